//! `joint` (ours): the projector input and the LED drive values optimised together
//! against the forward model, instead of the paper's alternating heuristic.
//!
//! Objective `J = sum_c sum_x (B_cx - B~_cx)^2` with `B_c = K_c^-1 E_c`,
//! `E_cx = r_cx G_x (black + (1 - black) q_cx)` (`q = p^gamma`, the linear light fraction,
//! so the gradient does not vanish at black), `r_c = f_c(W^T v)`. Gradients by the adjoint
//! method: `lambda_c = K_c^-T 2 (B_c - B~_c)`, which with reciprocal form factors is one
//! more forward solve (see [`adjoint`]). Then
//! `dJ/dq = lambda r G (1 - black)`, `dJ/dr = lambda (F B + I)`, `dJ/dl = sum_c dJ/dr f'`,
//! `dJ/dv = W dJ/dl`.
//!
//! Where the problem knows the target's detail finer than the patches, `J` also counts the
//! detail each patch's headroom cannot carry (see [`detail`](super::detail)), with its
//! slopes in `E` and `r`: the per-patch error alone rewards a dark coating under a projector
//! near full white, which leaves the pixels no room for the image's highlights.
//!
//! Steps are taken in mixed coordinates (see [`Gradient`]): where a patch's light is inside
//! its bounds, in its emission `E`, at which `dJ/dr = lambda (F B)`. In `q` a darker
//! coating needs more projector light to keep a patch's emission, and a diagonally scaled
//! step cannot see that coupling: it crawled along the valley it makes (on the corner,
//! `camera` stopped at MSE 5.69 in 40 steps; in emission coordinates 4.04). Steps are
//! projected onto the box `[0, 1]`, scaled by a Gauss–Newton diagonal, with backtracking;
//! it starts from a given solution (`proposed`'s, or `projection`'s for `projection-qp`)
//! and keeps the best.

use std::time::Instant;

use super::detail::{ClippedDetail, PatchLight, SubPatchDetail};
use super::led_fit;
use super::problem::{InvalidOption, MethodError, MethodKind, Objective, Problem, Solution, ms};
use crate::field::RgbField;
use crate::imaging::metrics::patch_mse;
use crate::progress::Progress;
use crate::transport::radiosity::{self, SolveError, SolveReport};

/// Settings of the joint optimiser.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointOptions {
    /// Iteration limit.
    pub max_iterations: usize,
    /// Stop when an iteration lowers the objective by less than this fraction.
    pub relative_tolerance: f64,
    /// Optimise the LED values too (`false`: only the projector input, with the LEDs as
    /// they are — the bound-constrained least squares of `projection-qp`).
    pub optimise_leds: bool,
    /// What it minimises: the per-patch error, or with the target's detail finer than the
    /// patches too (where the problem has it).
    pub objective: Objective,
}

impl Default for JointOptions {
    /// `joint`'s settings. It minimises the image's error by default: what the
    /// installation shows, at a per-patch error a few per cent higher (the README measures
    /// both); where the problem has no detail (a patch-level target) that is the per-patch
    /// error.
    fn default() -> Self {
        Self {
            max_iterations: 40,
            relative_tolerance: 1e-4,
            optimise_leds: true,
            objective: Objective::Image,
        }
    }
}

impl JointOptions {
    /// Settings for `projection-qp`: projector input only, more iterations (the problem is
    /// a convex quadratic program, so more steps keep paying).
    pub fn projection_qp() -> Self {
        Self {
            max_iterations: 80,
            relative_tolerance: 1e-5,
            optimise_leds: false,
            objective: Objective::Patches,
        }
    }

    /// Refuses a tolerance that is not a non-negative number.
    pub fn validate(&self) -> Result<(), InvalidOption> {
        if self.relative_tolerance.is_finite() && self.relative_tolerance >= 0.0 {
            Ok(())
        } else {
            Err(InvalidOption {
                option: "relative-tolerance",
                value: self.relative_tolerance,
                expected: "a non-negative finite number",
            })
        }
    }
}

/// The state the objective is evaluated at.
#[derive(Clone)]
pub(crate) struct Point {
    /// Linear light fraction per patch and channel, in [0, 1].
    pub q: RgbField,
    /// LED drive values in [0, 1].
    pub v: Vec<f64>,
}

/// The forward model at a point.
pub(crate) struct Evaluated {
    pub uv: Vec<f64>,
    pub reflectance: RgbField,
    pub emission: RgbField,
    pub radiosity: RgbField,
    pub report: SolveReport,
    pub objective: f64,
}

fn irradiance(problem: &Problem, x: usize, q: f64) -> f64 {
    problem.blend.irradiance(x, q)
}

