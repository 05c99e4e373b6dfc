//! Form factors `F_xx'` between all patches (paper Eq. 4).
//!
//! Every pair is integrated once, as the symmetric exchange `S = A_x F_xx' = A_x' F_x'x`,
//! and both entries are derived from it, so reciprocity holds by construction. How finely a
//! pair is integrated depends on how close the two patches are relative to their size:
//!
//! * far apart: the centre-to-centre kernel `A A' cos cos / (pi r^2)`;
//! * closer: tensor Gauss–Legendre points on one patch ("outer"), and for each the exact
//!   point-to-polygon factor of a planar partner (Lambert's contour integral, clipped at the
//!   point's horizon), or Gauss points on a curved partner. On a concave curved surface the
//!   kernel stays bounded as two points approach, so plain quadrature converges; between
//!   flat patches meeting at an edge it does not, which is why the contour integral is
//!   used there;
//! * a curved patch also sees itself (`F_xx > 0` on a sphere): two different Gauss rules,
//!   whose nodes never coincide, integrate the bounded kernel.
//!
//! Visibility `H` is one ray between patch centres against the occluders' BVH.
//! [`FormFactors`] stores the result (see its module for why it is stored as it is).

use glam::DVec3;
use rayon::prelude::*;
use std::f64::consts::PI;
use std::ops::Range;

use super::matrix::FormFactors;
use super::visibility::OcclusionScene;
use crate::geometry::{PatchTable, SamplePoint};
use crate::progress::{Cancelled, Progress};

/// Distance / size ratios (centre distance over the larger patch radius) at which the
/// integration gets coarser. Chosen by convergence studies against the closed-form
/// factors in the tests: each tier keeps the pair's error well below 1e-3.
const TOUCHING: f64 = 2.5;
const NEAR: f64 = 6.0;
const MEDIUM: f64 = 14.0;

/// The pair integrator: per-patch data it reads over and over, and the exchange of any
/// pair. The dense matrix and the compressed operator both take their entries from it.
pub(crate) struct PairIntegrator<'a> {
    patches: &'a PatchTable,
    radius: Vec<f64>,
    corners: Vec<[DVec3; 4]>,
    planar: Vec<bool>,
    gauss2: Vec<[SamplePoint; 4]>,
}

impl<'a> PairIntegrator<'a> {
    /// Precomputes the per-patch data.
    pub(crate) fn new(patches: &'a PatchTable) -> Self {
        let n = patches.len();
        let (radius, (corners, (planar, gauss2))): (Vec<_>, (Vec<_>, (Vec<_>, Vec<_>))) = (0..n)
            .into_par_iter()
            .map(|x| {
                let g = patches.quadrature(x, 2, 2);
                (
                    patches.radius(x),
                    (
                        patches.corners(x),
                        (patches.is_planar(x), [g[0], g[1], g[2], g[3]]),
                    ),
                )
            })
            .unzip();
        Self {
            patches,
            radius,
            corners,
            planar,
            gauss2,
        }
    }

    /// Outer quadrature points of `x` at a given order.
    fn points(&self, x: usize, order: usize) -> Vec<SamplePoint> {
        if order == 2 {
            self.gauss2[x].to_vec()
        } else {
            self.patches.quadrature(x, order, order)
        }
    }

    /// The symmetric exchange `A_x F_xy` for `x != y`, without visibility; `known_facing`
    /// skips the test whether two planar patches face each other, for a caller that knows.
    fn exchange(&self, x: usize, y: usize, known_facing: bool) -> f64 {
        let p = self.patches;
        if self.planar[x] && p.surface_of[x] == p.surface_of[y] {
            return 0.0;
        }
        if !known_facing && self.planar[x] && self.planar[y] && !self.facing(x, y) {
            return 0.0;
        }
        let distance = p.centres[x].distance(p.centres[y]);
        let ratio = distance / self.radius[x].max(self.radius[y]);
        if ratio >= MEDIUM {
            return p.areas[x]
                * p.areas[y]
                * kernel(p.centres[x], p.normals[x], p.centres[y], p.normals[y]);
        }
        let order = if ratio < TOUCHING {
            8
        } else if ratio < NEAR {
            4
        } else {
            2
        };
        // The planar partner is integrated exactly; of two planar patches, the larger.
        let (outer, inner) = match (self.planar[x], self.planar[y]) {
            (true, false) => (y, x),
            (false, true) => (x, y),
            (true, true) if p.areas[x] > p.areas[y] => (y, x),
            _ => (x, y),
        };
        let outer_points = self.points(outer, order);
        if self.planar[inner] {
            let polygon = &self.corners[inner];
            let normal = p.normals[inner];
            outer_points
                .iter()
                .map(|q| q.weight * point_to_polygon(q.position, q.normal, polygon, normal))
                .sum::<f64>()
        } else {
            let inner_points = self.points(inner, order);
            gauss_gauss(&outer_points, &inner_points)
        }
    }

