//! `interreflect movie`: moving content on a coating that needs seconds to minutes to
//! switch.
//!
//! The pipeline, frame by frame:
//!
//! 1. [`frames`]: the frames the run needs are indexed, none decoded or held; identical
//!    frames (equal files, equal images of an animation) share one content;
//! 2. a content is solved when a frame shown or the planner
//!    ([`PlannerState::frames_read`]) first needs it, from that frame decoded: its
//!    target is mapped onto the patches and solved at steady state (`proposed`, or `joint`
//!    with `--method joint`): its [`Ideal`] reflectance and LED drive, and the two
//!    references of `mse_over_time.png` (projection only at `r_max`; an instant-switching
//!    screen that has the ideal reflectance at every frame). It is let go after the last
//!    frame that shows it, so a long movie holds only what its planner looks ahead to;
//! 3. the planner chooses the frame's LED drive ([`PlannerState::drive`]); the reflectance
//!    of every patch, and of the coating between patch centres, evolves by the exact
//!    kinetics over the frame;
//! 4. the projector is compensated for that reflectance ([`compensate_frame`]), the
//!    projector images are composed at their resolution and what they deliver is rendered
//!    ([`crate::model::delivery`]);
//! 5. [`outputs`] writes the frames, the LED schedule, the reflectance per frame, the plot,
//!    a preview and the report; [`ScreenState`] saves where a piece of a long movie ended.
//!
//! [`live`] plays a frame source in real time instead, for the viewer's live mode.

pub mod frames;
pub mod live;
pub mod outputs;
pub mod state;

/// The most frames per second a movie is played at: above any projector's video rate, so
/// that a slip of the keyboard (`--fps 300000`), or an edited report, is not a run of
/// hundreds of thousands of frames.
pub const MAX_FPS: f64 = 1000.0;

/// The fewest frames per second: one every quarter of an hour, a slide show on a coating
/// that takes a minute to switch (a rate far below it is a slip, and its frames' times
/// would not fit a clock).
pub const MIN_FPS: f64 = 1e-3;

use anyhow::{Context, Result, bail};
use std::collections::HashMap;
use std::ops::Range;
use std::time::Instant;

use crate::model::RgbField;
use crate::model::delivery::{self, DeliveredLight, DeliveryInputs, ProjectorImage};
use crate::model::devices::{CoatingField, UvField};
use crate::model::imaging::metrics::{patch_mse, ssim_rgb};
use crate::model::optimisation::{
    self, FrameCompensation, JointOptions, Method, MethodKind, compensate_frame, reflectance_model,
};
use crate::model::progress::Progress;
use crate::model::temporal::{self, Ideal, Ideals, Planner, PlannerState, Schedule};
use crate::simulate::Simulator;
use crate::simulate::target::{TargetSampling, target_radiosity};

pub use frames::{FrameIndex, FrameSource, IndexedFrames, index_frames, is_still};
pub use state::ScreenState;

/// How each frame is compensated, and which steady-state method gives the ideals.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum MovieMethod {
    /// Reverse radiosity for the screen's reflectance, clipped; ideals from `proposed`.
    Projection,
    /// Bound-constrained least squares for the screen's reflectance; ideals from
    /// `proposed`.
    ProjectionQp,
    /// Bound-constrained least squares for the screen's reflectance; ideals from `joint`.
    Joint,
}

impl MovieMethod {
    /// The steady-state method each content's ideal comes from.
    pub fn ideal_method(self) -> Method {
        Method::defaults(match self {
            MovieMethod::Joint => MethodKind::Joint,
            _ => MethodKind::Proposed,
        })
    }

    /// How a frame's projector light is found.
    pub fn compensation(self) -> FrameCompensation {
        match self {
            MovieMethod::Projection => FrameCompensation::Projection,
            _ => FrameCompensation::LeastSquares(JointOptions::projection_qp()),
        }
    }

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            MovieMethod::Projection => "projection",
            MovieMethod::ProjectionQp => "projection-qp",
            MovieMethod::Joint => "joint",
        }
    }
}

/// The screen before the first frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Start {
    /// Unexposed: `r_max` everywhere.
    Fresh,
    /// Already at the steady state of the first frame's drive.
    Steady,
}

