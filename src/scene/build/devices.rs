//! The coating, the viewer, the projectors and the occluders.

use super::{Checker, MAX_SENSITIVITY, SCALE_RANGE};
use crate::model::devices::{Intensity, PhcMaterial, ProjectorModel};
use crate::model::geometry::Pose;
use crate::model::imaging::metrics::SSIM_MIN_SIDE;
use crate::model::imaging::{Camera, Projection};
use crate::model::transport::visibility::Occluder;
use crate::scene::{
    IntensityDef, MaterialDef, OccluderDef, ProjectionDef, ProjectorDef, SceneError, ViewerDef,
};

/// The model's photochromic material from the scene's.
pub(super) fn material(check: &Checker, m: &MaterialDef) -> Result<PhcMaterial, SceneError> {
    for c in 0..3 {
        let (hi, lo) = (m.r_max[c], m.r_min[c]);
        if !(hi > 0.0 && hi < 1.0) {
            return Err(check.fail(
                format!("material.r_max[{c}]"),
                format!(
                    "reflectance must lie in (0, 1), got {}",
                    crate::input::shown(hi)
                ),
            ));
        }
        if !(lo > 0.0 && lo <= hi) {
            return Err(check.fail(
                format!("material.r_min[{c}]"),
                format!(
                    "reflectance must lie in (0, r_max = {}], got {}",
                    crate::input::shown(hi),
                    crate::input::shown(lo)
                ),
            ));
        }
    }
    if !(m.sensitivity.is_finite() && (0.0..=MAX_SENSITIVITY).contains(&m.sensitivity)) {
        return Err(check.fail(
            "material.sensitivity",
            format!(
                "must be a number in [0, {MAX_SENSITIVITY:e}], got {}",
                crate::input::shown(m.sensitivity)
            ),
        ));
    }
    if let Some(t) = m.switching_time_s
        && !(t.is_finite() && t > 0.0)
    {
        return Err(check.fail(
            "material.switching_time_s",
            format!("must be positive, got {}", crate::input::shown(t)),
        ));
    }
    Ok(PhcMaterial {
        r_max: m.r_max,
        r_min: m.r_min,
        sensitivity: m.sensitivity,
        // Switching fully takes about three time constants.
        recovery_rate: m.switching_time_s.map_or(1.0 / 20.0, |t| 3.0 / t),
    })
}

pub(super) fn viewer(check: &Checker, v: &ViewerDef) -> Result<Camera, SceneError> {
    let (position, target, up) = check.orientation("viewer", v.position, v.look_at, v.up)?;
    check.resolution("viewer.resolution".into(), v.resolution)?;
    let side = SSIM_MIN_SIDE as u32;
    if v.resolution.0.min(v.resolution.1) < side {
        return Err(check.fail(
            "viewer.resolution",
            format!(
                "must be at least {side} x {side} pixels (SSIM's window is {side} pixels across, so a smaller image has no SSIM), got {} x {}",
                v.resolution.0, v.resolution.1
            ),
        ));
    }
    let projection = match v.projection {
        ProjectionDef::Orthographic { height } => {
            check.positive("viewer.projection.height".into(), height)?;
            Projection::Orthographic { height }
        }
        ProjectionDef::Perspective { fov_y_deg } => {
            check.within(
                "viewer.projection.fov_y_deg".into(),
                fov_y_deg,
                0.0,
                179.0,
                "an angle in (0, 179] degrees",
            )?;
            Projection::Perspective {
                fov_y: fov_y_deg.to_radians(),
                shift: (0.0, 0.0),
            }
        }
    };
    Ok(Camera::looking_at(
        position,
        target,
        up,
        projection,
        v.resolution,
    ))
}

