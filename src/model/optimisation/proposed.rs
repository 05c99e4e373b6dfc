//! `proposed` (paper Sec. 3.3): from `r = r_max`, repeat: projector input from reverse
//! radiosity for the current `r` -> forward solve -> error `e = B - B~` ->
//! `r~ = r - phi (r / B) e` (Eq. 15) or `r~ = r - phi e / s` (Eq. 16) -> the LED drive
//! values that display `r~` best -> their reflectance is the next `r`. Stops after `M`
//! iterations or when the MSE changes by less than `epsilon`; the best iterate is kept.
//! "Best" for the LEDs is, by default, weighted by the radiosity error each reflectance
//! error implies ([`LedWeighting`]); the paper's unweighted fit is an option.

use serde::Serialize;
use std::time::Instant;

use super::led_fit::{self, LedFitOptions};
use super::problem::{
    Candidate, Evaluation, InvalidOption, MethodError, MethodKind, Problem, Record, Solution,
    evaluate, ms,
};
use crate::field::RgbField;
use crate::progress::Progress;

/// The reflectance update of the proposed method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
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
    /// Stop when the MSE (0–255 scale) changes by less than this (the paper's 1.0), times
    /// `phi` where `phi` is below 1 (a smaller step changes the MSE less).
    pub epsilon: f64,
    /// Also stop when it changes by less than this fraction of itself (times `phi` below
    /// 1).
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

impl ProposedOptions {
    /// Refuses settings the iteration cannot run with: a step that is not a positive
    /// number, a tolerance that is not a non-negative one. (A NaN would never compare as
    /// converged, and never equal to itself.)
    pub fn validate(&self) -> Result<(), InvalidOption> {
        let check = |option, value: f64, ok: bool, expected| {
            if ok {
                Ok(())
            } else {
                Err(InvalidOption {
                    option,
                    value,
                    expected,
                })
            }
        };
        check(
            "phi",
            self.phi,
            self.phi.is_finite() && self.phi > 0.0,
            "a positive finite number",
        )?;
        check(
            "epsilon",
            self.epsilon,
            self.epsilon.is_finite() && self.epsilon >= 0.0,
            "a non-negative finite number",
        )?;
        if let Some(tolerance) = self.relative_tolerance {
            check(
                "relative-tolerance",
                tolerance,
                tolerance.is_finite() && tolerance >= 0.0,
                "a non-negative finite number",
            )?;
        }
        Ok(())
    }
}

