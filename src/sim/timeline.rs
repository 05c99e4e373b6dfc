//! A movie's timeline (`view SCENE --movie DIR`, DIR written by
//! `interreflect movie`): play, pause and scrub through its frames at their rate; the
//! screens show each frame's perceived light, the coating's reflectance or the LEDs' UV at
//! patch level, from the movie's `radiosity.npy`, `reflectance.npy` and LED schedule.
//!
//! The live mode (`view SCENE --live FRAMES`, [`LiveMovie`]) plays a frame source in real
//! time instead, compensating each frame as it comes ([`crate::movie::live`]), and shows
//! whether the compensation keeps up.

use anyhow::{Context, Result, bail};
use bevy::prelude::*;
use std::ops::Range;
use std::path::{Path, PathBuf};

use super::SimResults;
use crate::hardware::movie::MovieTrack;
use crate::model::RgbField;
use crate::model::devices::LedWeights;
use crate::movie::IndexedFrames;
use crate::movie::live::LivePlayer;
use crate::movie::outputs;
use crate::simulate::Simulator;
use std::sync::Arc;

/// A frame source played live on the current scene.
#[derive(Resource)]
pub struct LiveMovie {
    /// The frames, indexed at the viewer's resolution.
    pub frames: Arc<IndexedFrames>,
    /// Frames per second.
    pub fps: f64,
    /// The playback, for the lit scene it was started on.
    pub player: Option<(Arc<Simulator>, LivePlayer)>,
}

/// Starts the live playback once the scene is lit, and again when it is lit anew (an
/// edit): the playback belongs to one scene.
pub fn run_live(results: Res<SimResults>, live: Option<ResMut<LiveMovie>>) {
    let (Some(mut live), Some(simulator)) = (live, &results.simulator) else {
        return;
    };
    let current = live
        .player
        .as_ref()
        .is_some_and(|(for_simulator, _)| Arc::ptr_eq(for_simulator, simulator));
    if !current {
        let paused = live.player.as_ref().is_some_and(|(_, p)| p.is_paused());
        let player = LivePlayer::start(simulator.clone(), live.frames.clone(), live.fps);
        player.set_paused(paused);
        live.player = Some((simulator.clone(), player));
    }
}

/// A recorded movie and where the timeline stands in it.
#[derive(Resource, Clone, Debug)]
pub struct MovieTimeline {
    /// The movie's directory.
    pub dir: PathBuf,
    /// Its frame rate and frames, and its LED schedule.
    pub track: MovieTrack,
    /// The name of the scene the movie was made for (`report.json`'s `scene`).
    pub scene: Option<String>,
    /// The digest of what that scene builds (`scene_digest`; movies before it have none).
    pub scene_digest: Option<String>,
    /// Patches per frame in the arrays.
    pub patches: usize,
    /// Per frame, patch and channel: the reflectance.
    reflectance: Vec<f32>,
    /// Per frame, patch and channel: the radiosity, 0–255.
    radiosity: Vec<f32>,
    /// The per-patch MSE of every frame.
    pub mse: Vec<f64>,
    /// Playing (else paused).
    pub playing: bool,
    /// Seconds since the first frame.
    pub time_s: f64,
}

impl MovieTimeline {
    /// Reads a movie directory: `report.json`, `leds.csv`, `reflectance.npy` and
    /// `radiosity.npy`.
    pub fn load(dir: &Path) -> Result<Self> {
        let track = MovieTrack::read(dir)?;
        let report: serde_json::Value = serde_json::from_str(
            &crate::input::read_text(&dir.join("report.json"), crate::input::MAX_REPORT_BYTES)
                .with_context(|| format!("cannot read {}", dir.join("report.json").display()))?,
        )?;
        let mse: Vec<f64> = report["frames"]
            .as_array()
            .map(|frames| frames.iter().filter_map(|f| f["mse"].as_f64()).collect())
            .unwrap_or_default();
        let frames = track.frames.len();
        let reflectance_range = Values {
            valid: |r| (0.0..=1.0).contains(&r),
            what: "a reflectance in [0, 1]",
        };
        let radiosity_range = Values {
            valid: |b| b.is_finite() && b >= 0.0,
            what: "a finite, non-negative radiosity",
        };
        let (reflectance, patches) =
            read_frames_npy(&dir.join("reflectance.npy"), frames, reflectance_range)?;
        let (radiosity, patches_b) =
            read_frames_npy(&dir.join("radiosity.npy"), frames, radiosity_range)?;
        if patches != patches_b {
            bail!(
                "{}: reflectance.npy has {patches} patches, radiosity.npy {patches_b}",
                dir.display()
            );
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            scene: report["scene"].as_str().map(str::to_string),
            scene_digest: report["scene_digest"].as_str().map(str::to_string),
            track,
            patches,
            reflectance,
            radiosity,
            mse,
            playing: true,
            time_s: 0.0,
        })
    }

    /// The frames.
    pub fn frames(&self) -> Range<usize> {
        self.track.frames.clone()
    }

    /// The frame shown now.
    pub fn frame(&self) -> usize {
        let offset = (self.time_s * self.track.fps).floor().max(0.0) as usize;
        (self.track.frames.start + offset).min(self.track.frames.end - 1)
    }

    /// Shows `frame` (clamped to the movie).
    pub fn seek(&mut self, frame: usize) {
        let frame = frame.clamp(self.track.frames.start, self.track.frames.end - 1);
        // The middle of the frame, so rounding never shows its neighbour.
        self.time_s = ((frame - self.track.frames.start) as f64 + 0.5) / self.track.fps;
    }

    /// Advances by `seconds` when playing, from the end back to the start.
    pub fn advance(&mut self, seconds: f64) {
        if !self.playing {
            return;
        }
        let length = self.track.frames.len() as f64 / self.track.fps;
        self.time_s = (self.time_s + seconds) % length;
    }

    /// The LED drive during `frame`.
    pub fn drive(&self, frame: usize) -> &[f64] {
        let at = self
            .track
            .changes
            .partition_point(|(f, _)| *f <= frame)
            .saturating_sub(1);
        &self.track.changes[at].1
    }

    /// `frame`'s radiosity (0–255) and reflectance per patch, and the UV of its drive.
    pub fn fields(&self, frame: usize, weights: &LedWeights) -> (RgbField, RgbField, Vec<f64>) {
        let k = frame - self.track.frames.start;
        let n = self.patches;
        let field =
            |data: &[f32]| RgbField::from_fn(n, |c, x| f64::from(data[(k * n + x) * 3 + c]));
        let drive = self.drive(frame);
        let uv = if drive.len() == weights.leds() {
            weights.illuminance(drive)
        } else {
            vec![0.0; n]
        };
        (field(&self.radiosity), field(&self.reflectance), uv)
    }
}

