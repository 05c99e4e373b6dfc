//! The optimal split (`--blend optimal`): among all the ways to split each patch's light
//! among the projectors that reach it, the one whose image suffers least when the
//! projectors are misregistered.
//!
//! Every split of a patch's light delivers the same light, so the patch-level methods
//! cannot tell them apart: what they decide is the total, and any total in
//! `[floor, floor + span]` can be split. The splits differ once a projector's image sits
//! a little off where calibration put it, as every real installation's does. Shifting
//! projector `p`'s image by `delta` on the screen changes its light above black by about
//! `c_p grad(f_p) . delta`, with `c_p = G_p (1 - b_p)` and `f_p` its linear light fraction.
//! With each projector off by an independent random shift of `sigma` pixels rms in each
//! direction, the expected squared error summed over the patches is
//!
//! ```text
//! J(f) = sum_p sum_(x~y) (sigma s_p c_p / h_xy)^2 (f_px - f_py)^2
//! ```
//!
//! over neighbouring patches `x ~ y` of one surface, `h_xy` apart, with `s_p` the size of
//! projector p's pixel on the screen (so that `sigma` pixels are `sigma s_p` metres). Where
//! `y` lies outside p's image, `f_py = 0`: the edge of an image moves with it, which is
//! why light should fade out toward it (the feather, derived rather than assumed). Where
//! `y` is in p's shadow nothing moves and there is no term. Two projectors sharing a
//! sharp edge of the content carry half of it each and their errors, being independent,
//! add in power: `(1/2)^2 + (1/2)^2 = 1/2` of one projector's error. So the optimal split
//! also spreads sharp content over the projectors that reach it.
//!
//! The split minimises `J` plus a small pull toward the feathered split (which makes the
//! answer unique where `J` is flat), subject to each patch's light being delivered
//! exactly and every projector staying in its range: a convex quadratic programme with one
//! equality and `P` bounds per patch. It is solved by block successive over-relaxation
//! over the patches that more than one projector reaches: each patch's block is the
//! exact minimiser of its `P` fractions with the neighbours held (a one-dimensional search
//! for the multiplier of its equality, over the breakpoints where fractions meet their
//! bounds), and the step over-relaxed along the line from the patch's split to it (every
//! point of that line delivers the patch's light, and any step short of twice the way
//! lowers `J`), stopping at the bounds.
//!
//! Every term of `J` scales with `sigma^2`, and the pull with it: the optimal split is the
//! same for any misregistration, which only scales the error it is expected to cause. The
//! model is first order, valid while `sigma s_p` is small against the patches.

use rayon::prelude::*;
use serde::Serialize;

use crate::devices::projector::ProjectorModel;
use crate::field::RgbField;
use crate::geometry::PatchTable;

/// Relative weight of the pull toward the feathered split, against the patch's own
/// misregistration terms.
const PULL: f64 = 1e-2;
/// Over-relaxation factor of the block sweeps.
const RELAXATION: f64 = 1.8;
/// A sweep that changes no fraction by more than this has converged.
const TOLERANCE: f64 = 1e-6;
/// The most sweeps before giving up (the split is still exact, only not optimal).
pub const MAX_SWEEPS: usize = 4000;

/// The geometry of the misregistration error: which patches neighbour which, and how much
/// light each projector's shift moves on each patch.
#[derive(Clone, Debug, PartialEq)]
pub struct Misregistration {
    /// The misregistration assumed, projector pixels rms in each direction.
    pub pixels: f64,
    /// `offsets[x]..offsets[x + 1]` index `x`'s neighbours in `links`.
    offsets: Vec<u32>,
    /// Neighbour patch and the distance between the two centres, metres.
    links: Vec<(u32, f64)>,
    /// Per projector and patch: `sigma s_p c_p` where the projector lights the patch, 0
    /// where the patch is in its image but unlit (shadowed or facing away), and `None`
    /// outside its image.
    scale: Vec<Vec<Option<f64>>>,
}

/// How the optimal split went.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SplitReport {
    /// Block sweeps run (the most over the three channels).
    pub sweeps: usize,
    /// Whether every channel converged within [`MAX_SWEEPS`].
    pub converged: bool,
    /// The expected squared misregistration error `J` of the feathered split per
    /// channel, in the gains' units squared, summed over patches.
    pub feathered_error: [f64; 3],
    /// The same for the optimal split.
    pub optimal_error: [f64; 3],
}