pub(super) fn projector(
    check: &Checker,
    i: usize,
    def: &ProjectorDef,
) -> Result<ProjectorModel, SceneError> {
    let field = format!("projectors[{i}]");
    let (position, target, up) = check.orientation(&field, def.position, def.look_at, def.up)?;
    check.resolution(format!("{field}.resolution"), def.resolution)?;
    let fov_y = lens(check, &field, def)?;
    check.within(format!("{field}.gamma"), def.gamma, 0.0, 10.0, "in (0, 10]")?;
    if !(def.black_level >= 0.0 && def.black_level < 1.0) {
        return Err(check.fail(
            format!("{field}.black_level"),
            format!(
                "must lie in [0, 1), got {}",
                crate::input::shown(def.black_level)
            ),
        ));
    }
    check.within(
        format!("{field}.uniformity"),
        def.uniformity,
        0.0,
        1.0,
        "a corner-to-centre brightness ratio in (0, 1]",
    )?;
    let mut model = ProjectorModel {
        name: def.name.clone(),
        position,
        rotation: Pose::looking_at(position, target, up),
        fov_y,
        resolution: def.resolution,
        gamma: def.gamma,
        black_level: def.black_level,
        power: 1.0,
        intensity: match def.intensity {
            IntensityDef::FlatField => Intensity::FlatField,
            IntensityDef::Constant => Intensity::Constant,
        },
        uniformity: def.uniformity,
        lens_shift: (def.lens_shift[0], def.lens_shift[1]),
    };
    model.power = power(check, &field, def, &model)?;
    Ok(model)
}

/// The vertical field of view (radians) of projector `field`'s lens, given as `fov_y_deg`
/// or `throw_ratio`, after checking that its shifted image stays in front of the lens.
fn lens(check: &Checker, field: &str, def: &ProjectorDef) -> Result<f64, SceneError> {
    let aspect = f64::from(def.resolution.0) / f64::from(def.resolution.1);
    let fov_y = match (def.fov_y_deg, def.throw_ratio) {
        (Some(fov_y_deg), None) => {
            check.within(
                format!("{field}.fov_y_deg"),
                fov_y_deg,
                0.0,
                179.0,
                "an angle in (0, 179] degrees",
            )?;
            fov_y_deg.to_radians()
        }
        (None, Some(throw_ratio)) => {
            check.within(
                format!("{field}.throw_ratio"),
                throw_ratio,
                0.01,
                100.0,
                "a distance-to-width ratio in (0.01, 100]",
            )?;
            ProjectorModel::fov_y_for_throw_ratio(throw_ratio, aspect)
        }
        (Some(_), Some(_)) => {
            return Err(check.fail(
                format!("{field}.throw_ratio"),
                "give either fov_y_deg or throw_ratio, not both",
            ));
        }
        (None, None) => {
            return Err(check.fail(
                format!("{field}.fov_y_deg"),
                "is missing: give the lens as fov_y_deg (degrees) or throw_ratio (distance over image width)",
            ));
        }
    };
    for (axis, shift) in ["right", "up"].iter().zip(def.lens_shift) {
        if !(shift.is_finite() && shift.abs() <= 2.0) {
            return Err(check.fail(
                format!("{field}.lens_shift"),
                format!(
                    "the {axis} shift must be in [-2, 2] image sizes, got {}",
                    crate::input::shown(shift)
                ),
            ));
        }
    }
    // The shifted image must stay in front of the lens.
    let half_tan = (0.5 * fov_y).tan();
    let widest = (def.lens_shift[0].abs() * 2.0 + 1.0) * half_tan * aspect;
    let tallest = (def.lens_shift[1].abs() * 2.0 + 1.0) * half_tan;
    if widest.atan().to_degrees() >= 89.5 || tallest.atan().to_degrees() >= 89.5 {
        // Unshifted, the lens and the image's shape put the edge there.
        if def.lens_shift == [0.0, 0.0] {
            let lens = if def.fov_y_deg.is_some() {
                "fov_y_deg"
            } else {
                "throw_ratio"
            };
            return Err(check.fail(
                format!("{field}.{lens}"),
                format!(
                    "with the resolution's aspect ratio ({}) the image's edge lies 90 degrees off the axis or beyond: give a narrower lens or a less elongated resolution",
                    crate::input::shown((aspect * 1000.0).round() / 1000.0)
                ),
            ));
        }
        return Err(check.fail(
            format!("{field}.lens_shift"),
            "moves the image's edge to 90 degrees off the axis or beyond: reduce the shift or the field of view",
        ));
    }
    Ok(fov_y)
}

