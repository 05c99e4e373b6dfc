//! The cluster tree: patches grouped into nested boxes, so that light between two groups
//! far apart (relative to their size) can be stored as one low-rank block.
//!
//! Clusters never mix surfaces: a range of several surfaces is first split between
//! surfaces, and only a single surface's patches are split in space (at the median of the
//! longest side of their centres' box). Two clusters of one planar surface therefore
//! exchange no light at all, exactly as in the dense matrix.

use glam::DVec3;
use std::ops::Range;

use crate::geometry::PatchTable;
use crate::transport::visibility::Aabb;

/// Patches per leaf: small enough that a leaf pair is cheap to store exactly, large enough
/// that the per-block bookkeeping is small against the entries (smaller leaves along a
/// shadow's edge were tried: fewer bytes there, but more blocks and a slower build).
pub(super) const LEAF_SIZE: usize = 32;

/// One node of the tree.
#[derive(Clone, Debug)]
pub(super) struct Cluster {
    /// Its patches: positions in the tree's order.
    pub range: Range<usize>,
    /// Box of the patch centres (what the centre-to-centre visibility rays span).
    pub centres: Aabb,
    /// Box of the patches themselves (centres widened by the largest patch radius).
    pub extent: Aabb,
    /// The surface, when the cluster lies on one planar surface.
    pub plane: Option<u32>,
    /// The surfaces its patches lie on (a cluster spans whole surfaces or lies within one).
    pub surfaces: Range<u32>,
    /// The two halves, for inner nodes.
    pub children: Option<[usize; 2]>,
}

impl Cluster {
    /// Number of patches.
    pub fn len(&self) -> usize {
        self.range.len()
    }
}

/// Patches reordered so that every cluster is a contiguous range.
#[derive(Clone, Debug)]
pub(super) struct ClusterTree {
    /// `order[i]`: the patch at tree position `i`.
    pub order: Vec<u32>,
    /// Nodes; the root is node 0.
    pub clusters: Vec<Cluster>,
}

impl ClusterTree {
    /// Builds the tree over all patches of `patches`.
    pub fn build(patches: &PatchTable) -> Self {
        let mut order: Vec<u32> = (0..patches.len() as u32).collect();
        // Already grouped by surface: patches of one surface are contiguous.
        let mut tree = Self {
            order: Vec::new(),
            clusters: Vec::new(),
        };
        if !order.is_empty() {
            tree.split(patches, &mut order, 0);
        }
        tree.order = order;
        tree
    }

    /// Adds the node for `order[offset..offset + len]` (and its subtree); returns its index.
    fn split(&mut self, patches: &PatchTable, part: &mut [u32], offset: usize) -> usize {
        let index = self.clusters.len();
        let centres = Aabb::of(part.iter().map(|&x| patches.centres[x as usize]));
        let radius = part
            .iter()
            .map(|&x| patches.radius(x as usize))
            .fold(0.0, f64::max);
        let extent = Aabb {
            min: centres.min - DVec3::splat(radius),
            max: centres.max + DVec3::splat(radius),
        };
        let first_surface = patches.surface_of[part[0] as usize];
        let one_surface = part
            .iter()
            .all(|&x| patches.surface_of[x as usize] == first_surface);
        let plane = (one_surface && patches.surfaces[first_surface as usize].surface.is_planar())
            .then_some(first_surface);
        // A part spanning surfaces keeps their order (it is split at their boundaries), so
        // its last patch's surface ends the range.
        let last_surface = part
            .last()
            .map_or(first_surface, |&x| patches.surface_of[x as usize]);
        let surfaces = first_surface..last_surface + 1;
        self.clusters.push(Cluster {
            range: offset..offset + part.len(),
            centres,
            extent,
            plane,
            surfaces,
            children: None,
        });
        if part.len() <= LEAF_SIZE {
            return index;
        }
        let middle = if one_surface {
            let axis = (centres.max - centres.min).max_position();
            let middle = part.len() / 2;
            part.select_nth_unstable_by(middle, |&a, &b| {
                patches.centres[a as usize][axis].total_cmp(&patches.centres[b as usize][axis])
            });
            middle
        } else {
            // The surface boundary closest to the middle (surfaces are contiguous runs).
            let half = part.len() / 2;
            (1..part.len())
                .filter(|&i| {
                    patches.surface_of[part[i] as usize] != patches.surface_of[part[i - 1] as usize]
                })
                .min_by_key(|&i| i.abs_diff(half))
                .expect("several surfaces have a boundary")
        };
        let (low, high) = part.split_at_mut(middle);
        let a = self.split(patches, low, offset);
        let b = self.split(patches, high, offset + middle);
        self.clusters[index].children = Some([a, b]);
        index
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::PlacedScreen;

    #[test]
    fn every_patch_is_in_exactly_one_leaf_and_clusters_keep_to_one_surface() {
        let patches = PatchTable::build(&[PlacedScreen::paper_corner(40, 30)]);
        let tree = ClusterTree::build(&patches);
        let mut seen = vec![0u32; patches.len()];
        for cluster in &tree.clusters {
            match cluster.children {
                None => {
                    assert!(cluster.len() <= LEAF_SIZE);
                    for &x in &tree.order[cluster.range.clone()] {
                        seen[x as usize] += 1;
                    }
                }
                Some([a, b]) => {
                    let (a, b) = (&tree.clusters[a], &tree.clusters[b]);
                    assert_eq!(a.range.start, cluster.range.start);
                    assert_eq!(a.range.end, b.range.start);
                    assert_eq!(b.range.end, cluster.range.end);
                }
            }
            if cluster.len() <= patches.len() / 2 {
                assert!(cluster.plane.is_some(), "a wall's cluster lies on its wall");
            }
            for &x in &tree.order[cluster.range.clone()] {
                let c = patches.centres[x as usize];
                assert!(c.cmpge(cluster.centres.min).all() && c.cmple(cluster.centres.max).all());
            }
        }
        assert!(seen.iter().all(|&s| s == 1));
    }
}