impl SplitReport {
    /// The optimal split's `J` over the feathered split's, all channels together.
    pub fn improvement(&self) -> f64 {
        let feathered: f64 = self.feathered_error.iter().sum();
        let optimal: f64 = self.optimal_error.iter().sum();
        if feathered > 0.0 {
            optimal / feathered
        } else {
            1.0
        }
    }
}

impl Misregistration {
    /// The misregistration geometry of `projectors`, with gains `gains` and black levels
    /// `black`, on `patches`, for a shift of `pixels` pixels rms.
    pub fn new(
        projectors: &[ProjectorModel],
        gains: &[Vec<f64>],
        patches: &PatchTable,
        pixels: f64,
    ) -> Self {
        let n = patches.len();
        let mut offsets = Vec::with_capacity(n + 1);
        let mut links = Vec::with_capacity(4 * n);
        offsets.push(0);
        for x in 0..n {
            let surface = patches.surface(x);
            let (i, j) = patches.grid[x];
            let steps: [(i64, i64); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];
            for (di, dj) in steps {
                let (ni, nj) = (i64::from(i) + di, i64::from(j) + dj);
                if ni < 0
                    || nj < 0
                    || ni >= i64::from(surface.columns)
                    || nj >= i64::from(surface.rows)
                {
                    continue;
                }
                let y =
                    surface.first_patch + (nj as usize) * surface.columns as usize + ni as usize;
                let h = patches.centres[x].distance(patches.centres[y]);
                if h > 0.0 {
                    links.push((y as u32, h));
                }
            }
            offsets.push(links.len() as u32);
        }
        let scale = projectors
            .par_iter()
            .zip(gains)
            .map(|(projector, gain)| {
                (0..n)
                    .map(|x| {
                        let (centre, normal) = (patches.centres[x], patches.normals[x]);
                        projector.project(centre)?;
                        if gain[x] <= 0.0 {
                            return Some(0.0);
                        }
                        let size = projector.pixel_size_at(centre, normal).unwrap_or(0.0);
                        Some(pixels * size * gain[x] * (1.0 - projector.black_level))
                    })
                    .collect()
            })
            .collect();
        Self {
            pixels,
            offsets,
            links,
            scale,
        }
    }

    fn neighbours(&self, x: usize) -> &[(u32, f64)] {
        &self.links[self.offsets[x] as usize..self.offsets[x + 1] as usize]
    }

    /// Whether projector `p` lights patch `x`.
    fn lights(&self, p: usize, x: usize) -> bool {
        self.scale[p][x].is_some_and(|s| s > 0.0)
    }

    /// The weight of the term `(f_px - f_py)^2` in `J`, for a patch `x` that projector `p`
    /// lights (0 where it has none).
    fn weight(&self, p: usize, x: usize, y: usize, h: f64) -> f64 {
        let Some(here) = self.scale[p][x].filter(|&s| s > 0.0) else {
            return 0.0;
        };
        match self.scale[p][y] {
            Some(there) if there > 0.0 => (0.5 * (here + there) / h).powi(2),
            // In the image but unlit: the shadow stays where it is.
            Some(_) => 0.0,
            // The image's edge moves with the image.
            None => (here / h).powi(2),
        }
    }

    /// `J` of one channel's fractions (per projector, per patch).
    fn error(&self, fractions: &[&[f64]]) -> f64 {
        let n = self.offsets.len() - 1;
        (0..n)
            .into_par_iter()
            .map(|x| {
                let mut sum = 0.0;
                for (p, f) in fractions.iter().enumerate() {
                    for &(y, h) in self.neighbours(x) {
                        let y = y as usize;
                        let w = self.weight(p, x, y, h);
                        if w > 0.0 {
                            // A link between two lit patches is counted from both ends;
                            // beyond the image's edge there is no light.
                            let (half, there) = if self.lights(p, y) {
                                (0.5, f[y])
                            } else {
                                (1.0, 0.0)
                            };
                            sum += half * w * (f[x] - there).powi(2);
                        }
                    }
                }
                sum
            })
            .sum()
    }

    /// `J` of every projector's fractions, per channel.
    pub fn errors(&self, fractions: &[RgbField]) -> [f64; 3] {
        std::array::from_fn(|c| {
            let channel: Vec<&[f64]> = fractions.iter().map(|f| &f[c][..]).collect();
            self.error(&channel)
        })
    }

