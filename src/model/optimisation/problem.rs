//! What every method works on and what it gives back: the [`Problem`] (light transport,
//! projector, coating, LEDs, target), the [`Solution`], and the one evaluation all methods
//! share (projector input -> emission -> forward solve -> MSE).

use serde::Serialize;
use std::time::Instant;

use super::detail::SubPatchDetail;
use crate::devices::{Blend, LedWeights, PhcMaterial, SplitReport};
use crate::field::RgbField;
use crate::imaging::metrics::patch_mse;
use crate::transport::LightTransport;
use crate::transport::radiosity::{self, SolveError, SolveReport, SolverOptions};

/// Which compensation method a solution comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum MethodKind {
    /// Project the target as it is, no UV.
    Direct,
    /// Reverse radiosity with uniform `r_max`, clipped (the paper's baseline).
    Projection,
    /// Sheng et al.'s bound-constrained least-squares projector input, LEDs off.
    ProjectionQp,
    /// The paper's iteration over reflectance and projector input.
    Proposed,
    /// Ours: projector input and LEDs optimised together by adjoint gradients.
    Joint,
}

impl MethodKind {
    /// Every method, in the order the paper and the menus list them.
    pub const ALL: [MethodKind; 5] = [
        MethodKind::Direct,
        MethodKind::Projection,
        MethodKind::ProjectionQp,
        MethodKind::Proposed,
        MethodKind::Joint,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            MethodKind::Direct => "direct",
            MethodKind::Projection => "projection",
            MethodKind::ProjectionQp => "projection-qp",
            MethodKind::Proposed => "proposed",
            MethodKind::Joint => "joint",
        }
    }
}

impl std::fmt::Display for MethodKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a method minimises (the variants' docs are the command line's help; the detail is
/// [`detail`](super::detail)'s).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    /// The per-patch squared error, as the paper measures it (every method's but
    /// `joint`'s by default).
    #[default]
    Patches,
    /// The image's squared error within each patch (`joint`'s default; `projection-qp`
    /// offers it too): the per-patch error plus the target's detail finer than the patches
    /// that a patch's headroom to white and to black cannot carry. For a patch-level target
    /// it is the per-patch error.
    Image,
}

impl Objective {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Objective::Patches => "patches",
            Objective::Image => "image",
        }
    }
}

/// Everything a method needs.
#[derive(Clone, Copy, Debug)]
pub struct Problem<'a> {
    /// The form factors.
    pub transport: &'a dyn LightTransport,
    /// The projectors: each one's gains and response, and how a patch's light is split
    /// among them.
    pub blend: &'a Blend,
    /// The photochromic coating.
    pub material: &'a PhcMaterial,
    /// `w_kx`.
    pub led_weights: &'a LedWeights,
    /// Target radiosity `B~` per patch.
    pub target: &'a RgbField,
    /// White scale `s`: the radiosity of target white (MSE is on `255 / s`).
    pub white: f64,
    /// Forward-solver settings.
    pub solver: SolverOptions,
    /// The target's detail finer than the patches, where it is known (a target image, not
    /// a patch-level target): `joint` weighs what each patch's headroom cannot carry.
    pub detail: Option<&'a SubPatchDetail>,
}

