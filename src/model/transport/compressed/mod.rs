//! The compressed light-transport operator: a hierarchical matrix of the symmetric exchange
//! `S = diag(A) F`, so that rooms of 10^5 to 10^6 patches fit in memory and a product
//! costs `O(N log N)` instead of `N^2`.
//!
//! The pipeline of [`CompressedTransport::build`]:
//!
//! 1. [`cluster`]: a tree of nested patch clusters, one surface per cluster.
//! 2. The block partition of the upper triangle of `S`, from the pair (root, root) down:
//!    * a cluster pair on one plane exchanges nothing (skipped, as in the dense matrix);
//!      so does a pair of planar clusters of which one lies wholly behind the other;
//!    * a pair that an occluder hides wholly from itself (every segment between the two
//!      clusters' centres crosses a slab of an occluder box) exchanges nothing;
//!    * an admissible pair (`max(diam) <= ETA * distance`) becomes a far-field block when
//!      no occluder can cut the shaft between the two clusters' centres; when one can, the
//!      pair is split further, so only the pairs a shadow edge crosses reach the leaves;
//!    * any other pair is split (the larger cluster first) down to pairs of leaves, which
//!      are stored exactly (the near field, with the pair integrator's edge treatment and
//!      one visibility ray per pair where an occluder may block).
//! 3. Every block in parallel: near blocks entry by entry, far blocks by adaptive cross
//!    approximation ([`aca`]) from entries of the same exact pair integrator. A far block
//!    that the approximation cannot hold below its rank limit is split, or stored exactly.
//!    An admissible leaf pair that reached the leaves because of a possible shadow is
//!    compressed from its computed entries when that meets the tolerance over every entry.
//!
//! Why the error is bounded: in an unoccluded admissible block the kernel
//! `cos cos / (pi r^2)` is smooth (analytic) over both clusters, with its nearest
//! singularity at least `ETA^-1` cluster diameters away, so the block's singular values
//! decay geometrically and a rank-k cross approximation converges; each block stops at a
//! relative Frobenius error `tolerance` (estimated by the approximation, then checked on
//! random entries). Hence `|S - S~|_F <= tolerance |S|_F` up to the check's sampling. (On
//! curved screens the kernel's `max(0, cos)` has a kink where a patch turns away; the
//! check is what catches a block that the kink makes richer than the pivots saw.) Every
//! entry the operator holds exactly is the dense matrix's entry.
//!
//! Products go through the same [`LightTransport`] as the dense matrix: each block is read
//! once and used twice (`S_st x_t` and `S_st^T x_s`), for all three channels.

mod aca;
mod cluster;

use rayon::prelude::*;
use std::ops::Range;

use self::aca::LowRank;
use self::cluster::{Cluster, ClusterTree, LEAF_SIZE};
use super::form_factor::PairIntegrator;
use super::operator::LightTransport;
use super::simd;
use super::visibility::OcclusionScene;
use crate::geometry::PatchTable;
use crate::progress::{Cancelled, Progress};

/// Cluster pairs with more patches than this are partitioned on two threads (the partition
/// of a room with an occluder visits millions of pairs, each with a shaft test).
const PARALLEL_PARTITION: usize = 4096;

/// Admissibility: two clusters are far apart when the larger diameter is at most `ETA`
/// times their distance.
const ETA: f64 = 2.0;

/// The default relative tolerance of the far-field blocks.
pub const DEFAULT_TOLERANCE: f64 = 1e-4;

/// One stored block of `S`, rows and columns in tree order.
#[derive(Clone, Debug)]
enum Block {
    /// Exact entries, row-major; a diagonal block (rows == columns) is stored whole.
    Exact {
        rows: Range<usize>,
        columns: Range<usize>,
        data: Vec<f32>,
    },
    /// `U V^T`.
    Far {
        rows: Range<usize>,
        columns: Range<usize>,
        factors: LowRank,
    },
}

impl Block {
    fn stored(&self) -> usize {
        match self {
            Block::Exact { data, .. } => data.len(),
            Block::Far { factors, .. } => factors.u.len() + factors.v.len(),
        }
    }