pub(crate) fn evaluate(
    problem: &Problem,
    point: &Point,
    warm: Option<&RgbField>,
) -> Result<Evaluated, SolveError> {
    evaluate_on(problem, None, point, warm)
}

/// The forward model at `point`, with the reflectance the LEDs display, or `fixed` (a
/// screen whose coating has not reached the LEDs' steady state).
fn evaluate_on(
    problem: &Problem,
    fixed: Option<&RgbField>,
    point: &Point,
    warm: Option<&RgbField>,
) -> Result<Evaluated, SolveError> {
    let displayed = match fixed {
        Some(r) => (problem.led_weights.illuminance(&point.v), r.clone()),
        None => led_fit::display(problem.material, problem.led_weights, &point.v),
    };
    evaluate_displayed(problem, displayed, &point.q, warm)
}

/// The forward model for light fraction `q` on a screen whose LEDs give the UV illuminance
/// and reflectance `displayed`.
fn evaluate_displayed(
    problem: &Problem,
    (uv, reflectance): (Vec<f64>, RgbField),
    q: &RgbField,
    warm: Option<&RgbField>,
) -> Result<Evaluated, SolveError> {
    let n = problem.n();
    let emission = RgbField::from_fn(n, |c, x| {
        reflectance[c][x] * irradiance(problem, x, q[c][x])
    });
    let (radiosity, report) = radiosity::forward(
        problem.transport,
        &reflectance,
        &emission,
        warm,
        &problem.solver,
    )?;
    let objective = objective(problem, &reflectance, &emission, &radiosity);
    Ok(Evaluated {
        uv,
        reflectance,
        emission,
        radiosity,
        report,
        objective,
    })
}

/// The objective: the squared error of every patch and channel, plus the detail its
/// headroom cannot carry where the problem has the target's detail.
fn objective(
    problem: &Problem,
    reflectance: &RgbField,
    emission: &RgbField,
    radiosity: &RgbField,
) -> f64 {
    let patches: f64 = (0..3)
        .map(|c| {
            radiosity[c]
                .iter()
                .zip(&problem.target[c])
                .map(|(b, t)| (b - t) * (b - t))
                .sum::<f64>()
        })
        .sum();
    let Some(detail) = problem.detail else {
        return patches;
    };
    let direct = per_reflectance(emission, reflectance);
    patches + clipped_detail(problem, detail, reflectance, &direct, false).penalty
}

/// The detail that the light's headroom cannot carry (see [`detail`](super::detail)), for
/// the coating `reflectance` and the direct irradiance `direct` (`D = E / r`); with
/// `slopes`, its slopes in the reflectance and in `D`.
fn clipped_detail(
    problem: &Problem,
    detail: &SubPatchDetail,
    reflectance: &RgbField,
    direct: &RgbField,
    slopes: bool,
) -> ClippedDetail {
    debug_assert_eq!(detail.n(), problem.n(), "the detail of another scene");
    let (black, span) = problem.blend.ranges();
    let light = PatchLight {
        reflectance,
        irradiance: direct,
        black,
        span,
    };
    detail.clipped(&light, slopes)
}

/// `field / r` per patch and channel (0 where the reflectance is 0): the direct irradiance
/// of an emission, or a slope in `E` of one in `D = E / r`.
fn per_reflectance(field: &RgbField, reflectance: &RgbField) -> RgbField {
    field.zip_map(reflectance, |_, _, v, r| if r > 0.0 { v / r } else { 0.0 })
}

/// `lambda = K^-T g` for reciprocal form factors: with `D = diag(A)`, `F^T = D F D^-1`, so
/// `K^T lambda = g` becomes `(I - R F) w = R D^-1 g` (a forward solve) and
/// `lambda = D (D^-1 g + F w)`.
pub(crate) fn adjoint(
    problem: &Problem,
    reflectance: &RgbField,
    g: &RgbField,
) -> Result<RgbField, MethodError> {
    let transport = problem.transport;
    let areas = transport.areas().ok_or(MethodError::NotReciprocal)?;
    let n = transport.n();
    let h = RgbField::from_fn(n, |c, x| g[c][x] / areas[x]);
    let rh = RgbField::from_fn(n, |c, x| reflectance[c][x] * h[c][x]);
    let (w, _) = radiosity::forward(transport, reflectance, &rh, None, &problem.solver)?;
    let fw = transport.product(&w);
    Ok(RgbField::from_fn(n, |c, x| areas[x] * (h[c][x] + fw[c][x])))
}

