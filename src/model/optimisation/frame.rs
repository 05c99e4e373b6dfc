//! One frame of a movie: the projector's light for the reflectance the screen actually has
//! (the coating lags behind the LEDs, so it is not the steady state any method assumed).

use super::joint::{self, JointOptions};
use super::problem::{Candidate, MethodError, MethodKind, Problem, Record, Solution, evaluate};
use crate::field::RgbField;

/// How a frame's projector light is found for a given reflectance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FrameCompensation {
    /// Reverse radiosity with that reflectance, clipped (one product and a clip: real time).
    Projection,
    /// The bound-constrained least squares of `projection-qp` from there.
    LeastSquares(JointOptions),
}

/// The projector light for frame target `problem.target` on a screen of reflectance
/// `reflectance`, which the LED drive `leds` (UV illuminance `uv`) is moving. `warm` starts
/// the forward solve (the previous frame's radiosity).
pub fn compensate_frame(
    problem: &Problem,
    reflectance: &RgbField,
    leds: &[f64],
    uv: &[f64],
    compensation: &FrameCompensation,
    warm: Option<&RgbField>,
) -> Result<Solution, MethodError> {
    let mut record = Record::start();
    let mut evaluation = evaluate(problem, reflectance, None, warm, &mut record.timings)?;
    record.push(&evaluation, record.started);
    let method = match compensation {
        FrameCompensation::Projection => MethodKind::Projection,
        FrameCompensation::LeastSquares(options) => {
            let refined = joint::refine_light(
                problem,
                reflectance,
                leds,
                &evaluation.light,
                Some(&evaluation.radiosity),
                options,
            )?;
            let mse = crate::imaging::metrics::patch_mse(
                &refined.radiosity,
                problem.target,
                problem.white,
            );
            if mse < evaluation.mse {
                evaluation.light = refined.light;
                evaluation.emission = refined.emission;
                evaluation.radiosity = refined.radiosity;
                evaluation.report = refined.report;
                evaluation.mse = mse;
                record.push(&evaluation, record.started);
            }
            MethodKind::ProjectionQp
        }
    };
    let kept = Candidate {
        evaluation,
        reflectance: reflectance.clone(),
        led_values: leds.to_vec(),
        uv: uv.to_vec(),
    };
    let best = record.mse_history.len() - 1;
    Ok(record.finish(problem, method, kept, (best, true)))
}

/// How a frame's per-patch MSE responds to the screen's reflectance near `solution` (a
/// frame compensated by `compensation`): the gradient `dMSE/dr` per patch and channel, and
/// a curvature, for planning the reflectance of frames to come.
///
/// With `E = r D`, `B = K(r)^-1 E` and `lambda = K^-T 2 (B - B~)` (one more forward solve),
/// `dJ/dr_x = lambda_x ((F B)_x + dE_x/dr_x)`. For `projection`, a patch whose light is not
/// clipped is compensated for its own reflectance (`E = B~ - r F B~`, so
/// `dE/dr = -(F B~)`); a clipped one keeps its light (`dE/dr = D`). For the least squares
/// the light is optimal for `r`, so by the envelope theorem `dE/dr = D` holds everywhere.
pub fn reflectance_sensitivity(
    problem: &Problem,
    solution: &Solution,
    compensation: &FrameCompensation,
) -> Result<(RgbField, RgbField), MethodError> {
    let n = problem.n();
    let r = &solution.reflectance;
    let b = &solution.radiosity;
    let residual = RgbField::from_fn(n, |c, x| 2.0 * (b[c][x] - problem.target[c][x]));
    let lambda = joint::adjoint(problem, r, &residual)?;
    let fb = problem.transport.product(b);
    let ft = match compensation {
        FrameCompensation::Projection => Some(problem.transport.product(problem.target)),
        FrameCompensation::LeastSquares(_) => None,
    };
    let to_mse = (255.0 / problem.white).powi(2) / (3 * n).max(1) as f64;
    let response = RgbField::from_fn(n, |c, x| {
        let q = solution.light[c][x];
        let de = match &ft {
            Some(ft) if q > 0.0 && q < 1.0 => -ft[c][x],
            _ => problem.blend.irradiance(x, q),
        };
        fb[c][x] + de
    });
    let gradient = RgbField::from_fn(n, |c, x| to_mse * lambda[c][x] * response[c][x]);
    // The curvature as if the projector kept its light: `dB/dr = F B + D = B / r`. Where it
    // does compensate, the error grows more slowly near `r` but without bound once the
    // light clips; this bound keeps a plan near the reflectances the model is true for.
    let curvature = RgbField::from_fn(n, |c, x| {
        let d = fb[c][x] + problem.blend.irradiance(x, solution.light[c][x]);
        2.0 * to_mse * d * d
    });
    Ok((gradient, curvature))
}
