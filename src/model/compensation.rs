//! The compensation methods the paper compares (Sec. 3–4), on one common problem.
//!
//! * `direct`: the target is sent as it is (linearised for a patch of median gain), no UV:
//!   right in the middle of the screen, wrong where patches are oblique or inter-reflect.
//! * `projection`: reverse radiosity with `r = r_max`, the projector input clipped to
//!   [0, 1] (the paper's baseline).
//! * `proposed` (Sec. 3.3): from `r = r_max`, repeat: projector input from reverse
//!   radiosity for the current `r` -> forward solve -> error `e = B - B~` ->
//!   `r~ = r - phi (r / B) e` (Eq. 15) or `r~ = r - phi e / s` (Eq. 16) -> the LED drive
//!   values that display `r~` best -> their reflectance is the next `r`. Stops after `M`
//!   iterations or when the MSE changes by less than `epsilon`; the best iterate is kept.
//!   "Best" for the LEDs is, by default, weighted by the radiosity error each reflectance
//!   error implies ([`LedWeighting`]); the paper's unweighted fit is an option.

use std::time::Instant;

use serde::Serialize;

use crate::Rgb;
use crate::form_factor::FormFactors;
use crate::led_fit::{self, LedFitOptions};
use crate::metrics::patch_mse;
use crate::phc::PhcMaterial;
use crate::progress::Progress;
use crate::projector::Projector;
use crate::radiosity::{self, SolveError, SolveReport, SolverOptions};

/// The reflectance update of the proposed method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum UpdateRule {
    /// Paper Eq. 15: `r <- r - phi (r / B) e` (multiplicative; phi = 1 aims at B = B~).
    Eq15,
    /// Paper Eq. 16: `r <- r - phi e`, with `e` in units of the white scale.
    Eq16,
}

/// How the LED projection weighs each patch's reflectance error.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum LedWeighting {
    /// Plain least squares in reflectance (the paper's statement of the projection).
    Uniform,
    /// Each error weighted by `(B / r)^2`: the radiosity error it implies, by the same
    /// linearisation `dB = (B / r) dr` that Eq. 15 uses. Keeps the LEDs from darkening
    /// bright patches (which would then need more light than the projector has) for the
    /// sake of dark ones.
    Radiosity,
}

/// Settings of the proposed method.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProposedOptions {
    /// Update rule.
    pub rule: UpdateRule,
    /// Step size `phi`.
    pub phi: f64,
    /// Iteration limit `M`.
    pub max_iterations: usize,
    /// Stop when the MSE (0–255 scale) changes by less than this (the paper's 1.0).
    pub epsilon: f64,
    /// Also stop when it changes by less than this fraction of itself.
    pub relative_tolerance: Option<f64>,
    /// The LED fit run every iteration.
    pub led_fit: LedFitOptions,
    /// Weights of the LED fit.
    pub weighting: LedWeighting,
}

impl Default for ProposedOptions {
    fn default() -> Self {
        Self {
            rule: UpdateRule::Eq15,
            phi: 1.0,
            max_iterations: 30,
            epsilon: 1.0,
            relative_tolerance: None,
            led_fit: LedFitOptions::default(),
            weighting: LedWeighting::Radiosity,
        }
    }
}

/// A compensation method.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// Project the target as it is.
    Direct,
    /// Reverse radiosity with uniform `r_max`, clipped.
    Projection,
    /// The paper's joint iteration.
    Proposed(ProposedOptions),
    /// Ours: `proposed`, then projector input and LEDs optimised together by adjoint
    /// gradients ([`crate::joint`]).
    Joint(crate::joint::JointOptions),
    /// Sheng et al.'s baseline: the projector input as the bound-constrained least-squares
    /// solution (no negative light, none above full) with uniform `r_max`, refined from
    /// `projection` by the same gradient machinery with the LEDs off.
    ProjectionQp(crate::joint::JointOptions),
}