/// Whether the projector light of patch `x`, channel `c`, is strictly inside its bounds:
/// there it can follow the coating, and a step moves its emission; at a bound a step
/// moves its input.
fn follows_coating(point: &Point, c: usize, x: usize) -> bool {
    let q = point.q[c][x];
    q > 0.0 && q < 1.0
}

/// The objective's gradient in mixed coordinates: the emission `E` of every patch and
/// channel whose projector light is inside its bounds, the light fraction `q` of the rest,
/// and the LED values `v`.
///
/// In `(q, v)` the objective has a narrow valley along which the projector input must
/// rise as the coating darkens; where the light follows the coating, `(E, v)` makes that
/// valley a coordinate axis. There `dJ/dE = lambda`, and `dJ/dr` at fixed `E` is
/// `lambda (F B)`, the inter-reflected light alone; at a bound `dJ/dq = lambda r span`
/// and `dJ/dr = lambda (F B + D)`. With `r` fixed the two coordinates are the same up to
/// the scale `r span`, so `projection-qp` and a movie's frames take the same steps in
/// either. Under [`Objective::Image`] the clipped detail `P` adds its own slopes: `dP/dE`
/// at fixed `r` to `dJ/dE` (and, times `r span`, to `dJ/dq`), and `dP/dr` at fixed `E` to
/// `dJ/dr` (at a bound also `dP/dE D`, since there `E` moves with `r`).
pub(crate) struct Gradient {
    /// `dJ/dE` where the light follows the coating, 0 elsewhere.
    pub emission: RgbField,
    /// `dJ/dq` where the light is at a bound, 0 elsewhere.
    pub light: RgbField,
    /// `dJ/dv` (empty where the LEDs are not optimised).
    pub leds: Vec<f64>,
    /// The Gauss–Newton diagonal of `v`: `B` responds to `v` through the reflectance of
    /// the patches each LED lights.
    pub led_diagonal: Vec<f64>,
}

/// The [`Gradient`] at an evaluated point, by one adjoint solve.
pub(crate) fn gradient(
    problem: &Problem,
    point: &Point,
    at: &Evaluated,
    optimise_leds: bool,
) -> Result<Gradient, MethodError> {
    let n = problem.n();
    let g = RgbField::from_fn(n, |c, x| 2.0 * (at.radiosity[c][x] - problem.target[c][x]));
    let lambda = adjoint(problem, &at.reflectance, &g)?;
    // The clipped detail's slopes: in `E` at fixed `r`, and in `r` at fixed `E` (through
    // every pixel's headroom `r (G1 - D)` above and `r (D - G0)` below, `D = E / r`).
    let (detail_emission, detail_reflectance) = match problem.detail {
        Some(detail) => {
            let direct = per_reflectance(&at.emission, &at.reflectance);
            let clipped = clipped_detail(problem, detail, &at.reflectance, &direct, true);
            // With `D = E / r`: `dP/dE = dP/dD / r` at fixed `r`, and at fixed `E`
            // `dP/dr = dP/dr|D - dP/dE E / r`.
            let by_emission = per_reflectance(&clipped.by_irradiance, &at.reflectance);
            let by_reflectance = RgbField::from_fn(n, |c, x| {
                clipped.by_reflectance[c][x] - by_emission[c][x] * direct[c][x]
            });
            (by_emission, by_reflectance)
        }
        None => (RgbField::zeros(n), RgbField::zeros(n)),
    };
    // `dJ/dE` at fixed `r`.
    let by_emission = RgbField::from_fn(n, |c, x| lambda[c][x] + detail_emission[c][x]);
    let emission = by_emission.map(|c, x, l| if follows_coating(point, c, x) { l } else { 0.0 });
    let light = by_emission.map(|c, x, l| {
        if follows_coating(point, c, x) {
            0.0
        } else {
            l * at.reflectance[c][x] * problem.blend.span(x)
        }
    });
    if !optimise_leds {
        return Ok(Gradient {
            emission,
            light,
            leds: Vec::new(),
            led_diagonal: Vec::new(),
        });
    }
    let fb = problem.transport.product(&at.radiosity);
    // What `B` responds to as `r` changes: the inter-reflected light, and the direct light
    // where the projector keeps its input.
    let response = RgbField::from_fn(n, |c, x| {
        if follows_coating(point, c, x) {
            fb[c][x]
        } else {
            fb[c][x] + irradiance(problem, x, point.q[c][x])
        }
    });
    // `dJ/dr`: through `B`, and through the clipped detail (whose `E` moves with `r` where
    // the projector keeps its input).
    let by_reflectance = RgbField::from_fn(n, |c, x| {
        let through_emission = if follows_coating(point, c, x) {
            0.0
        } else {
            detail_emission[c][x] * irradiance(problem, x, point.q[c][x])
        };
        lambda[c][x] * response[c][x] + detail_reflectance[c][x] + through_emission
    });
    let (dl, dl_scale): (Vec<f64>, Vec<f64>) = (0..n)
        .map(|x| {
            (0..3).fold((0.0, 0.0), |(d, h), c| {
                let slope = problem.material.slope(c, at.uv[x]);
                (
                    d + by_reflectance[c][x] * slope,
                    h + (response[c][x] * slope).powi(2),
                )
            })
        })
        .unzip();
    Ok(Gradient {
        emission,
        light,
        leds: problem.led_weights.weighted_sums(&dl),
        led_diagonal: problem
            .led_weights
            .squared_weighted_sums(&dl_scale)
            .into_iter()
            .map(|s| 2.0 * s + 1e-30)
            .collect(),
    })
}

