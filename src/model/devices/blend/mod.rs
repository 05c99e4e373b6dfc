//! Several projectors on one screen: how much light they can put on each patch together,
//! and how a patch's light is split among those that reach it (edge blending).
//!
//! Each projector `p` has its own gain `G_px`, black level `b_p` and gamma. Together they
//! put `D_x = sum_p G_px (b_p + (1 - b_p) f_px)` on patch x, with `f_px` in [0, 1] each
//! projector's linear light fraction (its input through its own gamma). The methods decide
//! one number per patch and channel: the linear fraction `q` of the light the projectors
//! can add above their black, `D_x = floor_x + span_x q`, with `floor_x = sum_p G_px b_p`
//! and `span_x = sum_p G_px (1 - b_p)`. The blend turns `q` into the `f_px`:
//!
//! * each projector's weight is its gain times a feather that falls to zero at the edge of
//!   its image (Raskar et al.'s distance-to-edge blend, smoothed), normalised over the
//!   projectors that reach the patch: where images overlap, the light fades from one
//!   projector to the next, and a small misregistration moves light by a little, not by a
//!   seam;
//! * the light above black is split by the weights; a projector that runs out of headroom
//!   keeps its maximum and the remainder goes to the others (water filling);
//! * a patch in one projector's shadow has no gain from it and is lit by the others.
//!
//! With one projector the blend is the identity: `f = q`, and the patch's light is that
//! projector's `G (b + (1 - b) f)`.
//!
//! [`BlendMode::Optimal`] replaces the feathered split by the one that least suffers from
//! misregistered projectors (see [`optimal`]): the same light on every patch, so the same
//! patch-level solution, split for robustness.

pub mod optimal;

use std::sync::Arc;

use super::projector::ProjectorModel;
use crate::field::RgbField;
use crate::geometry::PatchTable;
pub use optimal::{Misregistration, SplitReport};

/// How a patch's light is split among the projectors that reach it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum BlendMode {
    /// Feathered weights with water filling (the default): local, immediate.
    #[default]
    Feathered,
    /// The split with the least expected error when every projector's image is off by
    /// `misregistration_px` pixels rms in each direction (a global optimisation).
    Optimal {
        /// Assumed misregistration, projector pixels rms per direction (> 0).
        misregistration_px: f64,
    },
}

/// Every projector's linear light fractions, and how the split that made them went.
#[derive(Clone, Debug, PartialEq)]
pub struct Split {
    /// Per projector, per patch and channel, in [0, 1].
    pub fractions: Vec<RgbField>,
    /// The optimal split's report (`None` for the feathered split).
    pub report: Option<SplitReport>,
}

/// How far from the edge of a projector's image (as a fraction of the way to its centre)
/// its blend weight reaches its full value.
pub const FEATHER: f64 = 0.5;
/// The feather's value at the very edge, so that a projector reaching a patch always has a
/// weight there (a patch whose centre lies on the edge of every image it is in).
const EDGE_WEIGHT: f64 = 1e-6;

/// The projectors of a scene, as the methods see them: per-patch light range and the blend.
#[derive(Clone, Debug, PartialEq)]
pub struct Blend {
    /// `G_px`, per projector.
    gains: Vec<Vec<f64>>,
    /// Black level of each projector.
    black: Vec<f64>,
    /// Gamma of each projector.
    gamma: Vec<f64>,
    /// Blend weights per projector and patch: they sum to 1 over the projectors that reach
    /// a patch (0 on a patch none reaches).
    weights: Vec<Vec<f64>>,
    /// `sum_p G_px b_p`: the light on a patch with every projector at black.
    floor: Vec<f64>,
    /// `sum_p G_px (1 - b_p)`: the light the projectors can add above black.
    span: Vec<f64>,
    /// The misregistration model of [`BlendMode::Optimal`] (`None`: feathered).
    misregistration: Option<Arc<Misregistration>>,
}

/// The feather of a projector at a point of its image in normalised device coordinates,
/// as a fraction of its light: 0 at the image's edges, rising smoothly to 1 at [`FEATHER`]
/// of the way to the centre, the product of a horizontal and a vertical ramp (so that it
/// has no crease along the image's diagonals).
pub fn feather(ndc: (f64, f64)) -> f64 {
    let ramp = |v: f64| {
        let t = ((1.0 - v.abs()).max(0.0) / FEATHER).min(1.0);
        t * t * (3.0 - 2.0 * t)
    };
    ramp(ndc.0) * ramp(ndc.1)
}