    /// The self-exchange `A_x F_xx` of a curved patch.
    pub(crate) fn self_exchange(&self, x: usize) -> f64 {
        if self.planar[x] {
            return 0.0;
        }
        let a = self.patches.quadrature(x, 7, 7);
        let b = self.patches.quadrature(x, 8, 8);
        gauss_gauss(&a, &b)
    }

    /// The exchange `S_xy` as stored: the self-exchange on the diagonal, and off it the pair's
    /// exchange unless an occluder or another screen blocks the ray between the two centres.
    /// `known_facing`: the two are known to face each other.
    pub(crate) fn entry(
        &self,
        x: usize,
        y: usize,
        occlusion: Option<&OcclusionScene>,
        known_facing: bool,
    ) -> f64 {
        if x == y {
            return self.self_exchange(x);
        }
        let s = self.exchange(x, y, known_facing);
        match occlusion {
            Some(scene) if s > 0.0 && scene.blocked_between_patches(self.patches, x, y) => 0.0,
            _ => s,
        }
    }

    /// Whether some part of planar patch `y` lies in front of planar patch `x` and vice
    /// versa (otherwise neither sees the other).
    fn facing(&self, x: usize, y: usize) -> bool {
        let p = self.patches;
        let in_front = |a: usize, b: usize| {
            self.corners[b]
                .iter()
                .any(|&c| p.normals[a].dot(c - p.centres[a]) > 1e-12 * self.radius[a])
        };
        in_front(x, y) && in_front(y, x)
    }
}

/// Point-to-point kernel `cos cos / (pi r^2)`, zero for back-facing directions.
#[inline]
fn kernel(p: DVec3, np: DVec3, q: DVec3, nq: DVec3) -> f64 {
    let d = q - p;
    let r2 = d.length_squared();
    let cp = np.dot(d);
    let cq = -nq.dot(d);
    if cp <= 0.0 || cq <= 0.0 || r2 == 0.0 {
        return 0.0;
    }
    cp * cq / (PI * r2 * r2)
}

fn gauss_gauss(a: &[SamplePoint], b: &[SamplePoint]) -> f64 {
    a.iter()
        .map(|p| {
            p.weight
                * b.iter()
                    .map(|q| q.weight * kernel(p.position, p.normal, q.position, q.normal))
                    .sum::<f64>()
        })
        .sum()
}

/// Differential-area-to-polygon form factor from a point `p` with normal `n` to a planar
/// convex polygon (corners in order, facing `polygon_normal`), by Lambert's contour
/// integral; the polygon is first clipped to the half-space in front of `p`.
pub fn point_to_polygon(p: DVec3, n: DVec3, polygon: &[DVec3; 4], polygon_normal: DVec3) -> f64 {
    // Seen from behind the polygon's plane, its front is invisible.
    if polygon_normal.dot(p - polygon[0]) <= 0.0 {
        return 0.0;
    }
    let heights = polygon.map(|c| n.dot(c - p));
    let relative = polygon.map(|c| c - p);
    let sum = if heights.iter().all(|&h| h >= 0.0) {
        contour_sum(n, &relative)
    } else if heights.iter().all(|&h| h <= 0.0) {
        return 0.0;
    } else {
        // Sutherland–Hodgman against the plane n . v = 0 (v relative to p).
        let mut clipped: Vec<DVec3> = Vec::with_capacity(6);
        for k in 0..4 {
            let (a, b) = (relative[k], relative[(k + 1) % 4]);
            let (ha, hb) = (heights[k], heights[(k + 1) % 4]);
            if ha >= 0.0 {
                clipped.push(a);
            }
            if (ha >= 0.0) != (hb >= 0.0) {
                let t = ha / (ha - hb);
                clipped.push(a + (b - a) * t);
            }
        }
        contour_sum(n, &clipped)
    };
    (sum / (2.0 * PI)).abs()
}

#[inline]
fn contour_sum(n: DVec3, vertices: &[DVec3]) -> f64 {
    let mut sum = 0.0;
    let count = vertices.len();
    for k in 0..count {
        let a = vertices[k];
        let b = vertices[(k + 1) % count];
        let c = a.cross(b);
        let length = c.length();
        if length > 0.0 {
            let angle = length.atan2(a.dot(b));
            sum += angle * n.dot(c) / length;
        }
    }
    sum
}

/// Computes all form factors of `patches`. `occlusion` adds the visibility term; `progress`
/// counts rows and can cancel the computation.
pub fn compute(
    patches: &PatchTable,
    occlusion: Option<&OcclusionScene>,
    progress: &Progress,
) -> Result<FormFactors, Cancelled> {
    let integrator = PairIntegrator::new(patches);
    progress.start(patches.len());
    let groups: Vec<Range<usize>> = patches.surfaces.iter().map(|s| s.patch_range()).collect();
    // A plane does not see itself; everything else is integrated (and may still be zero).
    let nonzero = |a: usize, b: usize| a != b || !patches.surfaces[a].surface.is_planar();
    FormFactors::build_symmetric(patches.areas.clone(), &groups, nonzero, |row| {
        progress.check()?;
        let x = row.row;
        for (columns, values) in row.parts {
            for (y, value) in columns.zip(values.iter_mut()) {
                *value = integrator.entry(x, y, occlusion, false) as f32;
            }
        }
        progress.advance(1);
        Ok(())
    })
}