/// A projected gradient step from `point` in mixed coordinates (see [`Gradient`]),
/// scaled by the Gauss–Newton diagonal (2 for `E`: `B` responds to `E` about one to one;
/// `2 (r span)^2` for `q`), halved until the objective falls (at most 12 times); `None`
/// when no step lowers it. Each trial's light is the emission it steps to, for the
/// coating its LEDs give (or `fixed`).
fn descend(
    problem: &Problem,
    options: &JointOptions,
    fixed: Option<&RgbField>,
    point: &Point,
    current: &Evaluated,
) -> Result<Option<(Point, Evaluated)>, MethodError> {
    let optimise_leds = options.optimise_leds && fixed.is_none();
    let gradient = gradient(problem, point, current, optimise_leds)?;
    let mut step = 1.0;
    for _ in 0..12 {
        let v: Vec<f64> = if optimise_leds {
            (0..point.v.len())
                .map(|i| {
                    (point.v[i] - step * gradient.leds[i] / gradient.led_diagonal[i])
                        .clamp(0.0, 1.0)
                })
                .collect()
        } else {
            point.v.clone()
        };
        // The trial's coating: the LEDs' new display, or the one `current` was evaluated on.
        let displayed = if optimise_leds {
            led_fit::display(problem.material, problem.led_weights, &v)
        } else {
            (current.uv.clone(), current.reflectance.clone())
        };
        let reflectance = &displayed.1;
        let q = RgbField::from_fn(problem.n(), |c, x| {
            if follows_coating(point, c, x) {
                let wanted = current.emission[c][x] - step * 0.5 * gradient.emission[c][x];
                problem.blend.fraction_for(x, wanted / reflectance[c][x])
            } else {
                let direct = current.reflectance[c][x] * problem.blend.span(x);
                let scale = 2.0 * direct * direct + 1e-30;
                (point.q[c][x] - step * gradient.light[c][x] / scale).clamp(0.0, 1.0)
            }
        });
        let evaluated = evaluate_displayed(problem, displayed, &q, Some(&current.radiosity))?;
        let trial = Point { q, v };
        if evaluated.objective < current.objective {
            return Ok(Some((trial, evaluated)));
        }
        step *= 0.5;
    }
    Ok(None)
}

/// Refines `start` (a `proposed` solution, or `projection`'s with the LEDs frozen) by
/// projected, diagonally scaled gradient steps.
pub fn refine(
    problem: &Problem,
    start: &Solution,
    options: &JointOptions,
    progress: &Progress,
) -> Result<Solution, MethodError> {
    options.validate()?;
    let problem = &problem.for_objective(options.objective);
    let mut point = Point {
        q: start.light.clone(),
        v: start.led_values.clone(),
    };
    let mut current = evaluate(problem, &point, Some(&start.radiosity))?;
    let start_objective = objective(
        problem,
        &start.reflectance,
        &start.emission,
        &start.radiosity,
    );
    let mut history = start.mse_history.clone();
    let mut reports = start.solver_reports.clone();
    let mut timings = start.timings_ms.clone();
    let began = Instant::now();
    // Stopped by its own test: no step lowers the objective, or one lowers it too little.
    let mut converged = false;
    for _ in 0..options.max_iterations {
        if progress.is_cancelled() {
            return Err(MethodError::Cancelled);
        }
        let iteration_start = Instant::now();
        let Some((trial, evaluated)) = descend(problem, options, None, &point, &current)? else {
            converged = true;
            break;
        };
        let decrease =
            (current.objective - evaluated.objective) / current.objective.max(f64::MIN_POSITIVE);
        point = trial;
        current = evaluated;
        history.push(patch_mse(&current.radiosity, problem.target, problem.white));
        reports.push(current.report.clone());
        timings.per_iteration.push(ms(iteration_start));
        if decrease < options.relative_tolerance {
            converged = true;
            break;
        }
    }
    timings.total += ms(began);
    let mse = patch_mse(&current.radiosity, problem.target, problem.white);
    // The steps lower the objective of the start as evaluated here; the start's own fields
    // may be a little better (a forward solve's tolerance), and then they are kept.
    if current.objective > start_objective {
        return Ok(Solution {
            method: method_of(options),
            objective: problem.objective(),
            ..start.clone()
        });
    }
    let best_iteration = history.len() - 1;
    let split = problem.blend.split_light(&point.q);
    Ok(Solution {
        method: method_of(options),
        objective: problem.objective(),
        reflectance: current.reflectance,
        led_values: point.v,
        uv: current.uv,
        projector_inputs: problem.blend.inputs_of(&split.fractions),
        projector_fractions: split.fractions,
        split: split.report,
        light: point.q,
        emission: current.emission,
        radiosity: current.radiosity,
        mse,
        iterations: history.len() - 1,
        mse_history: history,
        best_iteration,
        converged,
        solver_reports: reports,
        timings_ms: timings,
    })
}

