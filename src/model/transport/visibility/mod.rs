//! Occluders in the room (a visitor, a table, a lectern), the screens themselves, and the
//! visibility term `H` of the form factors, answered by ray casting against obvhs
//! compressed wide BVHs.

pub(crate) mod screens;

pub use screens::ScreenShading;

use glam::DVec3;
use obvhs::{cwbvh::CwBvh, ray::Ray, triangle::Triangle};
use std::ops::Range;

use crate::geometry::PatchTable;
use crate::geometry::bvh::traceable_cwbvh;

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Smallest corner.
    pub min: DVec3,
    /// Largest corner.
    pub max: DVec3,
}

impl Aabb {
    /// The box of `points`.
    pub fn of(points: impl IntoIterator<Item = DVec3>) -> Self {
        let mut b = Self {
            min: DVec3::splat(f64::INFINITY),
            max: DVec3::splat(f64::NEG_INFINITY),
        };
        for p in points {
            b.min = b.min.min(p);
            b.max = b.max.max(p);
        }
        b
    }

    /// Length of the diagonal.
    pub fn diameter(&self) -> f64 {
        (self.max - self.min).length()
    }

    /// Shortest distance between two boxes (zero when they touch or overlap).
    pub fn distance(&self, other: &Aabb) -> f64 {
        let gap = (other.min - self.max)
            .max(self.min - other.max)
            .max(DVec3::ZERO);
        gap.length()
    }

    /// The eight corners.
    pub fn corners(&self) -> [DVec3; 8] {
        std::array::from_fn(|i| {
            DVec3::new(
                if i & 1 == 0 { self.min.x } else { self.max.x },
                if i & 2 == 0 { self.min.y } else { self.max.y },
                if i & 4 == 0 { self.min.z } else { self.max.z },
            )
        })
    }
}

/// The half-spaces whose intersection contains the convex hull of two boxes (a shaft, as
/// in Haines and Wallace's shaft culling): the union box's six faces and the planes through
/// matching edges of the two boxes that have all sixteen corners on one side.
struct Shaft {
    planes: Vec<(DVec3, f64)>,
}

impl Shaft {
    fn between(a: &Aabb, b: &Aabb) -> Self {
        let union = Aabb {
            min: a.min.min(b.min),
            max: a.max.max(b.max),
        };
        let scale = union.diameter().max(f64::MIN_POSITIVE);
        let mut planes = Vec::with_capacity(18);
        for axis in 0..3 {
            let mut n = DVec3::ZERO;
            n[axis] = 1.0;
            planes.push((n, union.max[axis] + 1e-5 * scale));
            planes.push((-n, -union.min[axis] + 1e-5 * scale));
        }
        let corners: Vec<DVec3> = a.corners().into_iter().chain(b.corners()).collect();
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            for (side_i, side_j) in [(false, false), (false, true), (true, false), (true, true)] {
                let pick = |bx: &Aabb, axis: usize, high: bool| {
                    if high { bx.max[axis] } else { bx.min[axis] }
                };
                let (ai, aj) = (pick(a, i, side_i), pick(a, j, side_j));
                let (bi, bj) = (pick(b, i, side_i), pick(b, j, side_j));
                let (di, dj) = (bi - ai, bj - aj);
                if di.hypot(dj) <= 1e-12 * scale {
                    continue;
                }
                let mut n = DVec3::ZERO;
                n[i] = dj;
                n[j] = -di;
                let n = n.normalize();
                let offset = n[i] * ai + n[j] * aj;
                let heights = corners.iter().map(|c| n.dot(*c) - offset);
                let (low, high) =
                    heights.fold((0.0f64, 0.0f64), |(lo, hi), h| (lo.min(h), hi.max(h)));
                let tolerance = 1e-5 * scale;
                if high <= tolerance {
                    planes.push((n, offset + tolerance));
                } else if low >= -tolerance {
                    planes.push((-n, -offset + tolerance));
                }
            }
        }
        Self { planes }
    }

    /// Whether the points (a triangle, or the corners of a convex hull) lie wholly outside
    /// one of the half-spaces.
    fn excludes(&self, points: &[DVec3]) -> bool {
        self.planes
            .iter()
            .any(|&(n, offset)| points.iter().all(|v| n.dot(*v) > offset))
    }
}

