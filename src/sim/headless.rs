//! The simulation without a window: what the command line runs, so that the viewer and the
//! CLI cannot disagree.

use anyhow::{Result, bail};
use bevy::prelude::*;
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::{LoadScene, MethodChoice, SimPlugin, SimResults, SimStatus, Target};
use crate::model::optimisation::Method;
use crate::scene::SceneFile;
use crate::simulate::{Simulation, Simulator, TargetImage, TargetSampling};

/// An app with `MinimalPlugins` and the [`SimPlugin`].
pub fn app() -> App {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, SimPlugin));
    app
}

/// Loads `scene` with `target` and `method` into `app`.
pub fn load(app: &mut App, scene: SceneFile, origin: &str, target: TargetImage, method: Method) {
    app.insert_resource(MethodChoice(method));
    let world = app.world_mut();
    let old: Vec<Entity> = world
        .query_filtered::<Entity, With<Target>>()
        .iter(world)
        .collect();
    for entity in old {
        world.despawn(entity);
    }
    world.spawn((
        Name::new("target"),
        Target {
            image: Arc::new(target),
        },
    ));
    world.write_message(LoadScene {
        scene,
        origin: origin.to_string(),
    });
}

/// Updates `app` until the simulation is idle with a solution, or fails, or `timeout`
/// passes.
pub fn run_until_solved(
    app: &mut App,
    timeout: Duration,
) -> Result<(Arc<Simulator>, Arc<Simulation>)> {
    run_watched(app, Some(timeout), |_| {})
}

/// Updates `app` until the simulation is idle with a solution, or fails, or `timeout`
/// (if any) passes; `watch` sees the status after every update (a progress bar does).
pub fn run_watched(
    app: &mut App,
    timeout: Option<Duration>,
    mut watch: impl FnMut(&SimStatus),
) -> Result<(Arc<Simulator>, Arc<Simulation>)> {
    let start = Instant::now();
    let solutions_before = app.world().resource::<SimStatus>().solutions;
    loop {
        app.update();
        let status = app.world().resource::<SimStatus>();
        watch(status);
        if let Some(error) = &status.error {
            bail!("{error}");
        }
        if status.idle() && status.solutions > solutions_before {
            let results = app.world().resource::<SimResults>();
            if let (Some(simulator), Some(simulation)) = (&results.simulator, &results.simulation) {
                return Ok((simulator.clone(), simulation.clone()));
            }
        }
        if let Some(timeout) = timeout
            && start.elapsed() > timeout
        {
            bail!(
                "the simulation did not finish within {} s",
                timeout.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Runs one simulation headless: load, solve, return the lit scene and the solution.
pub fn simulate(
    scene: SceneFile,
    origin: &str,
    target: TargetImage,
    method: Method,
) -> Result<(Arc<Simulator>, Arc<Simulation>)> {
    simulate_sampled(
        scene,
        origin,
        target,
        method,
        TargetSampling::default(),
        |_| {},
    )
}

/// [`simulate`] with targets mapped onto the patches as `sampling` says, `watch` seeing
/// the status as it runs. It runs as long as the simulation takes (a dense LED array's
/// fits take many minutes): only a failure stops it.
pub fn simulate_sampled(
    scene: SceneFile,
    origin: &str,
    target: TargetImage,
    method: Method,
    sampling: TargetSampling,
    watch: impl FnMut(&SimStatus),
) -> Result<(Arc<Simulator>, Arc<Simulation>)> {
    let mut app = app();
    app.insert_resource(super::SamplingChoice(sampling));
    load(&mut app, scene, origin, target, method);
    run_watched(&mut app, None, watch)
}