/// Everything a movie run is told.
#[derive(Clone, Debug)]
pub struct MovieOptions {
    /// Frames per second.
    pub fps: f64,
    /// The screen before the first frame (of the warm-up, when there is one).
    pub start: Start,
    /// How the LED drive is chosen.
    pub planner: Planner,
    /// How each frame is compensated.
    pub method: MovieMethod,
    /// The frames rendered (all when `None`).
    pub range: Option<Range<usize>>,
    /// Seconds simulated before the range without writing them.
    pub warmup_s: f64,
    /// Write the perceived and projector frames and the preview.
    pub images: bool,
}

impl MovieOptions {
    /// What makes two pieces of a movie one movie besides the scene and the frame rate:
    /// the planner with its settings, and the method.
    fn settings(&self) -> String {
        format!("{:?}, method {}", self.planner, self.method.name())
    }
}

/// One rendered frame's figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FrameRecord {
    /// Frame index in the whole movie.
    pub frame: usize,
    /// When it starts, seconds.
    pub time_s: f64,
    /// Per-patch MSE (0–255) of the frame on the screen as it is.
    pub mse: f64,
    /// SSIM of that radiosity against the target, through the patches (the paper's).
    pub ssim: f64,
    /// The same frame with projection only (`r_max`, no UV).
    pub projection_mse: f64,
    /// The same frame on an instant-switching screen at the frame's ideal reflectance.
    pub instant_mse: f64,
    /// Per-patch MSE of what the projector images deliver (when images are written).
    pub delivered_mse: Option<f64>,
    /// The mean coating reflectance over patches and channels.
    pub mean_reflectance: f64,
    /// Milliseconds: the kinetics and the compensation for the reflectance (including the
    /// forward solve that measures it).
    pub compensation_ms: f64,
    /// Milliseconds composing the projector images and rendering what they deliver.
    pub delivery_ms: Option<f64>,
}

/// A row of the LED schedule: LED `index` set to `value` at `time_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LedChange {
    /// Seconds.
    pub time_s: f64,
    /// The LED, in the scene's order over all arrays.
    pub index: usize,
    /// Drive value in [0, 1].
    pub value: f64,
}

impl LedChange {
    /// The rows of the LEDs whose drive at `time_s` differs from `previous` (every LED
    /// when there is none).
    fn between(previous: Option<&[f64]>, drive: &[f64], time_s: f64) -> Vec<LedChange> {
        drive
            .iter()
            .enumerate()
            .filter(|&(index, &value)| previous.is_none_or(|p| p[index] != value))
            .map(|(index, &value)| LedChange {
                time_s,
                index,
                value,
            })
            .collect()
    }
}

/// What a frame shows, handed to the writer as it is made (so that a long movie is never
/// held in memory).
pub struct RenderedFrame<'a> {
    /// Frame index.
    pub frame: usize,
    /// The reflectance after the frame's evolution.
    pub reflectance: &'a RgbField,
    /// The frame's radiosity at patch level, on the 0–255 scale.
    pub radiosity: &'a RgbField,
    /// With images: the perceived image (0–255, viewer resolution) and the projector
    /// images, in scene order.
    pub images: Option<(&'a [[f64; 3]], &'a [ProjectorImage])>,
    /// The LED schedule's rows from this frame on: every LED at the first frame rendered,
    /// then the LEDs whose drive changed.
    pub led_changes: &'a [LedChange],
}

/// A finished movie (or piece of one).
pub struct Movie {
    /// The rendered frames' figures.
    pub records: Vec<FrameRecord>,
    /// The frames rendered.
    pub range: Range<usize>,
    /// Frames simulated before the range (the warm-up).
    pub warmup_frames: usize,
    /// Milliseconds solving the ideals and references of the contents the run needed.
    pub ideals_ms: f64,
    /// Distinct contents solved: those of the frames rendered and of the frames the
    /// planner read (warm-up included), not the whole movie's.
    pub contents_solved: usize,
    /// The most contents held at once: each is let go after the last frame that shows it.
    pub most_contents_held: usize,
    /// Milliseconds the planner took, and the plans it made.
    pub planning_ms: f64,
    /// Plans the lookahead made.
    pub plans: usize,
    /// The screen after the last frame.
    pub state: ScreenState,
}

/// What each distinct content needs: its target on the patches, its ideal, and the
/// per-frame references.
struct Content {
    target: RgbField,
    ideal: Ideal,
    projection_mse: f64,
    instant_mse: f64,
}