/// An occluder: something in the room that blocks light between patches.
#[derive(Clone, Debug, PartialEq)]
pub enum Occluder {
    /// Axis-aligned box, corners in metres.
    Box {
        /// Minimum corner.
        min: DVec3,
        /// Maximum corner.
        max: DVec3,
    },
    /// Triangle mesh.
    Mesh {
        /// Vertex positions, metres.
        vertices: Vec<DVec3>,
        /// Vertex indices, three per triangle.
        triangles: Vec<[u32; 3]>,
    },
}

impl Occluder {
    /// Whether `point` lies strictly inside the occluder: a box's interior; never for a
    /// mesh, which need not be closed.
    pub fn holds(&self, point: DVec3) -> bool {
        match self {
            Occluder::Box { min, max } => point.cmpgt(*min).all() && point.cmplt(*max).all(),
            Occluder::Mesh { .. } => false,
        }
    }

    /// The occluder as triangles.
    pub fn triangles(&self) -> Vec<[DVec3; 3]> {
        match self {
            Occluder::Box { min, max } => box_triangles(*min, *max),
            Occluder::Mesh {
                vertices,
                triangles,
            } => triangles
                .iter()
                .map(|t| t.map(|i| vertices[i as usize]))
                .collect(),
        }
    }
}

fn box_triangles(min: DVec3, max: DVec3) -> Vec<[DVec3; 3]> {
    let corner = |i: usize| {
        DVec3::new(
            if i & 1 == 0 { min.x } else { max.x },
            if i & 2 == 0 { min.y } else { max.y },
            if i & 4 == 0 { min.z } else { max.z },
        )
    };
    // Six faces as quads of corner indices, each split into two triangles.
    const FACES: [[usize; 4]; 6] = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    FACES
        .iter()
        .flat_map(|q| {
            [
                [corner(q[0]), corner(q[1]), corner(q[2])],
                [corner(q[0]), corner(q[2]), corner(q[3])],
            ]
        })
        .collect()
}

/// What blocks light, ready for visibility queries: the occluders (boxes tested directly,
/// mesh triangles in a BVH) for every ray, and for the light between patches the screens
/// that may stand between two others.
pub struct OcclusionScene {
    /// BVH over the mesh occluders' triangles (`None` without meshes).
    bvh: Option<CwBvh>,
    /// The mesh occluders' triangles.
    triangles: Vec<Triangle>,
    /// Every occluder's triangles (boxes too) in double precision, for the shaft test.
    exact: Vec<[DVec3; 3]>,
    /// The box occluders, for the test that a box hides one region from another.
    boxes: Vec<Aabb>,
    /// The screens that may shade the light between patches (`None`: none can).
    screens: Option<ScreenShading>,
}

impl std::fmt::Debug for OcclusionScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OcclusionScene")
            .field("triangles", &self.triangles.len())
            .field("screens", &self.screens)
            .finish()
    }
}

impl OcclusionScene {
    /// What blocks light in an installation: its occluders, and its screens between
    /// patches; `None` when nothing can.
    pub fn for_installation(occluders: &[Occluder], patches: &PatchTable) -> Option<Self> {
        let screens = ScreenShading::build(patches);
        match Self::build(occluders) {
            Some(scene) => Some(Self { screens, ..scene }),
            None => screens.map(|screens| Self {
                bvh: None,
                triangles: Vec::new(),
                exact: Vec::new(),
                boxes: Vec::new(),
                screens: Some(screens),
            }),
        }
    }

