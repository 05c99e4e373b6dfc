//! Occluders in the room (a visitor, a table, a lectern) and the visibility term `H` of the
//! form factors, answered by ray casting against an obvhs compressed wide BVH.

use glam::DVec3;
use obvhs::{
    BvhBuildParams, cwbvh::CwBvh, cwbvh::builder::build_cwbvh_from_tris, ray::Ray,
    triangle::Triangle,
};
use std::time::Duration;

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

/// A BVH over all occluders' triangles.
pub struct OcclusionScene {
    bvh: CwBvh,
    triangles: Vec<Triangle>,
}

impl std::fmt::Debug for OcclusionScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OcclusionScene")
            .field("triangles", &self.triangles.len())
            .finish()
    }
}

impl OcclusionScene {
    /// Builds the BVH; `None` when there is nothing to occlude.
    pub fn build(occluders: &[Occluder]) -> Option<Self> {
        let triangles: Vec<Triangle> = occluders
            .iter()
            .flat_map(Occluder::triangles)
            .map(|[a, b, c]| Triangle {
                v0: to_vec3a(a),
                v1: to_vec3a(b),
                v2: to_vec3a(c),
            })
            .collect();
        if triangles.is_empty() {
            return None;
        }
        let bvh = build_cwbvh_from_tris(
            &triangles,
            BvhBuildParams::medium_build(),
            &mut Duration::default(),
        );
        Some(Self { bvh, triangles })
    }

    /// Whether the open segment from `a` to `b` is blocked. The ends are trimmed by a
    /// relative 1e-4 so surfaces touching an occluder do not shadow themselves.
    pub fn blocked(&self, a: DVec3, b: DVec3) -> bool {
        let d = b - a;
        let length = d.length();
        if length <= 0.0 {
            return false;
        }
        let direction = d / length;
        let ray = Ray::new(
            to_vec3a(a),
            to_vec3a(direction),
            (1e-4 * length) as f32,
            ((1.0 - 1e-4) * length) as f32,
        );
        // A ray through the shared edge of two triangles can slip between them (the
        // intersection test is not watertight); boxes are closed, so such a ray still hits
        // another face of the same box.
        !self.bvh.ray_traverse_miss(ray, |ray, id| {
            self.triangles[self.bvh.primitive_indices[id] as usize].intersect(ray)
        })
    }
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
    fn empty_occluder_list_builds_nothing() {
        assert!(OcclusionScene::build(&[]).is_none());
    }
}