    /// `y += S_block x` and, off the diagonal, `y += S_block^T x` for the mirrored block.
    fn apply(&self, x: [&[f64]; 3], y: &mut [Vec<f64>; 3]) {
        let (rows, columns) = match self {
            Block::Exact { rows, columns, .. } | Block::Far { rows, columns, .. } => {
                (rows.clone(), columns.clone())
            }
        };
        let xs = x.map(|c| &c[rows.clone()]);
        let [y0, y1, y2] = y;
        if rows == columns {
            let Block::Exact { data, .. } = self else {
                unreachable!("only exact blocks sit on the diagonal")
            };
            simd::diagonal_block(
                data,
                xs,
                [&mut y0[rows.clone()], &mut y1[rows.clone()], &mut y2[rows]],
            );
            return;
        }
        let xt = x.map(|c| &c[columns.clone()]);
        let [ys0, yt0] = disjoint(y0, &rows, &columns);
        let [ys1, yt1] = disjoint(y1, &rows, &columns);
        let [ys2, yt2] = disjoint(y2, &rows, &columns);
        let (ys, yt) = ([ys0, ys1, ys2], [yt0, yt1, yt2]);
        match self {
            Block::Exact { data, .. } => simd::off_diagonal_block(data, xs, xt, ys, yt),
            Block::Far { factors, .. } => {
                simd::low_rank_block(&factors.u, &factors.v, xs, xt, ys, yt);
            }
        }
    }
}

/// Runs both, on two threads when `parallel` (the top of the tree), in order otherwise.
fn in_parallel_if<A: Send, B: Send>(
    parallel: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if parallel {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}

/// Two disjoint ranges of one slice, mutably.
fn disjoint<'a>(y: &'a mut [f64], a: &Range<usize>, b: &Range<usize>) -> [&'a mut [f64]; 2] {
    y.get_disjoint_mut([a.clone(), b.clone()])
        .expect("blocks off the diagonal join disjoint clusters")
}

/// What was built: the figures `report.json` and `bench --json` give.
#[derive(Clone, Debug, PartialEq)]
pub struct CompressionStats {
    /// Relative Frobenius tolerance of the far-field blocks.
    pub tolerance: f64,
    /// Blocks stored exactly.
    pub near_blocks: usize,
    /// Blocks stored as low-rank factors.
    pub far_blocks: usize,
    /// Far pairs found to exchange nothing (blocked, back-facing).
    pub empty_blocks: usize,
    /// Bytes of the exact blocks.
    pub near_bytes: usize,
    /// Bytes of the low-rank factors.
    pub far_bytes: usize,
    /// Largest rank of a far block.
    pub max_rank: usize,
    /// Mean rank of the far blocks.
    pub mean_rank: f64,
}

/// The form factors as a hierarchical matrix (see the module documentation).
#[derive(Clone, Debug)]
pub struct CompressedTransport {
    n: usize,
    areas: Vec<f64>,
    /// `order[i]`: the patch at tree position `i`.
    order: Vec<u32>,
    blocks: Vec<Block>,
    /// Block ranges of about equal stored size, one per thread.
    partition: Vec<Range<usize>>,
    stats: CompressionStats,
}

/// A pair of clusters waiting to be computed.
#[derive(Clone, Copy, Debug)]
enum Task {
    Near { s: usize, t: usize, shadowed: bool },
    Far { s: usize, t: usize },
}

/// What the partition and the block computation read.
struct Builder<'a> {
    patches: &'a PatchTable,
    tree: ClusterTree,
    integrator: PairIntegrator<'a>,
    occlusion: Option<&'a OcclusionScene>,
    tolerance: f64,
}

enum Computed {
    Block(Block),
    Empty,
}

/// What one task computed: one block (the usual case) or the blocks of its split.
enum Outcome {
    One(Computed),
    Many(Vec<Computed>),
}

impl Outcome {
    fn len(&self) -> usize {
        match self {
            Outcome::One(_) => 1,
            Outcome::Many(many) => many.len(),
        }
    }
}

