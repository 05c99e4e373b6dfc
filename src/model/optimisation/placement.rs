//! Where the LEDs go: the positions behind each surface that give the lowest mean MSE of a
//! method (the paper's `proposed` by default) over a set of training targets.
//!
//! The cost is a mean of whole compensation runs, so it has no closed-form gradient in the
//! positions; a derivative-free search over 2K coordinates (240 on the paper's corner)
//! would need thousands of those runs. Instead each round builds, for every target, a
//! second-order model of its MSE in the reflectance at the method's solution (the exact
//! gradient `dMSE/dr` by the adjoint, [`reflectance_sensitivity`], and a Gauss–Newton
//! curvature). That model is minimised by displaying the reflectance `r - g / h` with
//! importance `h / 2`, a weighted LED fit, so the round's surrogate cost of a layout is
//! the sum of those fits' residuals. Its gradient in an LED's position follows by the
//! envelope theorem (the fitted drive is optimal, so only the weights move):
//! `dC/dp_k = sum_t v_tk sum_x a_tx dw_kx/dp_k`, `a_tx = sum_c 2 i_tcx (f_c(l_tx) -
//! r~_tcx) f_c'(l_tx)`, with `dw/dp` by central differences of the LED's own spread. A few
//! projected, backtracked gradient steps on the surrogate (no LED moves more than the trust
//! radius, none leaves its surface) give a candidate layout; the method is then run again
//! on every target, and the candidate is kept only if the true mean MSE fell (the trust
//! radius grows), else the round is undone (it shrinks). So the reported cost can only
//! improve, and every figure is the method's own.

use rayon::prelude::*;

use super::frame::{FrameCompensation, reflectance_sensitivity};
use super::led_fit::{self, LedFitOptions};
use super::method::{Method, solve};
use super::problem::{MethodError, Problem, Solution};
use crate::devices::PhcMaterial;
use crate::devices::blend::Blend;
use crate::devices::led::{self, LedArray, LedWeights};
use crate::field::RgbField;
use crate::geometry::PatchTable;
use crate::progress::Progress;
use crate::transport::LightTransport;
use crate::transport::radiosity::SolverOptions;

/// Everything a placement needs.
#[derive(Clone, Copy)]
pub struct PlacementProblem<'a> {
    /// The patches the LEDs sit behind.
    pub patches: &'a PatchTable,
    /// Form factors.
    pub transport: &'a dyn LightTransport,
    /// The projectors.
    pub blend: &'a Blend,
    /// The coating.
    pub material: &'a PhcMaterial,
    /// The training targets `B~`, per patch.
    pub targets: &'a [RgbField],
    /// The white scale.
    pub white: f64,
    /// Forward-solver settings.
    pub solver: SolverOptions,
    /// The method whose MSE is minimised.
    pub method: Method,
    /// Which arrays may move (the others keep their LEDs).
    pub movable: &'a [bool],
    /// Also choose each movable array's spread (a Gaussian's `sigma`).
    pub spread: bool,
}

/// Settings of the search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlacementOptions {
    /// Rounds (each: the method on every target, then surrogate steps).
    pub rounds: usize,
    /// Gradient steps on each round's surrogate.
    pub surrogate_steps: usize,
    /// The first trust radius, as a fraction of the LEDs' mean spacing.
    pub initial_trust: f64,
    /// Stop when the trust radius falls below this fraction of the mean spacing.
    pub minimum_trust: f64,
}

impl Default for PlacementOptions {
    fn default() -> Self {
        Self {
            rounds: 40,
            surrogate_steps: 8,
            initial_trust: 0.25,
            minimum_trust: 0.002,
        }
    }
}

/// One round of the search.
#[derive(Clone, Debug, PartialEq)]
pub struct PlacementRound {
    /// The true mean MSE of the candidate layout.
    pub candidate_mse: f64,
    /// Whether it was kept.
    pub accepted: bool,
    /// The trust radius used, metres.
    pub trust: f64,
}

/// The result of a placement.
#[derive(Clone, Debug)]
pub struct Placement {
    /// The arrays with their LEDs moved.
    pub arrays: Vec<LedArray>,
    /// The mean MSE of the starting layout.
    pub initial_mse: f64,
    /// The mean MSE of the result.
    pub mse: f64,
    /// Per target, the MSE of the result.
    pub per_target: Vec<f64>,
    /// Every round.
    pub rounds: Vec<PlacementRound>,
}

