//! The LED arrays: their spread, the count their layout declares, and the LEDs placed
//! behind their surface.

use super::Checker;
use super::devices::brightness;
use crate::model::devices::led::{self, Led, LedArray, LedSpread};
use crate::model::geometry::PatchTable;
use crate::scene::{LedArrayDef, LedLayoutDef, LedSpreadDef, SceneError};

/// The narrowest Gaussian spot, metres: far below any LED's, and far above where its
/// square underflows.
const MIN_SIGMA: f64 = 1e-9;

/// The spread of an LED array.
pub(super) fn led_spread(
    check: &Checker,
    field: &str,
    def: &LedArrayDef,
) -> Result<LedSpread, SceneError> {
    check.positive(format!("{field}.depth"), def.depth)?;
    brightness(check, format!("{field}.peak"), def.peak)?;
    match def.spread {
        LedSpreadDef::Gaussian { sigma } => {
            check.positive(format!("{field}.spread.sigma"), sigma)?;
            // Below about 1e-162 m, 2 sigma^2 underflows to zero and the spot is NaN.
            if sigma < MIN_SIGMA {
                return Err(check.fail(
                    format!("{field}.spread.sigma"),
                    format!(
                        "must be at least {} m (a nanometre), got {}",
                        crate::input::shown(MIN_SIGMA),
                        crate::input::shown(sigma)
                    ),
                ));
            }
            Ok(LedSpread::Gaussian { sigma })
        }
        LedSpreadDef::PointSource { exponent } => {
            if !(exponent.is_finite() && exponent >= 0.0) {
                return Err(check.fail(
                    format!("{field}.spread.exponent"),
                    format!(
                        "must be non-negative, got {}",
                        crate::input::shown(exponent)
                    ),
                ));
            }
            Ok(LedSpread::PointSource { exponent })
        }
    }
}

/// The number of LEDs a layout declares, checked for sense but not yet placed.
pub(super) fn declared_leds(
    check: &Checker,
    field: &str,
    layout: &LedLayoutDef,
) -> Result<u64, SceneError> {
    match layout {
        LedLayoutDef::Honeycomb {
            pitch,
            columns,
            rows,
            offset,
        } => {
            check.positive(format!("{field}.layout.pitch"), *pitch)?;
            check.finite(format!("{field}.layout.offset"), &[offset.0, offset.1])?;
            if *columns == 0 || *rows == 0 {
                return Err(check.fail(
                    format!("{field}.layout"),
                    "needs at least one column and one row",
                ));
            }
            Ok(u64::from(*columns) * u64::from(*rows))
        }
        LedLayoutDef::Even { count } => {
            if *count == 0 {
                return Err(check.fail(format!("{field}.layout.count"), "must be at least 1 LED"));
            }
            Ok(u64::from(*count))
        }
        LedLayoutDef::Explicit { positions } => {
            if positions.is_empty() {
                return Err(check.fail(format!("{field}.layout.positions"), "lists no LED"));
            }
            for (k, &(s, t)) in positions.iter().enumerate() {
                check.finite(format!("{field}.layout.positions[{k}]"), &[s, t])?;
            }
            Ok(positions.len() as u64)
        }
    }
}

/// Places the LEDs of one array behind surface `surface_index`.
pub(super) fn place_leds(
    check: &Checker,
    field: &str,
    def: &LedArrayDef,
    patches: &PatchTable,
    surface_index: usize,
) -> Result<Vec<Led>, SceneError> {
    let (length_u, length_v) = patches.surfaces[surface_index].surface.extent();
    match &def.layout {
        LedLayoutDef::Honeycomb {
            pitch,
            columns,
            rows,
            offset,
        } => {
            let leds = led::honeycomb(
                patches,
                surface_index,
                *pitch,
                *columns,
                *rows,
                *offset,
                def.depth,
            );
            let wanted = u64::from(*columns) * u64::from(*rows);
            let outside = wanted - leds.len() as u64;
            if outside > 0 {
                return Err(check.fail(
                    format!("{field}.layout"),
                    format!(
                        "{outside} of the {wanted} LEDs fall outside `{}` ({length_u:.4} x {length_v:.4} m): LEDs must be behind the screen; reduce pitch, columns or rows",
                        def.surface
                    ),
                ));
            }
            Ok(leds)
        }
        LedLayoutDef::Even { count } => Ok(led::even_positions(length_u, length_v, *count)
            .into_iter()
            .filter_map(|(s, t)| led::led_at(patches, surface_index, s, t, def.depth))
            .collect()),
        LedLayoutDef::Explicit { positions } => positions
            .iter()
            .enumerate()
            .map(|(k, &(s, t))| {
                led::led_at(patches, surface_index, s, t, def.depth).ok_or_else(|| {
                    check.fail(
                        format!("{field}.layout.positions[{k}]"),
                        format!(
                            "({}, {}) is not behind `{}`, whose surface spans (0..{length_u:.4}, 0..{length_v:.4}) m",
                            crate::input::shown(s),
                            crate::input::shown(t),
                            def.surface
                        ),
                    )
                })
            })
            .collect(),
    }
}

/// The index of the surface called `name`, or an error listing the surfaces there are.
pub(super) fn surface_named(
    check: &Checker,
    field: &str,
    patches: &PatchTable,
    name: &str,
) -> Result<usize, SceneError> {
    patches
        .surfaces
        .iter()
        .position(|s| s.name == name)
        .ok_or_else(|| {
            let known: Vec<&str> = patches.surfaces.iter().map(|s| s.name.as_str()).collect();
            check.fail(
                format!("{field}.surface"),
                format!(
                    "no surface called `{name}`; the scene has: {}",
                    known.join(", ")
                ),
            )
        })
}

