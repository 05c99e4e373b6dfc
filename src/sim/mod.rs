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
//! Nothing here renders or opens windows: the plugin runs with `MinimalPlugins` (that is
//! how the command line uses it, see [`headless`]) as well as inside the viewer.

// Bevy systems take their world access as parameters; long signatures are the norm there.
#![allow(clippy::type_complexity, clippy::too_many_arguments)]

pub mod headless;
mod watch;

pub use watch::SceneFileWatch;

use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, futures::check_ready};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::model::compensation::Method;
use crate::model::form_factor::FormFactors;
use crate::model::progress::Progress;
use crate::pipeline::Prepared;
use crate::scene::{
    LedArrayDef, MaterialDef, OccluderDef, ProjectorDef, SceneFile, ScreenDef, SolverDef, ViewerDef,
};
use crate::simulate::{Simulation, Stage, TargetImage};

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
    /// Projector input in [0, 1].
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
}

/// The compensation method to run.
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct MethodChoice(pub Method);

impl Default for MethodChoice {
    fn default() -> Self {
        Self(Method::from_name("proposed").expect("known"))
    }
}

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
    /// Why the current entities do not make a valid scene (or why a task failed).
    pub error: Option<String>,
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
    pub form_factors: Option<(GeometryKey, Arc<FormFactors>)>,
    /// The lit scene of the last solve.
    pub stage: Option<Arc<Stage>>,
    /// The last solution.
    pub simulation: Option<Arc<Simulation>>,
    /// With [`CompareMethods`]: direct, projection only and proposed, in that order.
    pub comparison: Vec<Arc<Simulation>>,
}

/// What the form factors depend on.
#[derive(Clone, Debug, PartialEq)]
pub struct GeometryKey {
    screens: Vec<ScreenDef>,
    occluders: Vec<OccluderDef>,
}

impl GeometryKey {
    fn of(scene: &SceneFile) -> Self {
        Self {
            screens: scene.screens.clone(),
            occluders: scene.occluders.clone(),
        }
    }
}

/// Everything a solve depends on.
#[derive(Clone, Debug, PartialEq)]
struct SolveKey {
    scene: SceneFile,
    target: String,
    target_pixels: usize,
    method: Method,
    rerun: u64,
    compare: bool,
}

type SolveOutput = anyhow::Result<(Stage, Simulation, Vec<Simulation>)>;

#[derive(Resource, Default)]
struct SimTasks {
    form_factors: Option<(
        GeometryKey,
        Task<anyhow::Result<(FormFactors, Duration)>>,
        Arc<Progress>,
    )>,
    solve: Option<(SolveKey, Task<SolveOutput>, Arc<Progress>, Instant)>,
    /// Key of the last finished solve (successful or not), so it is not repeated.
    solved: Option<SolveKey>,
}

fn load_scene(
    mut commands: Commands,
    mut loads: MessageReader<LoadScene>,
    old: Query<
        Entity,
        Or<(
            With<Screen>,
            With<Projector>,
            With<UvLedArray>,
            With<Viewer>,
        )>,
    >,
) {
    let Some(load) = loads.read().last() else {
        return;
    };
    for entity in &old {
        commands.entity(entity).despawn();
    }
    let scene = &load.scene;
    for (order, def) in scene.screens.iter().enumerate() {
        commands.spawn((
            Name::new(def.name.clone()),
            Screen {
                order,
                def: def.clone(),
            },
        ));
    }
    for (order, def) in scene.projectors.iter().enumerate() {
        commands.spawn((
            Name::new(def.name.clone()),
            Projector {
                order,
                def: def.clone(),
            },
        ));
    }
    for (order, def) in scene.leds.iter().enumerate() {
        commands.spawn((
            Name::new(format!("LEDs behind {}", def.surface)),
            UvLedArray {
                order,
                def: def.clone(),
            },
        ));
    }
    commands.spawn((
        Name::new("viewer"),
        Viewer {
            def: scene.viewer.clone(),
        },
    ));
    commands.insert_resource(SceneSettings {
        name: scene.name.clone(),
        description: scene.description.clone(),
        origin: load.origin.clone(),
        material: scene.material.clone(),
        occluders: scene.occluders.clone(),
        solver: scene.solver.clone(),
        white_scale: scene.white_scale,
    });
}

