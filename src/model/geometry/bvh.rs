//! Triangle BVHs that obvhs' CWBVH traversal can walk whole.
//!
//! That traversal keeps its stack on the stack, 32 entries deep, and a tree deeper than
//! that overwrites its last entry: rays then miss what they should hit, silently in a
//! release build (a debug build asserts while building). obvhs' builders make such trees
//! from fans of slivers that all touch one point, where no split separates them: the pole of
//! a dome or sphere of many columns (30,000 columns of one row give 35 levels), or an
//! occluder mesh fanned from one vertex. [`traceable_cwbvh`] builds as obvhs does (PLOC,
//! then reinsertion), and where that tree is too deep builds it again by median splits,
//! which are at most `ceil(log2 n)` levels deep whatever the triangles.

use obvhs::{
    BvhBuildParams,
    aabb::Aabb,
    bvh2::{Bvh2, node::Bvh2Node, reinsertion::ReinsertionOptimizer},
    cwbvh::{CwBvh, bvh2_to_cwbvh::bvh2_to_cwbvh},
    ploc::PlocBuilder,
    triangle::Triangle,
};

/// The most levels below its root a CWBVH may have for obvhs' traversal to walk it
/// (`TRAVERSAL_STACK_SIZE`, 32, less one: what its validation asserts).
pub const MAX_TRAVERSAL_DEPTH: u32 = 31;

/// A CWBVH over `triangles` (at most `2^31 - 1` of them) that every ray traversal walks
/// whole: obvhs' medium build, or median splits where that is deeper than
/// [`MAX_TRAVERSAL_DEPTH`]. Empty without triangles.
pub fn traceable_cwbvh(triangles: &[Triangle]) -> CwBvh {
    if triangles.is_empty() {
        return CwBvh::default();
    }
    let built = obvhs_cwbvh(triangles);
    if depth(&built) <= MAX_TRAVERSAL_DEPTH {
        return built;
    }
    let balanced = bvh2_to_cwbvh(&median_split_bvh2(triangles), LEAF_SIZE, true, false);
    debug_assert!(depth(&balanced) <= MAX_TRAVERSAL_DEPTH);
    balanced
}

/// The most triangles in a CWBVH leaf (obvhs' largest).
const LEAF_SIZE: u32 = 3;

/// obvhs' `build_cwbvh_from_tris` with `pre_split` off, less its debug validation, which
/// panics on the very trees [`traceable_cwbvh`] replaces.
fn obvhs_cwbvh(triangles: &[Triangle]) -> CwBvh {
    let params = BvhBuildParams::medium_build();
    let mut bvh2 = PlocBuilder::with_capacity(triangles.len()).build(
        params.ploc_search_distance,
        triangles,
        (0..triangles.len() as u32).collect(),
        params.sort_precision,
        params.search_depth_threshold,
    );
    ReinsertionOptimizer::default().run(&mut bvh2, params.reinsertion_batch_ratio, None);
    bvh2_to_cwbvh(&bvh2, params.max_prims_per_leaf.min(LEAF_SIZE), true, false)
}

/// Levels below the root, counted as obvhs' validation counts them (a lone root: 0).
pub fn depth(bvh: &CwBvh) -> u32 {
    if bvh.nodes.is_empty() {
        return 0;
    }
    let mut deepest = 0;
    let mut pending = vec![(0usize, 0u32)];
    while let Some((index, level)) = pending.pop() {
        deepest = deepest.max(level);
        let node = &bvh.nodes[index];
        for child in 0..8 {
            if !node.is_child_empty(child) && !node.is_leaf(child) {
                pending.push((node.child_node_index(child) as usize, level + 1));
            }
        }
    }
    deepest
}

