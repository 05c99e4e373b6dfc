//! The 3D viewer: the simulation's results drawn on the screens, seen from the viewer's
//! pose, walked through, orbited or compared method by method, with egui panels to edit
//! the installation while the simulation keeps up in the background.
//!
//! # The view, stage by stage ([`ViewSet`])
//!
//! 1. [`ViewSet::Input`] — camera controls (walk, orbit) and LED picking read the input.
//! 2. [`ViewSet::Meshes`] — when the lit scene changes, one mesh per surface (and per
//!    method in the comparison view) is built; when a solution arrives, the light its
//!    projector images deliver is sampled on a texel grid over every surface on the async
//!    pool, and the textures are filled from it (and refilled when another quantity is
//!    chosen). With a movie ([`crate::sim::timeline`]), the timeline moves on and its frame is painted
//!    over the main view.
//! 3. [`ViewSet::Overlay`] — gizmos for the projectors' frusta, the LEDs and the viewer.
//! 4. [`ViewSet::Automation`] — for `--screenshot`, the frame counting, the capture and
//!    the exit. (Hot reload of the scene file is the simulation's, see
//!    [`SceneFileWatch`](crate::sim::SceneFileWatch).)
//!
//! The panels run in bevy_egui's pass ([`ui`]). Colours are shown as computed: unlit
//! materials, no tonemapping, vertex colours converted from the 0–255 display scale as
//! sRGB, so a pixel shows the value `simulate` writes into its PNGs.

// Bevy systems take their world access as parameters; long signatures are the norm there.
#![allow(clippy::type_complexity, clippy::too_many_arguments)]

mod cameras;
mod meshes;
mod overlay;
mod picking;
pub mod ui;

use bevy::prelude::*;
use std::path::PathBuf;

use crate::sim::design::{DesignJobs, RequestedStudy};
use crate::sim::{SceneFileWatch, SimSet, SimStatus};

pub use ui::UiState;

pub use cameras::{CameraMode, WalkStart};
pub use meshes::Quantity;
pub use picking::LedPicker;

/// The view's stages, after the simulation's.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ViewSet {
    /// Camera controls and picking.
    Input,
    /// Screen meshes and their colours.
    Meshes,
    /// Gizmos.
    Overlay,
    /// Screenshots, frame counting.
    Automation,
}

/// What the view shows and how.
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct ViewSettings {
    /// The quantity the screens are coloured by.
    pub quantity: Quantity,
    /// The active camera.
    pub camera: CameraMode,
    /// Hide the panels (for screenshots and demos).
    pub hide_ui: bool,
    /// Draw projector frusta, LEDs and the viewer pose.
    pub overlays: bool,
    /// Walk-through speed, metres per second.
    pub walk_speed: f32,
}

impl Default for ViewSettings {
    fn default() -> Self {
        Self {
            quantity: Quantity::Perceived,
            camera: CameraMode::Orbit,
            hide_ui: false,
            overlays: true,
            walk_speed: 0.5,
        }
    }
}

/// Render a number of frames after the first solution, save a screenshot, exit.
#[derive(Resource, Clone, Debug)]
pub struct ScreenshotRequest {
    /// Where to save it.
    pub path: PathBuf,
    /// Frames to render after the first solution is shown.
    pub frames: u32,
    /// Frames rendered so far after the solution.
    pub counted: u32,
    /// Whether the capture was requested.
    pub requested: bool,
    /// Frames waited after the request.
    pub waited: u32,
    /// Also capture the projector windows: the path for one window (with `_NAME` added
    /// before the extension when there are several).
    pub projector: Option<PathBuf>,
    /// Projector windows captured.
    pub projector_captures: usize,
    /// Captures saved so far.
    pub saved: usize,
    /// Why a capture could not be saved.
    pub failure: Option<String>,
}