impl Builder<'_> {
    fn cluster(&self, s: usize) -> &Cluster {
        &self.tree.clusters[s]
    }

    fn patch(&self, position: usize) -> usize {
        self.tree.order[position] as usize
    }

    fn shadowed(&self, s: &Cluster, t: &Cluster) -> bool {
        self.occlusion.is_some_and(|o| {
            o.may_block_patches_between(
                (&s.centres, s.surfaces.clone()),
                (&t.centres, t.surfaces.clone()),
            )
        })
    }

    /// Whether two different clusters cannot exchange light: one plane, or planar clusters
    /// one of which lies wholly behind the other.
    fn exchange_nothing(&self, s: &Cluster, t: &Cluster) -> bool {
        match (s.plane, t.plane) {
            (Some(a), Some(b)) if a == b => true,
            (Some(_), Some(_)) => {
                self.extent_heights(s, t).all(|h| h <= 0.0)
                    || self.extent_heights(t, s).all(|h| h <= 0.0)
            }
            _ => false,
        }
    }

    /// Heights of `b`'s extent corners above planar cluster `a`'s plane.
    fn extent_heights<'b>(&self, a: &Cluster, b: &'b Cluster) -> impl Iterator<Item = f64> + 'b {
        let x = self.patch(a.range.start);
        let (p, n) = (self.patches.centres[x], self.patches.normals[x]);
        b.extent.corners().into_iter().map(move |c| n.dot(c - p))
    }

    fn admissible(&self, s: &Cluster, t: &Cluster) -> bool {
        s.extent.diameter().max(t.extent.diameter()) <= ETA * s.extent.distance(&t.extent)
    }

    /// The tasks that cover the exchange between clusters `s` and `t` (`s == t`: within
    /// one cluster).
    fn partition(&self, s: usize, t: usize, tasks: &mut Vec<Task>) {
        let (cs, ct) = (self.cluster(s), self.cluster(t));
        if s == t {
            if cs.plane.is_some() {
                return;
            }
            let shadowed = self.shadowed(cs, cs);
            match cs.children {
                None => tasks.push(Task::Near { s, t, shadowed }),
                Some([a, b]) => {
                    let ((aa, ab), bb) = in_parallel_if(
                        cs.len() > PARALLEL_PARTITION,
                        || {
                            in_parallel_if(
                                true,
                                || self.partition_into(a, a),
                                || self.partition_into(a, b),
                            )
                        },
                        || self.partition_into(b, b),
                    );
                    tasks.extend(aa.into_iter().chain(ab).chain(bb));
                }
            }
            return;
        }
        if self.exchange_nothing(cs, ct) {
            return;
        }
        let shadowed = self.shadowed(cs, ct);
        if shadowed
            && self.occlusion.is_some_and(|o| {
                o.hides_patches_between(
                    (&cs.centres, cs.surfaces.clone()),
                    (&ct.centres, ct.surfaces.clone()),
                )
            })
        {
            return;
        }
        if !shadowed && self.admissible(cs, ct) {
            tasks.push(Task::Far { s, t });
            return;
        }
        self.split(s, t, shadowed, tasks);
    }

    /// Splits the pair into its children's pairs (the larger cluster first), or makes a
    /// near block of two leaves.
    fn split(&self, s: usize, t: usize, shadowed: bool, tasks: &mut Vec<Task>) {
        let (cs, ct) = (self.cluster(s), self.cluster(t));
        let halves = match (cs.children, ct.children) {
            (None, None) => {
                tasks.push(Task::Near { s, t, shadowed });
                return;
            }
            (Some([a, b]), None) => [(a, t), (b, t)],
            (None, Some([c, d])) => [(s, c), (s, d)],
            (Some([a, b]), Some([c, d])) => {
                if cs.len() >= ct.len() {
                    [(a, t), (b, t)]
                } else {
                    [(s, c), (s, d)]
                }
            }
        };
        let [(p, q), (r, u)] = halves;
        let (first, second) = in_parallel_if(
            cs.len() + ct.len() > PARALLEL_PARTITION,
            || self.partition_into(p, q),
            || self.partition_into(r, u),
        );
        tasks.extend(first.into_iter().chain(second));
    }

    fn partition_into(&self, s: usize, t: usize) -> Vec<Task> {
        let mut tasks = Vec::new();
        self.partition(s, t, &mut tasks);
        tasks
    }

    /// `S` between the patches at tree positions `i` and `j`, integrated as the dense
    /// matrix integrates it: from the lower patch index to the higher.
    fn entry(&self, i: usize, j: usize, shadowed: bool, facing: bool) -> f64 {
        let occlusion = if shadowed { self.occlusion } else { None };
        let (x, y) = (self.patch(i), self.patch(j));
        self.integrator.entry(x.min(y), x.max(y), occlusion, facing)
    }

    /// Whether two planar clusters lie wholly in front of each other, so that every pair of
    /// their patches faces (the per-pair test is then skipped).
    fn facing(&self, s: &Cluster, t: &Cluster) -> bool {
        s.plane.is_some()
            && t.plane.is_some()
            && self.extent_heights(s, t).all(|h| h > 0.0)
            && self.extent_heights(t, s).all(|h| h > 0.0)
    }

    fn compute(&self, task: Task, out: &mut Vec<Computed>) {
        match task {
            Task::Near { s, t, shadowed } => out.push(self.exact(s, t, shadowed)),
            Task::Far { s, t } => {
                let (cs, ct) = (self.cluster(s), self.cluster(t));
                let (rows, columns) = (cs.range.clone(), ct.range.clone());
                let (m, n) = (rows.len(), columns.len());
                // Beyond this rank the factors hold more than half the exact block.
                let max_rank = (m * n / (2 * (m + n))).max(1);
                let facing = self.facing(cs, ct);
                let entry = |i: usize, j: usize| {
                    self.entry(rows.start + i, columns.start + j, false, facing)
                };
                let seed = (s as u64) << 32 | t as u64;
                match aca::approximate(m, n, entry, self.tolerance, max_rank, seed) {
                    Some(factors) if factors.rank == 0 => out.push(Computed::Empty),
                    Some(factors) => out.push(Computed::Block(Block::Far {
                        rows,
                        columns,
                        factors,
                    })),
                    None => {
                        let mut tasks = Vec::new();
                        self.split(s, t, false, &mut tasks);
                        for task in tasks {
                            self.compute(task, out);
                        }
                    }
                }
            }
        }
    }

    fn exact(&self, s: usize, t: usize, shadowed: bool) -> Computed {
        let (rows, columns) = (self.cluster(s).range.clone(), self.cluster(t).range.clone());
        let facing = s != t && self.facing(self.cluster(s), self.cluster(t));
        let (m, n) = (rows.len(), columns.len());
        let mut data = vec![0.0f32; m * n];
        for (r, i) in rows.clone().enumerate() {
            // A diagonal block is symmetric: each pair once (the touching pairs are the
            // most expensive of all).
            let first = if s == t { r } else { 0 };
            for (k, j) in columns.clone().enumerate().skip(first) {
                let value = self.entry(i, j, shadowed, facing) as f32;
                data[r * n + k] = value;
                if s == t {
                    data[k * n + r] = value;
                }
            }
        }
        if data.iter().all(|&v| v == 0.0) {
            return Computed::Empty;
        }
        // A far pair reaches here only because an occluder may cut it; where the shadow
        // misses it, or its edge is simple, the exact block still has low rank (measured
        // over every entry, so the tolerance holds exactly).
        if shadowed
            && self.admissible(self.cluster(s), self.cluster(t))
            && let Some(factors) =
                aca::compress_known(m, n, &data, self.tolerance, m * n / (2 * (m + n)))
        {
            return Computed::Block(Block::Far {
                rows,
                columns,
                factors,
            });
        }
        Computed::Block(Block::Exact {
            rows,
            columns,
            data,
        })
    }
}