impl Problem<'_> {
    /// Number of patches.
    pub fn n(&self) -> usize {
        self.blend.n()
    }

    /// This problem as `objective` sees it: with its sub-patch detail for
    /// [`Objective::Image`] (where it has any), without for [`Objective::Patches`].
    pub fn for_objective(&self, objective: Objective) -> Self {
        Self {
            detail: self.detail.filter(|_| objective == Objective::Image),
            ..*self
        }
    }

    /// What a method minimises on this problem: [`Objective::Image`] only where it has
    /// the detail, so that a solution is labelled with what was minimised, not asked for.
    pub fn objective(&self) -> Objective {
        if self.detail.is_some() {
            Objective::Image
        } else {
            Objective::Patches
        }
    }

    /// Emission `E = r D(q)` for the projectors' linear light fraction `q` (of the light
    /// above black, all projectors together).
    pub fn emission(&self, reflectance: &RgbField, light: &RgbField) -> RgbField {
        RgbField::from_fn(self.n(), |c, x| {
            reflectance[c][x] * self.blend.irradiance(x, light[c][x])
        })
    }

    /// The clipped linear light fraction that comes closest to emitting `wanted`.
    pub fn light_for(&self, reflectance: &RgbField, wanted: &RgbField) -> RgbField {
        RgbField::from_fn(self.n(), |c, x| {
            self.blend.fraction_for(x, wanted[c][x] / reflectance[c][x])
        })
    }

    /// Median full-white irradiance of the lit patches (all projectors): the patch the
    /// direct method is right for.
    pub fn median_gain(&self) -> f64 {
        median_positive(&self.blend.total_gain())
    }

    /// Reflectance `r_max` on every patch (no UV).
    pub fn uniform_reflectance(&self) -> RgbField {
        RgbField::filled(self.n(), self.material.r_max)
    }

    /// The LEDs all off.
    pub(crate) fn leds_off(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![0.0; self.led_weights.leds()], vec![0.0; self.n()])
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
    /// The method.
    pub method: MethodKind,
    /// What it minimised.
    pub objective: Objective,
    /// Reflectance per patch.
    pub reflectance: RgbField,
    /// LED drive values in [0, 1].
    pub led_values: Vec<f64>,
    /// UV illuminance per patch.
    pub uv: Vec<f64>,
    /// The projectors' linear light fraction per patch, all of them together, in [0, 1]:
    /// what the methods decide (`D = floor + span q`, see [`Blend`]).
    pub light: RgbField,
    /// Each projector's input per patch in [0, 1] (gamma-encoded), in scene order: the
    /// blend's split of `light`.
    pub projector_inputs: Vec<RgbField>,
    /// Each projector's linear light fraction per patch in [0, 1], in scene order: the
    /// blend's split of `light`, before the gamma of `projector_inputs`.
    pub projector_fractions: Vec<RgbField>,
    /// How the optimal split went (`None` under the feathered blend).
    pub split: Option<SplitReport>,
    /// Emission `E = r I(p)` (the directly reflected projector light).
    pub emission: RgbField,
    /// Radiosity `B` (what the viewer sees).
    pub radiosity: RgbField,
    /// Per-patch MSE on the 0–255 scale.
    pub mse: f64,
    /// MSE after every iteration (entry 0: uniform `r_max`, i.e. projection only).
    pub mse_history: Vec<f64>,
    /// Iterations run.
    pub iterations: usize,
    /// Which iteration the kept solution comes from.
    pub best_iteration: usize,
    /// Whether the method's iteration met its stopping test before its iteration cap
    /// (`true` for a method without one): `false` says the MSE was still changing when it
    /// stopped, and the kept iterate is the best of those it ran.
    pub converged: bool,
    /// Reports of the forward solve of every iteration.
    pub solver_reports: Vec<SolveReport>,
    /// Time spent.
    pub timings_ms: Timings,
}

/// A setting of a method that cannot work: refused before any work starts.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
// Debug, not Display: 1e308 reads `1e308`, not 309 digits.
#[error("{option} must be {expected}, got {value:?}")]
pub struct InvalidOption {
    /// The setting's name as the command line spells it (`phi`, `epsilon`, ...).
    pub option: &'static str,
    /// The value given.
    pub value: f64,
    /// What it must be.
    pub expected: &'static str,
}