/// Runs a movie of the frames at `source` on `simulator`'s scene. `resume` continues from
/// a saved state; `emit` receives every rendered frame (with its images when
/// `options.images`).
pub fn run(
    simulator: &Simulator,
    source: &FrameSource,
    options: &MovieOptions,
    resume: Option<ScreenState>,
    progress: &dyn Fn(usize, usize),
    emit: &mut dyn FnMut(RenderedFrame) -> Result<()>,
) -> Result<Movie> {
    simulator.check_white_scale()?;
    let installation = &simulator.transport.installation;
    let material = &installation.material;
    let led_weights = &simulator.transport.led_weights;
    let total = source.len();
    let range = options.range.clone().unwrap_or(0..total);
    if range.start >= range.end || range.end > total {
        bail!(
            "--frames-range {}..{} is outside the movie's {total} frames (0..{total})",
            range.start,
            range.end
        );
    }
    if let Some(state) = &resume {
        state.check(simulator, (options.fps, &options.settings()), range.start)?;
        state.check_movie(source)?;
    }
    let window = frames_needed(options, total, resume.as_ref());
    let first = window.start;
    let mut store = ContentStore::new(simulator, options.method, source.index(window)?);
    let end = store.index.end();
    let dt = 1.0 / options.fps;
    let mut planner = PlannerState::new(options.planner);
    let resumed_plan = resume.as_ref().map(|s| (s.plan.clone(), s.plan_start));
    store.solve(source, &[first])?;
    let mut screen = initial_screen(simulator, options.start, store.ideal(first), resume)?;
    if let Some((plan, plan_start)) = resumed_plan {
        planner.restore(plan, plan_start);
    }
    let mut movie = Movie {
        records: Vec::new(),
        range: range.clone(),
        warmup_frames: range.start - first,
        ideals_ms: 0.0,
        contents_solved: 0,
        most_contents_held: 0,
        planning_ms: 0.0,
        plans: 0,
        state: ScreenState::default(),
    };
    let mut previous: Option<Vec<f64>> = None;
    let mut shown_last: Option<ShownContent> = None;
    for k in first..range.end {
        let frame_started = Instant::now();
        if k >= range.start {
            store.prepare_shown(source, k, options.images, &mut shown_last)?;
        }
        store.solve(source, &planner.frames_read(k, end, options.fps))?;
        let schedule = Schedule {
            material,
            led_weights,
            fps: options.fps,
            ideals: &store,
            end,
        };
        let next = planner.drive(&schedule, k, &screen.reflectance);
        if next != screen.drive {
            screen.drive = next;
            screen.uv_field = simulator.uv_field(&screen.drive);
        }
        let uv = led_weights.illuminance(&screen.drive);
        temporal::evolve_patches(material, &mut screen.reflectance, &uv, dt);
        screen.coating.evolve(material, &screen.uv_field, dt);
        if k < range.start {
            store.release_after(k);
            continue;
        }
        let time_s = k as f64 * dt;
        let led_changes = LedChange::between(previous.as_deref(), &screen.drive, time_s);
        previous = Some(screen.drive.clone());
        let shown = show_frame(
            simulator,
            (store.content(k), shown_last.as_ref().expect("read above")),
            (k, time_s, frame_started),
            &screen,
            &uv,
            options,
        )?;
        emit(RenderedFrame {
            frame: k,
            reflectance: &screen.reflectance,
            radiosity: &shown.radiosity_255,
            images: shown
                .delivered
                .as_ref()
                .map(|(perceived, delivered)| (perceived.as_slice(), delivered.images.as_slice())),
            led_changes: &led_changes,
        })?;
        movie.records.push(shown.record);
        screen.warm = Some(shown.radiosity);
        store.release_after(k);
        progress(k + 1 - range.start, range.len());
    }
    movie.ideals_ms = store.solving_ms;
    movie.contents_solved = store.solved_count;
    movie.most_contents_held = store.most_held;
    movie.planning_ms = planner.planning_ms;
    movie.plans = planner.plans;
    movie.state = ScreenState::new(
        simulator,
        options.fps,
        range.end,
        &screen.reflectance,
        &screen.coating,
        &screen.drive,
        planner.plan(),
        screen.warm.as_ref(),
        &options.settings(),
    )
    .of_movie(source)?;
    Ok(movie)
}

/// What the frames shown of one content share: the target as the viewer sees it through
/// the patches (0–255), and with `--images` the frame itself at the viewer's resolution.
struct ShownContent {
    content: usize,
    viewed_target: Vec<[f64; 3]>,
    image: Option<Vec<[f64; 3]>>,
}