impl CompressedTransport {
    /// Builds the operator for `patches` (with `occlusion`'s visibility) to relative
    /// tolerance `tolerance` in the far field; `progress` counts cluster pairs and can
    /// cancel the build.
    pub fn build(
        patches: &PatchTable,
        occlusion: Option<&OcclusionScene>,
        tolerance: f64,
        progress: &Progress,
    ) -> Result<Self, Cancelled> {
        let builder = Builder {
            patches,
            tree: ClusterTree::build(patches),
            integrator: PairIntegrator::new(patches),
            occlusion,
            tolerance,
        };
        let mut tasks = Vec::new();
        if !patches.is_empty() {
            builder.partition(0, 0, &mut tasks);
        }
        progress.start(tasks.len());
        // Most tasks give one block; a separate allocation for each of millions of tasks
        // would outlive the build as heap fragments.
        let computed: Vec<Outcome> = tasks
            .par_iter()
            .map(|&task| {
                progress.check()?;
                let mut out = Vec::new();
                builder.compute(task, &mut out);
                progress.advance(1);
                Ok(match out.len() {
                    1 => Outcome::One(out.pop().expect("one block")),
                    _ => Outcome::Many(out),
                })
            })
            .collect::<Result<_, Cancelled>>()?;
        drop(tasks);
        let count = computed.iter().map(Outcome::len).sum();
        let mut blocks = Vec::with_capacity(count);
        let mut empty_blocks = 0;
        let mut take = |computed: Computed| match computed {
            Computed::Block(block) => blocks.push(block),
            Computed::Empty => empty_blocks += 1,
        };
        for outcome in computed {
            match outcome {
                Outcome::One(one) => take(one),
                Outcome::Many(many) => many.into_iter().for_each(&mut take),
            }
        }
        let stats = statistics(&blocks, empty_blocks, tolerance);
        let partition = balanced_partition(&blocks, rayon::current_num_threads());
        Ok(Self {
            n: patches.len(),
            areas: patches.areas.clone(),
            order: builder.tree.order,
            blocks,
            partition,
            stats,
        })
    }

