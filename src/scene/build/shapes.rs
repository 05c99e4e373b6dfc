//! The screens' shapes, and the patches they are cut into.

use super::Checker;
use crate::model::geometry::overlap::{OverlapKind, first_overlap};
use crate::model::geometry::{CaveFaces, PatchTable, PlacedScreen, ScreenShape};
use crate::scene::{CaveFace, SceneError, ShapeDef};

pub(super) fn shape(
    check: &Checker,
    field: &str,
    def: &ShapeDef,
) -> Result<ScreenShape, SceneError> {
    let f = |name: &str| format!("{field}.{name}");
    let grid = |columns, rows| {
        check.count(f("columns"), columns)?;
        check.count(f("rows"), rows)
    };
    Ok(match *def {
        ShapeDef::Corner {
            wall_width,
            height,
            columns,
            rows,
        } => {
            check.positive(f("wall_width"), wall_width)?;
            check.positive(f("height"), height)?;
            grid(columns, rows)?;
            if columns % 2 != 0 {
                return Err(check.fail(
                    f("columns"),
                    format!("counts patches across both walls and must be even, got {columns}"),
                ));
            }
            ScreenShape::Corner {
                wall_width,
                height,
                columns,
                rows,
            }
        }
        ShapeDef::Cave {
            width,
            height,
            depth,
            ref faces,
            patches_per_metre,
        } => {
            check.positive(f("width"), width)?;
            check.positive(f("height"), height)?;
            check.positive(f("depth"), depth)?;
            let longest = width.max(height).max(depth);
            patch_density(check, f("patches_per_metre"), patches_per_metre, longest)?;
            ScreenShape::Cave {
                width,
                height,
                depth,
                faces: cave_faces(check, field, faces)?,
                patches_per_metre,
            }
        }
        ShapeDef::Cylinder {
            radius,
            height,
            angle_deg,
            columns,
            rows,
        } => {
            check.positive(f("radius"), radius)?;
            check.positive(f("height"), height)?;
            check.within(
                f("angle_deg"),
                angle_deg,
                0.0,
                360.0,
                "an angle in (0, 360] degrees",
            )?;
            grid(columns, rows)?;
            under_half_turn(check, f("columns"), angle_deg, columns)?;
            ScreenShape::Cylinder {
                radius,
                height,
                angle: angle_deg.to_radians(),
                columns,
                rows,
            }
        }
        ShapeDef::Dome {
            radius,
            cap_angle_deg,
            columns,
            rows,
        } => {
            check.positive(f("radius"), radius)?;
            check.within(
                f("cap_angle_deg"),
                cap_angle_deg,
                0.0,
                180.0,
                "an angle in (0, 180] degrees",
            )?;
            grid(columns, rows)?;
            under_half_turn(check, f("columns"), 360.0, columns)?;
            under_half_turn(check, f("rows"), cap_angle_deg, rows)?;
            ScreenShape::Dome {
                radius,
                cap_angle: cap_angle_deg.to_radians(),
                columns,
                rows,
            }
        }
        ShapeDef::Sphere {
            radius,
            columns,
            rows,
        } => {
            check.positive(f("radius"), radius)?;
            grid(columns, rows)?;
            under_half_turn(check, f("columns"), 360.0, columns)?;
            under_half_turn(check, f("rows"), 180.0, rows)?;
            ScreenShape::Sphere {
                radius,
                columns,
                rows,
            }
        }
    })
}

/// Refuses a CAVE's patch density that is not a positive number, or one that cuts its
/// longest side (`longest` metres) into more patches than a side's count holds.
fn patch_density(
    check: &Checker,
    field: String,
    per_metre: f64,
    longest: f64,
) -> Result<(), SceneError> {
    if !(per_metre.is_finite() && per_metre > 0.0) {
        return Err(check.fail(
            field,
            format!("must be positive, got {}", crate::input::shown(per_metre)),
        ));
    }
    let across = (longest * per_metre).round();
    if across > f64::from(u32::MAX) {
        return Err(check.fail(
            field,
            format!(
                "{} patches per metre cut the {} m side into {} patches, more than {} (the most a side holds); the memory check refuses far fewer",
                crate::input::shown(per_metre),
                crate::input::shown(longest),
                crate::input::shown(across),
                u32::MAX
            ),
        ));
    }
    Ok(())
}

/// Refuses `count` patches across `degrees` of a curve (the field `field`) when each spans
/// half a turn or more: its corners are then in one line or on one diameter, and the quad
/// the viewer and the projectors see of it is empty or flat through the axis (a whole
/// cylinder in one column renders as nothing).
fn under_half_turn(
    check: &Checker,
    field: String,
    degrees: f64,
    count: u32,
) -> Result<(), SceneError> {
    let each = degrees / f64::from(count);
    if each >= 180.0 {
        return Err(check.fail(
            field,
            format!(
                "{count} patch(es) across {} degrees span {} degrees each; a curved patch must span less than 180 degrees (at least {} here)",
                crate::input::shown(degrees),
                crate::input::shown(each),
                (degrees / 180.0).floor() as u64 + 1
            ),
        ));
    }
    Ok(())
}

