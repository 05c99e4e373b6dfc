//! Screens that occupy the same place: one lying on another, or passing through it.
//!
//! The light transport assumes that every screen is a separate surface in free space: two
//! screens on the same spot would both take the projectors' light and both be seen (the
//! light counted twice), and light passes through a screen that crosses another one,
//! because screens do not occlude each other. Both are mistakes in a scene (a screen copied
//! and not moved, a wall made too long), so [`first_overlap`] finds them before any work.
//!
//! Screens that only touch are fine: walls meeting along an edge, a partition standing on
//! a floor, and two screens back to back (a thin wall seen from both sides).

use std::collections::HashMap;

use glam::DVec3;
use rayon::prelude::*;

use super::PatchTable;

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

/// Within this fraction of the larger patch's radius of each other's plane, two patches
/// facing the same way count as lying on each other (a curved patch's centre lies off its
/// neighbour's tangent plane by far less at any patch size the form factors accept).
const COINCIDENT_DISTANCE: f64 = 0.1;

/// Normals closer than this (cosine) count as facing the same way.
const SAME_FACING: f64 = 0.99;

/// A point within this fraction of a patch's radius of its plane, or of its edge, is
/// treated as on it: touching is not crossing.
const TOUCHING: f64 = 1e-6;

/// The first overlap of two screens found, or `None` when no two screens overlap. Patches
/// of one screen are never compared: a screen's own surfaces meet only along their seams.
pub fn first_overlap(patches: &PatchTable) -> Option<Overlap> {
    let screen_of = |x: usize| patches.surface(x).screen;
    let n = patches.len();
    if n == 0 || (0..n).all(|x| screen_of(x) == screen_of(0)) {
        return None;
    }
    let largest = (0..n)
        .into_par_iter()
        .map(|x| patches.radius(x))
        .reduce(|| 0.0, f64::max);
    // Every pair tested below lies within a patch diameter plus a neighbour's step, which
    // is at most three radii of the largest patch: one cell either way covers it.
    let cell_size = 3.0 * largest;
    if !(cell_size > 0.0 && cell_size.is_finite()) {
        return None;
    }
    let cell = |p: DVec3| (p / cell_size).floor().as_i64vec3().to_array();
    let mut grid: HashMap<[i64; 3], Cell> = HashMap::new();
    for (x, &c) in patches.centres.iter().enumerate() {
        let entry = grid.entry(cell(c)).or_insert_with(|| Cell {
            patches: Vec::new(),
            screen: Some(screen_of(x)),
        });
        entry.patches.push(x as u32);
        if entry.screen != Some(screen_of(x)) {
            entry.screen = None;
        }
    }
    let around = |y: usize| {
        let [cx, cy, cz] = cell(patches.centres[y]);
        (-1..=1).flat_map(move |dx| {
            (-1..=1).flat_map(move |dy| (-1..=1).map(move |dz| [cx + dx, cy + dy, cz + dz]))
        })
    };
    (0..n).into_par_iter().find_map_first(|y| {
        // Most patches have only their own screen nearby.
        if around(y).all(|key| {
            grid.get(&key)
                .is_none_or(|c| c.screen == Some(screen_of(y)))
        }) {
            return None;
        }
        let neighbours = grid_neighbours(patches, y);
        around(y)
            .filter_map(|key| grid.get(&key))
            .flat_map(|c| c.patches.iter().map(|&x| x as usize))
            .filter(|&x| screen_of(x) != screen_of(y))
            .find_map(|x| {
                let kind = PatchFrame::of(patches, x).overlap(patches, y, &neighbours)?;
                Some(Overlap {
                    kind,
                    patch: x,
                    other: y,
                })
            })
    })
}

/// The patches whose centres fall in one cell of the search grid, and their screen when
/// they all share one.
struct Cell {
    patches: Vec<u32>,
    screen: Option<usize>,
}

/// The centres of patch `y`'s grid neighbours along +u and +v on its surface.
fn grid_neighbours(patches: &PatchTable, y: usize) -> Vec<DVec3> {
    let grid = patches.surface(y);
    let (i, j) = patches.grid[y];
    let mut out = Vec::with_capacity(2);
    if i + 1 < grid.columns {
        out.push(patches.centres[y + 1]);
    }
    if j + 1 < grid.rows {
        out.push(patches.centres[y + grid.columns as usize]);
    }
    out
}