/// Runs the proposed method.
pub fn proposed(
    problem: &Problem,
    options: &ProposedOptions,
    progress: &Progress,
) -> Result<Solution, MethodError> {
    options.validate()?;
    progress.start(options.max_iterations + 1);
    let mut record = Record::start();
    let (mut values, _) = problem.leds_off();
    let mut reflectance = problem.uniform_reflectance();
    let mut current = evaluate(problem, &reflectance, None, None, &mut record.timings)?;
    record.push(&current, record.started);
    progress.advance(1);
    let mut best = (0usize, current.mse);
    let mut kept: Option<Candidate> = None;
    let fitter_start = Instant::now();
    let fitter = led_fit::LedFitter::new(problem.led_weights);
    record.timings.led_fit += ms(fitter_start);
    let mut converged = false;
    for iteration in 1..=options.max_iterations {
        if progress.is_cancelled() {
            return Err(MethodError::Cancelled);
        }
        let iteration_start = Instant::now();
        let wanted = wanted_reflectance(problem, options, &reflectance, &current.radiosity);
        if iteration == 1 && wanted == reflectance {
            refuse_a_step_that_moves_nothing(problem, options, &reflectance, &current)?;
        }
        let fit_start = Instant::now();
        let importance = led_importance(problem, options.weighting, &reflectance, &current);
        let fit = fitter.fit(
            problem.material,
            &wanted,
            importance.as_ref(),
            Some(&values),
            &options.led_fit,
        );
        record.timings.led_fit += ms(fit_start);
        values = fit.values;
        reflectance = fit.reflectance;
        let previous_mse = current.mse;
        let evaluation = evaluate(
            problem,
            &reflectance,
            None,
            Some(&current.radiosity),
            &mut record.timings,
        )?;
        record.push(&evaluation, iteration_start);
        progress.advance(1);
        let change = (evaluation.mse - previous_mse).abs();
        let improved = evaluation.mse < best.1;
        if improved {
            best = (iteration, evaluation.mse);
            kept = Some(Candidate {
                evaluation: evaluation.clone(),
                reflectance: reflectance.clone(),
                led_values: values.clone(),
                uv: fit.illuminance,
            });
        }
        // The paper's test, per unit of step: a step of phi < 1 changes the MSE about phi
        // times as much, and compared with the paper's epsilon as it is, a small step
        // would read as converged after one iteration of barely moving.
        let per_step = options.phi.min(1.0);
        converged = change < options.epsilon * per_step
            || options
                .relative_tolerance
                .is_some_and(|tol| change < tol * per_step * previous_mse);
        current = evaluation;
        if converged {
            break;
        }
    }
    let kept = match kept {
        Some(candidate) => candidate,
        // No iteration beat uniform r_max: keep that (the projection-only result).
        None => {
            let reflectance = problem.uniform_reflectance();
            let evaluation = evaluate(problem, &reflectance, None, None, &mut record.timings)?;
            let (led_values, uv) = problem.leds_off();
            Candidate {
                evaluation,
                reflectance,
                led_values,
                uv,
            }
        }
    };
    Ok(record.finish(problem, MethodKind::Proposed, kept, (best.0, converged)))
}

/// The reflectance the update rule asks for, clamped to what the coating can show.
fn wanted_reflectance(
    problem: &Problem,
    options: &ProposedOptions,
    reflectance: &RgbField,
    radiosity: &RgbField,
) -> RgbField {
    let material = problem.material;
    RgbField::from_fn(problem.n(), |c, x| {
        let (r, b, t) = (reflectance[c][x], radiosity[c][x], problem.target[c][x]);
        let e = b - t;
        let next = match options.rule {
            UpdateRule::Eq15 if b > 0.0 => r - options.phi * (r / b) * e,
            UpdateRule::Eq15 => r,
            UpdateRule::Eq16 => r - options.phi * e / problem.white,
        };
        next.clamp(material.r_min[c], material.r_max[c])
    })
}

/// Refuses a step `phi` too small to move any patch's reflectance in floating point when
/// a step of 1 would: the MSE would not change, and the paper's test would read that as
/// converged. (Where a step of 1 moves nothing either, uniform `r_max` is the fixed point.)
fn refuse_a_step_that_moves_nothing(
    problem: &Problem,
    options: &ProposedOptions,
    reflectance: &RgbField,
    current: &Evaluation,
) -> Result<(), InvalidOption> {
    let unit = ProposedOptions {
        phi: 1.0,
        ..*options
    };
    if wanted_reflectance(problem, &unit, reflectance, &current.radiosity) == *reflectance {
        return Ok(());
    }
    Err(InvalidOption {
        option: "phi",
        value: options.phi,
        expected: "large enough to move a patch's reflectance (its first step moves none, where a step of 1 would)",
    })
}

/// The LED fit's weight per patch and channel ([`LedWeighting`]).
fn led_importance(
    problem: &Problem,
    weighting: LedWeighting,
    reflectance: &RgbField,
    current: &Evaluation,
) -> Option<RgbField> {
    match weighting {
        LedWeighting::Uniform => None,
        LedWeighting::Radiosity => Some(RgbField::from_fn(problem.n(), |c, x| {
            (current.radiosity[c][x] / (reflectance[c][x] * problem.white)).powi(2)
        })),
    }
}
