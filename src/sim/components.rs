//! The simulation's entities, messages and resources.

use bevy::prelude::*;
use std::sync::Arc;
use std::time::Duration;

use crate::model::optimisation::{Method, MethodKind};
use crate::model::progress::Progress;
use crate::model::transport::Operator;
use crate::scene::GeometryKey;
use crate::scene::{
    BlendDef, LedArrayDef, MaterialDef, OccluderDef, ProjectorDef, SceneFile, ScreenDef, SolverDef,
    ViewerDef,
};
use crate::simulate::{Simulation, Simulator, TargetImage, TargetSampling};

/// Replace the scene with this file.
#[derive(Message, Clone, Debug)]
pub struct LoadScene {
    /// The parsed scene.
    pub scene: SceneFile,
    /// Where it came from, for messages.
    pub origin: String,
}

/// A new solution has been published.
#[derive(Message, Clone, Copy, Debug)]
pub struct SolutionReady {
    /// Its serial number (counts solutions since start).
    pub serial: u64,
}

/// A screen of the installation; its patches are [`PhcPatch`] children.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct Screen {
    /// Position in the scene file.
    pub order: usize,
    /// Its definition (shape, patch counts, pose).
    pub def: ScreenDef,
}

/// One patch of the photochromic coating, a child of its [`Screen`], holding the current
/// solution at that patch.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
pub struct PhcPatch {
    /// Index in the installation's patch table.
    pub index: usize,
    /// Reflectance per channel.
    pub reflectance: [f32; 3],
    /// UV illuminance.
    pub uv: f32,
    /// Perceived radiosity, 0–255 scale.
    pub radiosity: [f32; 3],
    /// Target radiosity, 0–255 scale.
    pub target: [f32; 3],
    /// Input in [0, 1] of the projector that gives the patch most of its light.
    pub input: [f32; 3],
}

/// A projector.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct Projector {
    /// Position in the scene file.
    pub order: usize,
    /// Its definition.
    pub def: ProjectorDef,
}

/// An array of UV LEDs behind one surface; its LEDs are [`UvLed`] children.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct UvLedArray {
    /// Position in the scene file.
    pub order: usize,
    /// Its definition.
    pub def: LedArrayDef,
}

/// One UV LED with its current drive value.
#[derive(Component, Clone, Copy, Debug, PartialEq)]
pub struct UvLed {
    /// Index over all LEDs of the installation.
    pub index: usize,
    /// Position, metres.
    pub position: [f32; 3],
    /// Drive value in [0, 1].
    pub value: f32,
}

/// The viewer the target is defined for.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct Viewer {
    /// Its definition.
    pub def: ViewerDef,
}

/// The target image the viewer should perceive.
#[derive(Component, Clone, Debug)]
pub struct Target {
    /// The image.
    pub image: Arc<TargetImage>,
}

/// Scene parts that are not entities.
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct SceneSettings {
    /// Scene name.
    pub name: String,
    /// Description.
    pub description: String,
    /// Where it came from.
    pub origin: String,
    /// The photochromic material.
    pub material: MaterialDef,
    /// Occluders.
    pub occluders: Vec<OccluderDef>,
    /// Solver settings.
    pub solver: SolverDef,
    /// White scale override.
    pub white_scale: Option<f64>,
    /// How the light is split among the projectors.
    pub blend: BlendDef,
}

/// The compensation method to run.
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct MethodChoice(pub Method);

impl Default for MethodChoice {
    fn default() -> Self {
        Self(Method::defaults(MethodKind::Proposed))
    }
}

/// How targets are mapped onto the patches.
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SamplingChoice(pub TargetSampling);

/// Bumped to run the method again with nothing changed.
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Rerun(pub u64);

/// Also run `direct` and `projection` beside the chosen method (the comparison view).
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CompareMethods(pub bool);

/// What the simulation is doing, for the UI and for tests.
#[derive(Resource, Clone, Debug, Default)]
pub struct SimStatus {
    /// The assembled scene, when valid.
    pub scene: Option<SceneFile>,
    /// Where that scene came from (its file, or the embedded default): messages name it.
    pub origin: String,
    /// Why the current entities do not make a valid scene (or why a task failed).
    pub error: Option<String>,
    /// What the scene's checks found odd but not wrong (see `Installation::warnings`).
    pub warnings: Vec<String>,
    /// Form-factor computations started.
    pub form_factor_runs: u64,
    /// Lighting-and-optimisation runs started.
    pub solve_runs: u64,
    /// Solutions published.
    pub solutions: u64,
    /// Progress of the running form-factor task.
    pub form_factor_progress: Option<Arc<Progress>>,
    /// Progress of the running solve task.
    pub solve_progress: Option<Arc<Progress>>,
    /// How long the last form factors and the last solve took.
    pub last_form_factor_time: Option<Duration>,
    /// Wall time of the last solve task.
    pub last_solve_time: Option<Duration>,
}

impl SimStatus {
    /// Whether no task is running.
    pub fn idle(&self) -> bool {
        self.form_factor_progress.is_none() && self.solve_progress.is_none()
    }
}

/// The current results.
#[derive(Resource, Clone, Default)]
pub struct SimResults {
    /// Form factors and the geometry they are for.
    pub form_factors: Option<(GeometryKey, Arc<Operator>)>,
    /// The lit scene of the last solve.
    pub simulator: Option<Arc<Simulator>>,
    /// The last solution.
    pub simulation: Option<Arc<Simulation>>,
    /// With [`CompareMethods`]: direct, projection only and proposed, in that order.
    pub comparison: Vec<Arc<Simulation>>,
}