    /// The occluders alone (no screen shades another); `None` when there is nothing to
    /// occlude.
    pub fn build(occluders: &[Occluder]) -> Option<Self> {
        if occluders.iter().all(|o| o.triangles().is_empty()) {
            return None;
        }
        let boxes: Vec<Aabb> = occluders
            .iter()
            .filter_map(|o| match o {
                Occluder::Box { min, max } => Some(Aabb {
                    min: *min,
                    max: *max,
                }),
                Occluder::Mesh { .. } => None,
            })
            .collect();
        // Boxes are tested exactly (the slab method); only meshes go into the BVH, snapped
        // to a micrometre and in the single precision it traces: each triangle once, and
        // none that has no area there (it blocks no ray). The BVH build slows
        // quadratically on triangles it cannot tell apart (40,000 copies of one, each
        // 1e-12 m from the last, took 16 s).
        let mut seen = std::collections::HashSet::new();
        let mesh: Vec<[DVec3; 3]> = occluders
            .iter()
            .filter(|o| matches!(o, Occluder::Mesh { .. }))
            .flat_map(Occluder::triangles)
            .map(|t| t.map(snapped))
            .filter(|t| {
                let [a, b, c] = t.map(to_vec3a);
                (b - a).cross(c - a).length_squared() > 0.0
            })
            .filter(|t| {
                let mut key = t.map(|v| to_vec3a(v).to_array().map(f32::to_bits));
                key.sort_unstable();
                seen.insert(key)
            })
            .collect();
        let triangles: Vec<Triangle> = mesh
            .iter()
            .map(|&[a, b, c]| Triangle {
                v0: to_vec3a(a),
                v1: to_vec3a(b),
                v2: to_vec3a(c),
            })
            .collect();
        // The shaft test sees the triangles the rays see.
        let exact: Vec<[DVec3; 3]> = occluders
            .iter()
            .filter(|o| matches!(o, Occluder::Box { .. }))
            .flat_map(Occluder::triangles)
            .chain(mesh)
            .collect();
        let bvh = (!triangles.is_empty()).then(|| traceable_cwbvh(&triangles));
        Some(Self {
            bvh,
            triangles,
            exact,
            boxes,
            screens: None,
        })
    }

    /// Whether some screen may shade the light between two patches.
    pub fn has_screen_shading(&self) -> bool {
        self.screens.is_some()
    }

    /// Whether something may block a segment between a patch centre in box `a` on the
    /// surfaces `sa` and one in box `b` on the surfaces `sb`: an occluder
    /// ([`may_block_between`](Self::may_block_between)) or a screen standing between them.
    /// `false` guarantees nothing does.
    pub fn may_block_patches_between(
        &self,
        (a, sa): (&Aabb, Range<u32>),
        (b, sb): (&Aabb, Range<u32>),
    ) -> bool {
        self.may_block_between(a, b)
            || self
                .screens
                .as_ref()
                .is_some_and(|screens| screens.may_shade(a, sa, b, sb))
    }

    /// Whether one occluder box or one flat screen lies across every segment between a
    /// patch centre in box `a` on the surfaces `sa` and one in box `b` on the surfaces `sb`
    /// ([`hides_between`](Self::hides_between)); `true` guarantees it.
    pub fn hides_patches_between(
        &self,
        (a, sa): (&Aabb, Range<u32>),
        (b, sb): (&Aabb, Range<u32>),
    ) -> bool {
        self.hides_between(a, b)
            || self
                .screens
                .as_ref()
                .is_some_and(|screens| screens.hides(a, sa, b, sb))
    }

    /// Whether an occluder or another screen blocks the segment between the centres of
    /// patches `x` and `y`.
    pub fn blocked_between_patches(&self, patches: &PatchTable, x: usize, y: usize) -> bool {
        self.blocked(patches.centres[x], patches.centres[y])
            || self
                .screens
                .as_ref()
                .is_some_and(|screens| screens.blocked(patches, x, y))
    }

    /// Whether some occluder may block a segment from a point of box `a` to a point of box
    /// `b`: `false` guarantees that none does (the test is conservative, and widened so
    /// that the single-precision rays of [`blocked`](Self::blocked) agree).
    pub fn may_block_between(&self, a: &Aabb, b: &Aabb) -> bool {
        let shaft = Shaft::between(a, b);
        self.exact.iter().any(|t| !shaft.excludes(t))
    }