impl Blend {
    /// The blend of `projectors` whose gains on `patches` are `gains` (in the same order).
    pub fn new(projectors: &[ProjectorModel], gains: Vec<Vec<f64>>, patches: &PatchTable) -> Self {
        assert_eq!(
            projectors.len(),
            gains.len(),
            "one gain vector per projector"
        );
        let n = patches.len();
        // `with_weights` normalises them over the projectors reaching each patch.
        let weights: Vec<Vec<f64>> = projectors
            .iter()
            .zip(&gains)
            .map(|(projector, gain)| {
                (0..n)
                    .map(|x| {
                        if gain[x] <= 0.0 {
                            return 0.0;
                        }
                        let edge = projector.project(patches.centres[x]).map_or(0.0, feather);
                        gain[x] * (edge + EDGE_WEIGHT)
                    })
                    .collect()
            })
            .collect();
        Self::with_weights(projectors, gains, weights)
    }

    /// A blend with given weights (per projector and patch, non-negative, zero where a
    /// projector has no gain, normalised here over the projectors that reach each patch).
    pub fn with_weights(
        projectors: &[ProjectorModel],
        gains: Vec<Vec<f64>>,
        weights: Vec<Vec<f64>>,
    ) -> Self {
        let n = gains.first().map_or(0, Vec::len);
        let black: Vec<f64> = projectors.iter().map(|p| p.black_level).collect();
        let gamma = projectors.iter().map(|p| p.gamma).collect();
        let floor = (0..n)
            .map(|x| gains.iter().zip(&black).map(|(g, b)| g[x] * b).sum())
            .collect();
        let span = (0..n)
            .map(|x| {
                gains
                    .iter()
                    .zip(&black)
                    .map(|(g, b)| g[x] * (1.0 - b))
                    .sum()
            })
            .collect();
        let mut weights = weights;
        for x in 0..n {
            for (w, g) in weights.iter_mut().zip(&gains) {
                if g[x] <= 0.0 {
                    w[x] = 0.0;
                }
            }
            let total: f64 = weights.iter().map(|w| w[x]).sum();
            for w in weights.iter_mut() {
                w[x] = if total > 0.0 { w[x] / total } else { 0.0 };
            }
        }
        Self {
            gains,
            black,
            gamma,
            weights,
            floor,
            span,
            misregistration: None,
        }
    }

    /// This blend split as `mode` says, for `projectors` (the blend's own, in order) on
    /// `patches`.
    pub fn with_mode(
        mut self,
        mode: BlendMode,
        projectors: &[ProjectorModel],
        patches: &PatchTable,
    ) -> Self {
        self.misregistration = match mode {
            BlendMode::Feathered => None,
            BlendMode::Optimal { misregistration_px } => Some(Arc::new(Misregistration::new(
                projectors,
                &self.gains,
                patches,
                misregistration_px,
            ))),
        };
        self
    }

    /// How this blend splits the light.
    pub fn mode(&self) -> BlendMode {
        match &self.misregistration {
            None => BlendMode::Feathered,
            Some(m) => BlendMode::Optimal {
                misregistration_px: m.pixels,
            },
        }
    }

    /// Number of patches.
    pub fn n(&self) -> usize {
        self.floor.len()
    }

    /// Number of projectors.
    pub fn projectors(&self) -> usize {
        self.gains.len()
    }

    /// `G_px`, per projector.
    pub fn gains(&self) -> &[Vec<f64>] {
        &self.gains
    }

    /// The blend weights, per projector and patch.
    pub fn weights(&self) -> &[Vec<f64>] {
        &self.weights
    }

    /// `sum_p G_px`: every projector's full-white irradiance on each patch.
    pub fn total_gain(&self) -> Vec<f64> {
        (0..self.n())
            .map(|x| self.gains.iter().map(|g| g[x]).sum())
            .collect()
    }

    /// How many projectors reach patch `x`.
    pub fn reaching(&self, x: usize) -> usize {
        self.gains.iter().filter(|g| g[x] > 0.0).count()
    }

    /// The light above black the projectors can add on patch `x` (`span_x`).
    pub fn span(&self, x: usize) -> f64 {
        self.span[x]
    }

