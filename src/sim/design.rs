//! The design tools the viewer runs beside the pipeline: a small study of one field of the
//! current scene, and an LED placement on the current scene and target. Each runs on a
//! thread of its own (they are minutes of work, longer than a task should hold the compute
//! pool) and reports through a channel; [`poll_design`] drains the channels every frame
//! into [`DesignJobs`], and writes each layout the placement keeps into the
//! [`UvLedArray`] entities, so the LEDs move in the view and the pipeline re-solves.

use bevy::prelude::*;
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Mutex};

use super::{SimSet, UvLedArray};
use crate::model::RgbField;
use crate::model::devices::LedSpread;
use crate::model::optimisation::placement::{self, PlacementOptions};
use crate::model::optimisation::{Method, MethodKind};
use crate::model::progress::Progress;
use crate::scene::{FieldPath, LedLayoutDef, LedSpreadDef, SceneFile};
use crate::simulate::{Simulator, TargetImage};
use crate::study::PointRunner;

/// Adds [`DesignJobs`] and the system that follows them.
pub struct DesignPlugin;

impl Plugin for DesignPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<DesignJobs>()
            .add_systems(Update, poll_design.in_set(SimSet::Load));
    }
}

/// A one-field study to run: `steps` values of `path` from `from` to `to`.
#[derive(Clone, Debug, PartialEq)]
pub struct StudyRequest {
    /// The field path (`material.r_min`).
    pub path: String,
    /// First value.
    pub from: f64,
    /// Last value.
    pub to: f64,
    /// Number of values (at least 2).
    pub steps: u32,
    /// The method.
    pub method: MethodKind,
}

/// One point of the panel's study.
#[derive(Clone, Debug)]
pub struct DesignPoint {
    /// The field's value.
    pub value: f64,
    /// Its scene.
    pub scene: SceneFile,
    /// Its MSE once simulated.
    pub mse: Option<f64>,
}

/// A study running (or run) in the background.
pub struct StudyJob {
    /// What was asked.
    pub request: StudyRequest,
    /// Every point, in order.
    pub points: Vec<DesignPoint>,
    /// Why it stopped early.
    pub error: Option<String>,
    /// Whether the thread is finished.
    pub done: bool,
    // A resource must be Sync; only `poll_design` locks it.
    receiver: Mutex<Receiver<Result<(usize, f64), String>>>,
    cancel: Arc<Progress>,
}

/// A placement running (or run) in the background.
pub struct PlacementJob {
    /// The MSE of each round's candidate, and whether it was kept.
    pub rounds: Vec<(f64, bool)>,
    /// The mean MSE it started from and ended at, once finished.
    pub result: Option<(f64, f64)>,
    /// Why it stopped early.
    pub error: Option<String>,
    /// Whether the thread is finished.
    pub done: bool,
    receiver: Mutex<Receiver<PlacementMessage>>,
    cancel: Arc<Progress>,
}

enum PlacementMessage {
    Round {
        mse: f64,
        accepted: bool,
        /// Per array: its LEDs' surface coordinates and its Gaussian spread.
        layout: Vec<(Vec<(f64, f64)>, Option<f64>)>,
    },
    /// The mean MSE it started from and ended at.
    Finished(Result<(f64, f64), String>),
}

/// The panel's background work.
#[derive(Resource, Default)]
pub struct DesignJobs {
    /// The last study.
    pub study: Option<StudyJob>,
    /// The last placement.
    pub placement: Option<PlacementJob>,
}

impl DesignJobs {
    /// Starts a study of `request` on `scene` with `target`; every point is validated
    /// first, and a bad path or value is refused naming the point.
    pub fn start_study(
        &mut self,
        scene: &SceneFile,
        target: Arc<TargetImage>,
        request: StudyRequest,
    ) -> Result<(), String> {
        let path: FieldPath = request.path.parse().map_err(|e| format!("{e}"))?;
        scene.field(&path).map_err(|e| e.to_string())?;
        if request.steps < 2 {
            return Err("a study needs at least 2 values".into());
        }
        let mut points = Vec::new();
        for k in 0..request.steps {
            let t = f64::from(k) / f64::from(request.steps - 1);
            let value = request.from + (request.to - request.from) * t;
            let json = serde_json::Number::from_f64(value)
                .map(serde_json::Value::Number)
                .ok_or("the values must be finite")?;
            let scene = scene
                .with_fields([(&path, &json)])
                .map_err(|e| format!("point {k} ({path} = {value}): {e}"))?;
            scene
                .build(&format!("design study point {k}"))
                .map_err(|e| format!("point {k} ({path} = {value}): {e}"))?;
            points.push(DesignPoint {
                value,
                scene,
                mse: None,
            });
        }
        self.cancel_study();
        let (sender, receiver) = channel();
        let cancel = Arc::new(Progress::new());
        let scenes: Vec<SceneFile> = points.iter().map(|p| p.scene.clone()).collect();
        let (method, stop) = (request.method, cancel.clone());
        std::thread::spawn(move || {
            let mut runner = PointRunner::default();
            let targets = [(*target).clone()];
            for (k, scene) in scenes.iter().enumerate() {
                if stop.is_cancelled() {
                    return;
                }
                let result = runner
                    .run(scene, "design study", k, (&targets, &[method]), &mut |_| {})
                    .map(|rows| (k, rows[0].mse))
                    .map_err(|e| format!("point {k}: {e:#}"));
                let failed = result.is_err();
                if sender.send(result).is_err() || failed {
                    return;
                }
            }
        });
        self.study = Some(StudyJob {
            request,
            points,
            error: None,
            done: false,
            receiver: Mutex::new(receiver),
            cancel,
        });
        Ok(())
    }

