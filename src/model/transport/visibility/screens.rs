//! The screens as blockers of the light between patches: one screen standing between two
//! others, or between two parts of one, casts a shadow on the light they exchange.
//!
//! One screen never shades its own light: each shape is the inside of a convex region (a
//! plane, a corner's two walls, a box's faces, a cylinder's or sphere's inside), and a
//! segment between two points of such a boundary stays inside it. So for a pair of
//! patches on surfaces `s` and `t`, the surfaces that may stand between them are those of
//! other screens, and, when `s` and `t` lie on different screens, those screens' other
//! surfaces too. Which of them can actually reach between the two is decided once per pair
//! of surfaces (a plane with both surfaces on one side of it cannot, nor can a surface
//! outside the shaft between them); the rays between patch centres are tested against
//! those only, so that a surface touching the pair (a floor under two walls) is never hit
//! by a ray that grazes it in single precision.

use glam::DVec3;
use obvhs::{
    BvhBuildParams, cwbvh::CwBvh, cwbvh::builder::build_cwbvh_from_tris, ray::Ray,
    triangle::Triangle,
};
use std::ops::Range;
use std::time::Duration;

use super::{Aabb, Shaft, to_vec3a};
use crate::geometry::{PatchTable, Surface};

/// Patches per leaf of a surface's hull tree.
const HULL_LEAF: usize = 16;

/// A surface's patches as nested convex hulls, for the shaft test: every node's box, and
/// at the leaves the corners of their patches (whose convex hull holds the flat triangles
/// the rays meet).
#[derive(Debug)]
struct HullTree {
    nodes: Vec<HullNode>,
    points: Vec<DVec3>,
}

#[derive(Debug)]
struct HullNode {
    bounds: Aabb,
    points: Range<usize>,
    children: Option<[usize; 2]>,
}

impl HullTree {
    fn build(patches: &PatchTable, range: Range<usize>) -> Self {
        let mut tree = Self {
            nodes: Vec::new(),
            points: Vec::with_capacity(4 * range.len()),
        };
        let mut part: Vec<usize> = range.collect();
        tree.split(patches, &mut part);
        tree
    }

    fn split(&mut self, patches: &PatchTable, part: &mut [usize]) -> usize {
        let index = self.nodes.len();
        self.nodes.push(HullNode {
            bounds: Aabb::of(std::iter::empty()),
            points: 0..0,
            children: None,
        });
        if part.len() <= HULL_LEAF {
            let start = self.points.len();
            self.points
                .extend(part.iter().flat_map(|&x| patches.corners(x)));
            let points = start..self.points.len();
            self.nodes[index].bounds = Aabb::of(self.points[points.clone()].iter().copied());
            self.nodes[index].points = points;
            return index;
        }
        let centres = Aabb::of(part.iter().map(|&x| patches.centres[x]));
        let axis = (centres.max - centres.min).max_position();
        let middle = part.len() / 2;
        part.select_nth_unstable_by(middle, |&a, &b| {
            patches.centres[a][axis].total_cmp(&patches.centres[b][axis])
        });
        let (low, high) = part.split_at_mut(middle);
        let a = self.split(patches, low);
        let b = self.split(patches, high);
        let (ba, bb) = (self.nodes[a].bounds, self.nodes[b].bounds);
        self.nodes[index].bounds = Aabb {
            min: ba.min.min(bb.min),
            max: ba.max.max(bb.max),
        };
        self.nodes[index].children = Some([a, b]);
        index
    }

    /// Whether some of the surface may lie inside `shaft` (`false` guarantees none does).
    fn meets(&self, shaft: &Shaft) -> bool {
        let mut stack = vec![0];
        while let Some(i) = stack.pop() {
            let node = &self.nodes[i];
            if shaft.excludes(&node.bounds.corners()) {
                continue;
            }
            match node.children {
                Some([a, b]) => stack.extend([a, b]),
                None if !shaft.excludes(&self.points[node.points.clone()]) => return true,
                None => {}
            }
        }
        false
    }
}

/// The screens' triangles that may shade the light between patches, with the surfaces
/// that may stand between each pair of surfaces.
pub struct ScreenShading {
    surfaces: usize,
    /// `between[s * surfaces + t]`: the surfaces that may stand between a patch of `s` and
    /// a patch of `t`, ascending.
    between: Vec<Vec<u32>>,
    /// The hull tree of every surface that stands between some pair.
    hulls: Vec<Option<HullTree>>,
    /// Every flat surface as its parallelogram: origin and edges.
    rectangles: Vec<Option<[DVec3; 3]>>,
    bvh: CwBvh,
    triangles: Vec<Triangle>,
    /// The surface of each triangle.
    surface_of: Vec<u32>,
}