    /// Every patch's irradiance with all projectors at black (`floor`) and the light above
    /// it they can add (`span`).
    pub fn ranges(&self) -> (&[f64], &[f64]) {
        (&self.floor, &self.span)
    }

    /// Projector `p`'s irradiance on patch `x` at its linear light fraction `fraction`.
    pub fn projector_light(&self, p: usize, x: usize, fraction: f64) -> f64 {
        self.gains[p][x] * (self.black[p] + (1.0 - self.black[p]) * fraction)
    }

    /// The irradiance on patch `x` for the linear fraction `q` of the light above black.
    pub fn irradiance(&self, x: usize, q: f64) -> f64 {
        self.floor[x] + self.span[x] * q.clamp(0.0, 1.0)
    }

    /// The fraction `q` in [0, 1] whose irradiance on patch `x` comes closest to `wanted`.
    pub fn fraction_for(&self, x: usize, wanted: f64) -> f64 {
        if self.span[x] <= 0.0 {
            return 0.0;
        }
        ((wanted - self.floor[x]) / self.span[x]).clamp(0.0, 1.0)
    }

    /// The fraction of full irradiance above black that a target of `wanted`, shown as it
    /// is on a patch whose full-white irradiance is `reference` (the `direct` method), asks
    /// of patch `x`: the light is linearised for `reference` and the black of the
    /// projectors reaching `x`.
    pub fn fraction_for_reference(&self, x: usize, reference: f64, wanted: f64) -> f64 {
        let total = self.floor[x] + self.span[x];
        if total <= 0.0 || reference <= 0.0 {
            return 0.0;
        }
        let black = self.floor[x] / total;
        ((wanted / reference - black) / (1.0 - black)).clamp(0.0, 1.0)
    }

    /// Each projector's linear light fraction on patch `x` for the blend's fraction `q`:
    /// the light above black split by the weights, a projector at its maximum passing the
    /// rest to the others.
    pub fn split(&self, x: usize, q: f64) -> Vec<f64> {
        let p = self.projectors();
        let capacity: Vec<f64> = (0..p)
            .map(|i| self.gains[i][x] * (1.0 - self.black[i]))
            .collect();
        let mut remaining = self.span[x] * q.clamp(0.0, 1.0);
        // A projector that does not reach the patch takes no part (and stays at 0).
        let mut full: Vec<bool> = capacity.iter().map(|&c| c <= 0.0).collect();
        let mut fractions = vec![0.0; p];
        // Water filling: each round saturates the projectors whose weighted share of what
        // is left exceeds their capacity; at most one round per projector.
        for _ in 0..=p {
            let weight: f64 = (0..p)
                .filter(|&i| !full[i])
                .map(|i| self.weights[i][x])
                .sum();
            if weight <= 0.0 {
                break;
            }
            let mut saturated = false;
            for i in 0..p {
                if !full[i] && self.weights[i][x] / weight * remaining >= capacity[i] {
                    full[i] = true;
                    fractions[i] = 1.0;
                    remaining -= capacity[i];
                    saturated = true;
                }
            }
            if !saturated {
                for i in 0..p {
                    if !full[i] && capacity[i] > 0.0 {
                        fractions[i] = self.weights[i][x] / weight * remaining / capacity[i];
                    }
                }
                break;
            }
        }
        fractions
    }

    /// Every projector's linear light fraction on every patch for the blend's fractions
    /// `q`, split as the blend's mode says.
    pub fn split_light(&self, q: &RgbField) -> Split {
        let feathered = self.feathered_fractions(q);
        match &self.misregistration {
            None => Split {
                fractions: feathered,
                report: None,
            },
            Some(model) => {
                let (fractions, report) = model.split(&self.capacities(), &feathered);
                Split {
                    fractions,
                    report: Some(report),
                }
            }
        }
    }

    /// `G_px (1 - b_p)`: what each projector can add above its black, per patch.
    fn capacities(&self) -> Vec<Vec<f64>> {
        self.gains
            .iter()
            .zip(&self.black)
            .map(|(g, b)| g.iter().map(|g| g * (1.0 - b)).collect())
            .collect()
    }

    /// Every projector's linear light fraction on every patch for the blend's fractions
    /// `q`, split as the blend's mode says.
    pub fn fractions(&self, q: &RgbField) -> Vec<RgbField> {
        self.split_light(q).fractions
    }

