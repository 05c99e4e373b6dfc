//! A method with its settings, and the one entry point that runs any of them.

use super::baseline;
use super::joint::{self, JointOptions};
use super::problem::{InvalidOption, MethodError, MethodKind, Objective, Problem, Solution};
use super::proposed::{self, ProposedOptions};
use crate::progress::Progress;

/// A compensation method with its settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// Project the target as it is.
    Direct,
    /// Reverse radiosity with uniform `r_max`, clipped.
    Projection,
    /// The paper's joint iteration.
    Proposed(ProposedOptions),
    /// Ours: `proposed`, then projector input and LEDs optimised together by adjoint
    /// gradients ([`joint`]).
    Joint(JointOptions),
    /// Sheng et al.'s baseline: the projector input as the bound-constrained least-squares
    /// solution (no negative light, none above full) with uniform `r_max`, refined from
    /// `projection` by the same gradient machinery with the LEDs off.
    ProjectionQp(JointOptions),
}

impl Method {
    /// The method of `kind` with its default settings.
    pub fn defaults(kind: MethodKind) -> Self {
        match kind {
            MethodKind::Direct => Method::Direct,
            MethodKind::Projection => Method::Projection,
            MethodKind::ProjectionQp => Method::ProjectionQp(JointOptions::projection_qp()),
            MethodKind::Proposed => Method::Proposed(ProposedOptions::default()),
            MethodKind::Joint => Method::Joint(JointOptions::default()),
        }
    }

    /// Which method this is.
    pub fn kind(&self) -> MethodKind {
        match self {
            Method::Direct => MethodKind::Direct,
            Method::Projection => MethodKind::Projection,
            Method::Proposed(_) => MethodKind::Proposed,
            Method::Joint(_) => MethodKind::Joint,
            Method::ProjectionQp(_) => MethodKind::ProjectionQp,
        }
    }

    /// The method's name.
    pub fn name(&self) -> &'static str {
        self.kind().name()
    }

    /// What the method minimises.
    pub fn objective(&self) -> Objective {
        match self {
            Method::Joint(options) | Method::ProjectionQp(options) => options.objective,
            Method::Direct | Method::Projection | Method::Proposed(_) => Objective::Patches,
        }
    }

    /// Refuses settings the method cannot run with.
    pub fn validate(&self) -> Result<(), InvalidOption> {
        match self {
            Method::Direct | Method::Projection => Ok(()),
            Method::Proposed(options) => options.validate(),
            Method::Joint(options) | Method::ProjectionQp(options) => options.validate(),
        }
    }
}

/// Runs `method` on `problem`. `progress` counts iterations and can cancel.
pub fn solve(
    problem: &Problem,
    method: &Method,
    progress: &Progress,
) -> Result<Solution, MethodError> {
    method.validate()?;
    match method {
        Method::Direct => baseline::direct(problem, progress),
        Method::Projection => baseline::projection(problem, progress),
        Method::Proposed(options) => proposed::proposed(problem, options, progress),
        Method::Joint(options) => {
            let start = proposed::proposed(problem, &ProposedOptions::default(), progress)?;
            joint::refine(problem, &start, options, progress)
        }
        Method::ProjectionQp(options) => {
            let start = baseline::projection(problem, progress)?;
            let mut refined = joint::refine(problem, &start, options, progress)?;
            refined.method = MethodKind::ProjectionQp;
            Ok(refined)
        }
    }
}