/// The weights of `arrays` over `patches` (arrays in order).
pub fn weights_of(patches: &PatchTable, arrays: &[LedArray]) -> LedWeights {
    LedWeights::stacked(
        patches.len(),
        arrays.iter().map(|a| led::influence(patches, a)),
    )
}

/// The method's mean MSE over the targets with the LEDs of `arrays`, and its solutions.
pub fn evaluate_layout(
    problem: &PlacementProblem,
    weights: &LedWeights,
    progress: &Progress,
) -> Result<(f64, Vec<Solution>), MethodError> {
    let mut solutions = Vec::with_capacity(problem.targets.len());
    for target in problem.targets {
        let p = method_problem(problem, weights, target);
        solutions.push(solve(&p, &problem.method, progress)?);
    }
    let mean = solutions.iter().map(|s| s.mse).sum::<f64>() / solutions.len().max(1) as f64;
    Ok((mean, solutions))
}

fn method_problem<'a>(
    problem: &PlacementProblem<'a>,
    weights: &'a LedWeights,
    target: &'a RgbField,
) -> Problem<'a> {
    Problem {
        transport: problem.transport,
        blend: problem.blend,
        material: problem.material,
        led_weights: weights,
        target,
        white: problem.white,
        solver: problem.solver,
        detail: None,
    }
}

/// One target's quadratic model of its MSE in the reflectance, as an LED fit: display
/// `wanted` with `importance`.
struct Sample {
    wanted: RgbField,
    importance: RgbField,
    /// The drive of the last fit (warm start).
    drive: Vec<f64>,
}

fn sample(
    problem: &PlacementProblem,
    weights: &LedWeights,
    target: &RgbField,
    solution: &Solution,
) -> Result<Sample, MethodError> {
    let p = method_problem(problem, weights, target);
    let (gradient, curvature) =
        reflectance_sensitivity(&p, solution, &FrameCompensation::Projection)?;
    let m = problem.material;
    let r = &solution.reflectance;
    let wanted = RgbField::from_fn(r.len(), |c, x| {
        let h = curvature[c][x];
        let step = if h > 0.0 { gradient[c][x] / h } else { 0.0 };
        (r[c][x] - step).clamp(m.r_min[c], m.r_max[c])
    });
    let importance = RgbField::from_fn(r.len(), |c, x| 0.5 * curvature[c][x].max(0.0));
    Ok(Sample {
        wanted,
        importance,
        drive: solution.led_values.clone(),
    })
}

const FIT: LedFitOptions = LedFitOptions {
    max_iterations: 30,
    relative_tolerance: 1e-7,
};

/// The surrogate cost of `weights`, and each sample's fitted drive.
fn surrogate(
    material: &PhcMaterial,
    weights: &LedWeights,
    samples: &[Sample],
) -> (f64, Vec<led_fit::LedFit>) {
    let fitter = led_fit::LedFitter::new(weights);
    let fits: Vec<led_fit::LedFit> = samples
        .par_iter()
        .map(|s| {
            fitter.fit(
                material,
                &s.wanted,
                Some(&s.importance),
                Some(&s.drive),
                &FIT,
            )
        })
        .collect();
    (fits.iter().map(|f| f.cost).sum(), fits)
}

/// Surface coordinates of every LED of the movable arrays: (array, LED, s, t).
fn coordinates(arrays: &[LedArray], movable: &[bool]) -> Vec<(usize, usize, f64, f64)> {
    arrays
        .iter()
        .enumerate()
        .filter(|(a, _)| movable[*a])
        .flat_map(|(a, array)| {
            array
                .leds
                .iter()
                .enumerate()
                .map(move |(k, led)| (a, k, led.coordinates.0, led.coordinates.1))
        })
        .collect()
}

/// Every LED's offset into the stacked weights.
fn offsets(arrays: &[LedArray]) -> Vec<usize> {
    let mut offsets = Vec::with_capacity(arrays.len());
    let mut total = 0;
    for array in arrays {
        offsets.push(total);
        total += array.leds.len();
    }
    offsets
}

/// The surrogate's gradient.
struct Gradient {
    /// `dC/d(s, t)` of every movable LED (in [`coordinates`] order).
    positions: Vec<[f64; 2]>,
    /// `dC/d(ln sigma)` of every array whose spread is chosen (`None` for the others).
    spreads: Vec<Option<f64>>,
}