    /// The expected squared misregistration error of a split per channel (see
    /// [`optimal`]), for a blend in [`BlendMode::Optimal`].
    pub fn misregistration_error(&self, fractions: &[RgbField]) -> Option<[f64; 3]> {
        self.misregistration.as_ref().map(|m| m.errors(fractions))
    }

    /// Every projector's linear light fraction on every patch for the blend's fractions
    /// `q` under the feathered split.
    pub fn feathered_fractions(&self, q: &RgbField) -> Vec<RgbField> {
        let n = self.n();
        let mut out = vec![RgbField::filled(n, [0.0; 3]); self.projectors()];
        for c in 0..3 {
            for x in 0..n {
                for (i, f) in self.split(x, q[c][x]).into_iter().enumerate() {
                    out[i][c][x] = f;
                }
            }
        }
        out
    }

    /// Every projector's input (gamma-encoded, in [0, 1]) on every patch for the blend's
    /// fractions `q`.
    pub fn inputs(&self, q: &RgbField) -> Vec<RgbField> {
        self.inputs_of(&self.fractions(q))
    }

    /// Every projector's input (gamma-encoded, in [0, 1]) for its linear light fractions.
    pub fn inputs_of(&self, fractions: &[RgbField]) -> Vec<RgbField> {
        fractions
            .iter()
            .zip(&self.gamma)
            .map(|(f, &gamma)| f.map(|_, _, v| v.powf(1.0 / gamma)))
            .collect()
    }

