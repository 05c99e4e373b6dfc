//! Screens that occupy the same place: one lying on another, or passing through it.
//!
//! The light transport assumes that every screen is a separate surface in free space: two
//! screens on the same spot would both take the projectors' light and both be seen (the
//! light counted twice), and light passes through a screen that crosses another one,
//! because screens do not occlude each other. Both are mistakes in a scene (a screen copied
//! and not moved, a wall made too long), so [`first_overlap`] finds them before any work.
//!
//! Screens that only touch are fine: walls meeting along an edge, a partition standing on
//! a floor, two screens back to back (a thin wall seen from both sides), curved screens
//! touching along a line or at a point, parallel screens apart.
//!
//! How: every pair of patches of different screens near enough to meet is found through
//! hash grids of patch centres, one per size class (a coarse wall beside a fine floor is
//! not searched at the coarse wall's scale). For a pair, points of one patch (its centre,
//! its edges' midpoints, and its neighbours' centres) are measured against the other's
//! actual surface, not its tangent plane, so that curvature alone never looks like
//! contact:
//! * the patch lies on the other when all its points are within a hundredth of the
//!   patches' size (at most a millimetre) of the other's surface, with the same normals
//!   there, and one of them inside the other patch;
//! * it passes through when a segment between two of its points crosses the other's
//!   surface strictly (both ends off it) inside the other patch, and strictly inside the
//!   other's surface where the patch is on its boundary.

use std::collections::HashMap;

use glam::DVec3;
use rayon::prelude::*;

use super::{PatchTable, Surface};

/// How two screens overlap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OverlapKind {
    /// A patch of one screen lies on a patch of the other, both facing the same way.
    Coincident,
    /// One screen passes through a patch of the other (it continues on both sides).
    Crossing,
}

/// Two patches, of different screens, that overlap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Overlap {
    /// How they overlap.
    pub kind: OverlapKind,
    /// The patch that is lain on or passed through.
    pub patch: usize,
    /// The patch of the other screen that lies on it or passes through it.
    pub other: usize,
}

/// A patch lies on another when all its points are within this fraction of the smaller
/// patch's radius of the other's surface ...
const COINCIDENT_FRACTION: f64 = 0.01;

/// ... and within this many metres, whatever the patch size (a coarse preview of a wall
/// with a panel a few centimetres in front is two screens, not one).
const COINCIDENT_GAP: f64 = 1e-3;

/// Normals closer than this (cosine) at every point count as the same surface's.
const SAME_NORMAL: f64 = 0.99999;

/// A point within this fraction of a patch's radius of its surface is on it: touching is
/// not crossing.
const TOUCHING: f64 = 1e-6;

