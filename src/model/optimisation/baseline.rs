//! The paper's two reference methods, one evaluation each at uniform `r_max` (no UV):
//!
//! * `direct`: the target sent as it is, linearised for a patch of median gain: right in
//!   the middle of the screen, wrong where patches are oblique or inter-reflect;
//! * `projection`: reverse radiosity, the projector input clipped to [0, 1] (the paper's
//!   baseline).

use super::problem::{Candidate, MethodError, MethodKind, Problem, Record, Solution, evaluate};
use crate::field::RgbField;
use crate::progress::Progress;

/// The `direct` method.
pub fn direct(problem: &Problem, progress: &Progress) -> Result<Solution, MethodError> {
    let reference = problem.median_gain();
    let light = problem.target.map(|c, x, t| {
        problem
            .blend
            .fraction_for_reference(x, reference, t / problem.material.r_max[c])
    });
    single(problem, MethodKind::Direct, Some(light), progress)
}

/// The `projection` method.
pub fn projection(problem: &Problem, progress: &Progress) -> Result<Solution, MethodError> {
    single(problem, MethodKind::Projection, None, progress)
}

/// One evaluation at uniform `r_max`, with the given light or reverse radiosity's.
fn single(
    problem: &Problem,
    method: MethodKind,
    light: Option<RgbField>,
    progress: &Progress,
) -> Result<Solution, MethodError> {
    progress.start(1);
    let mut record = Record::start();
    let reflectance = problem.uniform_reflectance();
    let evaluation = evaluate(problem, &reflectance, light, None, &mut record.timings)?;
    record.push(&evaluation, record.started);
    progress.advance(1);
    let (led_values, uv) = problem.leds_off();
    let kept = Candidate {
        evaluation,
        reflectance,
        led_values,
        uv,
    };
    Ok(record.finish(problem, method, kept, (0, true)))
}