impl ShownContent {
    /// Those of `content`, whose target on the patches is `target`, and its frame's
    /// `image` when images are made.
    fn new(
        simulator: &Simulator,
        content: usize,
        target: &RgbField,
        image: Option<Vec<[f64; 3]>>,
    ) -> Self {
        Self {
            content,
            viewed_target: simulator.render_viewer(&target.scaled(255.0 / simulator.white)),
            image,
        }
    }
}

/// The contents a run needs, each solved when a frame shown or the planner first needs it
/// and let go after the last frame of the run's window that shows it. A movie of distinct
/// frames so holds only the frames its planner looks ahead to, whatever its length.
struct ContentStore<'a> {
    simulator: &'a Simulator,
    method: MovieMethod,
    /// Which content every frame of the window shows.
    index: FrameIndex,
    /// Per content, the last frame of the window that shows it.
    last_shown: Vec<usize>,
    /// The solutions held, by content.
    held: HashMap<usize, Content>,
    /// Contents solved so far, how many were held at once at most, and the milliseconds
    /// solving them took.
    solved_count: usize,
    most_held: usize,
    solving_ms: f64,
}

impl<'a> ContentStore<'a> {
    fn new(simulator: &'a Simulator, method: MovieMethod, index: FrameIndex) -> Self {
        let contents = index.first_shown.len();
        let mut last_shown = vec![0; contents];
        for (offset, &content) in index.content.iter().enumerate() {
            last_shown[content] = index.first + offset;
        }
        Self {
            simulator,
            method,
            index,
            last_shown,
            held: HashMap::new(),
            solved_count: 0,
            most_held: 0,
            solving_ms: 0.0,
        }
    }

    /// Solves the contents of `frames` that are not held, each from its frame read from
    /// `source`.
    fn solve(&mut self, source: &FrameSource, frames: &[usize]) -> Result<()> {
        for &frame in frames {
            self.solve_frame(source, frame, None)?;
        }
        Ok(())
    }

    /// Solves the content of `frame` unless it is held, from `image` (the frame at the
    /// viewer's resolution) or else the frame read from `source`.
    fn solve_frame(
        &mut self,
        source: &FrameSource,
        frame: usize,
        image: Option<&[[f64; 3]]>,
    ) -> Result<()> {
        if self.holds(frame) {
            return Ok(());
        }
        let read;
        let image = match image {
            Some(image) => image,
            None => {
                read = source.frame(frame, self.simulator.viewer().resolution)?;
                &read
            }
        };
        let started = Instant::now();
        let content = self.index.content_of(frame);
        let solved = solve_content(self.simulator, image, self.method)
            .with_context(|| format!("the steady state of the content of frame {frame}"))?;
        self.held.insert(content, solved);
        self.solving_ms += started.elapsed().as_secs_f64() * 1e3;
        self.solved_count += 1;
        self.most_held = self.most_held.max(self.held.len());
        Ok(())
    }

    /// Readies output `frame` to be shown: its content solved and, when it shows another
    /// content than the frame before, what the frames of that content share (`shown`).
    /// The frame is decoded once for both, and only when either needs it.
    fn prepare_shown(
        &mut self,
        source: &FrameSource,
        frame: usize,
        images: bool,
        shown: &mut Option<ShownContent>,
    ) -> Result<()> {
        let content = self.index.content_of(frame);
        let new_content = shown.as_ref().is_none_or(|s| s.content != content);
        let image = if (new_content && images) || !self.holds(frame) {
            Some(source.frame(frame, self.simulator.viewer().resolution)?)
        } else {
            None
        };
        self.solve_frame(source, frame, image.as_deref())?;
        if new_content {
            *shown = Some(ShownContent::new(
                self.simulator,
                content,
                &self.content(frame).target,
                image.filter(|_| images),
            ));
        }
        Ok(())
    }

    /// Whether the content of `frame` is solved and held.
    fn holds(&self, frame: usize) -> bool {
        self.held.contains_key(&self.index.content_of(frame))
    }

    /// The solved content of `frame`.
    fn content(&self, frame: usize) -> &Content {
        self.held
            .get(&self.index.content_of(frame))
            .expect("a frame's content is solved before it is read")
    }

    /// Lets go of the contents no frame after `frame` shows.
    fn release_after(&mut self, frame: usize) {
        let content = self.index.content_of(frame);
        if self.last_shown[content] == frame {
            self.held.remove(&content);
        }
    }
}