/// The first overlap of two screens found, or `None` when no two screens overlap. Patches
/// of one screen are never compared: a screen's own surfaces meet only along their seams.
pub fn first_overlap(patches: &PatchTable) -> Option<Overlap> {
    let screen_of = |x: usize| patches.surface(x).screen;
    let n = patches.len();
    if n == 0 || (0..n).all(|x| screen_of(x) == screen_of(0)) {
        return None;
    }
    let radii: Vec<f64> = (0..n).into_par_iter().map(|x| patches.radius(x)).collect();
    let smallest = radii
        .iter()
        .copied()
        .filter(|&r| r > 0.0)
        .fold(f64::INFINITY, f64::min);
    if !smallest.is_finite() {
        return None;
    }
    // Size class L holds the patches of radius up to `smallest * 2^L`; its grid's cells are
    // a little over three such radii across, so that every patch of the class within reach
    // of a smaller one (centres at most 1.01 (r_x + r_y + max(r_x, r_y)) apart, below)
    // is in one of the 27 cells around it.
    let level = |r: f64| (r / smallest).log2().ceil().max(0.0) as usize;
    let levels = radii.iter().map(|&r| level(r)).max().unwrap_or(0) + 1;
    let cell_size = |l: usize| 3.05 * smallest * 2f64.powi(l as i32);
    let cell = |p: DVec3, l: usize| (p / cell_size(l)).floor().as_i64vec3().to_array();
    let mut grids: Vec<HashMap<[i64; 3], Cell>> = vec![HashMap::new(); levels];
    for (x, &c) in patches.centres.iter().enumerate() {
        let l = level(radii[x]);
        let entry = grids[l].entry(cell(c, l)).or_insert_with(|| Cell {
            patches: Vec::new(),
            screen: Some(screen_of(x)),
        });
        entry.patches.push(x as u32);
        if entry.screen != Some(screen_of(x)) {
            entry.screen = None;
        }
    }
    // The 27 cells around a point (saturating: a key at the end of the range is its own
    // neighbour rather than an overflow).
    let around = |p: DVec3, l: usize| -> [[i64; 3]; 27] {
        let [cx, cy, cz] = cell(p, l);
        std::array::from_fn(|k| {
            let d = [k as i64 / 9 - 1, (k as i64 / 3) % 3 - 1, k as i64 % 3 - 1];
            [
                cx.saturating_add(d[0]),
                cy.saturating_add(d[1]),
                cz.saturating_add(d[2]),
            ]
        })
    };
    // Each pair is met from its smaller patch (the larger one's class or above; within a
    // class from the lower index), and tested both ways round.
    (0..n).into_par_iter().find_map_first(|y| {
        let centre = patches.centres[y];
        let own = std::cell::OnceCell::new();
        let level_y = level(radii[y]);
        (level_y..levels)
            .filter(|&l| !grids[l].is_empty())
            .find_map(|l| {
                let cells = around(centre, l).map(|key| grids[l].get(&key));
                // Most patches have only their own screen nearby.
                if cells
                    .iter()
                    .flatten()
                    .all(|c| c.screen == Some(screen_of(y)))
                {
                    return None;
                }
                cells
                    .iter()
                    .flatten()
                    .flat_map(|c| c.patches.iter().map(|&x| x as usize))
                    .filter(|&x| {
                        // A patch's points lie within two radii of its centre (its
                        // neighbours' centres), the other's surface within one.
                        let (rx, ry) = (radii[x], radii[y]);
                        (l > level_y || x > y)
                            && screen_of(x) != screen_of(y)
                            && centre.distance(patches.centres[x]) <= 1.01 * (rx + ry + rx.max(ry))
                    })
                    .find_map(|x| {
                        let found = |patch, other, kind| Overlap { kind, patch, other };
                        let probe = Probe::of(patches, x, radii[x]);
                        let own = own.get_or_init(|| Probe::of(patches, y, radii[y]));
                        probe
                            .overlap(own)
                            .map(|kind| found(x, y, kind))
                            .or_else(|| own.overlap(&probe).map(|kind| found(y, x, kind)))
                    })
            })
    })
}

/// The patches whose centres fall in one cell of a search grid, and their screen when
/// they all share one.
#[derive(Clone)]
struct Cell {
    patches: Vec<u32>,
    screen: Option<usize>,
}

/// What the tests need of one patch: its surface and cell, its tangent plane and how far
/// the patch bulges from it, and the points that stand for it.
struct Probe<'a> {
    surface: &'a Surface,
    /// The table, for the other surfaces of the patch's screen (a corner's other wall, a
    /// CAVE's other faces), which continue it past its surface's edges.
    patches: &'a PatchTable,
    /// The index of the patch's surface.
    surface_index: usize,
    cell: [f64; 4],
    /// Which of the cell's sides (u0, u1, v0, v1) lie on the surface's boundary.
    outer: [bool; 4],
    centre: DVec3,
    normal: DVec3,
    radius: f64,
    /// The largest distance of a corner from the tangent plane at the centre.
    bulge: f64,
    /// The centre, then the midpoints of the sides u0, u1, v0, v1, with their normals.
    points: [(DVec3, DVec3); 5],
    /// The centres of the grid neighbours along +u and +v, where there are any.
    neighbours: [Option<DVec3>; 2],
}