/// The surrogate's gradient in the positions, and in the spreads when `spread`.
fn gradient(
    (patches, m, movable, spread): (&PatchTable, &PhcMaterial, &[bool], bool),
    arrays: &[LedArray],
    samples: &[Sample],
    fits: &[led_fit::LedFit],
) -> Gradient {
    // Per sample, per patch: the cost's derivative in the patch's UV illuminance.
    let adjoints: Vec<Vec<f64>> = samples
        .par_iter()
        .zip(fits)
        .map(|(s, fit)| {
            (0..patches.len())
                .map(|x| {
                    let l = fit.illuminance[x];
                    (0..3)
                        .map(|c| {
                            2.0 * s.importance[c][x]
                                * (fit.reflectance[c][x] - s.wanted[c][x])
                                * m.slope(c, l)
                        })
                        .sum()
                })
                .collect()
        })
        .collect();
    let offsets = offsets(arrays);
    // Per LED (stacked index), per patch: the chain rule's factor `sum_t v_tk a_tx`.
    let factor = |index: usize, x: usize| -> f64 {
        fits.iter()
            .zip(&adjoints)
            .map(|(fit, adjoint)| fit.values[index] * adjoint[x])
            .sum()
    };
    let spreads = arrays
        .iter()
        .enumerate()
        .map(|(a, array)| match array.spread {
            led::LedSpread::Gaussian { sigma } if spread && movable[a] => {
                let at = |sigma| LedArray {
                    spread: led::LedSpread::Gaussian { sigma },
                    ..array.clone()
                };
                let (minus, plus) = (at(sigma * (1.0 - 1e-3)), at(sigma * (1.0 + 1e-3)));
                let derivative: f64 = (0..array.leds.len())
                    .into_par_iter()
                    .map(|k| {
                        patches.surfaces[array.leds[k].surface]
                            .patch_range()
                            .map(|x| {
                                let (c, n) = (patches.centres[x], patches.normals[x]);
                                let dw = (plus.weight_at(k, c, n) - minus.weight_at(k, c, n))
                                    / (2e-3 * sigma);
                                if dw == 0.0 {
                                    0.0
                                } else {
                                    dw * factor(offsets[a] + k, x)
                                }
                            })
                            .sum::<f64>()
                    })
                    .sum();
                Some(derivative * sigma)
            }
            _ => None,
        })
        .collect();
    let positions = coordinates(arrays, movable)
        .par_iter()
        .map(|&(a, k, s, t)| {
            let array = &arrays[a];
            let led = &array.leds[k];
            let depth = led.foot.distance(led.position);
            let (length_u, length_v) = patches.surfaces[led.surface].surface.extent();
            let delta = 1e-3 * length_u.min(length_v);
            let mut grad = [0.0; 2];
            for (axis, g) in grad.iter_mut().enumerate() {
                let (lo, hi) = if axis == 0 {
                    ((s - delta).max(0.0), (s + delta).min(length_u))
                } else {
                    ((t - delta).max(0.0), (t + delta).min(length_v))
                };
                let at = |c: f64| {
                    let (s, t) = if axis == 0 { (c, t) } else { (s, c) };
                    led::led_at(patches, led.surface, s, t, depth).expect("clamped to the surface")
                };
                let (minus, plus) = (at(lo), at(hi));
                let single = |led| LedArray {
                    leds: vec![led],
                    spread: array.spread,
                    peak: array.peak,
                };
                let (minus, plus) = (single(minus), single(plus));
                let index = offsets[a] + k;
                let mut sum = 0.0;
                for x in patches.surfaces[led.surface].patch_range() {
                    let (centre, normal) = (patches.centres[x], patches.normals[x]);
                    let dw = (plus.weight_at(0, centre, normal)
                        - minus.weight_at(0, centre, normal))
                        / (hi - lo);
                    if dw != 0.0 {
                        sum += factor(index, x) * dw;
                    }
                }
                *g = sum;
            }
            grad
        })
        .collect();
    Gradient { positions, spreads }
}