    /// What was built.
    pub fn stats(&self) -> &CompressionStats {
        &self.stats
    }

    /// `S x` in tree order.
    fn exchange_in_tree_order(&self, x: [&[f64]; 3]) -> [Vec<f64>; 3] {
        let n = self.n;
        let partial = |range: &Range<usize>| {
            let mut y = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
            for block in &self.blocks[range.clone()] {
                block.apply(x, &mut y);
            }
            y
        };
        self.partition.par_iter().map(partial).reduce(
            || [Vec::new(), Vec::new(), Vec::new()],
            |mut a, b| {
                if a[0].is_empty() {
                    return b;
                }
                if !b[0].is_empty() {
                    for c in 0..3 {
                        a[c].iter_mut().zip(&b[c]).for_each(|(p, q)| *p += q);
                    }
                }
                a
            },
        )
    }

    /// `out = S x` in patch order, or `diag(A)^-1 S x` with `divide`.
    fn apply_permuted(&self, x: [&[f64]; 3], out: [&mut [f64]; 3], divide: bool) {
        for (c, o) in x.iter().zip(&out) {
            assert_eq!(c.len(), self.n, "one value per patch");
            assert_eq!(o.len(), self.n, "one value per patch");
        }
        let permuted: [Vec<f64>; 3] =
            std::array::from_fn(|c| self.order.iter().map(|&p| x[c][p as usize]).collect());
        let y = self.exchange_in_tree_order([&permuted[0], &permuted[1], &permuted[2]]);
        for (c, out) in out.into_iter().enumerate() {
            if y[c].is_empty() {
                out.fill(0.0);
                continue;
            }
            for (i, &p) in self.order.iter().enumerate() {
                let p = p as usize;
                out[p] = if divide {
                    y[c][i] / self.areas[p]
                } else {
                    y[c][i]
                };
            }
        }
    }

    /// The whole matrix F, dense and row-major (for export and tests; `N^2` floats).
    pub fn to_dense(&self) -> Vec<f32> {
        let n = self.n;
        let mut dense = vec![0.0f32; n * n];
        let mut put = |i: usize, j: usize, s: f64| {
            let (x, y) = (self.order[i] as usize, self.order[j] as usize);
            dense[x * n + y] = (s / self.areas[x]) as f32;
            dense[y * n + x] = (s / self.areas[y]) as f32;
        };
        for block in &self.blocks {
            match block {
                Block::Exact {
                    rows,
                    columns,
                    data,
                } => {
                    for (r, i) in rows.clone().enumerate() {
                        for (k, j) in columns.clone().enumerate() {
                            put(i, j, f64::from(data[r * columns.len() + k]));
                        }
                    }
                }
                Block::Far {
                    rows,
                    columns,
                    factors,
                } => {
                    let (m, w) = (rows.len(), columns.len());
                    for (r, i) in rows.clone().enumerate() {
                        for (k, j) in columns.clone().enumerate() {
                            put(i, j, factors.entry(m, w, r, k));
                        }
                    }
                }
            }
        }
        dense
    }
}