impl Method {
    /// The names accepted by [`Method::from_name`].
    pub const NAMES: [&'static str; 5] =
        ["direct", "projection", "projection-qp", "proposed", "joint"];

    /// The method's name.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Direct => "direct",
            Method::Projection => "projection",
            Method::Proposed(_) => "proposed",
            Method::Joint(_) => "joint",
            Method::ProjectionQp(_) => "projection-qp",
        }
    }

    /// Parses a method name (default options for `proposed`).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "direct" => Some(Method::Direct),
            "projection" => Some(Method::Projection),
            "proposed" => Some(Method::Proposed(ProposedOptions::default())),
            "joint" => Some(Method::Joint(crate::joint::JointOptions::default())),
            "projection-qp" => Some(Method::ProjectionQp(
                crate::joint::JointOptions::projection_qp(),
            )),
            _ => None,
        }
    }
}

/// Everything a method needs.
#[derive(Clone, Copy, Debug)]
pub struct Problem<'a> {
    /// Form factors.
    pub form_factors: &'a FormFactors,
    /// The projector's response curve (gamma, black level); gains come from `gain`.
    pub projector: &'a Projector,
    /// `G_x` per patch.
    pub gain: &'a [f64],
    /// The photochromic coating.
    pub material: &'a PhcMaterial,
    /// `w_kx`, K x N row-major.
    pub led_weights: &'a [f32],
    /// Target radiosity `B~` per patch.
    pub target: &'a Rgb,
    /// White scale `s`: the radiosity of target white (MSE is on `255 / s`).
    pub white: f64,
    /// Forward-solver settings.
    pub solver: SolverOptions,
}

/// Milliseconds spent, for reports.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Timings {
    /// Whole method.
    pub total: f64,
    /// Each iteration of `proposed` (one for the other methods).
    pub per_iteration: Vec<f64>,
    /// All forward solves.
    pub forward: f64,
    /// All reverse steps.
    pub reverse: f64,
    /// All LED fits.
    pub led_fit: f64,
}

/// What a method produced.
#[derive(Clone, Debug)]
pub struct Solution {
    /// The method's name.
    pub method: &'static str,
    /// Reflectance per patch.
    pub reflectance: Rgb,
    /// LED drive values in [0, 1].
    pub led_values: Vec<f64>,
    /// UV illuminance per patch.
    pub uv: Vec<f64>,
    /// Projector input per patch in [0, 1].
    pub projector_input: Rgb,
    /// Emission `E = r I(p)` (the directly reflected projector light).
    pub emission: Rgb,
    /// Radiosity `B` (what the viewer sees).
    pub radiosity: Rgb,
    /// Per-patch MSE on the 0–255 scale.
    pub mse: f64,
    /// MSE after every iteration (entry 0: uniform `r_max`, i.e. projection only).
    pub mse_history: Vec<f64>,
    /// Iterations run.
    pub iterations: usize,
    /// Which iteration the kept solution comes from.
    pub best_iteration: usize,
    /// Reports of the forward solve of every iteration.
    pub solver_reports: Vec<SolveReport>,
    /// Time spent.
    pub timings_ms: Timings,
}

/// Why a method failed.
#[derive(Debug, thiserror::Error)]
pub enum MethodError {
    /// A forward solve failed.
    #[error(transparent)]
    Solve(#[from] SolveError),
    /// The user cancelled.
    #[error("cancelled")]
    Cancelled,
    /// The joint optimiser's adjoint needs form factors known to be reciprocal.
    #[error("the joint method needs reciprocal form factors (computed, not read from a file)")]
    NotReciprocal,
}

impl Problem<'_> {
    fn n(&self) -> usize {
        self.gain.len()
    }

    /// Emission `E = r I(p)`.
    pub fn emission(&self, reflectance: &Rgb, input: &Rgb) -> Rgb {
        std::array::from_fn(|c| {
            (0..self.n())
                .map(|x| reflectance[c][x] * self.projector.irradiance(self.gain[x], input[c][x]))
                .collect()
        })
    }

    /// The clipped projector input that comes closest to emitting `wanted`.
    pub fn input_for(&self, reflectance: &Rgb, wanted: &Rgb) -> Rgb {
        std::array::from_fn(|c| {
            (0..self.n())
                .map(|x| {
                    self.projector
                        .input_for(self.gain[x], wanted[c][x] / reflectance[c][x])
                })
                .collect()
        })
    }

    /// Median gain of the lit patches: the patch the direct method is right for.
    pub fn median_gain(&self) -> f64 {
        median_positive(self.gain)
    }