/// The method `options` run: `joint`, or `projection-qp` with the LEDs held.
fn method_of(options: &JointOptions) -> MethodKind {
    if options.optimise_leds {
        MethodKind::Joint
    } else {
        MethodKind::ProjectionQp
    }
}

/// The projector's linear light fraction for a screen whose reflectance is `reflectance`
/// (whatever the LEDs' drive `leds` would give at steady state): the bound-constrained
/// least squares of `projection-qp`, by the same projected, scaled steps from `start`.
pub fn refine_light(
    problem: &Problem,
    reflectance: &RgbField,
    leds: &[f64],
    start: &RgbField,
    warm: Option<&RgbField>,
    options: &JointOptions,
) -> Result<RefinedLight, MethodError> {
    options.validate()?;
    let problem = &problem.for_objective(options.objective);
    let fixed = Some(reflectance);
    let mut point = Point {
        q: start.clone(),
        v: leds.to_vec(),
    };
    let mut current = evaluate_on(problem, fixed, &point, warm)?;
    for _ in 0..options.max_iterations {
        let Some((trial, evaluated)) = descend(problem, options, fixed, &point, &current)? else {
            break;
        };
        let decrease =
            (current.objective - evaluated.objective) / current.objective.max(f64::MIN_POSITIVE);
        point = trial;
        current = evaluated;
        if decrease < options.relative_tolerance {
            break;
        }
    }
    Ok(RefinedLight {
        light: point.q,
        uv: current.uv,
        emission: current.emission,
        radiosity: current.radiosity,
        report: current.report,
    })
}

/// What [`refine_light`] found.
pub struct RefinedLight {
    /// The linear light fraction per patch and channel.
    pub light: RgbField,
    /// The LEDs' UV illuminance per patch.
    pub uv: Vec<f64>,
    /// Emission `E = r D(q)`.
    pub emission: RgbField,
    /// Radiosity.
    pub radiosity: RgbField,
    /// The last forward solve.
    pub report: SolveReport,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::devices::led::{self, LedArray, LedSpread, LedWeights};
    use crate::devices::{Blend, PhcMaterial, ProjectorModel};
    use crate::geometry::{PatchTable, PlacedScreen, Pose};
    use crate::optimisation::{Method, median_positive, solve};
    use crate::transport::radiosity::SolverOptions;
    use crate::transport::{FormFactors, form_factor};
    use glam::DVec3;

    struct Setup {
        ff: FormFactors,
        blend: Blend,
        gain: Vec<f64>,
        material: PhcMaterial,
        weights: LedWeights,
        target: RgbField,
    }