impl std::fmt::Debug for ScreenShading {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScreenShading")
            .field("surfaces", &self.surfaces)
            .field("triangles", &self.triangles.len())
            .finish()
    }
}

impl ScreenShading {
    /// The screens of `patches` as blockers; `None` when no screen can stand between two
    /// patches (a single screen, or screens that all face one inside).
    pub fn build(patches: &PatchTable) -> Option<Self> {
        let surfaces = patches.surfaces.len();
        let screen_of: Vec<usize> = patches.surfaces.iter().map(|s| s.screen).collect();
        if screen_of.iter().all(|&s| s == screen_of[0]) {
            return None;
        }
        let ranges: Vec<Range<usize>> = patches.surfaces.iter().map(|s| s.patch_range()).collect();
        let boxes: Vec<Aabb> = ranges
            .iter()
            .map(|r| Aabb::of(patches.centres[r.clone()].iter().copied()))
            .collect();
        // A surface within a hundredth of its smallest patch of another's plane lies on it:
        // tiles of one wall placed to the millimetre shade one another in slivers of that
        // width at most.
        let scale = 1e-9 * Aabb::of(patches.centres.iter().copied()).diameter();
        let tolerances: Vec<f64> = ranges
            .iter()
            .map(|r| {
                scale
                    + 1e-2
                        * r.clone()
                            .map(|x| patches.radius(x))
                            .fold(f64::INFINITY, f64::min)
            })
            .collect();
        // `beside[s * surfaces + u]`: whether every centre of `s` lies in front of flat `u`
        // (or inside curved `u`'s ball or cylinder), and whether every one lies behind it.
        // Between two surfaces both in front, both behind or both inside, no segment
        // crosses it (the ball and the cylinder are convex, and a segment between two
        // points of one cylinder's wall along it meets no patch face on).
        let beside: Vec<(bool, bool)> = (0..surfaces * surfaces)
            .map(|k| {
                let (s, u) = (k / surfaces, k % surfaces);
                let centres = &patches.centres[ranges[s].clone()];
                let tolerance = tolerances[s];
                match patches.surfaces[u].surface {
                    Surface::Rectangle {
                        origin,
                        edge_u,
                        edge_v,
                    } => {
                        let normal = edge_u.cross(edge_v).normalize();
                        let height = |c: &DVec3| normal.dot(*c - origin);
                        (
                            centres.iter().all(|c| height(c) >= -tolerance),
                            centres.iter().all(|c| height(c) <= tolerance),
                        )
                    }
                    Surface::Cylinder {
                        base, axis, radius, ..
                    } => {
                        let off_axis = |c: &DVec3| {
                            let d = *c - base;
                            (d - axis * d.dot(axis)).length()
                        };
                        (
                            centres.iter().all(|c| off_axis(c) <= radius + tolerance),
                            false,
                        )
                    }
                    Surface::Sphere { centre, radius, .. } => (
                        centres
                            .iter()
                            .all(|c| c.distance(centre) <= radius + tolerance),
                        false,
                    ),
                }
            })
            .collect();
        let mut hulls: Vec<Option<HullTree>> = (0..surfaces).map(|_| None).collect();
        let mut between = vec![Vec::new(); surfaces * surfaces];
        let mut standing = vec![false; surfaces];
        for s in (0..surfaces).filter(|&s| !ranges[s].is_empty()) {
            for t in (s..surfaces).filter(|&t| !ranges[t].is_empty()) {
                let mut shaft = None;
                let mut found = Vec::new();
                for u in 0..surfaces {
                    let own = u == s
                        || u == t
                        || (screen_of[s] == screen_of[t] && screen_of[u] == screen_of[s]);
                    let ((front_s, behind_s), (front_t, behind_t)) =
                        (beside[s * surfaces + u], beside[t * surfaces + u]);
                    if own || ranges[u].is_empty() || (front_s && front_t) || (behind_s && behind_t)
                    {
                        continue;
                    }
                    let shaft = shaft.get_or_insert_with(|| Shaft::between(&boxes[s], &boxes[t]));
                    let hull =
                        hulls[u].get_or_insert_with(|| HullTree::build(patches, ranges[u].clone()));
                    if hull.meets(shaft) {
                        found.push(u as u32);
                        standing[u] = true;
                    }
                }
                between[t * surfaces + s].clone_from(&found);
                between[s * surfaces + t] = found;
            }
        }
        if !standing.iter().any(|&b| b) {
            return None;
        }
        let mut triangles = Vec::new();
        let mut surface_of = Vec::new();
        for (u, range) in ranges.iter().enumerate().filter(|(u, _)| standing[*u]) {
            for x in range.clone() {
                let c = patches.corners(x);
                for [a, b, d] in [[0, 1, 2], [0, 2, 3]] {
                    let [p, q, r] = [c[a], c[b], c[d]].map(to_vec3a);
                    // A pole patch is a triangle: its other half has no area and blocks
                    // nothing.
                    if (q - p).cross(r - p).length_squared() > 0.0 {
                        triangles.push(Triangle {
                            v0: p,
                            v1: q,
                            v2: r,
                        });
                        surface_of.push(u as u32);
                    }
                }
            }
        }
        let bvh = build_cwbvh_from_tris(
            &triangles,
            BvhBuildParams::medium_build(),
            &mut Duration::default(),
        );
        let hulls = hulls
            .into_iter()
            .zip(&standing)
            .map(|(hull, &standing)| hull.filter(|_| standing))
            .collect();
        let rectangles = patches
            .surfaces
            .iter()
            .map(|grid| match grid.surface {
                Surface::Rectangle {
                    origin,
                    edge_u,
                    edge_v,
                } => Some([origin, edge_u, edge_v]),
                _ => None,
            })
            .collect();
        Some(Self {
            surfaces,
            between,
            hulls,
            rectangles,
            bvh,
            triangles,
            surface_of,
        })
    }