impl<'a> Probe<'a> {
    /// Patch `x`, whose [radius](PatchTable::radius) is `radius`.
    fn of(patches: &'a PatchTable, x: usize, radius: f64) -> Self {
        let grid = patches.surface(x);
        let surface = &grid.surface;
        let cell = patches.cells[x];
        let [u0, u1, v0, v1] = cell;
        let (um, vm) = (0.5 * (u0 + u1), 0.5 * (v0 + v1));
        let at = |u, v| {
            let p = surface.point(u, v);
            (p.position, p.normal)
        };
        let (i, j) = patches.grid[x];
        let centre = patches.centres[x];
        let normal = patches.normals[x];
        // The seam of a full turn (a sphere, a closed cylinder) is no edge of the surface.
        let closed = match *surface {
            Surface::Sphere { .. } => true,
            Surface::Cylinder { phi_span, .. } => phi_span.abs() >= std::f64::consts::TAU - 1e-9,
            Surface::Rectangle { .. } => false,
        };
        Self {
            surface,
            patches,
            surface_index: patches.surface_of[x] as usize,
            cell,
            outer: [
                i == 0 && !closed,
                i + 1 == grid.columns && !closed,
                j == 0,
                j + 1 == grid.rows,
            ],
            centre,
            normal,
            radius,
            bulge: patches
                .corners(x)
                .iter()
                .map(|p| (*p - centre).dot(normal).abs())
                .fold(0.0, f64::max),
            points: [at(um, vm), at(u0, vm), at(u1, vm), at(um, v0), at(um, v1)],
            neighbours: [
                (i + 1 < grid.columns).then(|| patches.centres[x + 1]),
                (j + 1 < grid.rows).then(|| patches.centres[x + grid.columns as usize]),
            ],
        }
    }

    /// How `other` overlaps this patch, if it does.
    fn overlap(&self, other: &Probe) -> Option<OverlapKind> {
        if self.lies_on_me(other) {
            return Some(OverlapKind::Coincident);
        }
        self.crossed_by(other).then_some(OverlapKind::Crossing)
    }

    /// Whether every point of `other` lies on this patch's surface, with the same normal,
    /// and one of them in this patch (strictly inside the surface: screens side by side in
    /// one plane only touch).
    fn lies_on_me(&self, other: &Probe) -> bool {
        // Cheap first: patches of one surface near each other face nearly the same way.
        if other.normal.dot(self.normal) < 0.9 {
            return false;
        }
        let gap = (COINCIDENT_FRACTION * self.radius.min(other.radius)).min(COINCIDENT_GAP);
        // And far off the tangent plane is far off the surface near it.
        let reach = 10.0 * self.bulge + gap;
        if other
            .points
            .iter()
            .any(|(p, _)| self.height(*p).abs() > reach)
        {
            return false;
        }
        let mut inside = false;
        for &(p, normal) in &other.points {
            let nearest = self.nearest(p);
            if nearest.point.distance(p) > gap || nearest.normal.dot(normal) < SAME_NORMAL {
                return false;
            }
            inside |= self.contains(nearest.uv, true);
        }
        inside
    }

    /// Whether a segment between two points of `other` crosses this patch's surface inside
    /// the patch, with both ends strictly off it.
    fn crossed_by(&self, other: &Probe) -> bool {
        let [(centre, _), (u0, _), (u1, _), (v0, _), (v1, _)] = other.points;
        let touching = TOUCHING * self.radius;
        let reach = 10.0 * self.bulge + touching;
        let segments = other
            .neighbours
            .iter()
            .flatten()
            .map(|&next| (centre, next))
            .chain([(u0, u1), (v0, v1)]);
        for (a, b) in segments {
            let (ha, hb) = (self.height(a), self.height(b));
            if (ha > reach && hb > reach) || (ha < -reach && hb < -reach) {
                continue;
            }
            let (sa, sb) = (self.signed_distance(a), self.signed_distance(b));
            if !((sa > touching && sb < -touching) || (sa < -touching && sb > touching)) {
                continue;
            }
            let through = a + (b - a) * (sa / (sa - sb));
            let uv = self.nearest(through).uv;
            // On the surface's edge, the screen may go on (a corner's fold): crossed there
            // too, unless the edge is the screen's own.
            if self.contains(uv, true) || (self.contains(uv, false) && self.continues_at(through)) {
                return true;
            }
        }
        false
    }

