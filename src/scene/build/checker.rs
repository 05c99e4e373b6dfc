//! The field-level checks every part of a scene shares: numbers, points, orientations,
//! image sizes and names, each failing with the file and the field path.

use glam::DVec3;
use std::collections::HashMap;

use super::{MAX_METRES, MAX_PIXELS_ACROSS};
use crate::scene::SceneError;

/// The longest name a screen or projector may have (names become file names).
const MAX_NAME: usize = 64;

pub(in crate::scene) struct Checker<'a> {
    pub path: &'a str,
}

impl Checker<'_> {
    pub fn fail(&self, field: impl Into<String>, message: impl Into<String>) -> SceneError {
        SceneError::Invalid {
            path: self.path.to_string(),
            field: field.into(),
            message: message.into(),
        }
    }

    pub(super) fn positive(&self, field: String, value: f64) -> Result<(), SceneError> {
        if value.is_finite() && value > MAX_METRES {
            Err(self.fail(
                field,
                format!(
                    "must be at most {MAX_METRES:e} metres, got {}",
                    crate::input::shown(value)
                ),
            ))
        } else if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(self.fail(
                field,
                format!(
                    "must be a positive number of metres, got {}",
                    crate::input::shown(value)
                ),
            ))
        }
    }

    pub(super) fn within(
        &self,
        field: String,
        value: f64,
        lo: f64,
        hi: f64,
        what: &str,
    ) -> Result<(), SceneError> {
        if value.is_finite() && value > lo && value <= hi {
            Ok(())
        } else {
            Err(self.fail(
                field,
                format!("must be {what}, got {}", crate::input::shown(value)),
            ))
        }
    }

    pub(super) fn count(&self, field: String, value: u32) -> Result<(), SceneError> {
        if value == 0 {
            Err(self.fail(field, "must be at least 1 patch"))
        } else {
            Ok(())
        }
    }

    pub(super) fn finite(&self, field: String, values: &[f64]) -> Result<(), SceneError> {
        if values.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(self.fail(field, format!("must be finite, got {values:?}")))
        }
    }

    /// An image size: at least 1 x 1, at most [`MAX_PIXELS_ACROSS`] on a side.
    pub(super) fn resolution(
        &self,
        field: String,
        (width, height): (u32, u32),
    ) -> Result<(), SceneError> {
        if width == 0 || height == 0 {
            return Err(self.fail(field, "must be at least 1 x 1 pixels"));
        }
        if width.max(height) > MAX_PIXELS_ACROSS {
            return Err(self.fail(
                field,
                format!(
                    "must be at most {MAX_PIXELS_ACROSS} pixels on a side, got {width} x {height}"
                ),
            ));
        }
        Ok(())
    }

    /// Yaw, pitch and roll in degrees: finite, and within a million degrees.
    pub(super) fn angles(&self, field: String, angles: [f64; 3]) -> Result<DVec3, SceneError> {
        self.bounded(field, angles, 1e6, "degrees either way")
    }

    pub(super) fn point(&self, field: String, p: [f64; 3]) -> Result<DVec3, SceneError> {
        self.bounded(field, p, MAX_METRES, "m of the origin on each axis")
    }

    /// Three finite numbers of magnitude at most `bound` (`unit` says of what).
    pub(super) fn bounded(
        &self,
        field: String,
        values: [f64; 3],
        bound: f64,
        unit: &str,
    ) -> Result<DVec3, SceneError> {
        self.finite(field.clone(), &values)?;
        if values.iter().any(|v| v.abs() > bound) {
            return Err(self.fail(
                field,
                format!(
                    "must lie within {bound:e} {unit}, got [{}]",
                    values.map(crate::input::shown).join(", ")
                ),
            ));
        }
        Ok(DVec3::from_array(values))
    }

    pub(super) fn orientation(
        &self,
        field: &str,
        position: [f64; 3],
        look_at: [f64; 3],
        up: [f64; 3],
    ) -> Result<(DVec3, DVec3, DVec3), SceneError> {
        let p = self.point(format!("{field}.position"), position)?;
        let t = self.point(format!("{field}.look_at"), look_at)?;
        let u = self.point(format!("{field}.up"), up)?;
        let forward = t - p;
        if forward.length() < 1e-9 {
            return Err(self.fail(format!("{field}.look_at"), "must differ from position"));
        }
        if forward.normalize().cross(u).length() < 1e-6 {
            return Err(self.fail(
                format!("{field}.up"),
                "must not be parallel to the viewing direction",
            ));
        }
        Ok((p, t, u))
    }

    /// A name that becomes part of file names and CSV fields: short, of letters, digits,
    /// spaces, `-`, `_` and `.`, not starting with a dot or a space nor ending with either,
    /// and unique among its kind whatever the case of its letters.
    pub(super) fn name(
        &self,
        field: String,
        name: &str,
        taken: &mut HashMap<String, String>,
    ) -> Result<(), SceneError> {
        let allowed = |c: char| c.is_ascii_alphanumeric() || matches!(c, ' ' | '-' | '_' | '.');
        let problem = if name.trim().is_empty() {
            Some("must not be empty".to_string())
        } else if name.chars().count() > MAX_NAME {
            Some(format!("must be at most {MAX_NAME} characters long"))
        } else if name.starts_with('.') {
            Some("must not start with '.'".to_string())
        } else if let Some(c) = name.chars().find(|&c| !allowed(c)) {
            Some(format!(
                "may hold only ASCII letters and digits, spaces, '-', '_' and '.', not '{}' (names become file names)",
                crate::input::shown_char(c)
            ))
        } else if name.starts_with(' ') || name.ends_with([' ', '.']) {
            // Windows drops a file name's trailing spaces and dots: `front ` would be
            // `front`'s file there, and a space at either end is seldom meant.
            Some(
                "must not begin with a space or end with a space or '.' (names become file names)"
                    .to_string(),
            )
        } else if let Some(other) = taken.get(&name.to_ascii_lowercase()) {
            // File systems that ignore case (macOS's, Windows') would make `front` and
            // `FRONT` one file.
            Some(if other == name {
                "is used twice (names become file names and must be unique)".to_string()
            } else {
                format!(
                    "differs from `{other}` only in upper and lower case (names become file names, and where a file system ignores case those are one file)"
                )
            })
        } else {
            taken.insert(name.to_ascii_lowercase(), name.to_string());
            None
        };
        match problem {
            Some(problem) => Err(self.fail(
                field,
                format!("`{}` {problem}", crate::input::excerpt(name)),
            )),
            None => Ok(()),
        }
    }
}