    /// Whether some screen may stand between a point of box `a` on the surfaces `sa` and a
    /// point of box `b` on the surfaces `sb`: `false` guarantees none does.
    pub fn may_shade(&self, a: &Aabb, sa: Range<u32>, b: &Aabb, sb: Range<u32>) -> bool {
        let mut candidates: Vec<u32> = sa
            .flat_map(|s| {
                sb.clone()
                    .flat_map(move |t| self.between[s as usize * self.surfaces + t as usize].iter())
            })
            .copied()
            .collect();
        if candidates.is_empty() {
            return false;
        }
        candidates.sort_unstable();
        candidates.dedup();
        let shaft = Shaft::between(a, b);
        candidates.iter().any(|&u| {
            self.hulls[u as usize]
                .as_ref()
                .is_some_and(|hull| hull.meets(&shaft))
        })
    }

    /// Whether one flat screen surface lies across every segment from a point of box `a`
    /// on the surfaces `sa` to a point of box `b` on the surfaces `sb`; `true` guarantees it
    /// (a sufficient test, not a necessary one).
    ///
    /// With the boxes on either side of the surface's plane, the segments cross the plane
    /// inside the convex hull of the 64 points where the corner-to-corner segments cross
    /// it (the hull of the two boxes, cut by the plane); when those all lie inside the
    /// parallelogram, so does every crossing.
    pub fn hides(&self, a: &Aabb, sa: Range<u32>, b: &Aabb, sb: Range<u32>) -> bool {
        let pairs: Vec<&Vec<u32>> = sa
            .flat_map(|s| {
                sb.clone()
                    .map(move |t| &self.between[s as usize * self.surfaces + t as usize])
            })
            .collect();
        let Some((first, rest)) = pairs.split_first() else {
            return false;
        };
        let scale = a.max.max(b.max).distance(a.min.min(b.min));
        let margin = 1e-5 * scale;
        first
            .iter()
            .filter(|u| rest.iter().all(|list| list.contains(u)))
            .filter_map(|&u| self.rectangles[u as usize])
            .any(|[origin, edge_u, edge_v]| {
                let normal = edge_u.cross(edge_v).normalize();
                let height = |p: DVec3| normal.dot(p - origin);
                let (ca, cb) = (a.corners(), b.corners());
                let above = |c: &[DVec3; 8]| c.iter().all(|&p| height(p) > margin);
                let below = |c: &[DVec3; 8]| c.iter().all(|&p| height(p) < -margin);
                if !((above(&ca) && below(&cb)) || (below(&ca) && above(&cb))) {
                    return false;
                }
                // Coordinates along the edges through the dual basis of the parallelogram.
                let (uu, uv, vv) = (edge_u.dot(edge_u), edge_u.dot(edge_v), edge_v.dot(edge_v));
                let determinant = uu * vv - uv * uv;
                let (mu, mv) = (margin / uu.sqrt(), margin / vv.sqrt());
                ca.iter().all(|&p| {
                    cb.iter().all(|&q| {
                        let (hp, hq) = (height(p), height(q));
                        let crossing = p + (q - p) * (hp / (hp - hq)) - origin;
                        let (du, dv) = (crossing.dot(edge_u), crossing.dot(edge_v));
                        let u = (vv * du - uv * dv) / determinant;
                        let v = (uu * dv - uv * du) / determinant;
                        u > mu && u < 1.0 - mu && v > mv && v < 1.0 - mv
                    })
                })
            })
    }