    /// The share of each projector in every patch's irradiance (its black included) for
    /// every projector's linear light fractions: what the projector images must put on
    /// each patch. The shares sum to 1 on every patch a projector reaches.
    pub fn shares_of(&self, fractions: &[RgbField]) -> Vec<RgbField> {
        let n = self.n();
        let mut out = vec![RgbField::filled(n, [0.0; 3]); self.projectors()];
        for c in 0..3 {
            for x in 0..n {
                let light: Vec<f64> = (0..self.projectors())
                    .map(|i| self.projector_light(i, x, fractions[i][c][x]))
                    .collect();
                let total: f64 = light.iter().sum();
                for (i, l) in light.iter().enumerate() {
                    // No light at all (black, no black level): the split's limit as the
                    // light rises from zero, the weights.
                    out[i][c][x] = if total > 0.0 {
                        l / total
                    } else {
                        self.weights[i][x]
                    };
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::devices::projector::Intensity;
    use crate::geometry::{CaveFaces, PlacedScreen, Pose, ScreenShape};
    use glam::DVec3;
    use proptest::prelude::*;

    /// A 4 x 2 m wall at z = 0 facing +Z, and two projectors side by side whose images
    /// overlap in the middle.
    fn wall_and_two_projectors() -> (PatchTable, Vec<ProjectorModel>) {
        let wall = PatchTable::build(&[PlacedScreen {
            name: "wall".into(),
            shape: ScreenShape::Cave {
                width: 4.0,
                height: 2.0,
                depth: 1.0,
                faces: CaveFaces::FRONT,
                patches_per_metre: 10.0,
            },
            pose: Pose::from_position_ypr_deg(DVec3::new(0.0, -1.0, 1.0), DVec3::ZERO),
        }]);
        let projector = |name: &str, x: f64, black: f64| {
            let position = DVec3::new(x, 0.0, 3.0);
            ProjectorModel {
                name: name.into(),
                position,
                rotation: Pose::looking_at(position, DVec3::new(x, 0.0, 0.0), DVec3::Y),
                fov_y: 40f64.to_radians(),
                resolution: (1280, 800),
                gamma: 2.2,
                black_level: black,
                power: 3.0,
                intensity: Intensity::FlatField,
                uniformity: 1.0,
                lens_shift: (0.0, 0.0),
            }
        };
        (
            wall,
            vec![projector("left", -0.9, 0.01), projector("right", 0.9, 0.03)],
        )
    }

    fn blend() -> (PatchTable, Blend) {
        let (wall, projectors) = wall_and_two_projectors();
        let gains = projectors.iter().map(|p| p.gains(&wall, None)).collect();
        let blend = Blend::new(&projectors, gains, &wall);
        (wall, blend)
    }

    #[test]
    fn weights_sum_to_one_where_any_projector_reaches() {
        let (_, b) = blend();
        let mut overlap = 0;
        for x in 0..b.n() {
            let total: f64 = b.weights.iter().map(|w| w[x]).sum();
            match b.reaching(x) {
                0 => assert_eq!(total, 0.0),
                k => {
                    assert!((total - 1.0).abs() < 1e-12, "patch {x}: {total}");
                    overlap += usize::from(k > 1);
                }
            }
        }
        assert!(overlap > 50, "{overlap} patches in the overlap");
    }

    #[test]
    fn one_projector_is_the_identity() {
        let (wall, projectors) = wall_and_two_projectors();
        let gain = projectors[0].gains(&wall, None);
        let b = Blend::new(&projectors[..1], vec![gain.clone()], &wall);
        for x in (0..b.n()).filter(|&x| gain[x] > 0.0) {
            for q in [0.0, 0.3, 1.0] {
                assert!((b.split(x, q)[0] - q).abs() < 1e-12);
                let black = projectors[0].black_level;
                let expected = gain[x] * (black + (1.0 - black) * q);
                assert!((b.irradiance(x, q) - expected).abs() < 1e-12 * expected);
            }
        }
    }

    proptest! {
        /// The split delivers exactly the blend's irradiance, every projector within its
        /// range, and a projector below its maximum only when no other one could take more.
        #[test]
        fn the_split_delivers_the_light_and_respects_headroom(
            x in 0usize..800,
            q in 0.0f64..=1.0,
        ) {
            let (_, b) = blend();
            let f = b.split(x, q);
            let light: f64 = (0..2)
                .map(|i| b.gains[i][x] * (b.black[i] + (1.0 - b.black[i]) * f[i]))
                .sum();
            let wanted = b.irradiance(x, q);
            prop_assert!((light - wanted).abs() <= 1e-9 * wanted.max(1e-12));
            for &fi in &f {
                prop_assert!((-1e-12..=1.0 + 1e-12).contains(&fi));
            }
        }
    }

    #[test]
    fn full_white_saturates_every_projector_that_reaches() {
        let (_, b) = blend();
        for x in 0..b.n() {
            let f = b.split(x, 1.0);
            for i in 0..2 {
                let expected = if b.gains[i][x] > 0.0 { 1.0 } else { 0.0 };
                assert!((f[i] - expected).abs() < 1e-9, "patch {x}, projector {i}");
            }
        }
    }

    #[test]
    fn a_projector_out_of_headroom_passes_the_rest_on() {
        let (_, b) = blend();
        // A patch in the overlap where the left projector has the smaller weight.
        let x = (0..b.n())
            .filter(|&x| b.reaching(x) == 2 && b.weights[0][x] < 0.3)
            .max_by(|&a, &c| b.weights[0][a].total_cmp(&b.weights[0][c]))
            .expect("an overlap patch");
        let f = b.split(x, 0.95);
        assert!(
            f[1] == 1.0 && f[0] < 1.0,
            "the right projector saturates first: {f:?}"
        );
    }

    /// Stripes four patches wide across the wall: sharp content for the split to share.
    fn stripes(wall: &PatchTable) -> RgbField {
        RgbField::from_fn(wall.len(), |c, x| {
            let (i, _) = wall.grid[x];
            if (i / 4) % 2 == 0 {
                0.15 + 0.05 * c as f64
            } else {
                0.8
            }
        })
    }

    fn optimal(blend: Blend, projectors: &[ProjectorModel], wall: &PatchTable) -> Blend {
        blend.with_mode(
            BlendMode::Optimal {
                misregistration_px: 1.0,
            },
            projectors,
            wall,
        )
    }

    #[test]
    fn the_optimal_split_keeps_every_patchs_light_and_lowers_the_error() {
        let (wall, projectors) = wall_and_two_projectors();
        let (_, feathered) = blend();
        let optimal = optimal(feathered.clone(), &projectors, &wall);
        let q = stripes(&wall);
        let split = optimal.split_light(&q);
        let report = split.report.expect("the optimal split reports");
        assert!(report.converged, "{report:?}");
        let before = feathered.fractions(&q);
        for c in 0..3 {
            for x in 0..wall.len() {
                let light = |f: &[RgbField]| -> f64 {
                    (0..2)
                        .map(|p| optimal.projector_light(p, x, f[p][c][x]))
                        .sum()
                };
                let (a, b) = (light(&split.fractions), light(&before));
                assert!(
                    (a - b).abs() <= 1e-9 * b.max(1e-12),
                    "patch {x}: {a} vs {b}"
                );
                for f in &split.fractions {
                    assert!((0.0..=1.0).contains(&f[c][x]));
                }
            }
        }
        assert_eq!(
            optimal.misregistration_error(&before),
            Some(report.feathered_error)
        );
        // Most of the wall is lit by one projector alone, whose error no split changes.
        assert!(report.improvement() < 0.99, "{report:?}");
    }

    /// The light error, summed over patches, when each projector's image in turn moves by
    /// one patch in each of the four directions of the grid (an actual shift of the
    /// fractions, not the model's derivative).
    fn shifted_error(blend: &Blend, wall: &PatchTable, fractions: &[RgbField]) -> f64 {
        let columns = wall.surfaces[0].columns as i64;
        let rows = wall.surfaces[0].rows as i64;
        let mut error = 0.0;
        for (p, f) in fractions.iter().enumerate() {
            for (di, dj) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                for c in 0..3 {
                    for x in 0..wall.len() {
                        let gain = blend.gains[p][x] * (1.0 - blend.black[p]);
                        if gain <= 0.0 {
                            continue;
                        }
                        let (i, j) = (wall.grid[x].0 as i64 - di, wall.grid[x].1 as i64 - dj);
                        let moved = if (0..columns).contains(&i) && (0..rows).contains(&j) {
                            f[c][(j * columns + i) as usize]
                        } else {
                            0.0
                        };
                        error += (gain * (moved - f[c][x])).powi(2);
                    }
                }
            }
        }
        error
    }

    #[test]
    fn the_optimal_split_suffers_less_from_a_shifted_image() {
        let (wall, projectors) = wall_and_two_projectors();
        let (_, feathered) = blend();
        let optimal = optimal(feathered.clone(), &projectors, &wall);
        let q = stripes(&wall);
        let before = shifted_error(&feathered, &wall, &feathered.fractions(&q));
        let after = shifted_error(&optimal, &wall, &optimal.fractions(&q));
        assert!(after < 0.98 * before, "{after} against {before}");
    }

    /// Two identical projectors in one place: however the light is split, a content edge
    /// costs `(a^2 + (1 - a)^2)` times one projector's error, least at the even split
    /// `a = 1/2` (both projectors at `q`). Started from an uneven 0.8 / 0.2 split, the
    /// optimal one comes within 0.2 % of that bound and never below it.
    #[test]
    fn two_projectors_in_one_place_split_sharp_content_evenly() {
        let (wall, projectors) = wall_and_two_projectors();
        let pair = vec![projectors[0].clone(), projectors[0].clone()];
        let gain = pair[0].gains(&wall, None);
        let weights = vec![
            gain.iter().map(|g| 0.8 * g).collect(),
            gain.iter().map(|g| 0.2 * g).collect(),
        ];
        let uneven = Blend::with_weights(&pair, vec![gain.clone(); 2], weights);
        let optimal = optimal(uneven, &pair, &wall);
        let q = stripes(&wall);
        let split = optimal.split_light(&q);
        let report = split.report.unwrap();
        let even: f64 = optimal
            .misregistration_error(&[q.clone(), q.clone()])
            .unwrap()
            .iter()
            .sum();
        let feathered: f64 = report.feathered_error.iter().sum();
        let optimal: f64 = report.optimal_error.iter().sum();
        assert!(feathered > 1.01 * even, "{report:?}, {even}");
        assert!(
            optimal >= even * (1.0 - 1e-9) && optimal <= 1.002 * even,
            "{report:?}, even split {even}"
        );
    }

    #[test]
    fn the_feather_is_zero_at_the_edge_and_one_inside() {
        assert_eq!(feather((1.0, 0.0)), 0.0);
        assert_eq!(feather((0.0, -1.0)), 0.0);
        assert_eq!(feather((0.2, 0.3)), 1.0);
        let ramp = feather((0.9, 0.0));
        assert!(ramp > 0.0 && ramp < 1.0);
        // Separable: a corner is the product of its two edges' ramps.
        assert!((feather((0.9, 0.8)) - ramp * feather((0.0, 0.8))).abs() < 1e-15);
    }
}