    fn uniform_reflectance(&self) -> Rgb {
        std::array::from_fn(|c| vec![self.material.r_max[c]; self.n()])
    }
}

/// Median of the positive entries (0 if none).
pub fn median_positive(values: &[f64]) -> f64 {
    let mut lit: Vec<f64> = values.iter().copied().filter(|&g| g > 0.0).collect();
    if lit.is_empty() {
        return 0.0;
    }
    lit.sort_by(f64::total_cmp);
    lit[lit.len() / 2]
}

/// One evaluation of a reflectance: inputs by reverse radiosity (or given), forward solve.
struct Evaluation {
    input: Rgb,
    emission: Rgb,
    radiosity: Rgb,
    report: SolveReport,
    mse: f64,
}

fn evaluate(
    problem: &Problem,
    reflectance: &Rgb,
    input: Option<Rgb>,
    warm: Option<&Rgb>,
    timings: &mut Timings,
) -> Result<Evaluation, MethodError> {
    let input = match input {
        Some(p) => p,
        None => {
            let start = Instant::now();
            let wanted = radiosity::reverse(problem.form_factors, reflectance, problem.target)?;
            timings.reverse += ms(start);
            problem.input_for(reflectance, &wanted)
        }
    };
    let emission = problem.emission(reflectance, &input);
    let start = Instant::now();
    let (radiosity, report) = radiosity::forward(
        problem.form_factors,
        reflectance,
        &emission,
        warm,
        &problem.solver,
    )?;
    timings.forward += ms(start);
    let mse = patch_mse(&radiosity, problem.target, problem.white);
    Ok(Evaluation {
        input,
        emission,
        radiosity,
        report,
        mse,
    })
}

fn ms(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}