/// `arrays` moved down `gradient`: the LEDs so that the largest move is `radius` metres,
/// none pushed off its surface (a component pushing an LED at an edge outward is dropped),
/// and each chosen spread by a factor of at most `exp(radius / spacing)`.
fn moved(
    patches: &PatchTable,
    arrays: &[LedArray],
    movable: &[bool],
    gradient: &Gradient,
    (radius, spacing): (f64, f64),
) -> Vec<LedArray> {
    let coordinates = coordinates(arrays, movable);
    let projected: Vec<[f64; 2]> = coordinates
        .iter()
        .zip(&gradient.positions)
        .map(|(&(a, k, s, t), g)| {
            let surface = arrays[a].leds[k].surface;
            let (length_u, length_v) = patches.surfaces[surface].surface.extent();
            // A derivative that overflowed moves nothing (the round then finds no step).
            let keep = |x: f64, length: f64, g: f64| {
                if !g.is_finite() || (x <= 0.0 && g > 0.0) || (x >= length && g < 0.0) {
                    0.0
                } else {
                    g
                }
            };
            [keep(s, length_u, g[0]), keep(t, length_v, g[1])]
        })
        .collect();
    let largest = projected
        .iter()
        .map(|g| g[0].hypot(g[1]))
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let scale = radius / largest;
    let mut out = arrays.to_vec();
    for (&(a, k, s, t), g) in coordinates.iter().zip(&projected) {
        let led = &arrays[a].leds[k];
        let (length_u, length_v) = patches.surfaces[led.surface].surface.extent();
        let depth = led.foot.distance(led.position);
        let s = (s - scale * g[0]).clamp(0.0, length_u);
        let t = (t - scale * g[1]).clamp(0.0, length_v);
        out[a].leds[k] = led::led_at(patches, led.surface, s, t, depth).expect("clamped");
    }
    let steepest = gradient
        .spreads
        .iter()
        .flatten()
        .filter(|g| g.is_finite())
        .fold(0.0f64, |m, g| m.max(g.abs()))
        .max(f64::MIN_POSITIVE);
    for (array, g) in out.iter_mut().zip(&gradient.spreads) {
        if let (Some(g), led::LedSpread::Gaussian { sigma }) = (g, array.spread)
            && g.is_finite()
        {
            let step = radius / spacing * g / steepest;
            array.spread = led::LedSpread::Gaussian {
                sigma: sigma * (-step).exp(),
            };
        }
    }
    out
}

/// The mean distance between neighbouring LEDs of the movable arrays, metres.
fn mean_spacing(patches: &PatchTable, arrays: &[LedArray], movable: &[bool]) -> f64 {
    let (area, count) = arrays
        .iter()
        .zip(movable)
        .filter(|(a, m)| **m && !a.leds.is_empty())
        .fold((0.0, 0usize), |(area, count), (a, _)| {
            let (u, v) = patches.surfaces[a.leds[0].surface].surface.extent();
            (area + u * v, count + a.leds.len())
        });
    (area / count.max(1) as f64).sqrt()
}