impl ScreenshotRequest {
    /// A request to save the primary window to `path` (and the projector window to
    /// `projector`) after `frames` frames of the solution.
    pub fn new(path: PathBuf, frames: u32, projector: Option<PathBuf>) -> Self {
        Self {
            path,
            frames: frames.max(1),
            counted: 0,
            requested: false,
            waited: 0,
            projector,
            projector_captures: 0,
            saved: 0,
            failure: None,
        }
    }

    fn expected(&self) -> usize {
        1 + self.projector_captures
    }
}

/// Frame times while the simulation works, for the closing note and the UI.
#[derive(Resource, Clone, Debug, Default)]
pub struct FrameTimes {
    /// Seconds per frame of frames during which a task was running.
    pub busy: Vec<f32>,
    /// Seconds per frame of idle frames.
    pub idle: Vec<f32>,
}

/// Adds the viewer: meshes, cameras, overlays, panels, hot reload, screenshots.
pub struct ViewPlugin;

impl Plugin for ViewPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<ViewSettings>()
            .init_resource::<FrameTimes>()
            .init_resource::<cameras::CameraRig>()
            .init_resource::<picking::LedPicker>()
            .init_resource::<meshes::SurfaceLight>()
            .insert_resource(ClearColor(Color::srgb(0.05, 0.05, 0.06)))
            .configure_sets(
                Update,
                (
                    ViewSet::Input,
                    ViewSet::Meshes,
                    ViewSet::Overlay,
                    ViewSet::Automation,
                )
                    .chain()
                    .after(SimSet::Publish),
            )
            .add_systems(Startup, cameras::spawn_cameras)
            .add_systems(
                Update,
                (
                    cameras::apply_camera_mode,
                    picking::pick_leds,
                    cameras::walk,
                    cameras::orbit,
                    cameras::frame_viewer,
                )
                    .chain()
                    .in_set(ViewSet::Input),
            )
            .add_systems(
                Update,
                (
                    meshes::rebuild_meshes,
                    meshes::sample_surface_light,
                    meshes::recolour_meshes,
                    crate::sim::timeline::advance_timeline,
                    crate::sim::timeline::run_live,
                    meshes::show_timeline_frame,
                )
                    .chain()
                    .in_set(ViewSet::Meshes),
            )
            .add_systems(Update, overlay::draw_overlays.in_set(ViewSet::Overlay))
            .add_systems(
                Update,
                (sync_comparison, record_frame_times, take_screenshot).in_set(ViewSet::Automation),
            )
            .add_systems(bevy_egui::EguiPrimaryContextPass, ui::panels);
    }
}

/// What `interreflect view` opens.
pub struct ViewOptions {
    /// The scene.
    pub scene: crate::scene::SceneFile,
    /// Where it came from.
    pub origin: String,
    /// The file to watch for changes (`None` for the embedded scene).
    pub path: Option<PathBuf>,
    /// The target image.
    pub target: crate::simulate::TargetImage,
    /// The method.
    pub method: crate::model::optimisation::Method,
    /// The camera.
    pub camera: CameraMode,
    /// Hide the panels.
    pub hide_ui: bool,
    /// With `screenshot`: frames to render after the first solution.
    pub frames: u32,
    /// Save a screenshot there and exit.
    pub screenshot: Option<PathBuf>,
    /// Open these projector output windows.
    pub projector_window: Vec<crate::hardware::projector_output::WindowRequest>,
    /// With `screenshot`: also capture the projector window there.
    pub projector_screenshot: Option<PathBuf>,
    /// Serial port of the LED driver to connect to.
    pub port: Option<String>,
    /// `--operator`, applied to the scene on every reload (the scene given is already
    /// overridden).
    pub operator: Option<crate::scene::OperatorKind>,
    /// A movie to play on the timeline (loaded), and the frame to start paused at.
    pub movie: Option<(crate::sim::timeline::MovieTimeline, Option<usize>)>,
    /// A frame source to play live, and its frame rate.
    pub live: Option<(crate::movie::IndexedFrames, f64)>,
    /// Where the walk-through starts (the viewer's pose when `None`).
    pub walk_start: Option<WalkStart>,
    /// A study for the Design panel to run once the first solution is shown.
    pub design_study: Option<crate::sim::design::StudyRequest>,
}