/// A binary BVH that halves its triangles at the median centroid along the longest axis
/// of their centroids' bounds, down to one triangle a leaf: every leaf within
/// `ceil(log2 n)` levels of the root. A CWBVH made from it is no deeper, since each of
/// its levels takes at least one of these.
fn median_split_bvh2(triangles: &[Triangle]) -> Bvh2 {
    let bounds: Vec<Aabb> = triangles.iter().map(Triangle::aabb).collect();
    let centres: Vec<_> = bounds.iter().map(Aabb::center).collect();
    let mut order: Vec<u32> = (0..triangles.len() as u32).collect();
    let mut nodes = vec![Bvh2Node::default(); 2 * triangles.len() - 1];
    // (node, its triangles' range in `order`); a node's two children sit side by side.
    let mut pending = vec![(0usize, 0..triangles.len())];
    let mut next = 1;
    while let Some((node, range)) = pending.pop() {
        let part = &mut order[range.clone()];
        let aabb = part
            .iter()
            .fold(Aabb::empty(), |all, &t| all.union(&bounds[t as usize]));
        if part.len() == 1 {
            nodes[node] = Bvh2Node::new(aabb, 1, range.start as u32);
            continue;
        }
        let mut spread = Aabb::empty();
        for &t in part.iter() {
            spread.extend(centres[t as usize]);
        }
        let axis = spread.largest_axis();
        let half = part.len() / 2;
        part.select_nth_unstable_by(half, |&a, &b| {
            centres[a as usize][axis].total_cmp(&centres[b as usize][axis])
        });
        nodes[node] = Bvh2Node::new(aabb, 0, next as u32);
        pending.push((next, range.start..range.start + half));
        pending.push((next + 1, range.start + half..range.end));
        next += 2;
    }
    Bvh2 {
        nodes,
        primitive_indices: order,
        children_are_ordered_after_parents: true,
        ..Bvh2::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use obvhs::ray::{Ray, RayHit};
    use obvhs::triangle::Triangle;

    fn vec3a(x: f64, y: f64, z: f64) -> glam::Vec3A {
        glam::Vec3A::new(x as f32, y as f32, z as f32)
    }

    /// A dome's cap at the scale of one patch row: `columns` slivers from the pole to a
    /// rim 60 degrees down.
    fn pole_fan(columns: usize) -> Vec<Triangle> {
        let rim = |k: usize| {
            let phi = std::f64::consts::TAU * k as f64 / columns as f64;
            let theta = std::f64::consts::FRAC_PI_3;
            vec3a(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            )
        };
        (0..columns)
            .map(|k| Triangle {
                v0: vec3a(0.0, 0.0, 1.0),
                v1: rim(k),
                v2: rim(k + 1),
            })
            .collect()
    }

    /// The nearest hit along `ray`, through the BVH and by testing every triangle.
    fn nearest(bvh: &CwBvh, triangles: &[Triangle], ray: Ray) -> (f32, f32) {
        let mut hit = RayHit::none();
        bvh.ray_traverse(ray, &mut hit, |r, id| {
            triangles[bvh.primitive_indices[id] as usize].intersect(r)
        });
        let every = triangles
            .iter()
            .map(|t| t.intersect(&ray))
            .fold(f32::INFINITY, f32::min);
        (hit.t, every)
    }

    #[test]
    fn a_fan_of_slivers_round_a_pole_is_traced_whole() {
        let triangles = pole_fan(30_000);
        let obvhs = depth(&obvhs_cwbvh(&triangles));
        assert!(obvhs > MAX_TRAVERSAL_DEPTH, "obvhs builds {obvhs} levels");
        let bvh = traceable_cwbvh(&triangles);
        assert!(depth(&bvh) <= MAX_TRAVERSAL_DEPTH, "{}", depth(&bvh));
        let mut state = 0x9e37_79b9_u64;
        let mut uniform = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        // Rays from above the cap straight down onto it, near the pole where the slivers
        // crowd and out to the rim.
        let mut hits = 0;
        for _ in 0..2000 {
            let (radius, phi) = (0.85 * uniform().powi(3), std::f64::consts::TAU * uniform());
            let origin = vec3a(radius * phi.cos(), radius * phi.sin(), 2.0);
            let ray = Ray::new(origin, vec3a(0.0, 0.0, -1.0), 0.0, f32::INFINITY);
            let (traced, every) = nearest(&bvh, &triangles, ray);
            assert_eq!(traced, every, "the ray down at ({radius}, {phi})");
            hits += usize::from(every.is_finite());
        }
        assert!(hits > 1900, "{hits} of 2000 rays meet the cap");
    }

    #[test]
    fn an_ordinary_mesh_keeps_the_tree_obvhs_builds() {
        // A 100 x 100 grid of squares, each two triangles.
        let mut triangles = Vec::new();
        for i in 0..100 {
            for j in 0..100 {
                let (x, y) = (f64::from(i), f64::from(j));
                let [a, b, c, d] = [
                    vec3a(x, y, 0.0),
                    vec3a(x + 1.0, y, 0.0),
                    vec3a(x + 1.0, y + 1.0, 0.0),
                    vec3a(x, y + 1.0, 0.0),
                ];
                triangles.push(Triangle {
                    v0: a,
                    v1: b,
                    v2: c,
                });
                triangles.push(Triangle {
                    v0: a,
                    v1: c,
                    v2: d,
                });
            }
        }
        let bvh = traceable_cwbvh(&triangles);
        let obvhs = obvhs::cwbvh::builder::build_cwbvh_from_tris(
            &triangles,
            BvhBuildParams::medium_build(),
            &mut std::time::Duration::default(),
        );
        assert_eq!(bvh.nodes.len(), obvhs.nodes.len());
        assert_eq!(bvh.primitive_indices, obvhs.primitive_indices);
        let ray = Ray::new(
            vec3a(37.3, 61.8, 5.0),
            vec3a(0.0, 0.0, -1.0),
            0.0,
            f32::INFINITY,
        );
        assert_eq!(nearest(&bvh, &triangles, ray), (5.0, 5.0));
    }

    #[test]
    fn median_splits_stay_within_log2_levels() {
        for n in [1, 2, 3, 1000, 4097] {
            let triangles = pole_fan(n);
            let balanced = bvh2_to_cwbvh(&median_split_bvh2(&triangles), LEAF_SIZE, true, false);
            let bound = (n as f64).log2().ceil() as u32;
            assert!(depth(&balanced) <= bound, "{n}: {}", depth(&balanced));
            assert_eq!(balanced.primitive_indices.len(), n);
        }
        assert!(depth(&traceable_cwbvh(&[])) == 0);
    }
}