    /// Whether another surface of this patch's screen holds `p` (within touching distance,
    /// its edges included).
    fn continues_at(&self, p: DVec3) -> bool {
        let touching = 10.0 * TOUCHING * self.radius;
        let screen = self.patches.surfaces[self.surface_index].screen;
        // Looked up only here, on an edge crossing: a probe is built for every candidate.
        let siblings = self
            .patches
            .surfaces
            .iter()
            .enumerate()
            .filter(|&(k, other)| other.screen == screen && k != self.surface_index);
        siblings.into_iter().any(|(_, grid)| {
            let surface = &grid.surface;
            let (u, v) = surface.nearest_coordinates(p, 0.5);
            let inside = |t: f64| (-1e-9..=1.0 + 1e-9).contains(&t);
            inside(u) && inside(v) && surface.point(u, v).position.distance(p) <= touching
        })
    }

    /// Signed distance of `p` from the tangent plane at the centre.
    fn height(&self, p: DVec3) -> f64 {
        (p - self.centre).dot(self.normal)
    }

    /// Signed distance of `p` from the surface (positive in front), near this patch.
    fn signed_distance(&self, p: DVec3) -> f64 {
        let nearest = self.nearest(p);
        (p - nearest.point).dot(nearest.normal)
    }

    /// Whether the surface coordinates `uv` lie in this patch's cell. With `strictly`, a
    /// point on a side that is the surface's boundary is outside (screens meeting there
    /// only touch); other sides are shared with a neighbour, and count as inside.
    fn contains(&self, (u, v): (f64, f64), strictly: bool) -> bool {
        let [u0, u1, v0, v1] = self.cell;
        let (du, dv) = (1e-6 * (u1 - u0), 1e-6 * (v1 - v0));
        let margin = |outer: bool, d: f64| if strictly && outer { d } else { -d };
        u - u0 >= margin(self.outer[0], du)
            && u1 - u >= margin(self.outer[1], du)
            && v - v0 >= margin(self.outer[2], dv)
            && v1 - v >= margin(self.outer[3], dv)
    }

    /// The point of the surface (continued past its edges) nearest to `p`.
    fn nearest(&self, p: DVec3) -> Nearest {
        let [u0, u1, ..] = self.cell;
        let uv = self.surface.nearest_coordinates(p, 0.5 * (u0 + u1));
        let point = self.surface.point(uv.0, uv.1);
        Nearest {
            uv,
            point: point.position,
            normal: point.normal,
        }
    }
}