/// Opens the viewer window and runs until it is closed (or the screenshot is taken).
pub fn run(options: ViewOptions) -> AppExit {
    use bevy::window::WindowResolution;
    let resolution = if options.camera == CameraMode::Viewer {
        options.scene.viewer.resolution
    } else {
        (1280, 720)
    };
    let mut app = App::new();
    app.add_plugins(
        DefaultPlugins
            .set(WindowPlugin {
                primary_window: Some(Window {
                    title: format!("interreflect — {}", options.scene.name),
                    resolution: WindowResolution::new(resolution.0, resolution.1)
                        .with_scale_factor_override(1.0),
                    resizable: options.screenshot.is_none(),
                    ..default()
                }),
                ..default()
            })
            .set(bevy::render::RenderPlugin {
                synchronous_pipeline_compilation: true,
                ..default()
            }),
    )
    .add_plugins((
        bevy_egui::EguiPlugin::default(),
        crate::sim::SimPlugin,
        crate::sim::design::DesignPlugin,
        ViewPlugin,
        crate::hardware::HardwarePlugin {
            port: options.port.clone(),
        },
        crate::hardware::projector_output::ProjectorOutputPlugin,
    ))
    .insert_resource(ViewSettings {
        camera: options.camera,
        hide_ui: options.hide_ui,
        ..default()
    })
    .insert_resource(SceneFileWatch {
        operator: options.operator,
        ..options
            .path
            .clone()
            .map(SceneFileWatch::new)
            .unwrap_or_default()
    });
    if !options.projector_window.is_empty() {
        app.insert_resource(crate::hardware::projector_output::ProjectorOutputs::new(
            options.projector_window.clone(),
        ));
    }
    if let Some((mut movie, frame)) = options.movie {
        if let Some(frame) = frame {
            movie.playing = false;
            movie.seek(frame);
        }
        app.insert_resource(movie);
    }
    if let Some(start) = options.walk_start {
        app.insert_resource(start);
    }
    app.insert_resource(RequestedStudy(options.design_study));
    if let Some((frames, fps)) = options.live {
        app.insert_resource(crate::sim::timeline::LiveMovie {
            frames: std::sync::Arc::new(frames),
            fps,
            player: None,
        });
    }
    if let Some(path) = options.screenshot {
        app.insert_resource(ScreenshotRequest::new(
            path,
            options.frames,
            options.projector_screenshot.clone(),
        ));
    }
    crate::sim::headless::load(
        &mut app,
        options.scene,
        &options.origin,
        options.target,
        options.method,
    );
    app.run()
}

fn sync_comparison(settings: Res<ViewSettings>, mut compare: ResMut<crate::sim::CompareMethods>) {
    let wanted = settings.camera == CameraMode::Compare;
    if compare.0 != wanted {
        compare.0 = wanted;
    }
}

fn record_frame_times(
    time: Res<Time<Real>>,
    status: Res<SimStatus>,
    mut times: ResMut<FrameTimes>,
) {
    // Real time: the virtual clock clamps long frames to 250 ms.
    let dt = time.delta_secs();
    if dt <= 0.0 {
        return;
    }
    if status.idle() {
        times.idle.push(dt);
    } else {
        times.busy.push(dt);
    }
}