    /// Improves one channel's `fractions` (per projector, per patch, starting from the
    /// feathered split) so that `J` is least, each patch of `free` still receiving
    /// `sum_p capacity[p][x] f_px` unchanged. Returns the sweeps run and whether they
    /// converged.
    fn optimise(
        &self,
        capacity: &[Vec<f64>],
        free: &[usize],
        fractions: &mut [Vec<f64>],
    ) -> (usize, bool) {
        let projectors = fractions.len();
        let start: Vec<Vec<f64>> = fractions.to_vec();
        // Each free patch's light, as the feathered split delivers it: kept exactly.
        let light: Vec<f64> = free
            .iter()
            .map(|&x| (0..projectors).map(|p| capacity[p][x] * start[p][x]).sum())
            .collect();
        // Per free patch and projector, its terms of `J`: the neighbour, the weight, and
        // whether the neighbour is lit (else its fraction counts as 0); then the pull
        // toward the feathered split.
        let mut terms: Vec<(u32, f64, bool)> = Vec::new();
        let mut term_offsets: Vec<usize> = Vec::with_capacity(free.len() * projectors + 1);
        let mut pull: Vec<f64> = Vec::with_capacity(free.len() * projectors);
        term_offsets.push(0);
        for &x in free {
            let links = self.neighbours(x);
            for p in 0..projectors {
                let mut total = 0.0;
                for &(y, h) in links {
                    let w = self.weight(p, x, y as usize, h);
                    if w > 0.0 {
                        terms.push((y, w, self.lights(p, y as usize)));
                        total += w;
                    }
                }
                term_offsets.push(terms.len());
                pull.push(PULL * total / links.len().max(1) as f64);
            }
        }
        let mut curvature = vec![0.0; projectors];
        let mut centre = vec![0.0; projectors];
        let mut cap = vec![0.0; projectors];
        let mut block = vec![0.0; projectors];
        let mut breakpoints = Vec::with_capacity(2 * projectors);
        for sweep in 1..=MAX_SWEEPS {
            let mut largest_change = 0.0f64;
            for (k, &x) in free.iter().enumerate() {
                for p in 0..projectors {
                    cap[p] = capacity[p][x];
                    let slot = k * projectors + p;
                    let mut a = pull[slot];
                    let mut b = pull[slot] * start[p][x];
                    for &(y, w, lit) in &terms[term_offsets[slot]..term_offsets[slot + 1]] {
                        a += w;
                        if lit {
                            b += w * fractions[p][y as usize];
                        }
                    }
                    if !(a > 0.0 && a.is_finite() && b.is_finite()) {
                        // Nothing ties this projector here: keep where it is.
                        a = 1.0;
                        b = fractions[p][x];
                    }
                    curvature[p] = a;
                    centre[p] = b / a;
                }
                split_block(
                    &centre,
                    &curvature,
                    &cap,
                    light[k],
                    &mut block,
                    &mut breakpoints,
                );
                // Over-relax along the line from the current split to the block's
                // minimiser: every point on it delivers the patch's light, and any step
                // short of twice the way to the minimiser lowers `J`; stop at the bounds.
                let mut step = RELAXATION;
                for p in 0..projectors {
                    let d = block[p] - fractions[p][x];
                    if d > 0.0 {
                        step = step.min((1.0 - fractions[p][x]) / d);
                    } else if d < 0.0 {
                        step = step.min(-fractions[p][x] / d);
                    }
                }
                let step = step.max(1.0);
                for p in 0..projectors {
                    let moved =
                        (fractions[p][x] + step * (block[p] - fractions[p][x])).clamp(0.0, 1.0);
                    largest_change = largest_change.max((moved - fractions[p][x]).abs());
                    fractions[p][x] = moved;
                }
            }
            if largest_change < TOLERANCE {
                return (sweep, true);
            }
        }
        (MAX_SWEEPS, false)
    }