    /// Whether a screen blocks the segment between the centres of patches `x` and `y`.
    /// The ends are trimmed by a relative 1e-4, as for the occluders.
    pub fn blocked(&self, patches: &PatchTable, x: usize, y: usize) -> bool {
        let (s, t) = (patches.surface_of[x], patches.surface_of[y]);
        let standing = &self.between[s as usize * self.surfaces + t as usize];
        if standing.is_empty() {
            return false;
        }
        let (a, b) = (patches.centres[x], patches.centres[y]);
        let d = b - a;
        let length = d.length();
        if length <= 0.0 {
            return false;
        }
        let ray = Ray::new(
            to_vec3a(a),
            to_vec3a(d / length),
            (1e-4 * length) as f32,
            ((1.0 - 1e-4) * length) as f32,
        );
        !self.bvh.ray_traverse_miss(ray, |ray, id| {
            let index = self.bvh.primitive_indices[id] as usize;
            if standing.binary_search(&self.surface_of[index]).is_ok() {
                self.triangles[index].intersect(ray)
            } else {
                f32::INFINITY
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CaveFaces, PlacedScreen, Pose, ScreenShape};

    /// A CAVE with a panel standing in it, turned a little.
    fn room_with_a_panel() -> PatchTable {
        let screen = |name: &str, (w, h, d), faces, per_metre, pose| PlacedScreen {
            name: name.into(),
            shape: ScreenShape::Cave {
                width: w,
                height: h,
                depth: d,
                faces,
                patches_per_metre: per_metre,
            },
            pose,
        };
        PatchTable::build(&[
            screen(
                "cave",
                (3.0, 2.5, 3.0),
                CaveFaces {
                    ceiling: false,
                    ..CaveFaces::ALL
                },
                4.0,
                Pose::IDENTITY,
            ),
            screen(
                "panel",
                (1.0, 1.2, 1.0),
                CaveFaces::FRONT,
                5.0,
                Pose::from_position_ypr_deg(DVec3::new(0.2, 0.5, -0.5), DVec3::new(20.0, 0.0, 0.0)),
            ),
        ])
    }

    /// Where the shaft test says no screen stands between two groups of patches, no ray
    /// between them is blocked, and where the panel hides one group from the other, every
    /// ray is; the panel does block some, and hide some groups wholly.
    #[test]
    fn the_shaft_test_never_contradicts_the_rays() {
        let patches = room_with_a_panel();
        let shading = ScreenShading::build(&patches).expect("the panel stands in the room");
        let n = patches.len();
        let group = |start: usize, len: usize| {
            let range = start..(start + len).min(n);
            let surfaces = patches.surface_of[range.start]..patches.surface_of[range.end - 1] + 1;
            let bounds = Aabb::of(patches.centres[range.clone()].iter().copied());
            (range, bounds, surfaces)
        };
        let (mut blocked, mut cleared, mut hidden) = (0, 0, 0);
        for len in [1, 3] {
            for start in (0..n).step_by(len) {
                let (xs, a, sa) = group(start, len);
                for other in (0..n).step_by(len * 3) {
                    let (ys, b, sb) = group(other, len);
                    let may = shading.may_shade(&a, sa.clone(), &b, sb.clone());
                    let hides = shading.hides(&a, sa.clone(), &b, sb.clone());
                    assert!(may || !hides);
                    cleared += usize::from(!may);
                    hidden += usize::from(hides && len > 1);
                    for x in xs.clone() {
                        for y in ys.clone() {
                            let hit = shading.blocked(&patches, x, y);
                            blocked += usize::from(hit);
                            assert!(may || !hit, "patches {x} and {y}: cleared, yet blocked");
                            assert!(!hides || hit, "patches {x} and {y}: hidden, yet open");
                        }
                    }
                }
            }
        }
        assert!(
            blocked > 100 && cleared > 100 && hidden > 100,
            "{blocked} blocked, {cleared} cleared, {hidden} groups hidden"
        );
    }

    /// The panel stands between the CAVE's faces, never between the CAVE and itself.
    #[test]
    fn a_screen_never_shades_its_own_light() {
        let patches = room_with_a_panel();
        let shading = ScreenShading::build(&patches).unwrap();
        let panel = patches.surfaces.len() - 1;
        for s in 0..patches.surfaces.len() {
            for t in 0..patches.surfaces.len() {
                let between = &shading.between[s * shading.surfaces + t];
                assert!(!between.contains(&(s as u32)) && !between.contains(&(t as u32)));
                if s != panel && t != panel {
                    assert!(between.iter().all(|&u| u as usize == panel), "{s}, {t}");
                }
            }
        }
        // Left wall to right wall: the panel is in the way.
        let named = |name: &str| {
            patches
                .surfaces
                .iter()
                .position(|g| g.name == name)
                .unwrap()
        };
        let (left, right) = (named("cave/left"), named("cave/right"));
        assert_eq!(
            shading.between[left * shading.surfaces + right],
            vec![panel as u32]
        );
    }
}