/// The power (W/sr on the axis) of projector `field`, given as `power` or as `lumens`
/// (converted through `model`'s light distribution).
fn power(
    check: &Checker,
    field: &str,
    def: &ProjectorDef,
    model: &ProjectorModel,
) -> Result<f64, SceneError> {
    Ok(match (def.power, def.lumens) {
        (Some(power), None) => {
            brightness(check, format!("{field}.power"), power)?;
            power
        }
        (None, Some(lumens)) => {
            brightness(check, format!("{field}.lumens"), lumens)?;
            lumens / model.flux_per_unit_power()
        }
        (Some(_), Some(_)) => {
            return Err(check.fail(
                format!("{field}.lumens"),
                "give either power (W/sr on the axis) or lumens, not both",
            ));
        }
        (None, None) => {
            return Err(check.fail(
                format!("{field}.power"),
                "is missing: give the brightness as power (W/sr on the axis) or lumens",
            ));
        }
    })
}

/// A projector's brightness (or another light scale) must lie in [`SCALE_RANGE`].
pub(super) fn brightness(check: &Checker, field: String, value: f64) -> Result<(), SceneError> {
    if SCALE_RANGE.contains(&value) {
        Ok(())
    } else if value.is_finite() && value > 0.0 {
        Err(check.fail(
            field,
            format!(
                "must lie between {:e} and {:e}, got {}",
                SCALE_RANGE.start(),
                SCALE_RANGE.end(),
                crate::input::shown(value)
            ),
        ))
    } else {
        Err(check.fail(
            field,
            format!("must be positive, got {}", crate::input::shown(value)),
        ))
    }
}

pub(super) fn occluder(
    check: &Checker,
    i: usize,
    def: &OccluderDef,
) -> Result<Occluder, SceneError> {
    let field = format!("occluders[{i}]");
    match def {
        OccluderDef::Box { min, max } => {
            let lo = check.point(format!("{field}.min"), *min)?;
            let hi = check.point(format!("{field}.max"), *max)?;
            if !(lo.cmplt(hi).all()) {
                return Err(check.fail(
                    format!("{field}.max"),
                    format!("must exceed min on every axis: min {min:?}, max {max:?}"),
                ));
            }
            Ok(Occluder::Box { min: lo, max: hi })
        }
        OccluderDef::Mesh {
            vertices,
            triangles,
        } => {
            let vertices = vertices
                .iter()
                .enumerate()
                .map(|(k, v)| check.point(format!("{field}.vertices[{k}]"), *v))
                .collect::<Result<Vec<_>, _>>()?;
            if let Some((k, t)) = triangles
                .iter()
                .enumerate()
                .find(|(_, t)| t.iter().any(|&v| v as usize >= vertices.len()))
            {
                return Err(check.fail(
                    format!("{field}.triangles[{k}]"),
                    format!(
                        "{t:?} refers to a vertex beyond the {} given",
                        vertices.len()
                    ),
                ));
            }
            // A mesh of no triangle, or of triangles without area, hides nothing: an
            // occluder that was meant to and does not is a mistake, not a choice.
            let has_area = |t: &[u32; 3]| {
                let [a, b, c] = t.map(|v| vertices[v as usize]);
                (b - a).cross(c - a).length() > 0.0
            };
            if !triangles.iter().any(has_area) {
                return Err(check.fail(
                    format!("{field}.triangles"),
                    if triangles.is_empty() {
                        "is empty: the mesh hides nothing (give at least one triangle, or leave the occluder out)".to_string()
                    } else if triangles.len() == 1 {
                        "its one triangle has no area (its corners lie on a line or on one point), so the mesh hides nothing".to_string()
                    } else {
                        format!(
                            "none of its {} triangles has an area (their corners lie on a line or on one point), so the mesh hides nothing",
                            triangles.len()
                        )
                    },
                ));
            }
            Ok(Occluder::Mesh {
                vertices,
                triangles: triangles.clone(),
            })
        }
    }
}