fn statistics(blocks: &[Block], empty_blocks: usize, tolerance: f64) -> CompressionStats {
    let mut stats = CompressionStats {
        tolerance,
        near_blocks: 0,
        far_blocks: 0,
        empty_blocks,
        near_bytes: 0,
        far_bytes: 0,
        max_rank: 0,
        mean_rank: 0.0,
    };
    let mut rank_sum = 0usize;
    for block in blocks {
        let bytes = block.stored() * std::mem::size_of::<f32>();
        match block {
            Block::Exact { .. } => {
                stats.near_blocks += 1;
                stats.near_bytes += bytes;
            }
            Block::Far { factors, .. } => {
                stats.far_blocks += 1;
                stats.far_bytes += bytes;
                stats.max_rank = stats.max_rank.max(factors.rank);
                rank_sum += factors.rank;
            }
        }
    }
    if stats.far_blocks > 0 {
        stats.mean_rank = rank_sum as f64 / stats.far_blocks as f64;
    }
    stats
}

/// Consecutive block ranges of about equal stored size.
fn balanced_partition(blocks: &[Block], parts: usize) -> Vec<Range<usize>> {
    let total: usize = blocks.iter().map(Block::stored).sum();
    let target = total.div_ceil(parts.max(1)).max(1);
    let mut ranges = Vec::new();
    let (mut start, mut size) = (0, 0);
    for (i, block) in blocks.iter().enumerate() {
        size += block.stored();
        if size >= target {
            ranges.push(start..i + 1);
            start = i + 1;
            size = 0;
        }
    }
    if start < blocks.len() {
        ranges.push(start..blocks.len());
    }
    ranges
}

impl LightTransport for CompressedTransport {
    fn n(&self) -> usize {
        self.n
    }

    fn areas(&self) -> Option<&[f64]> {
        Some(&self.areas)
    }

    fn apply_rgb(&self, x: [&[f64]; 3], out: [&mut [f64]; 3]) {
        self.apply_permuted(x, out, true);
    }

    fn apply_exchange_rgb(&self, x: [&[f64]; 3], out: [&mut [f64]; 3]) -> Option<()> {
        self.apply_permuted(x, out, false);
        Some(())
    }

    fn stored_bytes(&self) -> usize {
        self.stats.near_bytes
            + self.stats.far_bytes
            + self.order.len() * std::mem::size_of::<u32>()
            + self.areas.len() * std::mem::size_of::<f64>()
    }
}

/// A rough upper estimate of the bytes the operator of `patches` patches holds at the
/// far-field `tolerance`, for the memory check before the build. Without occluders the near
/// field grows with N and the far field with N log N, both with the digits the tolerance
/// asks for; an occluder adds the exact blocks along its shadow's edge, which
/// grow faster (about N^1.5 at a fixed room size).
pub fn estimated_bytes(patches: u64, occluded: bool, tolerance: f64) -> u128 {
    let n = u128::from(patches);
    let levels = u128::from(64 - (patches / LEAF_SIZE as u64).max(1).leading_zeros());
    // Measured on the shipped corner and CAVE at 5,000 to 330,000 patches: at most about
    // 1.2 kB per patch without occluders at the default tolerance (1e-4), and 5 to 9 kB with
    // the CAVE's visitor at 36,000 and 146,000 patches. The corner's operator grows from
    // 3.1 MB at 1e-4 to 5.7 MB at 1e-7, the CAVE at 20 patches a metre from 15.3 to 28.8 MB
    // (ranks about in proportion to the digits, and blocks that no rank within the bound
    // compresses stored exactly).
    let digits = (-tolerance.log10()).max(4.0);
    let open = (n * (1024 + 64 * levels)) as f64 * digits / 4.0;
    let open = open.ceil() as u128;
    if occluded {
        let shadow = (2500.0 * (patches as f64 / 1e4).sqrt()) as u128;
        open + n * shadow
    } else {
        open
    }
}

#[cfg(test)]
mod tests;
