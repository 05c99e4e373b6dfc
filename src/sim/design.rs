//! The design tools the viewer runs beside the pipeline: a small study of one field of the
//! current scene, and an LED placement on the current scene and target. Each runs on a
//! thread of its own (they are minutes of work, longer than a task should hold the compute
//! pool) and reports through a channel; [`poll_design`] drains the channels every frame
//! into [`DesignJobs`], and writes each layout the placement keeps into the
//! [`UvLedArray`] entities, so the LEDs move in the view and the pipeline re-solves.

use bevy::prelude::*;
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Mutex};

use super::{SimSet, SimStatus, Target, UvLedArray};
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
            .init_resource::<RequestedStudy>()
            .add_systems(
                Update,
                (start_requested_study, poll_design).in_set(SimSet::Load),
            );
    }
}

/// The most values a Design panel study takes (each is a whole simulation, and every
/// point's scene is checked before the window opens).
const MAX_DESIGN_STEPS: u32 = 1000;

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

impl StudyRequest {
    /// The study `PATH=FROM..TO:STEPS` (`material.r_min=0.2..0.6:5`) with `method`, as
    /// `view --design-study` takes it.
    pub fn parse(text: &str, method: MethodKind) -> Result<Self, String> {
        let expected =
            || format!("`{text}`: expected PATH=FROM..TO:STEPS, e.g. material.r_min=0.2..0.6:5");
        let (path, range) = text.split_once('=').ok_or_else(expected)?;
        let (range, steps) = range.rsplit_once(':').ok_or_else(expected)?;
        let (from, to) = range.split_once("..").ok_or_else(expected)?;
        let number = |part: &str, what: &str| -> Result<f64, String> {
            part.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("`{text}`: the {what} `{part}` is not a finite number"))
        };
        Ok(Self {
            path: path.trim().to_string(),
            from: number(from, "first value")?,
            to: number(to, "last value")?,
            steps: steps
                .trim()
                .parse()
                .map_err(|_| format!("`{text}`: the number of values `{steps}` is not a count"))?,
            method,
        })
    }

    /// Every point of the study on `scene`, each validated as a scene: a bad path, too few
    /// values or a value the scene refuses is an error naming the point and the field.
    pub fn points(&self, scene: &SceneFile) -> Result<Vec<DesignPoint>, String> {
        let path: FieldPath = self.path.parse().map_err(|e| format!("{e}"))?;
        scene.settable(&path).map_err(|e| e.to_string())?;
        if self.steps < 2 {
            return Err("a study needs at least 2 values".into());
        }
        if self.steps > MAX_DESIGN_STEPS {
            return Err(format!(
                "{} values are more than the {MAX_DESIGN_STEPS} a Design panel study runs; `interreflect study` runs larger ones",
                self.steps
            ));
        }
        let mut points: Vec<DesignPoint> = Vec::new();
        // A range narrower than the field can tell apart (or of one value) builds one
        // scene again and again.
        let mut built = std::collections::HashMap::new();
        for k in 0..self.steps {
            let t = f64::from(k) / f64::from(self.steps - 1);
            // Not `from + (to - from) t`: the width of a range near the largest floats
            // overflows.
            let value = self.from * (1.0 - t) + self.to * t;
            let json = serde_json::Number::from_f64(value)
                .map(serde_json::Value::Number)
                .ok_or("the values must be finite")?;
            let scene = scene
                .with_fields([(&path, &json)])
                .map_err(|e| format!("point {k} ({path} = {value}): {e}"))?;
            let digest = scene
                .build(&format!("design study point {k}"))
                .map_err(|e| format!("point {k} ({path} = {value}): {e}"))?
                .simulation_digest();
            if let Some(&earlier) = built.get(&digest) {
                let earlier: &DesignPoint = &points[earlier];
                return Err(format!(
                    "point {k} ({path} = {value}) builds the same scene as {path} = {}: every point would be simulated twice; give a wider range or fewer values",
                    earlier.value
                ));
            }
            built.insert(digest, points.len());
            points.push(DesignPoint {
                value,
                scene,
                mse: None,
            });
        }
        Ok(points)
    }
}

/// A study to start once the first solution is shown (`view --design-study`).
#[derive(Resource, Clone, Debug, Default)]
pub struct RequestedStudy(pub Option<StudyRequest>);

/// Starts the [`RequestedStudy`] on the current scene and target once they have a first
/// solution, so that the study does not compete with it for the cores.
pub fn start_requested_study(
    mut requested: ResMut<RequestedStudy>,
    status: Res<SimStatus>,
    targets: Query<&Target>,
    mut jobs: ResMut<DesignJobs>,
) {
    if requested.0.is_none() || status.solutions == 0 {
        return;
    }
    let (Some(scene), Some(target)) = (status.scene.as_ref(), targets.iter().next()) else {
        return;
    };
    let request = requested.0.take().expect("checked above");
    // The request was checked against the scene before the window opened; the scene may
    // have been edited or reloaded since.
    if let Err(error) = jobs.start_study(scene, target.image.clone(), request) {
        error!("--design-study: {error}");
    }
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
        let points = request.points(scene)?;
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