#[allow(clippy::type_complexity)]
fn assemble_scene(
    settings: Option<Res<SceneSettings>>,
    screens: Query<Ref<Screen>>,
    projectors: Query<Ref<Projector>>,
    leds: Query<Ref<UvLedArray>>,
    viewers: Query<Ref<Viewer>>,
    mut removed_screens: RemovedComponents<Screen>,
    mut removed_projectors: RemovedComponents<Projector>,
    mut removed_leds: RemovedComponents<UvLedArray>,
    mut status: ResMut<SimStatus>,
) {
    let Some(settings) = settings else {
        return;
    };
    let removed = removed_screens.read().count()
        + removed_projectors.read().count()
        + removed_leds.read().count()
        > 0;
    let changed = settings.is_changed()
        || removed
        || screens.iter().any(|s| s.is_changed())
        || projectors.iter().any(|p| p.is_changed())
        || leds.iter().any(|l| l.is_changed())
        || viewers.iter().any(|v| v.is_changed());
    if !changed {
        return;
    }
    let Some(viewer) = viewers.iter().next() else {
        return;
    };
    let mut screens: Vec<&Screen> = screens.iter().map(|s| s.into_inner()).collect();
    screens.sort_by_key(|s| s.order);
    let mut projectors: Vec<&Projector> = projectors.iter().map(|p| p.into_inner()).collect();
    projectors.sort_by_key(|p| p.order);
    let mut leds: Vec<&UvLedArray> = leds.iter().map(|l| l.into_inner()).collect();
    leds.sort_by_key(|l| l.order);
    let scene = SceneFile {
        name: settings.name.clone(),
        description: settings.description.clone(),
        screens: screens.iter().map(|s| s.def.clone()).collect(),
        projectors: projectors.iter().map(|p| p.def.clone()).collect(),
        viewer: viewer.def.clone(),
        material: settings.material.clone(),
        leds: leds.iter().map(|l| l.def.clone()).collect(),
        occluders: settings.occluders.clone(),
        solver: settings.solver.clone(),
        white_scale: settings.white_scale,
    };
    // Validation is cheap next to the work it guards (patches, gains, LED layouts).
    match scene.build(&settings.origin) {
        Ok(_) => {
            status.scene = Some(scene);
            status.error = None;
        }
        Err(error) => status.error = Some(error.to_string()),
    }
}

fn run_form_factors(
    mut tasks: ResMut<SimTasks>,
    mut status: ResMut<SimStatus>,
    mut results: ResMut<SimResults>,
) {
    let Some(scene) = status.scene.clone() else {
        return;
    };
    let key = GeometryKey::of(&scene);
    if results
        .form_factors
        .as_ref()
        .is_some_and(|(k, _)| *k == key)
    {
        return;
    }
    // Collect a finished task, or replace one computing outdated geometry.
    if let Some((task_key, task, _)) = &mut tasks.form_factors {
        if *task_key == key {
            let Some(outcome) = check_ready(task) else {
                return;
            };
            tasks.form_factors = None;
            status.form_factor_progress = None;
            match outcome {
                Ok((ff, time)) => {
                    results.form_factors = Some((key, Arc::new(ff)));
                    status.last_form_factor_time = Some(time);
                }
                Err(error) => status.error = Some(format!("form factors: {error:#}")),
            }
            return;
        }
        if let Some((_, _, progress)) = &tasks.form_factors {
            progress.cancel();
        }
        tasks.form_factors = None;
    }
    let progress = Arc::new(Progress::new());
    let task_progress = progress.clone();
    let origin = scene.name.clone();
    let task = AsyncComputeTaskPool::get().spawn(async move {
        let start = Instant::now();
        let installation = scene.build(&origin)?;
        let ff = installation.form_factors(&task_progress)?;
        Ok((ff, start.elapsed()))
    });
    status.form_factor_runs += 1;
    status.form_factor_progress = Some(progress.clone());
    tasks.form_factors = Some((key, task, progress));
}