/// Why a method failed.
#[derive(Debug, thiserror::Error)]
pub enum MethodError {
    /// A forward solve failed.
    #[error(transparent)]
    Solve(#[from] SolveError),
    /// A setting is out of range.
    #[error(transparent)]
    InvalidOption(#[from] InvalidOption),
    /// The user cancelled.
    #[error("cancelled")]
    Cancelled,
    /// The joint optimiser's adjoint needs form factors known to be reciprocal.
    #[error("the joint method needs reciprocal form factors (computed, not read from a file)")]
    NotReciprocal,
}

/// One evaluation of a reflectance: the light by reverse radiosity (or given), forward
/// solve.
#[derive(Clone)]
pub(crate) struct Evaluation {
    /// The projectors' linear light fraction.
    pub light: RgbField,
    pub emission: RgbField,
    pub radiosity: RgbField,
    pub report: SolveReport,
    pub mse: f64,
}

/// A reflectance the LEDs display, with the drive values and its evaluation: what a method
/// keeps as its answer.
pub(crate) struct Candidate {
    pub evaluation: Evaluation,
    pub reflectance: RgbField,
    pub led_values: Vec<f64>,
    pub uv: Vec<f64>,
}

/// What a run has recorded so far.
pub(crate) struct Record {
    pub started: Instant,
    pub mse_history: Vec<f64>,
    pub reports: Vec<SolveReport>,
    pub timings: Timings,
}

impl Record {
    pub fn start() -> Self {
        Self {
            started: Instant::now(),
            mse_history: Vec::new(),
            reports: Vec::new(),
            timings: Timings::default(),
        }
    }

    /// Logs an evaluated iterate that took `since` to compute.
    pub fn push(&mut self, evaluation: &Evaluation, since: Instant) {
        self.timings.per_iteration.push(ms(since));
        self.mse_history.push(evaluation.mse);
        self.reports.push(evaluation.report.clone());
    }

    /// The solution: `kept`, from iteration `best_iteration`.
    pub fn finish(
        self,
        problem: &Problem,
        method: MethodKind,
        kept: Candidate,
        (best_iteration, converged): (usize, bool),
    ) -> Solution {
        let split = problem.blend.split_light(&kept.evaluation.light);
        let mut timings = self.timings;
        timings.total = ms(self.started);
        Solution {
            method,
            objective: Objective::Patches,
            reflectance: kept.reflectance,
            led_values: kept.led_values,
            uv: kept.uv,
            projector_inputs: problem.blend.inputs_of(&split.fractions),
            projector_fractions: split.fractions,
            split: split.report,
            light: kept.evaluation.light,
            emission: kept.evaluation.emission,
            radiosity: kept.evaluation.radiosity,
            mse: kept.evaluation.mse,
            iterations: self.mse_history.len().saturating_sub(1),
            mse_history: self.mse_history,
            best_iteration,
            converged,
            solver_reports: self.reports,
            timings_ms: timings,
        }
    }
}

/// Evaluates `reflectance` with the linear light fraction `light`, or reverse radiosity's
/// when `None`; `warm` starts the forward solve.
pub(crate) fn evaluate(
    problem: &Problem,
    reflectance: &RgbField,
    light: Option<RgbField>,
    warm: Option<&RgbField>,
    timings: &mut Timings,
) -> Result<Evaluation, MethodError> {
    let light = match light {
        Some(q) => q,
        None => {
            let start = Instant::now();
            let wanted = radiosity::reverse(problem.transport, reflectance, problem.target)?;
            timings.reverse += ms(start);
            problem.light_for(reflectance, &wanted)
        }
    };
    let emission = problem.emission(reflectance, &light);
    let start = Instant::now();
    let (radiosity, report) = radiosity::forward(
        problem.transport,
        reflectance,
        &emission,
        warm,
        &problem.solver,
    )?;
    timings.forward += ms(start);
    let mse = patch_mse(&radiosity, problem.target, problem.white);
    Ok(Evaluation {
        light,
        emission,
        radiosity,
        report,
        mse,
    })
}

/// Milliseconds since `start`.
pub(crate) fn ms(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}