impl Ideals for ContentStore<'_> {
    fn ideal(&self, frame: usize) -> &Ideal {
        &self.content(frame).ideal
    }
}

/// A frame as the screen shows it: its figures, the radiosity of its compensation, and
/// with `--images` the perceived image (0–255) and what the projector images deliver.
struct ShownFrame {
    record: FrameRecord,
    radiosity: RgbField,
    /// `radiosity` on the 0–255 scale.
    radiosity_255: RgbField,
    delivered: Option<(Vec<[f64; 3]>, delivery::Delivery)>,
}

/// Compensates the projector for the reflectance on `screen` now (step 4), measures the
/// frame against its content's target and, with `options.images`, composes its projector
/// images and renders what they deliver.
fn show_frame(
    simulator: &Simulator,
    (content, shown): (&Content, &ShownContent),
    (frame, time_s, started): (usize, f64, Instant),
    screen: &Screen,
    uv: &[f64],
    options: &MovieOptions,
) -> Result<ShownFrame> {
    let problem = simulator.problem(&content.target);
    let solution = compensate_frame(
        &problem,
        &screen.reflectance,
        &screen.drive,
        uv,
        &options.method.compensation(),
        screen.warm.as_ref(),
    )
    .with_context(|| format!("frame {frame} ({} s)", crate::input::shown(time_s)))?;
    let compensation_ms = started.elapsed().as_secs_f64() * 1e3;
    let radiosity_255 = solution.radiosity.scaled(255.0 / simulator.white);
    let (w, h) = simulator.viewer().resolution;
    let ssim = ssim_rgb(
        &simulator.render_viewer(&radiosity_255),
        &shown.viewed_target,
        w as usize,
        h as usize,
    );
    let reflectance = &screen.reflectance;
    let mut record = FrameRecord {
        frame,
        time_s,
        mse: solution.mse,
        ssim,
        projection_mse: content.projection_mse,
        instant_mse: content.instant_mse,
        delivered_mse: None,
        mean_reflectance: reflectance.values().sum::<f64>() / (3 * reflectance.len()) as f64,
        compensation_ms,
        delivery_ms: None,
    };
    let delivered = if let Some(image) = &shown.image {
        let delivery_started = Instant::now();
        let (perceived, delivered) = deliver_frame(
            simulator,
            image,
            &content.target,
            &solution,
            &screen.uv_field,
            &screen.coating,
        )?;
        record.delivered_mse = Some(patch_mse(
            &delivered.radiosity,
            &content.target,
            simulator.white,
        ));
        record.delivery_ms = Some(delivery_started.elapsed().as_secs_f64() * 1e3);
        Some((perceived, delivered))
    } else {
        None
    };
    Ok(ShownFrame {
        record,
        radiosity: solution.radiosity,
        radiosity_255,
        delivered,
    })
}

/// An upper bound of any patch's radiosity: `B = r (G + F B)` with every row of `F`
/// summing to at most 1 gives `max B <= max (r G) / (1 - max r)`, `G` the irradiance at
/// full white and `r = r_max`. A little slack covers the rounding of a saved solve.
fn reachable_radiosity(simulator: &Simulator) -> f64 {
    let transport = &simulator.transport;
    let r_max = transport.installation.material.r_max;
    let reflectance = r_max.iter().copied().fold(0.0, f64::max);
    let emission = (0..transport.installation.patches.len())
        .map(|x| reflectance * transport.blend.irradiance(x, 1.0))
        .fold(0.0, f64::max);
    (1.0 + 1e-6) * emission / (1.0 - reflectance).max(1e-12)
}

/// The screen before the first frame: the LED drive, its UV between patch centres, the
/// patches' and the coating's reflectance, and the radiosity that starts the next solve —
/// from a saved state, or fresh, or at the steady state of the first frame's `ideal`.
fn initial_screen(
    simulator: &Simulator,
    start: Start,
    ideal: &Ideal,
    resume: Option<ScreenState>,
) -> Result<Screen> {
    let material = &simulator.transport.installation.material;
    if let Some(state) = resume {
        state.check_radiosity_bound(reachable_radiosity(simulator))?;
        let uv_field = simulator.uv_field(&state.drive);
        let coating = state.coating(material, &uv_field)?;
        return Ok(Screen {
            drive: state.drive.clone(),
            uv_field,
            reflectance: state.reflectance(),
            coating,
            warm: state.warm_radiosity(),
        });
    }
    let drive = ideal.led_values.clone();
    let uv_field = simulator.uv_field(&drive);
    let (reflectance, coating) = match start {
        Start::Fresh => (
            RgbField::filled(
                simulator.transport.installation.patches.len(),
                material.r_max,
            ),
            CoatingField::unexposed(material, &uv_field),
        ),
        Start::Steady => (
            ideal.reflectance.clone(),
            CoatingField::steady(material, &uv_field),
        ),
    };
    Ok(Screen {
        drive,
        uv_field,
        reflectance,
        coating,
        warm: None,
    })
}