/// Moves the LEDs of `problem.movable` arrays, from `arrays`, to lower the method's mean
/// MSE over the training targets (see the module's documentation for how). `progress`
/// counts rounds and can cancel (the best layout so far is returned).
pub fn place(
    problem: &PlacementProblem,
    arrays: &[LedArray],
    options: &PlacementOptions,
    progress: &Progress,
    mut on_round: impl FnMut(&PlacementRound, &[LedArray]),
) -> Result<Placement, MethodError> {
    let spacing = mean_spacing(problem.patches, arrays, problem.movable);
    let mut current = arrays.to_vec();
    let mut weights = weights_of(problem.patches, &current);
    let quiet = Progress::new();
    let (initial_mse, mut solutions) = evaluate_layout(problem, &weights, &quiet)?;
    let mut mse = initial_mse;
    let mut trust = options.initial_trust * spacing;
    let mut rounds = Vec::new();
    for _ in 0..options.rounds {
        if trust < options.minimum_trust * spacing || progress.is_cancelled() {
            break;
        }
        let mut samples = problem
            .targets
            .iter()
            .zip(&solutions)
            .map(|(target, solution)| sample(problem, &weights, target, solution))
            .collect::<Result<Vec<_>, _>>()?;
        let mut candidate = current.clone();
        let (mut cost, mut fits) = surrogate(problem.material, &weights, &samples);
        // The radius of the steps the surrogate took; the next trust region follows it
        // (a rejected round must not find the same step again).
        let mut radius = trust;
        for _ in 0..options.surrogate_steps {
            let g = gradient(
                (
                    problem.patches,
                    problem.material,
                    problem.movable,
                    problem.spread,
                ),
                &candidate,
                &samples,
                &fits,
            );
            let mut improved = false;
            for _ in 0..6 {
                let trial = moved(
                    problem.patches,
                    &candidate,
                    problem.movable,
                    &g,
                    (radius, spacing),
                );
                let trial_weights = weights_of(problem.patches, &trial);
                let (trial_cost, trial_fits) =
                    surrogate(problem.material, &trial_weights, &samples);
                if trial_cost < cost {
                    candidate = trial;
                    cost = trial_cost;
                    fits = trial_fits;
                    for (s, f) in samples.iter_mut().zip(&fits) {
                        s.drive.clone_from(&f.values);
                    }
                    improved = true;
                    break;
                }
                radius *= 0.5;
            }
            if !improved {
                break;
            }
        }
        let candidate_weights = weights_of(problem.patches, &candidate);
        let (candidate_mse, candidate_solutions) =
            evaluate_layout(problem, &candidate_weights, &quiet)?;
        let accepted = candidate_mse < mse;
        let round = PlacementRound {
            candidate_mse,
            accepted,
            trust,
        };
        if accepted {
            current = candidate;
            weights = candidate_weights;
            solutions = candidate_solutions;
            mse = candidate_mse;
            trust = radius * 1.5;
        } else {
            trust = radius * 0.5;
        }
        on_round(&round, &current);
        rounds.push(round);
        progress.advance(1);
    }
    Ok(Placement {
        arrays: current,
        initial_mse,
        mse,
        per_target: solutions.iter().map(|s| s.mse).collect(),
        rounds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::devices::led::LedSpread;
    use crate::geometry::PlacedScreen;

    #[test]
    fn the_position_gradient_matches_finite_differences_of_the_surrogate() {
        let patches = PatchTable::build(&[PlacedScreen::paper_corner(28, 20)]);
        let arrays: Vec<LedArray> = (0..2)
            .map(|surface| LedArray {
                leds: led::honeycomb(&patches, surface, 0.023, 3, 5, (0.0, 0.0), 0.01),
                spread: LedSpread::Gaussian { sigma: 0.008 },
                peak: 1.0,
            })
            .collect();
        let material = PhcMaterial {
            r_max: [0.8; 3],
            r_min: [0.4; 3],
            sensitivity: 4.0,
            recovery_rate: 0.05,
        };
        let n = patches.len();
        // A wanted pattern the LEDs cannot show exactly, with uneven importance.
        let samples = vec![Sample {
            wanted: RgbField::from_fn(n, |c, x| {
                let p = patches.centres[x];
                0.45 + 0.3 * (40.0 * p.x + 30.0 * p.y + c as f64).sin().abs()
            }),
            importance: RgbField::from_fn(n, |_, x| 1.0 + (x % 7) as f64),
            drive: vec![0.3; 30],
        }];
        let movable = [true, true];
        // The fit converged tightly, so the envelope theorem holds.
        let tight = |weights: &LedWeights| {
            led_fit::fit_weighted(
                &material,
                weights,
                &samples[0].wanted,
                Some(&samples[0].importance),
                None,
                &LedFitOptions::default(),
            )
        };
        let fit = tight(&weights_of(&patches, &arrays));
        let g = gradient(
            (&patches, &material, &movable, true),
            &arrays,
            &samples,
            std::slice::from_ref(&fit),
        );
        // The spread: d C / d ln(sigma) of the second array.
        let cost_with = |sigma: f64| {
            let mut changed = arrays.clone();
            changed[1].spread = LedSpread::Gaussian { sigma };
            tight(&weights_of(&patches, &changed)).cost
        };
        let h = 1e-4;
        let fd = (cost_with(0.008 * (1.0 + h)) - cost_with(0.008 * (1.0 - h))) / (2.0 * h);
        let analytic = g.spreads[1].unwrap();
        assert!(fd.abs() > 1e-3, "{fd}");
        assert!(
            (fd - analytic).abs() <= 0.03 * fd.abs(),
            "spread: finite differences {fd}, gradient {analytic}"
        );
        for &(a, k) in &[(0, 4), (1, 7), (1, 12)] {
            let index = coordinates(&arrays, &movable)
                .iter()
                .position(|c| c.0 == a && c.1 == k)
                .unwrap();
            for axis in 0..2 {
                let h = 2e-4;
                let cost_at = |d: f64| {
                    let mut moved = arrays.clone();
                    let led = moved[a].leds[k];
                    let (s, t) = led.coordinates;
                    let (s, t) = if axis == 0 { (s + d, t) } else { (s, t + d) };
                    moved[a].leds[k] = led::led_at(&patches, led.surface, s, t, 0.01).unwrap();
                    tight(&weights_of(&patches, &moved)).cost
                };
                let fd = (cost_at(h) - cost_at(-h)) / (2.0 * h);
                let analytic = g.positions[index][axis];
                // The pattern moves the cost (tens per metre), so agreement is not 0 = 0.
                assert!(fd.abs() > 1.0, "LED {a}/{k} axis {axis}: {fd}");
                assert!(
                    (fd - analytic).abs() <= 0.03 * fd.abs().max(analytic.abs()) + 1e-6,
                    "LED {a}/{k} axis {axis}: finite differences {fd}, gradient {analytic}"
                );
            }
        }
    }
}