fn cave_faces(check: &Checker, field: &str, faces: &[CaveFace]) -> Result<CaveFaces, SceneError> {
    if faces.is_empty() {
        return Err(check.fail(format!("{field}.faces"), "a CAVE needs at least one face"));
    }
    let mut set = CaveFaces {
        front: false,
        left: false,
        right: false,
        floor: false,
        ceiling: false,
    };
    for (i, face) in faces.iter().enumerate() {
        let slot = match face {
            CaveFace::Front => &mut set.front,
            CaveFace::Left => &mut set.left,
            CaveFace::Right => &mut set.right,
            CaveFace::Floor => &mut set.floor,
            CaveFace::Ceiling => &mut set.ceiling,
        };
        if *slot {
            return Err(check.fail(
                format!("{field}.faces[{i}]"),
                format!("{face:?} is listed twice"),
            ));
        }
        *slot = true;
    }
    Ok(set)
}

/// The smallest a patch may be across, as a fraction of its distance from the origin.
/// Below it the differences of nearby points' coordinates, which the form factors between
/// neighbouring patches are computed from, have lost most of their digits.
const MIN_RELATIVE_PATCH_SIZE: f64 = 1e-6;

/// The smallest a surface may be, metres along its longer side: the pixels' rays are
/// cast in single precision, and against the triangles of a screen a few micrometres
/// across, seen from tenths of a metre, they no longer meet it (any projection screen is
/// centimetres across at least).
const MIN_SURFACE_SIZE: f64 = 1e-3;

/// Refuses a surface under [`MIN_SURFACE_SIZE`], or one whose smallest patch is below
/// [`MIN_RELATIVE_PATCH_SIZE`] of its distance from the origin.
pub(super) fn check_patch_sizes(check: &Checker, patches: &PatchTable) -> Result<(), SceneError> {
    for surface in &patches.surfaces {
        let first = surface.first_patch;
        let count = surface.columns as usize * surface.rows as usize;
        let Some((x, size)) = (first..first + count)
            .map(|x| (x, patches.areas[x].sqrt()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
        else {
            continue;
        };
        let distance = patches.centres[x].length();
        let (along_u, along_v) = surface.surface.extent();
        if along_u.max(along_v) < MIN_SURFACE_SIZE {
            return Err(check.fail(
                format!("screens[{}].shape", surface.screen),
                format!(
                    "`{}` is {} m across: too small for the rays that render it (at least {MIN_SURFACE_SIZE} m)",
                    surface.name,
                    crate::input::shown(along_u.max(along_v))
                ),
            ));
        }
        let large_enough = size > 0.0 && size >= MIN_RELATIVE_PATCH_SIZE * distance.max(size);
        if !large_enough {
            return Err(check.fail(
                format!("screens[{}].shape", surface.screen),
                format!(
                    "`{}` has patches {}, {distance:.3} m from the origin: too small for the form factors between them to be computed (at least {MIN_RELATIVE_PATCH_SIZE:e} of that distance across); make the screen larger or its patches fewer",
                    surface.name,
                    if size > 0.0 {
                        format!("{size:.3e} m across")
                    } else {
                        "of no area".into()
                    }
                ),
            ));
        }
    }
    Ok(())
}

/// Refuses two screens in one place: one lying on the other, or passing through it (see
/// [`first_overlap`] for what counts; screens that only touch are fine).
pub(super) fn check_screens_apart(
    check: &Checker,
    screens: &[PlacedScreen],
    patches: &PatchTable,
) -> Result<(), SceneError> {
    let Some(overlap) = first_overlap(patches) else {
        return Ok(());
    };
    let screen = |x: usize| {
        let index = patches.surface(x).screen;
        (index, screens[index].name.as_str())
    };
    let (mut first, mut second) = (screen(overlap.patch), screen(overlap.other));
    // The later screen is named as the one at fault: it is the one more likely added last.
    if second.0 < first.0 {
        std::mem::swap(&mut first, &mut second);
    }
    let ((a, a_name), (b, b_name)) = (first, second);
    let at = patches.centres[overlap.other];
    let at = format!("({:.3}, {:.3}, {:.3}) m", at.x, at.y, at.z);
    let message = match overlap.kind {
        OverlapKind::Coincident => format!(
            "`{b_name}` lies on screens[{a}] `{a_name}` near {at}, facing the same way: both would take the projectors' light and both be seen; move or remove one"
        ),
        OverlapKind::Crossing => format!(
            "`{b_name}` and screens[{a}] `{a_name}` pass through each other near {at}: screens do not block light in the model, so light would cross where they cut; shorten or move one so that they only touch"
        ),
    };
    Err(check.fail(format!("screens[{b}]"), message))
}