/// How many of an array's LEDs reach no patch centre of their surface (their weight on
/// every centre is below `e^-32` of their peak, where a Gaussian spot's reach of 8 sigma
/// ends; a point source of a very high exponent too): they would change nothing. The
/// nearest centre to an LED is that of the patch in front of it or of one of its grid
/// neighbours.
fn leds_reaching_no_patch(patches: &PatchTable, array: &LedArray) -> usize {
    let negligible = array.peak * (-32.0f64).exp();
    (0..array.leds.len())
        .filter(|&k| {
            let led = &array.leds[k];
            let grid = &patches.surfaces[led.surface];
            let front = front_patch(patches, led);
            let (i, j) = patches.grid[front];
            let (i, j) = (i64::from(i), i64::from(j));
            let near = (j - 1..=j + 1)
                .flat_map(|j| (i - 1..=i + 1).map(move |i| (i, j)))
                .filter(|&(i, j)| {
                    (0..i64::from(grid.columns)).contains(&i)
                        && (0..i64::from(grid.rows)).contains(&j)
                })
                .map(|(i, j)| grid.first_patch + (j * i64::from(grid.columns) + i) as usize);
            !near
                .into_iter()
                .any(|x| array.weight_at(k, patches.centres[x], patches.normals[x]) >= negligible)
        })
        .count()
}

/// The patch in front of `led`.
fn front_patch(patches: &PatchTable, led: &Led) -> usize {
    let (length_u, length_v) = patches.surfaces[led.surface].surface.extent();
    let (s, t) = led.coordinates;
    patches.patch_at(led.surface, s / length_u, t / length_v)
}

/// How many of `array`'s LEDs light a spot narrower than the patch in front of them (its
/// light falls to half within half the patch's side of the foot: the spot's full width at
/// half its peak is less than the patch): there the coating's reflectance varies across the
/// patch, which the patch model takes at the patch centre, and the image composed per point
/// departs from what the patches promise.
fn leds_narrower_than_their_patch(patches: &PatchTable, array: &LedArray) -> usize {
    (0..array.leds.len())
        .filter(|&k| {
            let led = &array.leds[k];
            let front = front_patch(patches, led);
            let normal = patches.normals[front];
            let aside = normal.any_orthonormal_vector() * (0.5 * patches.areas[front].sqrt());
            let peak = array.weight_at(k, led.foot, normal);
            array.weight_at(k, led.foot + aside, normal) < 0.5 * peak
        })
        .count()
}

/// What is odd about the spots of `array` (`field`, behind `surface`): LEDs that reach no
/// patch centre, and spots narrower than the patches in front of them.
pub(super) fn spot_warnings(
    field: &str,
    surface: &str,
    patches: &PatchTable,
    array: &LedArray,
) -> Vec<String> {
    let mut warnings = Vec::new();
    let idle = leds_reaching_no_patch(patches, array);
    if idle > 0 {
        warnings.push(format!(
            "{field}: {idle} of its {} LEDs reach no patch centre of `{surface}` (their spread is narrow against the patches), so they change nothing; widen the spread (a lower exponent for a point source) or cut the surface into finer patches",
            array.leds.len()
        ));
    }
    let narrow = leds_narrower_than_their_patch(patches, array);
    if narrow > 0 {
        warnings.push(format!(
            "{field}: {narrow} of its {} LEDs light spots narrower than the patch in front of them (their light falls to half within half its side), so the coating's reflectance varies across a patch, which the patches take at their centres: the image departs from the patch solution (widen the spread, or cut `{surface}` into finer patches)",
            array.leds.len()
        ));
    }
    warnings
}

/// The warning for two LEDs of `arrays` that stand at the same place behind a surface,
/// if any do: two LEDs where one is make the same spot, and the optimiser cannot tell them
/// apart.
pub(super) fn coincident_leds(arrays: &[LedArray]) -> Option<String> {
    let ((i, a), (j, b)) = first_coincident_pair(arrays)?;
    let (first, second) = if i == j {
        (format!("leds[{i}]: LEDs {a} and {b}"), "")
    } else {
        (
            format!("leds[{i}]'s LED {a} and leds[{j}]'s LED {b}"),
            " (two arrays on one surface)",
        )
    };
    Some(format!(
        "{first} stand at the same place (within a micrometre){second}, so they make one spot twice (check the layouts' pitch or positions)"
    ))
}

/// The first two LEDs (as `(array, LED)`, in scene order) of `arrays` that stand at the
/// same place, to a micrometre, behind one surface.
fn first_coincident_pair(arrays: &[LedArray]) -> Option<((usize, usize), (usize, usize))> {
    const APART: f64 = 1e-6;
    // A grid of cells a micrometre wide: a pair this close lies in neighbouring cells, so
    // each LED is compared with a few others, not with all (a CAVE wall's LEDs share an x).
    let cell = |p: glam::DVec3| (p / APART).floor().as_i64vec3();
    let led = |(i, k): (usize, usize)| &arrays[i].leds[k];
    let mut cells: std::collections::HashMap<glam::I64Vec3, Vec<(usize, usize)>> =
        std::collections::HashMap::new();
    for (i, array) in arrays.iter().enumerate() {
        for (k, this) in array.leds.iter().enumerate() {
            let home = cell(this.position);
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let near = cells.get(&(home + glam::I64Vec3::new(dx, dy, dz)));
                        if let Some(&earlier) = near.into_iter().flatten().find(|&&earlier| {
                            led(earlier).surface == this.surface
                                && led(earlier).position.distance(this.position) <= APART
                        }) {
                            return Some((earlier, (i, k)));
                        }
                    }
                }
            }
            cells.entry(home).or_default().push((i, k));
        }
    }
    None
}