#[cfg(test)]
mod closed_form_tests;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{PlacedScreen, Pose, ScreenShape};
    use crate::transport::LightTransport;

    fn corner(width: f64, height: f64, per_wall: u32, rows: u32) -> PatchTable {
        PatchTable::build(&[PlacedScreen {
            name: "c".into(),
            shape: ScreenShape::Corner {
                wall_width: width,
                height,
                columns: 2 * per_wall,
                rows,
            },
            pose: Pose::IDENTITY,
        }])
    }

    #[test]
    fn unit_square_above_a_point_has_the_closed_form_factor() {
        // Point under the corner of a 1 x 1 square at height 1, parallel:
        // F = 1/(2 pi) (a/sqrt(1+a^2) atan(b/sqrt(1+a^2)) + b/sqrt(1+b^2) atan(a/sqrt(1+b^2))).
        let square = [
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.0, 1.0, 1.0),
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(1.0, 0.0, 1.0),
        ];
        let f = point_to_polygon(DVec3::ZERO, DVec3::Z, &square, DVec3::NEG_Z);
        let s = 2.0f64.sqrt();
        let exact = 2.0 / (2.0 * PI) * (1.0 / s * (1.0 / s).atan());
        assert!((f - exact).abs() < 1e-14, "{f} vs {exact}");
    }

    #[test]
    fn clipping_keeps_only_the_part_above_the_horizon() {
        // A vertical wall straddling the point's tangent plane sees half of what the
        // upper half alone would give when mirrored: compare with the upper half directly.
        let wall = [
            DVec3::new(-1.0, 1.0, -1.0),
            DVec3::new(-1.0, 1.0, 1.0),
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(1.0, 1.0, -1.0),
        ];
        let upper = [
            DVec3::new(-1.0, 1.0, 0.0),
            DVec3::new(-1.0, 1.0, 1.0),
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(1.0, 1.0, 0.0),
        ];
        let full = point_to_polygon(DVec3::ZERO, DVec3::Z, &wall, DVec3::NEG_Y);
        let half = point_to_polygon(DVec3::ZERO, DVec3::Z, &upper, DVec3::NEG_Y);
        assert!(full > 0.0);
        assert!((full - half).abs() < 1e-14);
    }

    #[test]
    fn an_occluder_blocks_exactly_the_pairs_it_stands_between() {
        use crate::geometry::CaveFaces;
        use crate::transport::visibility::{Occluder, OcclusionScene};
        // The left and right faces of a 2 m CAVE, and a wall-high box between them up to
        // 1 m: pairs of patches both below 1 m cannot see each other, pairs above can.
        let table = PatchTable::build(&[PlacedScreen {
            name: "cave".into(),
            shape: ScreenShape::Cave {
                width: 2.0,
                height: 2.0,
                depth: 2.0,
                faces: CaveFaces {
                    front: false,
                    left: true,
                    right: true,
                    floor: false,
                    ceiling: false,
                },
                patches_per_metre: 4.0,
            },
            pose: Pose::IDENTITY,
        }]);
        let open = compute(&table, None, &Progress::new()).unwrap();
        let scene = OcclusionScene::build(&[Occluder::Box {
            min: DVec3::new(-0.2, -0.1, -2.5),
            max: DVec3::new(0.2, 1.0, 0.5),
        }])
        .unwrap();
        let shadowed = compute(&table, Some(&scene), &Progress::new()).unwrap();
        let (left, right) = (
            table.surfaces[0].patch_range(),
            table.surfaces[1].patch_range(),
        );
        let (mut blocked, mut kept) = (0, 0);
        for x in left {
            for y in right.clone() {
                assert!(open.get(x, y) > 0.0);
                let (hx, hy) = (table.centres[x].y, table.centres[y].y);
                if hx < 1.0 && hy < 1.0 {
                    assert_eq!(shadowed.get(x, y), 0.0, "({x}, {y}) at heights {hx}, {hy}");
                    assert_eq!(shadowed.get(y, x), 0.0);
                    blocked += 1;
                } else if hx > 1.0 && hy > 1.0 {
                    assert_eq!(shadowed.get(x, y), open.get(x, y));
                    kept += 1;
                }
            }
        }
        assert!(blocked > 0 && kept > 0);
    }

    #[test]
    fn flat_patches_do_not_see_their_own_plane() {
        let table = corner(1.0, 1.0, 4, 4);
        let ff = compute(&table, None, &Progress::new()).unwrap();
        for x in 0..16 {
            for y in 0..16 {
                assert_eq!(ff.get(x, y), 0.0);
            }
        }
        assert_eq!(ff.stored_bytes(), 16 * 16 * 4);
    }
}