    /// Whether every segment from a point of box `a` to a point of box `b` passes through
    /// one occluder box; `true` guarantees it (a sufficient test, not a necessary one).
    ///
    /// The segments cross a plane between the two boxes inside the convex hull of the 64
    /// points where the corner-to-corner segments cross it (the hull of the two boxes cut
    /// by the plane). When that plane cuts through an occluder box and all 64 points lie
    /// inside the box's cross-section, so does every segment's crossing.
    pub fn hides_between(&self, a: &Aabb, b: &Aabb) -> bool {
        const PLANES: usize = 5;
        let scale = a.max.max(b.max).distance(a.min.min(b.min));
        let margin = 1e-5 * scale;
        self.boxes.iter().any(|o| {
            (0..3).any(|k| {
                let (near, far) = if a.max[k] < b.min[k] {
                    (a, b)
                } else if b.max[k] < a.min[k] {
                    (b, a)
                } else {
                    return false;
                };
                let low = near.max[k].max(o.min[k] + margin);
                let high = far.min[k].min(o.max[k] - margin);
                if low >= high {
                    return false;
                }
                // The cross-section moves with the plane; any of a few planes will do.
                (0..PLANES).any(|step| {
                    let plane = low + (high - low) * (step as f64 + 0.5) / PLANES as f64;
                    near.corners().iter().all(|p| {
                        far.corners().iter().all(|q| {
                            let t = (plane - p[k]) / (q[k] - p[k]);
                            let crossing = *p + (*q - *p) * t;
                            (0..3).filter(|&j| j != k).all(|j| {
                                crossing[j] > o.min[j] + margin && crossing[j] < o.max[j] - margin
                            })
                        })
                    })
                })
            })
        })
    }

    /// Whether an occluder blocks the open segment from `a` to `b` (the screens are not
    /// tested: a projector's or the viewer's ray meets them in
    /// [`ScreenRaycaster`](crate::imaging::render::ScreenRaycaster)). The ends are trimmed by a
    /// relative 1e-4 so surfaces touching an occluder do not shadow themselves.
    pub fn blocked(&self, a: DVec3, b: DVec3) -> bool {
        let d = b - a;
        let length = d.length();
        if length <= 0.0 {
            return false;
        }
        let (near, far) = (1e-4, 1.0 - 1e-4);
        if self
            .boxes
            .iter()
            .any(|o| segment_meets_box(a, d, near, far, o))
        {
            return true;
        }
        let Some(bvh) = &self.bvh else {
            return false;
        };
        let direction = d / length;
        let ray = Ray::new(
            to_vec3a(a),
            to_vec3a(direction),
            (near * length) as f32,
            (far * length) as f32,
        );
        // A ray through the shared edge of two triangles can slip between them (the
        // intersection test is not watertight); a closed mesh still stops it at another face.
        !bvh.ray_traverse_miss(ray, |ray, id| {
            self.triangles[bvh.primitive_indices[id] as usize].intersect(ray)
        })
    }
}

/// Whether `a + t d` for some `t` in `[near, far]` lies in the closed box (the slab method).
fn segment_meets_box(a: DVec3, d: DVec3, near: f64, far: f64, o: &Aabb) -> bool {
    let (mut low, mut high) = (near, far);
    for k in 0..3 {
        if d[k] == 0.0 {
            if a[k] < o.min[k] || a[k] > o.max[k] {
                return false;
            }
            continue;
        }
        let (t1, t2) = ((o.min[k] - a[k]) / d[k], (o.max[k] - a[k]) / d[k]);
        low = low.max(t1.min(t2));
        high = high.min(t1.max(t2));
        if low > high {
            return false;
        }
    }
    true
}

/// The grid mesh vertices are snapped to, steps per metre: a micrometre moves no shadow a
/// patch can see.
const MESH_STEPS_PER_METRE: f64 = 1e6;

/// `v` on the grid; dividing the whole number of steps keeps a vertex given in
/// micrometres or coarser exactly as written.
fn snapped(v: DVec3) -> DVec3 {
    (v * MESH_STEPS_PER_METRE).round() / MESH_STEPS_PER_METRE
}