    fn setup() -> Setup {
        let patches = PatchTable::build(&[PlacedScreen::paper_corner(16, 10)]);
        let ff = form_factor::compute(&patches, None, &Progress::new()).unwrap();
        let position = DVec3::new(0.0, 0.05, 0.45);
        let projector = ProjectorModel {
            name: "p".into(),
            position,
            rotation: Pose::looking_at(position, DVec3::new(0.0, 0.05, 0.0), DVec3::Y),
            fov_y: 16f64.to_radians(),
            resolution: (1024, 768),
            gamma: 2.2,
            black_level: 0.002,
            power: 1.0,
            intensity: crate::devices::projector::Intensity::Constant,
            uniformity: 1.0,
            lens_shift: (0.0, 0.0),
        };
        let gain = projector.gains(&patches, None);
        let blend = Blend::new(
            std::slice::from_ref(&projector),
            vec![gain.clone()],
            &patches,
        );
        let mut leds = led::honeycomb(&patches, 0, 0.0115, 6, 10, (0.0, 0.0), 0.01);
        leds.extend(led::honeycomb(&patches, 1, 0.0115, 6, 10, (0.0, 0.0), 0.01));
        let weights = led::influence(
            &patches,
            &LedArray {
                leds,
                spread: LedSpread::Gaussian { sigma: 0.006 },
                peak: 1.0,
            },
        );
        let material = PhcMaterial {
            r_max: [0.8; 3],
            r_min: [0.4; 3],
            sensitivity: 4.0,
            recovery_rate: 0.05,
        };
        let white = 0.8 * median_positive(&gain);
        // Black left wall, white right wall, a gradient in green.
        let target = RgbField::from_fn(patches.len(), |c, x| {
            let right = patches.surface_of[x] == 1;
            let base = if right { white } else { 0.0 };
            if c == 1 {
                base * (0.5 + 0.5 * f64::from(patches.grid[x].1) / 10.0)
            } else {
                base
            }
        });
        Setup {
            ff,
            blend,
            gain,
            material,
            weights,
            target,
        }
    }

