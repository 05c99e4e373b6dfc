//! The memory a scene will need, estimated from its declared counts before anything is
//! allocated, so that a scene too large for the machine is refused with what it needs
//! instead of aborting half way through (an LED fit of 160,000 LEDs alone would ask for
//! 200 GB).

use super::SceneError;
use super::build::Checker;
use crate::model::devices::ProjectorModel;
use crate::model::geometry::PlacedScreen;
use crate::model::imaging::Camera;
use crate::model::imaging::render::Hit;
use crate::model::transport::OperatorChoice;

/// Bytes per patch of everything kept per patch: the patch table (centre, normal, area,
/// cell, grid: about 150 bytes) and the few dozen per-patch fields a method holds at once
/// (three channels of `f64` each).
const PER_PATCH: u64 = 1024;

/// Bytes per viewer pixel: the ray hit, and the images rendered from it (perceived, target,
/// difference, intensity, reflectance, UV: three `f64` each), plus the resampled target.
const PER_VIEWER_PIXEL: u64 = (std::mem::size_of::<Option<Hit>>() + 8 * 24 + 12) as u64;

/// Bytes per projector pixel: the ray hit and the rendered image.
const PER_PROJECTOR_PIXEL: u64 = (std::mem::size_of::<Option<Hit>>() + 24 + 3) as u64;

/// One large allocation: what it is for, the field that sets its size, and its bytes.
struct Part {
    what: String,
    field: String,
    bytes: u128,
}

/// The large allocations a scene needs.
pub(super) struct MemoryEstimate {
    parts: Vec<Part>,
}

fn gib(bytes: u128) -> String {
    let gib = bytes as f64 / f64::from(1u32 << 30);
    if gib >= 1.0 {
        format!("{gib:.1} GiB")
    } else {
        format!("{:.0} MiB", bytes as f64 / f64::from(1u32 << 20))
    }
}

impl MemoryEstimate {
    /// Refuses a patch count whose form-factor operator cannot fit: the first and largest
    /// of the costs, checked as soon as the patch count is known.
    pub fn check_form_factors(
        check: &Checker,
        operator: OperatorChoice,
        (patches, occluded): (u64, bool),
        memory: u64,
    ) -> Result<(), SceneError> {
        let needed = operator.estimated_bytes(patches, occluded);
        if needed > u128::from(memory) {
            let what = match operator {
                OperatorChoice::Dense => {
                    format!("a {patches} x {patches} dense form-factor matrix")
                }
                OperatorChoice::Compressed { .. } => "a compressed form-factor operator".into(),
            };
            let advice = match operator {
                OperatorChoice::Dense => {
                    "use fewer patches or `solver: Solver(operator: Compressed())`"
                }
                OperatorChoice::Compressed { .. } => "use fewer patches",
            };
            return Err(check.fail(
                "screens",
                format!(
                    "{patches} patches need {what} of about {}, but only {} of memory is available; {advice}",
                    gib(needed),
                    gib(u128::from(memory))
                ),
            ));
        }
        Ok(())
    }

    /// The estimate for `screens`, LED arrays given as `(surface name, LED count)`, the
    /// viewer and the projectors.
    pub fn of(
        (operator, occluded): (OperatorChoice, bool),
        screens: &[PlacedScreen],
        led_arrays: &[(&str, u64)],
        viewer: &Camera,
        projectors: &[ProjectorModel],
    ) -> Self {
        let surfaces: Vec<(String, u64)> = screens
            .iter()
            .flat_map(|screen| {
                screen.shape.local_surfaces().into_iter().map(|s| {
                    let name = if s.face.is_empty() {
                        screen.name.clone()
                    } else {
                        format!("{}/{}", screen.name, s.face)
                    };
                    (name, u64::from(s.columns) * u64::from(s.rows))
                })
            })
            .collect();
        let n: u64 = surfaces.iter().map(|(_, count)| count).sum();
        let largest_surface = surfaces.iter().map(|(_, c)| *c).max().unwrap_or(0);
        let k: u64 = led_arrays.iter().map(|(_, count)| count).sum();
        let mut parts = vec![
            Part {
                what: format!("{} form factors of {n} patches", operator.kind()),
                field: "screens".into(),
                bytes: operator.estimated_bytes(n, occluded),
            },
            Part {
                what: format!("per-patch fields of {n} patches"),
                field: "screens".into(),
                bytes: u128::from(n) * u128::from(PER_PATCH),
            },
        ];
        if k > 0 {
            // The array with the most LEDs is the field to change.
            let largest = led_arrays
                .iter()
                .enumerate()
                .max_by_key(|(_, (_, count))| *count)
                .map_or(0, |(i, _)| i);
            let field = format!("leds[{largest}].layout");
            // The LED fit's K x K normal matrix and its damped copy; the influence is K x N.
            parts.push(Part {
                what: format!("LED fit for {k} LEDs"),
                field: field.clone(),
                bytes: 2 * u128::from(k) * u128::from(k) * 8,
            });
            parts.push(Part {
                what: format!("LED influence of {k} LEDs on {n} patches"),
                field: field.clone(),
                bytes: u128::from(k) * u128::from(n) * 4,
            });
            // Each patch's list of the LEDs that reach it: at most every LED behind its surface.
            let sparse: u128 = led_arrays
                .iter()
                .map(|(surface, count)| {
                    let covered = surfaces
                        .iter()
                        .find(|(name, _)| name == surface)
                        .map_or(largest_surface, |(_, c)| *c);
                    u128::from(*count) * u128::from(covered) * 16
                })
                .sum();
            parts.push(Part {
                what: "LED fit's sparse model".into(),
                field,
                bytes: sparse,
            });
        }
        let (w, h) = viewer.resolution;
        parts.push(Part {
            what: format!("viewer images of {w} x {h} pixels"),
            field: "viewer.resolution".into(),
            bytes: u128::from(w) * u128::from(h) * u128::from(PER_VIEWER_PIXEL),
        });
        for (i, projector) in projectors.iter().enumerate() {
            let (w, h) = projector.resolution;
            parts.push(Part {
                what: format!("projector `{}` image of {w} x {h} pixels", projector.name),
                field: format!("projectors[{i}].resolution"),
                bytes: u128::from(w) * u128::from(h) * u128::from(PER_PROJECTOR_PIXEL),
            });
        }
        Self { parts }
    }

    /// Total bytes.
    pub fn total(&self) -> u128 {
        self.parts.iter().map(|p| p.bytes).sum()
    }

    /// Refuses the scene when the estimate exceeds `memory` bytes, naming the field of the
    /// largest part and listing the parts over a hundredth of the total.
    pub fn check(&self, check: &Checker, memory: u64) -> Result<(), SceneError> {
        let total = self.total();
        if total <= u128::from(memory) {
            return Ok(());
        }
        let mut parts: Vec<&Part> = self.parts.iter().collect();
        parts.sort_by_key(|p| std::cmp::Reverse(p.bytes));
        let listed: Vec<String> = parts
            .iter()
            .filter(|p| p.bytes * 100 >= total)
            .map(|p| format!("{} {}", p.what, gib(p.bytes)))
            .collect();
        Err(check.fail(
            parts[0].field.clone(),
            format!(
                "the scene needs about {} of memory ({}), but only {} is available",
                gib(total),
                listed.join(", "),
                gib(u128::from(memory))
            ),
        ))
    }
}