/// What an array's values may be, and how a message says it.
struct Values {
    valid: fn(f32) -> bool,
    what: &'static str,
}

/// A float32 `.npy` of shape `frames x N x 3` whose values are all `values`: the data and N.
fn read_frames_npy(path: &Path, frames: usize, values: Values) -> Result<(Vec<f32>, usize)> {
    let bytes = crate::input::read_bytes(path, u64::MAX)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let npy = crate::input::npy_file(&bytes)
        .with_context(|| format!("{}: not a readable .npy file", path.display()))?;
    let shape = npy.shape().to_vec();
    if shape.len() != 3 || shape[0] as usize != frames || shape[2] != 3 {
        bail!(
            "{}: shape {shape:?}, expected [{frames}, N, 3] (the movie's frames)",
            path.display()
        );
    }
    if npy.order() != npyz::Order::C {
        bail!(
            "{}: the array is in Fortran (column-major) order, not as `movie` writes it",
            path.display()
        );
    }
    let data = npy
        .into_vec::<f32>()
        .with_context(|| format!("{}: not float32", path.display()))?;
    let patches = shape[1] as usize;
    // A damaged or hand-made array would play as black or white patches without a word.
    if let Some(at) = data.iter().position(|&v| !(values.valid)(v)) {
        bail!(
            "{}: frame {}, patch {}, channel {} holds {}, not {}",
            path.display(),
            at / (3 * patches.max(1)),
            at / 3 % patches.max(1),
            at % 3,
            data[at],
            values.what
        );
    }
    Ok((data, patches))
}

/// The file of `frame`'s image for the projector called `name` (of `projectors` in the
/// scene), as `interreflect movie` wrote it.
pub fn projector_frame_file(
    timeline: &MovieTimeline,
    name: &str,
    projectors: usize,
    frame: usize,
) -> PathBuf {
    let folder = outputs::projector_folder_named(name, projectors);
    timeline.dir.join(outputs::frame_file(&folder, frame))
}

/// Moves the timeline on by the real time since the last frame.
pub fn advance_timeline(time: Res<Time<Real>>, timeline: Option<ResMut<MovieTimeline>>) {
    if let Some(mut timeline) = timeline
        && timeline.playing
    {
        timeline.advance(f64::from(time.delta_secs()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_timeline_plays_loops_and_seeks_by_frame() {
        let n = 2;
        let frames = 4;
        let mut timeline = MovieTimeline {
            dir: PathBuf::new(),
            scene: None,
            scene_digest: None,
            track: MovieTrack {
                scene_digest: None,
                fps: 10.0,
                frames: 20..24,
                changes: vec![(20, vec![0.0]), (22, vec![1.0])],
            },
            patches: n,
            reflectance: (0..frames * n * 3).map(|i| i as f32).collect(),
            radiosity: vec![0.0; frames * n * 3],
            mse: vec![1.0; frames],
            playing: true,
            time_s: 0.0,
        };
        assert_eq!(timeline.frame(), 20);
        timeline.advance(0.25);
        assert_eq!(timeline.frame(), 22);
        timeline.advance(0.2);
        assert_eq!(timeline.frame(), 20, "loops after the last frame");
        timeline.seek(23);
        assert_eq!(timeline.frame(), 23);
        assert_eq!(timeline.drive(21), &[0.0]);
        assert_eq!(timeline.drive(23), &[1.0]);
        let weights = LedWeights::new(1, n, vec![0.5, 2.0]);
        let (_, reflectance, uv) = timeline.fields(23, &weights);
        assert_eq!(reflectance[1][1], ((3 * n + 1) * 3 + 1) as f64);
        assert_eq!(uv, vec![0.5, 2.0]);
        timeline.playing = false;
        timeline.advance(1.0);
        assert_eq!(timeline.frame(), 23, "paused");
    }

    #[test]
    fn an_array_of_values_a_movie_cannot_hold_is_refused_at_its_frame_and_patch() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("reflectance.npy");
        let mut data = vec![0.5f32; 2 * 4 * 3];
        data[(4 + 2) * 3 + 1] = f32::NAN;
        crate::export::write_npy_f32_shaped(&path, &[2, 4, 3], &data).unwrap();
        let reflectance = || Values {
            valid: |r| (0.0..=1.0).contains(&r),
            what: "a reflectance in [0, 1]",
        };
        let error = format!(
            "{:#}",
            read_frames_npy(&path, 2, reflectance()).unwrap_err()
        );
        assert!(
            error.contains("frame 1, patch 2, channel 1 holds NaN, not a reflectance in [0, 1]"),
            "{error}"
        );
    }
}