    /// The optimal split of every channel of `feathered` (per projector: each projector's
    /// linear light fractions under the feathered split), keeping each patch's light.
    pub fn split(
        &self,
        capacity: &[Vec<f64>],
        feathered: &[RgbField],
    ) -> (Vec<RgbField>, SplitReport) {
        let n = self.offsets.len() - 1;
        let free: Vec<usize> = (0..n)
            .filter(|&x| capacity.iter().filter(|c| c[x] > 0.0).count() > 1)
            .collect();
        // One channel's fractions per projector, with its sweeps and whether they converged.
        type Channel = (Vec<Vec<f64>>, (usize, bool));
        let channels: Vec<Channel> = (0..3)
            .into_par_iter()
            .map(|c| {
                let mut fractions: Vec<Vec<f64>> =
                    feathered.iter().map(|f| f[c].to_vec()).collect();
                let outcome = self.optimise(capacity, &free, &mut fractions);
                (fractions, outcome)
            })
            .collect();
        let mut out: Vec<RgbField> = feathered.to_vec();
        let mut sweeps = 0;
        let mut converged = true;
        for (c, (fractions, (s, ok))) in channels.into_iter().enumerate() {
            sweeps = sweeps.max(s);
            converged &= ok;
            for (p, f) in fractions.into_iter().enumerate() {
                out[p][c].copy_from_slice(&f);
            }
        }
        let report = SplitReport {
            sweeps,
            converged,
            feathered_error: self.errors(feathered),
            optimal_error: self.errors(&out),
        };
        (out, report)
    }
}

/// The fractions `out` in [0, 1] nearest `centre` in the metric `curvature` that deliver
/// `wanted = sum_p capacity_p out_p` (projectors of zero capacity get 0): `out_p =
/// clamp(centre_p + mu capacity_p / curvature_p, 0, 1)` with the multiplier `mu` found
/// among the breakpoints where fractions meet their bounds.
fn split_block(
    centre: &[f64],
    curvature: &[f64],
    capacity: &[f64],
    wanted: f64,
    out: &mut [f64],
    breakpoints: &mut Vec<f64>,
) {
    let at = |mu: f64, p: usize| {
        if capacity[p] <= 0.0 {
            0.0
        } else {
            (centre[p] + mu * capacity[p] / curvature[p]).clamp(0.0, 1.0)
        }
    };
    let delivered = |mu: f64| -> f64 { (0..centre.len()).map(|p| capacity[p] * at(mu, p)).sum() };
    breakpoints.clear();
    breakpoints.extend(
        (0..centre.len())
            .filter(|&p| capacity[p] > 0.0)
            .flat_map(|p| {
                let slope = capacity[p] / curvature[p];
                [-centre[p] / slope, (1.0 - centre[p]) / slope]
            }),
    );
    breakpoints.sort_by(f64::total_cmp);
    let total: f64 = capacity.iter().filter(|&&c| c > 0.0).sum();
    let wanted = wanted.clamp(0.0, total);
    // `delivered` is 0 below the first breakpoint, `total` above the last, and linear
    // between consecutive ones.
    let mut mu = breakpoints.last().copied().unwrap_or(0.0);
    let mut previous: Option<(f64, f64)> = None;
    for &b in breakpoints.iter() {
        let d = delivered(b);
        if d >= wanted {
            mu = match previous {
                Some((pb, pd)) if d > pd => pb + (wanted - pd) / (d - pd) * (b - pb),
                _ => b,
            };
            break;
        }
        previous = Some((b, d));
    }
    for (p, o) in out.iter_mut().enumerate() {
        *o = at(mu, p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The block's split delivers the light asked for, within the bounds, and is the
        /// nearest such split: no feasible move along the equality lowers the distance.
        #[test]
        fn a_block_delivers_its_light_and_is_nearest(
            centre in prop::collection::vec(-0.5f64..1.5, 3),
            curvature in prop::collection::vec(1e-6f64..1e6, 3),
            capacity in prop::collection::vec(0.1f64..5.0, 3),
            share in 0.0f64..=1.0,
        ) {
            let total: f64 = capacity.iter().sum();
            let wanted = share * total;
            let mut out = vec![0.0; 3];
            split_block(&centre, &curvature, &capacity, wanted, &mut out, &mut Vec::new());
            let delivered: f64 = (0..3).map(|p| capacity[p] * out[p]).sum();
            prop_assert!((delivered - wanted).abs() <= 1e-9 * total);
            let distance = |f: &[f64]| -> f64 {
                (0..3).map(|p| curvature[p] * (f[p] - centre[p]).powi(2)).sum()
            };
            // Moving light from one projector to another (keeping the total) never helps.
            for (a, b) in [(0, 1), (1, 2), (0, 2), (1, 0), (2, 1), (2, 0)] {
                let step = 1e-4;
                let mut moved = out.clone();
                moved[a] += step / capacity[a];
                moved[b] -= step / capacity[b];
                if moved.iter().all(|&f| (0.0..=1.0).contains(&f)) {
                    prop_assert!(distance(&moved) >= distance(&out) - 1e-12);
                }
            }
        }
    }
}