/// A surface point nearest to a given one.
struct Nearest {
    uv: (f64, f64),
    point: DVec3,
    normal: DVec3,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CaveFaces, PlacedScreen, Pose, ScreenShape};

    /// A flat wall (a CAVE's front face alone) centred on `centre`, facing +Z turned by
    /// `ypr` degrees, cut into patches of `1 / per_metre` metres.
    fn wall(width: f64, height: f64, per_metre: f64, centre: DVec3, ypr: DVec3) -> PlacedScreen {
        let turn = Pose::from_position_ypr_deg(DVec3::ZERO, ypr);
        // The front face lies at local z = -1, from y = 0 to y = height.
        let face_centre = turn.transform_vector(DVec3::new(0.0, 0.5 * height, -1.0));
        PlacedScreen {
            name: format!("wall at {centre}"),
            shape: ScreenShape::Cave {
                width,
                height,
                depth: 1.0,
                faces: CaveFaces::FRONT,
                patches_per_metre: per_metre,
            },
            pose: Pose::from_position_ypr_deg(centre - face_centre, ypr),
        }
    }

    fn placed(shape: ScreenShape, position: DVec3, ypr: DVec3) -> PlacedScreen {
        PlacedScreen {
            name: format!("{shape:?} at {position}"),
            shape,
            pose: Pose::from_position_ypr_deg(position, ypr),
        }
    }

    fn dome(radius: f64, cap_deg: f64, columns: u32, rows: u32) -> ScreenShape {
        ScreenShape::Dome {
            radius,
            cap_angle: cap_deg.to_radians(),
            columns,
            rows,
        }
    }

    /// A unit sphere of 24 x 12 patches.
    fn ball() -> ScreenShape {
        ScreenShape::Sphere {
            radius: 1.0,
            columns: 24,
            rows: 12,
        }
    }

    fn cylinder(columns: u32) -> ScreenShape {
        ScreenShape::Cylinder {
            radius: 1.0,
            height: 1.0,
            angle: 90f64.to_radians(),
            columns,
            rows: 10,
        }
    }

    fn overlap(screens: &[PlacedScreen]) -> Option<OverlapKind> {
        first_overlap(&PatchTable::build(screens)).map(|o| o.kind)
    }

    #[test]
    fn a_copied_screen_lies_on_the_original_even_shifted_or_finer() {
        let a = wall(2.0, 1.0, 4.0, DVec3::ZERO, DVec3::ZERO);
        assert_eq!(
            overlap(&[a.clone(), a.clone()]),
            Some(OverlapKind::Coincident)
        );
        // Half a patch across and up: every centre lies on a corner of the original's.
        let shifted = wall(2.0, 1.0, 4.0, DVec3::new(0.125, 0.125, 0.0), DVec3::ZERO);
        assert_eq!(
            overlap(&[a.clone(), shifted]),
            Some(OverlapKind::Coincident)
        );
        let finer = wall(0.5, 0.5, 14.0, DVec3::new(0.3, 0.1, 0.0), DVec3::ZERO);
        assert_eq!(overlap(&[a, finer]), Some(OverlapKind::Coincident));
    }

    #[test]
    fn a_wall_through_another_crosses_it_whether_or_not_its_patches_meet_the_plane() {
        let floor = wall(2.0, 2.0, 4.0, DVec3::ZERO, DVec3::ZERO);
        // Perpendicular, centred on the floor's plane: a patch edge lies in the plane.
        let through = wall(1.0, 1.0, 4.0, DVec3::ZERO, DVec3::new(90.0, 0.0, 0.0));
        assert_eq!(
            overlap(&[floor.clone(), through]),
            Some(OverlapKind::Crossing)
        );
        let off_grid = wall(
            1.0,
            1.0,
            5.0,
            DVec3::new(0.1, 0.0, 0.03),
            DVec3::new(90.0, 0.0, 0.0),
        );
        assert_eq!(overlap(&[floor, off_grid]), Some(OverlapKind::Crossing));
    }

    #[test]
    fn screens_that_only_touch_do_not_overlap() {
        let floor = wall(2.0, 2.0, 4.0, DVec3::ZERO, DVec3::ZERO);
        // A partition standing on the floor's plane, along its edge.
        let standing = wall(
            1.0,
            1.0,
            4.0,
            DVec3::new(0.0, 0.0, 0.5),
            DVec3::new(90.0, 0.0, 0.0),
        );
        assert_eq!(overlap(&[floor.clone(), standing]), None);
        // Side by side in one plane, sharing an edge.
        let beside = wall(2.0, 2.0, 2.5, DVec3::new(2.0, 0.0, 0.0), DVec3::ZERO);
        assert_eq!(overlap(&[floor.clone(), beside]), None);
        // Back to back: a thin wall seen from both sides.
        let back = wall(2.0, 2.0, 4.0, DVec3::ZERO, DVec3::new(180.0, 0.0, 0.0));
        assert_eq!(overlap(&[floor.clone(), back]), None);
        // Parallel, 10 cm in front: far beyond a hundredth of the patches' size (and a
        // millimetre).
        let front = wall(2.0, 2.0, 4.0, DVec3::new(0.0, 0.0, 0.1), DVec3::ZERO);
        assert_eq!(overlap(&[floor, front]), None);
    }

    #[test]
    fn curved_copies_and_curved_screens_that_cut_each_other_are_found() {
        let at = |x: f64, ypr: DVec3, shape: ScreenShape| placed(shape, DVec3::X * x, ypr);
        let half = dome(1.0, 90.0, 24, 12);
        assert_eq!(
            overlap(&[
                at(0.0, DVec3::ZERO, half.clone()),
                at(0.0, DVec3::ZERO, half.clone())
            ]),
            Some(OverlapKind::Coincident)
        );
        // A smaller cap inside the hemisphere, cut differently.
        assert_eq!(
            overlap(&[
                at(0.0, DVec3::ZERO, half.clone()),
                at(0.0, DVec3::ZERO, dome(1.0, 60.0, 50, 20))
            ]),
            Some(OverlapKind::Coincident)
        );
        let sphere = ball();
        // Turned about its pole by half a column: every patch centre on a seam.
        assert_eq!(
            overlap(&[
                at(0.0, DVec3::ZERO, sphere.clone()),
                at(0.0, DVec3::new(0.0, 0.0, 7.5), sphere.clone())
            ]),
            Some(OverlapKind::Coincident)
        );
        assert_eq!(
            overlap(&[
                at(0.0, DVec3::ZERO, half.clone()),
                at(0.6, DVec3::ZERO, half.clone())
            ]),
            Some(OverlapKind::Crossing)
        );
        assert_eq!(
            overlap(&[
                at(0.0, DVec3::ZERO, sphere),
                at(0.5, DVec3::new(40.0, 0.0, 0.0), half)
            ]),
            Some(OverlapKind::Crossing)
        );
        // A partition through the fold of a corner: the sheet goes on across the fold.
        let corner = placed(
            ScreenShape::Corner {
                wall_width: 0.07,
                height: 0.1,
                columns: 84,
                rows: 60,
            },
            DVec3::ZERO,
            DVec3::ZERO,
        );
        let through_fold = wall(
            0.05,
            0.1,
            200.0,
            DVec3::new(0.0, 0.05, -0.005),
            DVec3::new(90.0, 0.0, 0.0),
        );
        assert_eq!(
            overlap(&[corner.clone(), through_fold]),
            Some(OverlapKind::Crossing)
        );
        // Behind the fold, touching it: fine.
        let behind_fold = wall(
            0.03,
            0.1,
            200.0,
            DVec3::new(0.0, 0.05, -0.015),
            DVec3::new(90.0, 0.0, 0.0),
        );
        assert_eq!(overlap(&[corner, behind_fold]), None);
        // Two walls of one patch each, in an X.
        let coarse = |yaw: f64| wall(1.0, 1.0, 1.0, DVec3::ZERO, DVec3::new(yaw, 0.0, 0.0));
        assert_eq!(
            overlap(&[coarse(45.0), coarse(-45.0)]),
            Some(OverlapKind::Crossing)
        );
    }

    #[test]
    fn curved_screens_touching_along_a_line_or_at_a_point_do_not_overlap() {
        // Two cylinder sections back to back, touching along x = 0, z = -1, at column
        // counts that put a patch centre on the line and that do not.
        for columns in [25, 30, 44, 45] {
            let a = placed(cylinder(30), DVec3::ZERO, DVec3::ZERO);
            let b = placed(
                cylinder(columns),
                DVec3::new(0.0, 0.0, -2.0),
                DVec3::new(180.0, 0.0, 0.0),
            );
            assert_eq!(overlap(&[a, b]), None, "{columns} columns");
        }
        // A dome's pole resting on a wall that faces the same way as the dome's inside.
        let floor = wall(4.0, 4.0, 10.0, DVec3::ZERO, DVec3::ZERO);
        let bowl = placed(
            dome(1.0, 60.0, 24, 10),
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::ZERO,
        );
        assert_eq!(overlap(&[floor.clone(), bowl]), None);
        // A sphere resting on it.
        let resting = placed(
            ball(),
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.0, 90.0, 0.0),
        );
        assert_eq!(overlap(&[floor.clone(), resting]), None);
        // A small wall touching a sphere at its pole, where its coordinates degenerate.
        let pole = placed(ball(), DVec3::ZERO, DVec3::ZERO);
        let tangent = wall(0.5, 0.5, 20.0, DVec3::new(0.0, 0.0, -1.0), DVec3::ZERO);
        assert_eq!(overlap(&[pole, tangent]), None);
        // A ramp at 5 degrees, its lower edge on it.
        let tilt = DVec3::new(0.0, 5.0, 0.0);
        let ramp = wall(1.0, 1.0, 10.0, DVec3::ZERO, tilt);
        let lowest = PatchTable::build(&[ramp])
            .centres
            .iter()
            .map(|c| c.z)
            .fold(f64::INFINITY, f64::min);
        let drop = 0.05 * 5f64.to_radians().sin();
        let ramp = wall(1.0, 1.0, 10.0, DVec3::Z * (drop - lowest), tilt);
        assert_eq!(overlap(&[floor, ramp]), None);
        // A coarse wall (2 m patches) with a fine panel 10 cm in front of it.
        let coarse = wall(4.0, 3.0, 0.5, DVec3::ZERO, DVec3::ZERO);
        let panel = wall(1.0, 1.0, 10.0, DVec3::new(0.5, 0.2, 0.1), DVec3::ZERO);
        assert_eq!(overlap(&[coarse, panel]), None);
    }
}