fn take_screenshot(
    mut commands: Commands,
    request: Option<ResMut<ScreenshotRequest>>,
    outputs: Option<Res<crate::hardware::projector_output::ProjectorOutputs>>,
    status: Res<SimStatus>,
    results: Res<crate::sim::SimResults>,
    light: Res<meshes::SurfaceLight>,
    times: Res<FrameTimes>,
    design: (Option<Res<DesignJobs>>, Option<Res<RequestedStudy>>),
    mut exit: MessageWriter<AppExit>,
) {
    use bevy::render::view::screenshot::Screenshot;
    let Some(mut request) = request else {
        return;
    };
    // A study asked for with `--design-study` is shown finished.
    let (jobs, requested) = design;
    let studying = requested.is_some_and(|r| r.0.is_some())
        || jobs.is_some_and(|j| j.study.as_ref().is_some_and(|s| !s.done));
    if status.solutions == 0 || !status.idle() || studying {
        if let Some(error) = &status.error
            && status.idle()
        {
            error!("{error}");
            exit.write(AppExit::error());
        }
        return;
    }
    // The textures of the delivered light arrive a little after the solution.
    if !results
        .simulation
        .as_ref()
        .is_some_and(|simulation| light.shows(simulation))
    {
        return;
    }
    if !request.requested {
        request.counted += 1;
        if request.counted >= request.frames {
            request.requested = true;
            commands
                .spawn(Screenshot::primary_window())
                .observe(save_capture(request.path.clone()));
            if let (Some(path), Some(outputs)) = (request.projector.clone(), &outputs) {
                let several = outputs.windows.len() > 1;
                for output in &outputs.windows {
                    let Some(window) = output.window else {
                        continue;
                    };
                    let path = match (&output.projector, several) {
                        (Some(name), true) => with_suffix(&path, name),
                        _ => path.clone(),
                    };
                    commands
                        .spawn(Screenshot::window(window))
                        .observe(save_capture(path));
                    request.projector_captures += 1;
                }
            }
        }
        return;
    }
    request.waited += 1;
    if let Some(failure) = &request.failure {
        error!("{failure}");
        exit.write(AppExit::error());
    } else if request.saved == request.expected() {
        report_frame_times(&times);
        exit.write(AppExit::Success);
    } else if request.waited > 600 {
        error!(
            "the screenshot {} (or that of the projector window) never arrived",
            request.path.display()
        );
        exit.write(AppExit::error());
    }
}

/// `dir/name.ext` as `dir/name_SUFFIX.ext`.
pub fn with_suffix(path: &std::path::Path, suffix: &str) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match path.extension() {
        Some(ext) => format!("{stem}_{suffix}.{}", ext.to_string_lossy()),
        None => format!("{stem}_{suffix}"),
    };
    path.with_file_name(name)
}

/// Saves a captured screenshot to `path` (through a temporary file, so an interrupted save
/// leaves no partial image) and records the outcome in the [`ScreenshotRequest`].
fn save_capture(
    path: PathBuf,
) -> impl FnMut(On<bevy::render::view::screenshot::ScreenshotCaptured>, ResMut<ScreenshotRequest>) {
    move |captured, mut request| {
        let saved = captured
            .image
            .clone()
            .try_into_dynamic()
            .map_err(|e| anyhow::anyhow!("the captured image cannot be converted: {e}"))
            .and_then(|image| {
                let rgb = image.to_rgb8();
                crate::output::write_file_atomically(&path, |temporary| Ok(rgb.save(temporary)?))
            });
        match saved {
            Ok(()) => {
                info!("screenshot saved to {}", path.display());
                request.saved += 1;
            }
            Err(error) => request.failure = Some(format!("{error:#}")),
        }
    }
}

/// Logs median and worst frame times, busy (a task running) and idle.
pub fn report_frame_times(times: &FrameTimes) {
    let stats = |v: &[f32]| {
        if v.is_empty() {
            return "no frames".to_string();
        }
        let mut sorted = v.to_vec();
        sorted.sort_by(f32::total_cmp);
        format!(
            "{} frames, median {:.1} ms, 95th percentile {:.1} ms, worst {:.1} ms",
            sorted.len(),
            1e3 * sorted[sorted.len() / 2],
            1e3 * sorted[(sorted.len() * 95 / 100).min(sorted.len() - 1)],
            1e3 * sorted[sorted.len() - 1]
        )
    };
    info!(
        "frame times while the simulation worked: {}",
        stats(&times.busy)
    );
    info!("frame times while idle: {}", stats(&times.idle));
}