/// The screen as a movie goes: the LED drive held, its UV between patch centres, the
/// reflectance of the patches and of the coating between them, and the last radiosity.
struct Screen {
    drive: Vec<f64>,
    uv_field: UvField,
    reflectance: RgbField,
    coating: CoatingField,
    warm: Option<RgbField>,
}

/// Composes a frame's projector images at their resolution for the coating as it is, and
/// renders the light they deliver as the viewer sees it (0–255).
fn deliver_frame(
    simulator: &Simulator,
    image: &[[f64; 3]],
    target: &RgbField,
    solution: &crate::model::optimisation::Solution,
    uv_field: &UvField,
    coating: &CoatingField,
) -> Result<(Vec<[f64; 3]>, delivery::Delivery)> {
    let scale = 255.0 / simulator.white;
    let sharp: Vec<[f64; 3]> = image.iter().map(|p| p.map(|v| v / scale)).collect();
    let shares = simulator
        .transport
        .blend
        .shares_of(&solution.projector_fractions);
    let inputs = DeliveryInputs {
        scene: simulator.light_scene(uv_field, coating),
        solver: simulator.transport.installation.solver,
        shares: &shares,
        target,
        viewer: simulator.viewer(),
        image: &sharp,
    };
    let delivered = delivery::deliver(
        &inputs,
        &solution.reflectance,
        &solution.emission,
        &solution.radiosity,
    )?;
    let perceived = DeliveredLight::new(inputs.scene, &delivered)
        .render(&simulator.viewer_hits)
        .into_iter()
        .map(|p| p.map_or([0.0; 3], |l| l.radiosity.map(|v| v * scale)))
        .collect();
    Ok((perceived, delivered))
}

/// The output frames a run of `options` on a movie of `total` frames simulates, and those
/// its planner looks at past them: from the first frame of the warm-up (or the frame a
/// saved state `resume` stops at) to as far as the planner looks from the range's last.
/// Only their contents need be read and solved: a piece of a long movie does its own part.
fn frames_needed(
    options: &MovieOptions,
    total: usize,
    resume: Option<&ScreenState>,
) -> Range<usize> {
    let range = options.range.clone().unwrap_or(0..total);
    let warmup_frames = ((options.warmup_s * options.fps).round() as usize).min(range.start);
    let first = match resume {
        Some(state) => state.next_frame,
        None => range.start - warmup_frames,
    };
    let ahead = options.planner.frames_ahead(options.fps);
    let end = range.end.saturating_sub(1).saturating_add(ahead).min(total);
    // A state from elsewhere in the movie is refused by the run, not here.
    first.min(end)..end
}

/// The target, ideal and references of a content whose frame is `image` (0–255 at the
/// viewer's resolution).
fn solve_content(
    simulator: &Simulator,
    image: &[[f64; 3]],
    method: MovieMethod,
) -> Result<Content> {
    let installation = &simulator.transport.installation;
    let target = target_radiosity(
        &installation.patches,
        simulator.viewer(),
        &simulator.target_hits,
        image,
        simulator.white,
        TargetSampling::Area,
    );
    let problem = simulator.problem(&target);
    let none = Progress::new();
    let ideal = optimisation::solve(&problem, &method.ideal_method(), &none)?;
    let projection =
        optimisation::solve(&problem, &Method::defaults(MethodKind::Projection), &none)?;
    let instant = compensate_frame(
        &problem,
        &ideal.reflectance,
        &ideal.led_values,
        &ideal.uv,
        &method.compensation(),
        None,
    )?;
    let model = reflectance_model(&problem, &instant, &method.compensation())?;
    Ok(Content {
        ideal: Ideal {
            compensated: model.compensated,
            reflectance: ideal.reflectance,
            led_values: ideal.led_values,
            gradient: model.gradient,
            curvature: model.curvature,
        },
        projection_mse: projection.mse,
        instant_mse: instant.mse,
        target,
    })
}