fn to_vec3a(v: DVec3) -> glam::Vec3A {
    glam::Vec3A::new(v.x as f32, v.y as f32, v.z as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_blocks_segments_through_it_only() {
        let scene = OcclusionScene::build(&[Occluder::Box {
            min: DVec3::splat(-0.5),
            max: DVec3::splat(0.5),
        }])
        .unwrap();
        assert!(scene.blocked(DVec3::new(-2.0, 0.1, 0.2), DVec3::new(2.0, 0.1, 0.2)));
        assert!(!scene.blocked(DVec3::new(-2.0, 0.7, 0.0), DVec3::new(2.0, 0.7, 0.0)));
        // Stops short of the box.
        assert!(!scene.blocked(DVec3::new(-2.0, 0.0, 0.0), DVec3::new(-0.6, 0.0, 0.0)));
    }

    #[test]
    fn the_shaft_and_slab_tests_never_contradict_the_rays() {
        // A box between random pairs of boxes: where `may_block_between` says no, no ray
        // between the boxes is blocked; where `hides_between` says yes, every ray is.
        let scene = OcclusionScene::build(&[Occluder::Box {
            min: DVec3::new(-0.3, -1.0, -0.2),
            max: DVec3::new(0.3, 1.0, 0.2),
        }])
        .unwrap();
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut clear, mut hidden) = (0, 0);
        for _ in 0..400 {
            let mut region = |x: f64| {
                let centre = DVec3::new(x, 2.4 * uniform() - 1.2, 1.6 * uniform() - 0.8);
                let half = DVec3::new(0.05, 0.6 * uniform(), 0.4 * uniform());
                Aabb {
                    min: centre - half,
                    max: centre + half,
                }
            };
            let (a, b) = (region(-1.5), region(1.5));
            let may_block = scene.may_block_between(&a, &b);
            let hides = scene.hides_between(&a, &b);
            assert!(!hides || may_block);
            clear += usize::from(!may_block);
            hidden += usize::from(hides);
            for _ in 0..64 {
                let point = |r: &Aabb, u: f64, v: f64, w: f64| {
                    r.min + (r.max - r.min) * DVec3::new(u, v, w)
                };
                let p = point(&a, uniform(), uniform(), uniform());
                let q = point(&b, uniform(), uniform(), uniform());
                let blocked = scene.blocked(p, q);
                assert!(may_block || !blocked, "{a:?} {b:?}: {p} -> {q} blocked");
                assert!(!hides || blocked, "{a:?} {b:?}: {p} -> {q} open");
            }
        }
        assert!(clear > 20 && hidden > 20, "{clear} clear, {hidden} hidden");
    }

    #[test]
    fn empty_occluder_list_builds_nothing() {
        assert!(OcclusionScene::build(&[]).is_none());
    }

    /// Copies of one triangle (in any vertex order, or equal within a micrometre) go into
    /// the BVH once, and triangles without area not at all: its build slows quadratically
    /// on triangles it cannot tell apart (20,000 copies took 11 s).
    #[test]
    fn a_mesh_triangle_repeated_is_traced_once() {
        let mut vertices = vec![
            DVec3::new(-0.1, -0.1, 0.0),
            DVec3::new(0.1, -0.1, 0.0),
            DVec3::new(0.0, 0.1, 0.0),
        ];
        // The first corner again, a nanometre off, and a triangle of a nanometre; then
        // copies 1e-12 m apart near the origin (distinct even in single precision).
        vertices.push(DVec3::new(-0.1 + 1e-9, -0.1, 0.0));
        vertices.push(DVec3::new(1e-9, 0.0, 0.0));
        let mut triangles = vec![[0, 1, 2]; 5000];
        triangles.extend([[2, 0, 1], [3, 1, 2], [2, 4, 2], [0, 3, 4]]);
        for k in 0..100u32 {
            let shift = DVec3::new(f64::from(k) * 1e-12, 0.0, 0.0);
            let first = vertices.len() as u32;
            vertices.extend([
                DVec3::new(0.0, 0.2, 0.0) + shift,
                DVec3::new(0.001, 0.2, 0.0) + shift,
                DVec3::new(0.0, 0.201, 0.0) + shift,
            ]);
            triangles.push([first, first + 1, first + 2]);
        }
        let scene = OcclusionScene::build(&[Occluder::Mesh {
            vertices,
            triangles,
        }])
        .unwrap();
        assert_eq!(scene.triangles.len(), 2);
        assert!(scene.blocked(DVec3::new(0.0, 0.0, -1.0), DVec3::new(0.0, 0.0, 1.0)));
        assert!(!scene.blocked(DVec3::new(1.0, 0.0, -1.0), DVec3::new(1.0, 0.0, 1.0)));
    }
}