    /// Stops the running study (its finished points stay).
    pub fn cancel_study(&mut self) {
        if let Some(job) = &self.study {
            job.cancel.cancel();
        }
    }

    /// Starts placing every LED array of `simulator`'s scene for the lowest `method` MSE on
    /// `target`, from the LEDs where they are.
    pub fn start_placement(
        &mut self,
        simulator: Arc<Simulator>,
        target: RgbField,
        method: Method,
        rounds: usize,
    ) {
        self.cancel_placement();
        let (sender, receiver) = channel();
        let cancel = Arc::new(Progress::new());
        let stop = cancel.clone();
        std::thread::spawn(move || {
            let installation = &simulator.transport.installation;
            let movable = vec![true; installation.led_arrays.len()];
            let targets = [target];
            let problem =
                crate::placement::problem_for(&simulator, (&movable, false), method, &targets);
            let options = PlacementOptions {
                rounds,
                ..PlacementOptions::default()
            };
            let result = placement::place(
                &problem,
                &installation.led_arrays,
                &options,
                &stop,
                |round, arrays| {
                    let layout = arrays
                        .iter()
                        .map(|a| {
                            let sigma = match a.spread {
                                LedSpread::Gaussian { sigma } => Some(sigma),
                                LedSpread::PointSource { .. } => None,
                            };
                            (a.leds.iter().map(|l| l.coordinates).collect(), sigma)
                        })
                        .collect();
                    let _ = sender.send(PlacementMessage::Round {
                        mse: round.candidate_mse,
                        accepted: round.accepted,
                        layout,
                    });
                },
            );
            let _ = sender.send(PlacementMessage::Finished(
                result
                    .map(|p| (p.initial_mse, p.mse))
                    .map_err(|e| e.to_string()),
            ));
        });
        self.placement = Some(PlacementJob {
            rounds: Vec::new(),
            result: None,
            error: None,
            done: false,
            receiver: Mutex::new(receiver),
            cancel,
        });
    }

    /// Stops the running placement (the layout it last kept stays).
    pub fn cancel_placement(&mut self) {
        if let Some(job) = &self.placement {
            job.cancel.cancel();
        }
    }
}

/// Drains the design threads' channels; a kept layout goes into the LED arrays.
pub fn poll_design(mut jobs: ResMut<DesignJobs>, mut arrays: Query<&mut UvLedArray>) {
    if let Some(job) = jobs.study.as_mut() {
        let receiver = job.receiver.get_mut().unwrap_or_else(|e| e.into_inner());
        loop {
            match receiver.try_recv() {
                Ok(Ok((k, mse))) => job.points[k].mse = Some(mse),
                Ok(Err(error)) => job.error = Some(error),
                Err(std::sync::mpsc::TryRecvError::Empty) => break,
                Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                    job.done = true;
                    break;
                }
            }
        }
    }
    if let Some(job) = jobs.placement.as_mut() {
        let receiver = job.receiver.get_mut().unwrap_or_else(|e| e.into_inner());
        while let Ok(message) = receiver.try_recv() {
            match message {
                PlacementMessage::Round {
                    mse,
                    accepted,
                    layout,
                } => {
                    job.rounds.push((mse, accepted));
                    if accepted {
                        for mut array in &mut arrays {
                            let Some((positions, sigma)) = layout.get(array.order) else {
                                continue;
                            };
                            let def = &mut array.def;
                            def.layout = LedLayoutDef::Explicit {
                                positions: positions.clone(),
                            };
                            if let Some(sigma) = sigma {
                                def.spread = LedSpreadDef::Gaussian { sigma: *sigma };
                            }
                        }
                    }
                }
                PlacementMessage::Finished(result) => {
                    job.done = true;
                    match result {
                        Ok(figures) => job.result = Some(figures),
                        Err(error) => job.error = Some(error),
                    }
                }
            }
        }
    }
}