/// A patch in its tangent plane: its centre, normal, radius and its corners in plane
/// coordinates, for point-in-patch tests.
struct PatchFrame {
    centre: DVec3,
    normal: DVec3,
    tangent: DVec3,
    bitangent: DVec3,
    radius: f64,
    corners: [[f64; 2]; 4],
    /// Which of the edges (from corner k to k + 1) lie on the surface's boundary.
    outer: [bool; 4],
}

impl PatchFrame {
    fn of(patches: &PatchTable, x: usize) -> Self {
        let centre = patches.centres[x];
        let normal = patches.normals[x];
        let corners = patches.corners(x);
        let tangent = (corners[1] - corners[0])
            .reject_from(normal)
            .try_normalize()
            .unwrap_or_else(|| normal.any_orthonormal_vector());
        let bitangent = normal.cross(tangent);
        let radius = corners
            .iter()
            .map(|p| p.distance(centre))
            .fold(0.0, f64::max);
        let frame = |p: DVec3| [(p - centre).dot(tangent), (p - centre).dot(bitangent)];
        let grid = patches.surface(x);
        let (i, j) = patches.grid[x];
        Self {
            outer: [j == 0, i + 1 == grid.columns, j + 1 == grid.rows, i == 0],
            centre,
            normal,
            tangent,
            bitangent,
            radius,
            corners: corners.map(frame),
        }
    }

    /// Signed distance of `p` from the patch's tangent plane.
    fn height(&self, p: DVec3) -> f64 {
        (p - self.centre).dot(self.normal)
    }

    /// Whether `p`, projected onto the plane, lies inside the patch: at least `margin`
    /// (metres) inside its edges on the surface's boundary, and no more than `margin` outside
    /// its other edges (where the neighbouring patch of the surface takes over).
    fn contains(&self, p: DVec3, margin: f64) -> bool {
        let q = [
            (p - self.centre).dot(self.tangent),
            (p - self.centre).dot(self.bitangent),
        ];
        (0..4).all(|k| {
            let a = self.corners[k];
            let b = self.corners[(k + 1) % 4];
            let edge = [b[0] - a[0], b[1] - a[1]];
            let length = edge[0].hypot(edge[1]);
            // Counter-clockwise corners: the inside is on the left of every edge.
            let inside = if self.outer[k] { margin } else { -margin };
            length == 0.0 || (edge[0] * (q[1] - a[1]) - edge[1] * (q[0] - a[0])) / length >= inside
        })
    }

    /// How patch `y` (with the centres of its grid neighbours) overlaps this patch, if it
    /// does.
    fn overlap(&self, patches: &PatchTable, y: usize, neighbours: &[DVec3]) -> Option<OverlapKind> {
        let centre = patches.centres[y];
        let touching = TOUCHING * self.radius;
        let same_facing = patches.normals[y].dot(self.normal) > SAME_FACING;
        let near = COINCIDENT_DISTANCE * self.radius.max(patches.radius(y));
        if same_facing && self.height(centre).abs() < near && self.contains(centre, -touching) {
            return Some(OverlapKind::Coincident);
        }
        // A screen passes through this patch where the segment between two neighbouring
        // centres of it crosses the plane inside the patch, and strictly inside the
        // surface. A screen that only reaches the patch (a partition standing on a floor)
        // has all its centres on one side, and a floor seen from the partition is crossed
        // only on the partition's outer edge.
        let h0 = self.height(centre);
        neighbours.iter().find_map(|&next| {
            let h1 = self.height(next);
            let crosses = (h0 > touching && h1 < -touching) || (h0 < -touching && h1 > touching);
            let through = centre + (next - centre) * (h0 / (h0 - h1));
            (crosses && self.contains(through, touching)).then_some(OverlapKind::Crossing)
        })
    }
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
        // Parallel, 10 cm in front (a centimetre is within a tenth of these patches'
        // radius: that counts as lying on it).
        let front = wall(2.0, 2.0, 4.0, DVec3::new(0.0, 0.0, 0.1), DVec3::ZERO);
        assert_eq!(overlap(&[floor, front]), None);
    }
}
