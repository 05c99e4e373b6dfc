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

/// How a frame's MSE responds to the screen's reflectance near a solution, for planning
/// the reflectance of frames to come: see [`reflectance_model`].
#[derive(Clone, Debug, PartialEq)]
pub struct ReflectanceModel {
    /// `dMSE/dr` per patch and channel.
    pub gradient: RgbField,
    /// The Gauss–Newton curvature `d2 MSE / dr2` where the projector no longer
    /// compensates (non-negative).
    pub curvature: RgbField,
    /// Where, and how much more slowly, the error changes while it does.
    pub compensated: CompensatedRange,
}

/// Where a compensated frame's error changes slowly with the reflectance.
#[derive(Clone, Debug, PartialEq)]
pub struct CompensatedRange {
    /// Per patch and channel, the lowest reflectance at which the projector alone still
    /// gives the patch its light.
    pub low: RgbField,
    /// The highest such reflectance.
    pub high: RgbField,
    /// The Gauss–Newton curvature `d2 MSE / dr2` between them (non-negative): the
    /// compensation assumed the neighbours' light at their targets, so a patch keeps the
    /// part `r ((F B) - (F B~))` of the difference, and that alone grows with `r`.
    pub curvature: RgbField,
}

/// The operator products a frame's reflectance model reads, found once for all its parts:
/// `F B`, and `F B~` under `projection` compensation.
struct Products {
    fb: RgbField,
    ft: Option<RgbField>,
}

impl Products {
    fn of(problem: &Problem, solution: &Solution, compensation: &FrameCompensation) -> Self {
        Self {
            fb: problem.transport.product(&solution.radiosity),
            ft: match compensation {
                FrameCompensation::Projection => Some(problem.transport.product(problem.target)),
                FrameCompensation::LeastSquares(_) => None,
            },
        }
    }
}

/// The factor from squared irradiance error summed over patches and channels to the
/// per-patch MSE on the 0–255 scale.
fn to_mse(problem: &Problem) -> f64 {
    (255.0 / problem.white).powi(2) / (3 * problem.n()).max(1) as f64
}

/// The frame's [`ReflectanceModel`] near `solution`: [`reflectance_sensitivity`]'s
/// gradient and curvature, and the reflectances over which the projector alone keeps each
/// patch's light where `solution` has it (per patch and channel, the lowest and the highest
/// `r` for which the direct irradiance that `projection` compensation needs,
/// `B~ / r - (F B~)`, is one the projector can give) with how the error curves between
/// them. Outside that range the light clips, and the error grows with the full curvature.
/// A patch whose light is already clipped, and every patch under least-squares
/// compensation (whose light is shared among its neighbours), has the range of its own
/// reflectance alone.
pub fn reflectance_model(
    problem: &Problem,
    solution: &Solution,
    compensation: &FrameCompensation,
) -> Result<ReflectanceModel, MethodError> {
    let products = Products::of(problem, solution, compensation);
    let (gradient, curvature) = sensitivity(problem, solution, &products)?;
    Ok(ReflectanceModel {
        gradient,
        curvature,
        compensated: compensated_range(problem, solution, &products),
    })
}

fn compensated_range(
    problem: &Problem,
    solution: &Solution,
    products: &Products,
) -> CompensatedRange {
    let n = problem.n();
    let r = &solution.reflectance;
    let Some(ft) = &products.ft else {
        return CompensatedRange {
            low: r.clone(),
            high: r.clone(),
            curvature: RgbField::zeros(n),
        };
    };
    let fb = &products.fb;
    let bound = |c: usize, x: usize, q: f64| {
        let light = problem.blend.irradiance(x, q) + ft[c][x];
        if light > 0.0 {
            problem.target[c][x] / light
        } else {
            f64::INFINITY
        }
    };
    let unclipped = |c: usize, x: usize| {
        let q = solution.light[c][x];
        q > 0.0 && q < 1.0
    };
    let range = |q: f64, pick: fn(f64, f64) -> f64| {
        RgbField::from_fn(n, |c, x| {
            if unclipped(c, x) {
                pick(bound(c, x, q), r[c][x])
            } else {
                r[c][x]
            }
        })
    };
    let to_mse = to_mse(problem);
    CompensatedRange {
        // Full light allows the darkest coating, the projector's black the brightest.
        low: range(1.0, f64::min),
        high: range(0.0, f64::max),
        curvature: RgbField::from_fn(n, |c, x| {
            let kept = fb[c][x] - ft[c][x];
            2.0 * to_mse * kept * kept
        }),
    }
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
    sensitivity(
        problem,
        solution,
        &Products::of(problem, solution, compensation),
    )
}

fn sensitivity(
    problem: &Problem,
    solution: &Solution,
    products: &Products,
) -> Result<(RgbField, RgbField), MethodError> {
    let n = problem.n();
    let r = &solution.reflectance;
    let b = &solution.radiosity;
    let residual = RgbField::from_fn(n, |c, x| 2.0 * (b[c][x] - problem.target[c][x]));
    let lambda = joint::adjoint(problem, r, &residual)?;
    let (fb, ft) = (&products.fb, &products.ft);
    let to_mse = to_mse(problem);
    let response = RgbField::from_fn(n, |c, x| {
        let q = solution.light[c][x];
        let de = match ft {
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
