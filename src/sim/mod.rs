//! The simulation as a Bevy plugin: the installation's parts are entities, the pipeline
//! runs as systems, heavy steps run on the async compute pool.
//!
//! # The pipeline, stage by stage ([`SimSet`])
//!
//! 1. [`SimSet::Load`] — a [`LoadScene`] message (from the command line, the UI or the
//!    [`SceneFileWatch`] hot reload) replaces every scene entity: [`Screen`], [`Projector`], [`UvLedArray`],
//!    [`Viewer`], plus the [`SceneSettings`] resource (material, solver, occluders).
//! 2. [`SimSet::Assemble`] — when any of those changed, they are put back together into a
//!    scene file and validated (errors land in [`SimStatus`]; the last good results stay).
//! 3. [`SimSet::FormFactors`] — if the geometry (screens, occluders) differs from what the
//!    current form factors were computed for, they are recomputed in a task.
//! 4. [`SimSet::Solve`] — once the form factors match, any other change (projectors,
//!    LEDs, viewer, target, material, method) starts one task that brings the lighting up to
//!    date — LED influence only if the LEDs or screens changed, camera ray hits only if that
//!    camera or the screens changed, gains always (they are cheap) — and runs the chosen
//!    method. A newer change cancels an older task.
//! 5. [`SimSet::Publish`] — a finished solution is written into the [`PhcPatch`] children
//!    of each screen and the [`UvLed`] children of each array, and announced with
//!    [`SolutionReady`].
//!
//! Beside the pipeline, [`design`] runs the viewer's design tools (a small study, an LED
//! placement) on threads of their own, and [`timeline`] holds a movie on a timeline (recorded frames, or a
//! live playback on the lit scene) that the view paints and the hardware follows.
//!
//! Nothing here renders or opens windows: the plugin runs with `MinimalPlugins` (that is
//! how the command line uses it, see [`headless`]) as well as inside the viewer.

// Bevy systems take their world access as parameters; long signatures are the norm there.
#![allow(clippy::type_complexity, clippy::too_many_arguments)]

mod components;
pub mod design;
pub mod headless;
mod load;
mod publish;
mod tasks;
pub mod timeline;
mod watch;

pub use crate::scene::GeometryKey;
pub use components::*;
pub use watch::SceneFileWatch;

use bevy::prelude::*;

use load::{assemble_scene, load_scene};
use publish::publish_solution;
use tasks::{SimTasks, run_form_factors, run_solve};

/// The simulation's stages, in the order they run each frame.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SimSet {
    /// Replace the scene entities from a loaded scene file.
    Load,
    /// Rebuild and validate the scene from the entities when they changed.
    Assemble,
    /// Start or collect the form-factor task.
    FormFactors,
    /// Start or collect the lighting-and-optimisation task.
    Solve,
    /// Write a finished solution into the entities.
    Publish,
}

/// Adds the simulation's resources, messages and systems.
pub struct SimPlugin;

impl Plugin for SimPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<SimStatus>()
            .init_resource::<SimResults>()
            .init_resource::<SimTasks>()
            .init_resource::<MethodChoice>()
            .init_resource::<SamplingChoice>()
            .init_resource::<SceneFileWatch>()
            .init_resource::<Rerun>()
            .init_resource::<CompareMethods>()
            .add_message::<LoadScene>()
            .add_message::<SolutionReady>()
            .configure_sets(
                Update,
                (
                    SimSet::Load,
                    SimSet::Assemble,
                    SimSet::FormFactors,
                    SimSet::Solve,
                    SimSet::Publish,
                )
                    .chain(),
            )
            .add_systems(
                Update,
                (watch::watch_scene_file, load_scene)
                    .chain()
                    .in_set(SimSet::Load),
            )
            .add_systems(Update, assemble_scene.in_set(SimSet::Assemble))
            .add_systems(Update, run_form_factors.in_set(SimSet::FormFactors))
            .add_systems(Update, run_solve.in_set(SimSet::Solve))
            .add_systems(Update, publish_solution.in_set(SimSet::Publish));
    }
}
