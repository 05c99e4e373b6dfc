//! Live playback: a frame source played in real time (looping), each frame compensated for
//! the reflectance the screen has when it is due, on a thread of its own. When a frame
//! takes longer than the frame period, the frames it overran are dropped (the coating
//! still evolves through their time under the drive held) and counted, so the viewer can
//! say whether the compensation keeps up.
//!
//! The LEDs follow each content's `proposed` ideal (the greedy planner); an ideal is solved
//! the first time its content comes up, from its frame decoded from the source, which a
//! source of ever new frames pays for in dropped frames. Only the targets and drives of the
//! contents played are kept, not the frames.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::frames::IndexedFrames;
use crate::model::RgbField;
use crate::model::optimisation::{self, FrameCompensation, Method, MethodKind, compensate_frame};
use crate::model::progress::Progress;
use crate::model::temporal::evolve_patches;
use crate::simulate::Simulator;
use crate::simulate::target::{TargetSampling, target_radiosity};

/// How many frame times the status keeps (for the median).
const KEPT_TIMES: usize = 60;

/// The last frame computed.
#[derive(Clone, Debug)]
pub struct LiveFrame {
    /// Frame index in the source.
    pub frame: usize,
    /// Radiosity per patch, 0–255.
    pub radiosity: RgbField,
    /// Reflectance per patch.
    pub reflectance: RgbField,
    /// UV illuminance per patch.
    pub uv: Vec<f64>,
    /// Per-patch MSE.
    pub mse: f64,
}

/// Where the playback stands.
#[derive(Clone, Debug, Default)]
pub struct LiveStatus {
    /// The newest frame.
    pub shown: Option<Arc<LiveFrame>>,
    /// Frames computed.
    pub computed: usize,
    /// Frames dropped because the one before overran its period.
    pub dropped: usize,
    /// Milliseconds of the last frames (kinetics, compensation, its forward solve).
    pub frame_ms: VecDeque<f64>,
    /// Why playback stopped.
    pub error: Option<String>,
}

impl LiveStatus {
    /// The median of the recent frame times, ms.
    pub fn median_ms(&self) -> Option<f64> {
        let mut times: Vec<f64> = self.frame_ms.iter().copied().collect();
        times.sort_by(f64::total_cmp);
        times.get(times.len() / 2).copied()
    }
}

/// A live playback on its thread; stopped when dropped.
pub struct LivePlayer {
    status: Arc<Mutex<LiveStatus>>,
    paused: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Frames per second.
    pub fps: f64,
}

impl LivePlayer {
    /// Starts playing `frames` at `fps` on `simulator`'s scene, from an unexposed screen.
    pub fn start(simulator: Arc<Simulator>, frames: Arc<IndexedFrames>, fps: f64) -> Self {
        let status = Arc::new(Mutex::new(LiveStatus::default()));
        let paused = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (status, paused, stop) = (status.clone(), paused.clone(), stop.clone());
            std::thread::spawn(move || {
                if let Err(error) = play(&simulator, &frames, fps, &status, &paused, &stop) {
                    status.lock().expect("status").error = Some(format!("{error:#}"));
                }
            })
        };
        Self {
            status,
            paused,
            stop,
            thread: Some(thread),
            fps,
        }
    }

    /// A copy of the status.
    pub fn status(&self) -> LiveStatus {
        self.status.lock().expect("status").clone()
    }

    /// Pauses or resumes (the screen's time stands still while paused).
    pub fn set_paused(&self, paused: bool) {
        self.paused.store(paused, Ordering::Relaxed);
    }

    /// Whether it is paused.
    pub fn is_paused(&self) -> bool {
        self.paused.load(Ordering::Relaxed)
    }
}

impl Drop for LivePlayer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The playback loop.
fn play(
    simulator: &Simulator,
    frames: &IndexedFrames,
    fps: f64,
    status: &Mutex<LiveStatus>,
    paused: &AtomicBool,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let installation = &simulator.transport.installation;
    let material = &installation.material;
    let weights = &simulator.transport.led_weights;
    let n = installation.patches.len();
    let period = 1.0 / fps;
    let scale = 255.0 / simulator.white;
    let mut targets: HashMap<usize, (RgbField, Vec<f64>)> = HashMap::new();
    let mut reflectance = RgbField::filled(n, material.r_max);
    let mut drive = vec![0.0; weights.leds()];
    let mut warm: Option<RgbField> = None;
    // Seconds of the movie played; the frame due is `floor(played * fps)`, looping.
    let mut played = 0.0f64;
    let mut last_tick = Instant::now();
    let mut last_frame: Option<usize> = None;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if !paused.load(Ordering::Relaxed) {
            played += now.duration_since(last_tick).as_secs_f64();
        }
        last_tick = now;
        let count = (played * fps).floor() as usize;
        let due = count % frames.index.content.len();
        if last_frame == Some(count) {
            std::thread::sleep(Duration::from_secs_f64(period / 4.0).min(Duration::from_millis(5)));
            continue;
        }
        let started = Instant::now();
        // The frames overrun since the last one: the screen lived through them under the
        // drive held.
        let skipped = last_frame.map_or(0, |last| count.saturating_sub(last + 1));
        if skipped > 0 {
            let uv = weights.illuminance(&drive);
            evolve_patches(material, &mut reflectance, &uv, skipped as f64 * period);
        }
        let content = frames.index.content_of(due);
        if let std::collections::hash_map::Entry::Vacant(slot) = targets.entry(content) {
            let image = frames
                .source
                .frame(frames.index.first_shown[content], frames.size)?;
            let target = target_radiosity(
                &installation.patches,
                simulator.viewer(),
                &simulator.target_hits,
                &image,
                simulator.white,
                TargetSampling::Area,
            );
            let problem = simulator.problem(&target);
            let ideal = optimisation::solve(
                &problem,
                &Method::defaults(MethodKind::Proposed),
                &Progress::new(),
            )?;
            slot.insert((target, ideal.led_values));
        }
        let (target, ideal_drive) = &targets[&content];
        drive.clone_from(ideal_drive);
        let uv = weights.illuminance(&drive);
        evolve_patches(material, &mut reflectance, &uv, period);
        let solution = compensate_frame(
            &simulator.problem(target),
            &reflectance,
            &drive,
            &uv,
            &FrameCompensation::Projection,
            warm.as_ref(),
        )?;
        let frame = Arc::new(LiveFrame {
            frame: due,
            radiosity: solution.radiosity.scaled(scale),
            reflectance: reflectance.clone(),
            uv,
            mse: solution.mse,
        });
        warm = Some(solution.radiosity);
        last_frame = Some(count);
        let mut status = status.lock().expect("status");
        status.shown = Some(frame);
        status.computed += 1;
        status.dropped += skipped;
        status
            .frame_ms
            .push_back(started.elapsed().as_secs_f64() * 1e3);
        while status.frame_ms.len() > KEPT_TIMES {
            status.frame_ms.pop_front();
        }
    }
    Ok(())
}