fn run_solve(
    mut tasks: ResMut<SimTasks>,
    mut status: ResMut<SimStatus>,
    mut results: ResMut<SimResults>,
    method: Res<MethodChoice>,
    rerun: Res<Rerun>,
    compare: Res<CompareMethods>,
    targets: Query<&Target>,
) {
    let Some(scene) = status.scene.clone() else {
        return;
    };
    let Some((ff_key, form_factors)) = results.form_factors.clone() else {
        return;
    };
    if ff_key != GeometryKey::of(&scene) {
        return;
    }
    let Some(target) = targets.iter().next() else {
        return;
    };
    let key = SolveKey {
        scene: scene.clone(),
        target: target.image.name.clone(),
        target_pixels: target.image.pixels.len(),
        method: method.0,
        rerun: rerun.0,
        compare: compare.0,
    };
    if let Some((task_key, task, _, started)) = &mut tasks.solve {
        if *task_key == key {
            let Some(outcome) = check_ready(task) else {
                return;
            };
            let started = *started;
            tasks.solve = None;
            tasks.solved = Some(key);
            status.solve_progress = None;
            status.last_solve_time = Some(started.elapsed());
            match outcome {
                Ok((stage, simulation, comparison)) => {
                    results.stage = Some(Arc::new(stage));
                    results.simulation = Some(Arc::new(simulation));
                    results.comparison = comparison.into_iter().map(Arc::new).collect();
                    status.error = None;
                }
                Err(error) => status.error = Some(format!("{error:#}")),
            }
            return;
        }
        if let Some((_, _, progress, _)) = &tasks.solve {
            progress.cancel();
        }
        tasks.solve = None;
    }
    if tasks.solved.as_ref() == Some(&key) {
        return;
    }
    let progress = Arc::new(Progress::new());
    let task_progress = progress.clone();
    let image = target.image.clone();
    let chosen = method.0;
    let with_comparison = compare.0;
    let previous = results.stage.clone();
    let task = AsyncComputeTaskPool::get().spawn(async move {
        let installation = scene.build(&scene.name)?;
        let previous = previous.as_deref();
        let prepared = Prepared::reusing(installation, form_factors, previous.map(|s| &s.prepared));
        let stage = Stage::reusing(prepared, previous);
        let simulation = stage.simulate(&image, &chosen, &task_progress)?;
        let mut comparison = Vec::new();
        if with_comparison {
            for name in ["direct", "projection", "proposed"] {
                let method = Method::from_name(name).expect("known method");
                comparison.push(if method.name() == chosen.name() {
                    simulation.clone()
                } else {
                    stage.simulate(&image, &method, &Progress::new())?
                });
            }
        }
        Ok((stage, simulation, comparison))
    });
    status.solve_runs += 1;
    status.solve_progress = Some(progress.clone());
    tasks.solve = Some((key, task, progress, Instant::now()));
}

/// Makes `parent`'s children of type `C` hold `values`, in order: updated in place when
/// their number is right, respawned otherwise.
fn sync_children<C: Component<Mutability = bevy::ecs::component::Mutable> + Copy>(
    commands: &mut Commands,
    parent: Entity,
    children: Option<&Children>,
    existing: &mut Query<&mut C>,
    values: Vec<C>,
) {
    let current: Vec<Entity> = children
        .map(|c| c.iter().filter(|e| existing.contains(*e)).collect())
        .unwrap_or_default();
    if current.len() == values.len() {
        for (child, value) in current.iter().zip(values) {
            if let Ok(mut component) = existing.get_mut(*child) {
                *component = value;
            }
        }
    } else {
        for child in current {
            commands.entity(child).despawn();
        }
        commands.entity(parent).with_children(|p| {
            for value in values {
                p.spawn(value);
            }
        });
    }
}

fn publish_solution(
    mut commands: Commands,
    results: Res<SimResults>,
    mut status: ResMut<SimStatus>,
    mut ready: MessageWriter<SolutionReady>,
    screens: Query<(Entity, &Screen, Option<&Children>)>,
    arrays: Query<(Entity, &UvLedArray, Option<&Children>)>,
    mut patches: Query<&mut PhcPatch>,
    mut leds: Query<&mut UvLed>,
) {
    if !results.is_changed() {
        return;
    }
    let (Some(stage), Some(simulation)) = (&results.stage, &results.simulation) else {
        return;
    };
    let table = &stage.prepared.installation.patches;
    let solution = &simulation.solution;
    let scale = 255.0 / stage.white;
    let patch_value = |x: usize| PhcPatch {
        index: x,
        reflectance: std::array::from_fn(|c| solution.reflectance[c][x] as f32),
        uv: solution.uv[x] as f32,
        radiosity: std::array::from_fn(|c| (solution.radiosity[c][x] * scale) as f32),
        target: std::array::from_fn(|c| (simulation.target[c][x] * scale) as f32),
        input: std::array::from_fn(|c| solution.projector_input[c][x] as f32),
    };
    for (entity, screen, children) in &screens {
        let values: Vec<PhcPatch> = table
            .surfaces
            .iter()
            .filter(|s| s.screen == screen.order)
            .flat_map(|s| s.patch_range())
            .map(patch_value)
            .collect();
        sync_children(&mut commands, entity, children, &mut patches, values);
    }
    let installation = &stage.prepared.installation;
    let mut first = 0;
    for (order, model) in installation.led_arrays.iter().enumerate() {
        let values: Vec<UvLed> = model
            .leds
            .iter()
            .enumerate()
            .map(|(k, led)| UvLed {
                index: first + k,
                position: led.position.as_vec3().to_array(),
                value: solution.led_values[first + k] as f32,
            })
            .collect();
        first += model.leds.len();
        if let Some((entity, _, children)) = arrays.iter().find(|(_, a, _)| a.order == order) {
            sync_children(&mut commands, entity, children, &mut leds, values);
        }
    }
    status.solutions += 1;
    ready.write(SolutionReady {
        serial: status.solutions,
    });
}