/// Runs `method` on `problem`. `progress` counts iterations and can cancel.
pub fn solve(
    problem: &Problem,
    method: &Method,
    progress: &Progress,
) -> Result<Solution, MethodError> {
    let start = Instant::now();
    let n = problem.n();
    let k = problem.led_weights.len().checked_div(n).unwrap_or(0);
    let r_max = problem.uniform_reflectance();
    let timings = Timings::default();
    let finish = |e: Evaluation,
                  reflectance: Rgb,
                  led_values: Vec<f64>,
                  uv: Vec<f64>,
                  history: Vec<f64>,
                  reports: Vec<SolveReport>,
                  best: usize,
                  mut timings: Timings| {
        timings.total = ms(start);
        Solution {
            method: method.name(),
            reflectance,
            led_values,
            uv,
            projector_input: e.input,
            emission: e.emission,
            radiosity: e.radiosity,
            mse: e.mse,
            iterations: history.len().saturating_sub(1),
            mse_history: history,
            best_iteration: best,
            solver_reports: reports,
            timings_ms: timings,
        }
    };
    // One evaluation at uniform r_max, with the given input or reverse radiosity's.
    let single = |input: Option<Rgb>, mut timings: Timings| {
        let e = evaluate(problem, &r_max, input, None, &mut timings)?;
        timings.per_iteration.push(ms(start));
        progress.advance(1);
        let (history, reports) = (vec![e.mse], vec![e.report.clone()]);
        Ok(finish(
            e,
            r_max.clone(),
            vec![0.0; k],
            vec![0.0; n],
            history,
            reports,
            0,
            timings,
        ))
    };
    match method {
        Method::Direct => {
            progress.start(1);
            let reference = problem.median_gain();
            let input: Rgb = std::array::from_fn(|c| {
                problem.target[c]
                    .iter()
                    .map(|&t| {
                        problem
                            .projector
                            .input_for(reference, t / problem.material.r_max[c])
                    })
                    .collect()
            });
            single(Some(input), timings)
        }
        Method::Projection => {
            progress.start(1);
            single(None, timings)
        }
        Method::Joint(options) => {
            let start = solve(
                problem,
                &Method::Proposed(ProposedOptions::default()),
                progress,
            )?;
            crate::joint::refine(problem, &start, options, progress)
        }
        Method::ProjectionQp(options) => {
            let start = solve(problem, &Method::Projection, progress)?;
            let mut refined = crate::joint::refine(problem, &start, options, progress)?;
            refined.method = "projection-qp";
            Ok(refined)
        }
        Method::Proposed(options) => {
            proposed(problem, options, progress, start, timings, r_max, k, finish)
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn proposed(
    problem: &Problem,
    options: &ProposedOptions,
    progress: &Progress,
    start: Instant,
    mut timings: Timings,
    r_max: Rgb,
    k: usize,
    finish: impl Fn(
        Evaluation,
        Rgb,
        Vec<f64>,
        Vec<f64>,
        Vec<f64>,
        Vec<SolveReport>,
        usize,
        Timings,
    ) -> Solution,
) -> Result<Solution, MethodError> {
    let n = problem.n();
    progress.start(options.max_iterations + 1);
    let mut reflectance = r_max;
    let mut values = vec![0.0; k];
    let mut uv = vec![0.0; n];
    let mut current = evaluate(problem, &reflectance, None, None, &mut timings)?;
    timings.per_iteration.push(ms(start));
    progress.advance(1);
    let mut history = vec![current.mse];
    let mut reports = vec![current.report.clone()];
    let mut best = (0usize, current.mse);
    let mut kept: Option<(Evaluation, Rgb, Vec<f64>, Vec<f64>)> = None;
    for iteration in 1..=options.max_iterations {
        if progress.is_cancelled() {
            return Err(MethodError::Cancelled);
        }
        let iteration_start = Instant::now();
        let material = problem.material;
        let wanted: Rgb = std::array::from_fn(|c| {
            (0..n)
                .map(|x| {
                    let (r, b, t) = (
                        reflectance[c][x],
                        current.radiosity[c][x],
                        problem.target[c][x],
                    );
                    let e = b - t;
                    let next = match options.rule {
                        UpdateRule::Eq15 if b > 0.0 => r - options.phi * (r / b) * e,
                        UpdateRule::Eq15 => r,
                        UpdateRule::Eq16 => r - options.phi * e / problem.white,
                    };
                    next.clamp(material.r_min[c], material.r_max[c])
                })
                .collect()
        });
        let fit_start = Instant::now();
        let importance: Option<Rgb> = match options.weighting {
            LedWeighting::Uniform => None,
            LedWeighting::Radiosity => Some(std::array::from_fn(|c| {
                (0..n)
                    .map(|x| {
                        (current.radiosity[c][x] / (reflectance[c][x] * problem.white)).powi(2)
                    })
                    .collect()
            })),
        };
        let fit = led_fit::fit_weighted(
            material,
            problem.led_weights,
            &wanted,
            importance.as_ref(),
            Some(&values),
            &options.led_fit,
        );
        timings.led_fit += ms(fit_start);
        values = fit.values;
        uv = fit.illuminance;
        reflectance = fit.reflectance;
        let previous_mse = current.mse;
        let evaluation = evaluate(
            problem,
            &reflectance,
            None,
            Some(&current.radiosity),
            &mut timings,
        )?;
        timings.per_iteration.push(ms(iteration_start));
        progress.advance(1);
        history.push(evaluation.mse);
        reports.push(evaluation.report.clone());
        let change = (evaluation.mse - previous_mse).abs();
        let improved = evaluation.mse < best.1;
        if improved {
            best = (iteration, evaluation.mse);
        }
        let converged = change < options.epsilon
            || options
                .relative_tolerance
                .is_some_and(|tol| change < tol * previous_mse);
        if improved {
            kept = Some((
                Evaluation {
                    input: evaluation.input.clone(),
                    emission: evaluation.emission.clone(),
                    radiosity: evaluation.radiosity.clone(),
                    report: evaluation.report.clone(),
                    mse: evaluation.mse,
                },
                reflectance.clone(),
                values.clone(),
                uv.clone(),
            ));
        }
        current = evaluation;
        if converged {
            break;
        }
    }
    Ok(match kept {
        Some((e, r, v, l)) => finish(e, r, v, l, history, reports, best.0, timings),
        // No iteration beat uniform r_max: keep that (the projection-only result).
        None => {
            let e = evaluate(
                problem,
                &problem.uniform_reflectance(),
                None,
                None,
                &mut timings,
            )?;
            finish(
                e,
                problem.uniform_reflectance(),
                vec![0.0; k],
                vec![0.0; n],
                history,
                reports,
                0,
                timings,
            )
        }
    })
}