    fn problem(s: &Setup) -> Problem<'_> {
        Problem {
            transport: &s.ff,
            blend: &s.blend,
            material: &s.material,
            led_weights: &s.weights,
            target: &s.target,
            white: 0.8 * median_positive(&s.gain),
            solver: SolverOptions {
                tolerance: 1e-12,
                max_iterations: 2000,
            },
            detail: None,
        }
    }

    /// A step too small to move any reflectance would leave the MSE where it is, which
    /// the paper's test reads as converged: it is refused instead; a small step that does
    /// move runs.
    #[test]
    fn a_step_that_moves_no_reflectance_is_refused_not_called_converged() {
        use crate::optimisation::proposed::{ProposedOptions, proposed};
        let s = setup();
        let p = problem(&s);
        let run = |phi| {
            let options = ProposedOptions {
                phi,
                ..ProposedOptions::default()
            };
            proposed(&p, &options, &Progress::new())
        };
        match run(1e-300) {
            Err(MethodError::InvalidOption(invalid)) => assert_eq!(invalid.option, "phi"),
            other => panic!("phi 1e-300: {:?}", other.map(|s| s.converged)),
        }
        assert!(run(1e-3).is_ok());
        // Just above what moves nothing: every step barely moves, which is not converging
        // (the paper's epsilon compared per unit of step).
        let crawling = run(1e-10).unwrap();
        assert!(
            !crawling.converged,
            "phi 1e-10 after {} iterations",
            crawling.iterations
        );
        assert!(run(1.0).unwrap().converged, "the paper's step");
    }

    #[test]
    fn a_method_stopped_at_its_cap_says_it_did_not_converge() {
        use crate::optimisation::proposed::{ProposedOptions, proposed};
        let s = setup();
        let p = problem(&s);
        let none = Progress::new();
        let converged = |options: ProposedOptions| proposed(&p, &options, &none).unwrap().converged;
        assert!(
            converged(ProposedOptions::default()),
            "the paper's epsilon of 1.0"
        );
        let capped = ProposedOptions {
            max_iterations: 2,
            epsilon: 0.0,
            ..ProposedOptions::default()
        };
        assert!(!converged(capped));
        let start = proposed(&p, &ProposedOptions::default(), &none).unwrap();
        let joint = |max_iterations| {
            let options = JointOptions {
                max_iterations,
                ..JointOptions::default()
            };
            refine(&p, &start, &options, &none).unwrap().converged
        };
        assert!(!joint(1), "one step, still falling");
        assert!(joint(10_000), "stopped by its tolerance");
    }

    /// `point` with LED values `v`, the light of every patch that follows the coating
    /// moved to keep its emission `at.emission`, the rest as it was.
    fn at_the_same_emission(p: &Problem, point: &Point, at: &Evaluated, v: Vec<f64>) -> Point {
        let (_, r) = led_fit::display(p.material, p.led_weights, &v);
        let q = point.q.map(|c, x, q| {
            if follows_coating(point, c, x) {
                p.blend.fraction_for(x, at.emission[c][x] / r[c][x])
            } else {
                q
            }
        });
        Point { q, v }
    }

    #[test]
    fn adjoint_gradient_matches_finite_differences() {
        let s = setup();
        let detail = sub_patch_detail(&s);
        adjoint_gradient_matches_finite_differences_of(&s, &problem(&s));
        adjoint_gradient_matches_finite_differences_of(
            &s,
            &Problem {
                detail: Some(&detail),
                ..problem(&s)
            },
        );
    }

    /// Sub-patch detail of up to 0.8 of the target's white above and below, different on
    /// every patch: most patches' light leaves too little headroom for some of it.
    fn sub_patch_detail(s: &Setup) -> SubPatchDetail {
        let white = 0.8 * median_positive(&s.gain);
        let n = s.gain.len();
        let pixels = (0..n).flat_map(|x| {
            (0..6).map(move |k| {
                let d = |c: usize| {
                    let phase = ((x * 11 + k * 7 + c * 3) % 19) as f64 / 19.0;
                    1.6 * white * (phase - 0.5)
                };
                // Part of the way towards the next patch, as a pixel off its patch's centre.
                let w = k as f64 / 12.0;
                let taps = [(x, 1.0 - w), ((x + 1) % n, w), (x, 0.0), (x, 0.0)];
                (x, taps, [d(0), d(1), d(2)])
            })
        });
        SubPatchDetail::new(n, pixels)
    }

    fn adjoint_gradient_matches_finite_differences_of(s: &Setup, p: &Problem) {
        let n = s.gain.len();
        let k = s.weights.leds();
        // Most light inside its bounds, some at full white and some at black.
        let point = Point {
            q: RgbField::from_fn(n, |c, x| match (x * 7 + c) % 13 {
                0 => 1.0,
                1 => 0.0,
                i => 0.2 + 0.6 * i as f64 / 13.0,
            }),
            v: (0..k)
                .map(|i| 0.1 + 0.8 * ((i * 5) % 13) as f64 / 13.0)
                .collect(),
        };
        let objective = |point: &Point| evaluate(p, point, None).unwrap().objective;
        let at = evaluate(p, &point, None).unwrap();
        if p.detail.is_some() {
            let patches_alone = super::objective(
                &p.for_objective(Objective::Patches),
                &at.reflectance,
                &at.emission,
                &at.radiosity,
            );
            assert!(
                at.objective > 1.05 * patches_alone,
                "the detail weighs: {} vs {patches_alone}",
                at.objective
            );
        }
        let g = gradient(p, &point, &at, true).unwrap();
        let close = |analytic: f64, numeric: f64| {
            (numeric - analytic).abs() <= 1e-4 * numeric.abs().max(1e-12 * at.objective)
        };
        let h = 1e-6;
        // Emission where the light follows the coating: the light moved by `h / (r span)`.
        for (c, x) in [(0, 3), (1, 40), (2, 150), (1, 90)] {
            assert!(follows_coating(&point, c, x));
            let dq = h / (at.reflectance[c][x] * p.blend.span(x));
            let (mut plus, mut minus) = (point.clone(), point.clone());
            plus.q[c][x] += dq;
            minus.q[c][x] -= dq;
            let numeric = (objective(&plus) - objective(&minus)) / (2.0 * h);
            let analytic = g.emission[c][x];
            assert!(
                close(analytic, numeric),
                "dE[{c}][{x}]: {analytic} vs {numeric}"
            );
            assert_eq!(g.light[c][x], 0.0);
        }
        // Light at a bound: one-sided, into the box.
        for (c, x) in [(0, 0), (0, 2)] {
            let bound = point.q[c][x];
            assert!(bound == 0.0 || bound == 1.0, "q[{c}][{x}] = {bound}");
            let inward = if bound == 0.0 { h } else { -h };
            let mut moved = point.clone();
            moved.q[c][x] += inward;
            let numeric = (objective(&moved) - at.objective) / inward;
            let analytic = g.light[c][x];
            assert!(
                (numeric - analytic).abs() <= 1e-3 * numeric.abs().max(1e-12 * at.objective),
                "dq[{c}][{x}]: {analytic} vs {numeric}"
            );
            assert_eq!(g.emission[c][x], 0.0);
        }
        // LED values at the same emission wherever the light follows the coating.
        for i in [0, 17, 60, 119] {
            let shifted = |by: f64| {
                let mut v = point.v.clone();
                v[i] += by;
                at_the_same_emission(p, &point, &at, v)
            };
            let numeric = (objective(&shifted(h)) - objective(&shifted(-h))) / (2.0 * h);
            assert!(
                close(g.leds[i], numeric),
                "dv[{i}]: {} vs {numeric}",
                g.leds[i]
            );
        }
    }

    #[test]
    fn a_frames_reflectance_gradient_matches_finite_differences() {
        use crate::optimisation::frame::{
            FrameCompensation, compensate_frame, reflectance_sensitivity,
        };
        let s = setup();
        let p = problem(&s);
        let n = s.gain.len();
        let (leds, uv) = p.leds_off();
        // A screen part way between r_max and r_min, different on every patch.
        let r = RgbField::from_fn(n, |c, x| 0.45 + 0.3 * ((x * 13 + c * 5) % 17) as f64 / 17.0);
        for compensation in [
            FrameCompensation::Projection,
            FrameCompensation::LeastSquares(JointOptions {
                max_iterations: 400,
                relative_tolerance: 1e-12,
                ..JointOptions::projection_qp()
            }),
        ] {
            let mse = |r: &RgbField| {
                compensate_frame(&p, r, &leds, &uv, &compensation, None)
                    .unwrap()
                    .mse
            };
            let at = compensate_frame(&p, &r, &leds, &uv, &compensation, None).unwrap();
            let (gradient, _) = reflectance_sensitivity(&p, &at, &compensation).unwrap();
            // A block of patches moved together: the sum of their gradients.
            let block: Vec<usize> = (0..n).filter(|x| x % 7 == 3).collect();
            let h = 1e-4;
            let moved = |sign: f64| {
                let mut r2 = r.clone();
                for &x in &block {
                    for c in 0..3 {
                        r2[c][x] += sign * h;
                    }
                }
                mse(&r2)
            };
            let numeric = (moved(1.0) - moved(-1.0)) / (2.0 * h);
            let analytic: f64 = block
                .iter()
                .map(|&x| (0..3).map(|c| gradient[c][x]).sum::<f64>())
                .sum();
            assert!(
                (numeric - analytic).abs() <= 0.05 * numeric.abs().max(1e-3),
                "{compensation:?}: {analytic} vs {numeric}"
            );
        }
    }

    #[test]
    fn projection_qp_beats_clipped_reverse_radiosity_with_the_leds_off() {
        let s = setup();
        let p = problem(&s);
        let projection = solve(
            &p,
            &Method::defaults(MethodKind::Projection),
            &Progress::new(),
        )
        .unwrap();
        let qp = solve(
            &p,
            &Method::defaults(MethodKind::ProjectionQp),
            &Progress::new(),
        )
        .unwrap();
        assert_eq!(qp.method.name(), "projection-qp");
        assert!(qp.led_values.iter().all(|&v| v == 0.0), "the LEDs stay off");
        assert!(
            qp.mse < projection.mse,
            "qp {} vs projection {}",
            qp.mse,
            projection.mse
        );
    }

    #[test]
    fn the_image_objective_leaves_the_detail_more_headroom() {
        let s = setup();
        let detail = sub_patch_detail(&s);
        let p = Problem {
            detail: Some(&detail),
            ..problem(&s)
        };
        let run = |objective| {
            let options = JointOptions {
                objective,
                ..JointOptions::default()
            };
            solve(&p, &Method::Joint(options), &Progress::new()).unwrap()
        };
        let (patches, image) = (run(Objective::Patches), run(Objective::Image));
        assert_eq!(
            (patches.objective, image.objective),
            (Objective::Patches, Objective::Image)
        );
        let with_detail = |s: &Solution| objective(&p, &s.reflectance, &s.emission, &s.radiosity);
        let clipped = |s: &Solution| {
            with_detail(s)
                - objective(
                    &p.for_objective(Objective::Patches),
                    &s.reflectance,
                    &s.emission,
                    &s.radiosity,
                )
        };
        assert!(
            with_detail(&image) < with_detail(&patches),
            "{} vs {}",
            with_detail(&image),
            with_detail(&patches)
        );
        assert!(
            clipped(&image) < 0.9 * clipped(&patches),
            "clipped detail {} vs {}",
            clipped(&image),
            clipped(&patches)
        );
        // The per-patch error is what `patches` minimises.
        assert!(patches.mse <= image.mse, "{} vs {}", patches.mse, image.mse);
    }

    #[test]
    fn joint_improves_on_proposed() {
        let s = setup();
        let p = problem(&s);
        let proposed = solve(
            &p,
            &Method::defaults(MethodKind::Proposed),
            &Progress::new(),
        )
        .unwrap();
        let joint = solve(&p, &Method::defaults(MethodKind::Joint), &Progress::new()).unwrap();
        assert_eq!(joint.method.name(), "joint");
        // The default asks for the image objective; with no detail it minimised the
        // per-patch error, and says so.
        assert_eq!(
            (
                Method::defaults(MethodKind::Joint).objective(),
                joint.objective
            ),
            (Objective::Image, Objective::Patches)
        );
        assert!(
            joint.mse < proposed.mse,
            "joint {} vs proposed {}",
            joint.mse,
            proposed.mse
        );
        assert!(joint.led_values.iter().all(|v| (0.0..=1.0).contains(v)));
        assert!(
            joint.projector_inputs[0]
                .values()
                .all(|p| (0.0..=1.0).contains(&p))
        );
    }
}
