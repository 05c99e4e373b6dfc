//! The two background computations of the simulation, each keyed by what it depends on:
//! the form factors (by the geometry) and the solve (by everything else). A task for a key
//! that is no longer current is cancelled and replaced; a finished one is collected.

use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, futures::check_ready};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::{CompareMethods, MethodChoice, Rerun, SamplingChoice, SimResults, SimStatus, Target};
use crate::model::optimisation::{Method, MethodKind};
use crate::model::progress::Progress;
use crate::model::transport::Operator;
use crate::pipeline::SceneTransport;
use crate::scene::{GeometryKey, SceneFile};
use crate::simulate::{Simulation, Simulator};

/// Everything a solve depends on.
#[derive(Clone, Debug, PartialEq)]
struct SolveKey {
    scene: SceneFile,
    target: String,
    target_pixels: usize,
    method: Method,
    sampling: crate::simulate::TargetSampling,
    rerun: u64,
    compare: bool,
}

/// What a solve task produces: the lit scene, the solution, and the comparison runs.
type SolveOutput = anyhow::Result<(Simulator, Simulation, Vec<Simulation>)>;

/// A computation on the async pool, for the inputs `key`.
struct KeyedTask<K, T> {
    key: K,
    task: Task<T>,
    progress: Arc<Progress>,
    started: Instant,
}

/// What a [`KeyedTask`] slot holds for the current key.
enum Polled<T> {
    /// Nothing is running for the current key (any task for an old one was cancelled).
    Idle,
    /// The task for the current key is still running.
    Running,
    /// The task for the current key finished after this long.
    Finished(T, Duration),
}

impl<K: PartialEq, T: Send + 'static> KeyedTask<K, T> {
    /// Spawns `work` (given its progress) for `key`.
    fn spawn(
        key: K,
        work: impl FnOnce(Arc<Progress>) -> T + Send + 'static,
    ) -> (Self, Arc<Progress>) {
        let progress = Arc::new(Progress::new());
        let task_progress = progress.clone();
        let task = AsyncComputeTaskPool::get().spawn(async move { work(task_progress) });
        let started = Instant::now();
        (
            Self {
                key,
                task,
                progress: progress.clone(),
                started,
            },
            progress,
        )
    }

    /// Collects the task in `slot` if it is for `key` and done; cancels and drops it if it
    /// is for another key.
    fn poll(slot: &mut Option<Self>, key: &K) -> Polled<T> {
        let Some(running) = slot else {
            return Polled::Idle;
        };
        if running.key != *key {
            running.progress.cancel();
            *slot = None;
            return Polled::Idle;
        }
        match check_ready(&mut running.task) {
            None => Polled::Running,
            Some(outcome) => {
                let elapsed = running.started.elapsed();
                *slot = None;
                Polled::Finished(outcome, elapsed)
            }
        }
    }
}

#[derive(Resource, Default)]
pub(super) struct SimTasks {
    form_factors: Option<KeyedTask<GeometryKey, anyhow::Result<Operator>>>,
    solve: Option<KeyedTask<SolveKey, SolveOutput>>,
    /// Key of the last finished solve (successful or not), so it is not repeated.
    solved: Option<SolveKey>,
}

pub(super) fn run_form_factors(
    mut tasks: ResMut<SimTasks>,
    mut status: ResMut<SimStatus>,
    mut results: ResMut<SimResults>,
) {
    let Some(scene) = status.scene.clone() else {
        return;
    };
    let key = scene.geometry();
    if results
        .form_factors
        .as_ref()
        .is_some_and(|(k, _)| *k == key)
    {
        return;
    }
    match KeyedTask::poll(&mut tasks.form_factors, &key) {
        Polled::Running => return,
        Polled::Finished(outcome, time) => {
            status.form_factor_progress = None;
            match outcome {
                Ok(ff) => {
                    results.form_factors = Some((key, Arc::new(ff)));
                    status.last_form_factor_time = Some(time);
                }
                Err(error) => status.error = Some(format!("form factors: {error:#}")),
            }
            return;
        }
        Polled::Idle => {}
    }
    let origin = status.origin.clone();
    let (task, progress) = KeyedTask::spawn(key, move |progress| {
        let installation = scene.build(&origin)?;
        Ok(installation.form_factors(&progress)?)
    });
    status.form_factor_runs += 1;
    status.form_factor_progress = Some(progress);
    tasks.form_factors = Some(task);
}

pub(super) fn run_solve(
    mut tasks: ResMut<SimTasks>,
    mut status: ResMut<SimStatus>,
    mut results: ResMut<SimResults>,
    method: Res<MethodChoice>,
    sampling: Res<SamplingChoice>,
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
    if ff_key != scene.geometry() {
        return;
    }
    let Some(target) = targets.iter().next() else {
        return;
    };
    let key = SolveKey {
        scene,
        target: target.image.name.clone(),
        target_pixels: target.image.pixels.len(),
        method: method.0,
        sampling: sampling.0,
        rerun: rerun.0,
        compare: compare.0,
    };
    match KeyedTask::poll(&mut tasks.solve, &key) {
        Polled::Running => return,
        Polled::Finished(outcome, time) => {
            tasks.solved = Some(key);
            status.solve_progress = None;
            status.last_solve_time = Some(time);
            match outcome {
                Ok((simulator, simulation, comparison)) => {
                    results.simulator = Some(Arc::new(simulator));
                    results.simulation = Some(Arc::new(simulation));
                    results.comparison = comparison.into_iter().map(Arc::new).collect();
                    status.error = None;
                }
                Err(error) => status.error = Some(format!("{error:#}")),
            }
            return;
        }
        Polled::Idle => {}
    }
    if tasks.solved.as_ref() == Some(&key) {
        return;
    }
    // A setting that cannot run (a NaN, a negative step) is refused here, once, instead of
    // starting a task whose key never equals itself.
    if let Err(error) = method.0.validate() {
        status.error = Some(error.to_string());
        tasks.solved = Some(key);
        return;
    }
    let image = target.image.clone();
    let previous = results.simulator.clone();
    let scene = key.scene.clone();
    let (chosen, with_comparison, sampling) = (key.method, key.compare, key.sampling);
    // How long the operator in use took to build (it may be older than this solve).
    let form_factor_time = status.last_form_factor_time.unwrap_or_default();
    let origin = status.origin.clone();
    let (task, progress) = KeyedTask::spawn(key, move |progress| {
        let installation = scene.build(&origin)?;
        let previous = previous.as_deref();
        let mut transport =
            SceneTransport::reusing(installation, form_factors, previous.map(|s| &s.transport));
        transport.form_factor_time = form_factor_time;
        let simulator = Simulator::reusing(transport, previous).with_sampling(sampling);
        let simulation = simulator.simulate(&image, &chosen, &progress)?;
        let mut comparison = Vec::new();
        if with_comparison {
            for kind in [
                MethodKind::Direct,
                MethodKind::Projection,
                MethodKind::Proposed,
            ] {
                comparison.push(if kind == chosen.kind() {
                    simulation.clone()
                } else {
                    simulator.simulate(&image, &Method::defaults(kind), &Progress::new())?
                });
            }
        }
        Ok((simulator, simulation, comparison))
    });
    status.solve_runs += 1;
    status.solve_progress = Some(progress);
    tasks.solve = Some(task);
}
