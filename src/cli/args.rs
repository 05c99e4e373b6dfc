//! The command line's arguments (clap). Every name a user types that the program knows a
//! list of — methods, update rules, cameras — is an enum clap parses, so the help text and
//! the code cannot disagree; every number is checked for range as it is parsed.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

use interreflect::hardware::projector_output::{Placement, WindowRequest};
use interreflect::model::optimisation::{JointOptions, Method, MethodKind, Objective, UpdateRule};
use interreflect::movie::{MovieMethod, Start};
use interreflect::scene::{BlendKind, OperatorKind};
use interreflect::simulate::TargetSampling;
use interreflect::view::CameraMode;

#[derive(Parser)]
#[command(
    name = "interreflect",
    version,
    about = "Inter-reflection compensation for immersive projection screens",
    long_about = "Inter-reflection compensation for immersive projection screens: radiosity, \
                  reverse radiosity and photochromic reflectance modulation.\n\n\
                  Without a command, opens the viewer on the embedded default scene (the \
                  paper's corner)."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Subcommand)]
pub enum Command {
    /// Open the 3D viewer (the default command).
    View(ViewArgs),
    /// Compute a scene (default: the embedded corner) headless and print a summary.
    Run {
        /// Scene file (RON).
        scene: Option<PathBuf>,
    },
    /// Validate a scene file and report what it contains.
    Check {
        /// Scene file (RON).
        scene: PathBuf,
    },
    /// Write patches.csv, form_factors.npy (when it fits in memory), led_weights.npy,
    /// row_sums.npy, operator.json and, with --apply, F @ VEC as applied.npy.
    Export {
        /// Scene file (RON).
        scene: PathBuf,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Vectors to apply F to: a `.npy` of N values or N x C (float32 or float64, C at
        /// most 1024), one row per patch in patches.csv order.
        #[arg(long)]
        apply: Option<PathBuf>,
        #[arg(long, value_enum)]
        /// How the form factors are stored (default: the scene's choice).
        operator: Option<OperatorKind>,
        /// Also write the installation as VESA MPCDI (profile 3d: one region per projector
        /// with its frustum, a geometry warp and alpha/beta blend maps) to this file.
        #[arg(long)]
        mpcdi: Option<PathBuf>,
    },
    /// Compensate a target image with a method and write images, arrays and a report.
    Simulate {
        /// Scene file (RON).
        scene: PathBuf,
        /// Target image (PNG or JPEG, 8 or 16 bit, grey or colour).
        #[arg(long)]
        target: PathBuf,
        /// The compensation method.
        #[arg(long, value_enum, default_value_t = MethodKind::Proposed)]
        method: MethodKind,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// How the target is mapped onto the patches: the mean over each patch (area) or
        /// the patch centre's pixel (point, the paper's protocol).
        #[arg(long, value_enum, default_value_t = TargetSampling::Area)]
        target_sampling: TargetSampling,
        /// How the form factors are stored (default: the scene's choice).
        #[arg(long, value_enum)]
        operator: Option<OperatorKind>,
        /// How each patch's light is split among the projectors that reach it: feathered
        /// edge blending, or the split least hurt by misregistered projectors (default:
        /// the scene's choice).
        #[arg(long, value_enum)]
        blend: Option<BlendKind>,
        #[command(flatten)]
        proposed: MethodSettings,
    },
    /// Play a movie (a folder of frames, an animated GIF or APNG, or one still held for
    /// --duration) on the screen: the coating evolves by its kinetics under a planned LED
    /// schedule and every frame is compensated for the reflectance it has.
    Movie(MovieArgs),
    /// Rerun the paper's simulation study: corner, cylinder, dome (and the corner with a
    /// 30:1 coating) x six images x three methods.
    Reproduce {
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Also run `joint` (ours) on every screen and image.
        #[arg(long)]
        with_joint: bool,
        /// Instead of the paper's screens, the installations users design: the immersive
        /// room and the blended dome, with direct, projection, proposed and joint.
        #[arg(long, conflicts_with = "with_joint")]
        rooms: bool,
    },
    /// Run a parameter study: a base scene with fields varied over a grid or random
    /// points, every point x target x method simulated; writes study.csv, study.json,
    /// plots and best.ron. `study merge` joins shards.
    Study(StudyArgs),
    /// Optimise the LED positions for the lowest mean MSE over training images, against
    /// the even honeycomb of the same count (on those images and on --validate images);
    /// writes scene.ron with the placed layout and report.json.
    PlaceLeds(PlaceLedsArgs),
    /// Drive the UV LED array over serial.
    Hardware {
        #[command(subcommand)]
        command: HardwareCommand,
    },
    /// Time form factors, a forward RGB solve and a reverse RGB step (medians).
    Bench {
        /// Scene file (default: the embedded corner).
        scene: Option<PathBuf>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Repetitions per figure.
        #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=1000))]
        repeats: u64,
        /// Multiply every patch count by this (2: 84 x 60 becomes 168 x 120).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
        scale: u32,
        /// How the form factors are stored (default: the scene's choice at its scaled size).
        #[arg(long, value_enum)]
        operator: Option<OperatorKind>,
    },
}

/// `interreflect place-leds`.
#[derive(clap::Args)]
pub struct PlaceLedsArgs {
    /// Scene file (RON).
    pub scene: PathBuf,
    /// Training images: a folder of PNG/JPEG files, or one image.
    #[arg(long)]
    pub targets: PathBuf,
    /// LEDs per array: K, or A..B for a curve (every --count-step from A, and B).
    #[arg(long, value_parser = parse_counts)]
    pub count: CountRange,
    /// Step of a --count range.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    pub count_step: u32,
    /// Place only the array behind this surface (e.g. `corner/left`); default: every array.
    #[arg(long)]
    pub surface: Option<String>,
    /// Images the search never sees, to report the layouts on.
    #[arg(long)]
    pub validate: Option<PathBuf>,
    /// The method whose mean MSE is minimised.
    #[arg(long, value_enum, default_value_t = MethodKind::Proposed)]
    pub method: MethodKind,
    /// Also choose each placed array's spread (the Gaussian's sigma), by the same
    /// gradient.
    #[arg(long)]
    pub spread: bool,
    /// Rounds of the search (each runs the method on every training image).
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(1..=10000))]
    pub rounds: u64,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// `--count`: one count or an inclusive range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CountRange {
    /// First count.
    pub from: u32,
    /// Last count.
    pub to: u32,
}

/// The most counts one `place-leds` runs: each is a whole placement search (minutes), so
/// a longer curve is a mistake in `--count` or `--count-step`.
pub const MAX_COUNTS: u32 = 200;

impl CountRange {
    /// Every `step` from `from`, and `to`; refused when that is more than [`MAX_COUNTS`].
    pub fn counts(self, step: u32) -> Result<Vec<u32>, String> {
        let step = step.max(1);
        let span = self.to - self.from;
        let runs = span / step + 1 + u32::from(!span.is_multiple_of(step));
        if runs > MAX_COUNTS {
            return Err(format!(
                "--count {}..{} in steps of {step} is {runs} placements; at most {MAX_COUNTS} run in one call (raise --count-step, or split the range)",
                self.from, self.to
            ));
        }
        let mut counts: Vec<u32> = (self.from..=self.to).step_by(step as usize).collect();
        if counts.last() != Some(&self.to) {
            counts.push(self.to);
        }
        Ok(counts)
    }
}

fn parse_counts(text: &str) -> Result<CountRange, String> {
    let number = |t: &str| -> Result<u32, String> {
        match t.trim().parse::<u32>() {
            Ok(0) => Err("a count must be at least 1".to_string()),
            Ok(n) => Ok(n),
            Err(_) => Err(format!("`{t}` is not a count of LEDs")),
        }
    };
    match text.split_once("..") {
        None => number(text).map(|n| CountRange { from: n, to: n }),
        Some((a, b)) => {
            let (from, to) = (number(a)?, number(b)?);
            if from > to {
                return Err(format!("{from}..{to} is an empty range"));
            }
            Ok(CountRange { from, to })
        }
    }
}

/// `interreflect study`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct StudyArgs {
    #[command(subcommand)]
    pub command: Option<StudyCommand>,
    /// The study spec (RON): base scene, parameters (field paths and values), targets,
    /// methods.
    #[arg(required = true)]
    pub spec: Option<PathBuf>,
    /// Output directory (created if missing; a stopped study resumes from what it holds).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Run every N-th point from the I-th (I/N, from 0/N); `study merge` joins the shards.
    #[arg(long)]
    pub shard: Option<interreflect::study::Shard>,
}

/// `interreflect study merge`.
#[derive(Subcommand)]
pub enum StudyCommand {
    /// Join the output directories of a study's shards into what one unsharded run
    /// writes.
    Merge {
        /// The shards' output directories.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
}

/// `interreflect movie`.
#[derive(clap::Args)]
pub struct MovieArgs {
    /// Scene file (RON).
    pub scene: PathBuf,
    /// The frames: a folder of PNG/JPEG files (sorted by name, numbers by value), an
    /// animated GIF or APNG, or a single image (with --duration).
    #[arg(long)]
    pub frames: PathBuf,
    /// Frames per second of the output (at most 1000).
    #[arg(long, default_value_t = 30.0, value_parser = frame_rate)]
    pub fps: f64,
    /// Seconds a single image is shown (or an animation looped).
    #[arg(long, value_parser = positive)]
    pub duration: Option<f64>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// The screen before the first frame [default: fresh; a saved --state gives it
    /// exactly].
    #[arg(long, value_enum)]
    pub start: Option<Start>,
    /// How the LED drive is chosen.
    #[arg(long, value_enum, default_value_t = PlannerKind::Greedy)]
    pub planner: PlannerKind,
    /// How far the lookahead plans, seconds (default: two switching times).
    #[arg(long, value_parser = positive)]
    pub horizon: Option<f64>,
    /// How each frame is compensated for the reflectance on the screen.
    #[arg(long, value_enum, default_value_t = MovieMethod::Projection)]
    pub method: MovieMethod,
    /// Render only frames A..B (A included, B not) of the movie.
    #[arg(long, value_parser = parse_range)]
    pub frames_range: Option<std::ops::Range<usize>>,
    /// Seconds simulated before --frames-range without writing them (the screen forgets
    /// its history within a few switching times).
    #[arg(long, default_value_t = 0.0, value_parser = non_negative)]
    pub warmup: f64,
    /// Load the screen's exact state from this file when it exists (a piece that follows
    /// another), and save it there at the end.
    #[arg(long)]
    pub state: Option<PathBuf>,
    /// Write only the schedule, the reflectance, the plot and the report (no frames).
    #[arg(long)]
    pub no_images: bool,
}

/// Which planner chooses the LED drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PlannerKind {
    /// Each frame's own ideal drive.
    Greedy,
    /// A receding horizon over the coming frames.
    Lookahead,
}

/// `X,Y,Z` as a point (finite numbers).
fn point(text: &str) -> Result<[f32; 3], String> {
    let parts: Vec<&str> = text.split(',').collect();
    let values: Vec<f32> = parts
        .iter()
        .filter_map(|p| p.trim().parse::<f32>().ok().filter(|v| v.is_finite()))
        .collect();
    match values.as_slice() {
        [x, y, z] if parts.len() == 3 => Ok([*x, *y, *z]),
        _ => Err(format!("`{text}`: expected X,Y,Z (three numbers, metres)")),
    }
}

/// `A..B` (or `A..`, to the end) as a range of frames.
fn parse_range(text: &str) -> Result<std::ops::Range<usize>, String> {
    let (a, b) = text
        .split_once("..")
        .ok_or_else(|| format!("`{text}`: expected A..B, e.g. 0..300"))?;
    let a: usize = a
        .trim()
        .parse()
        .map_err(|_| format!("`{text}`: the first frame `{a}` is not a frame number"))?;
    let b: usize = if b.trim().is_empty() {
        usize::MAX
    } else {
        b.trim()
            .parse()
            .map_err(|_| format!("`{text}`: the end `{b}` is not a frame number"))?
    };
    if b <= a {
        return Err(format!("`{text}`: the range is empty (B must exceed A)"));
    }
    Ok(a..b)
}

/// `interreflect view`.
#[derive(clap::Args)]
pub struct ViewArgs {
    /// Scene file (default: the embedded corner).
    pub scene: Option<PathBuf>,
    /// Target image (default: the embedded camera image).
    #[arg(long)]
    pub target: Option<PathBuf>,
    /// The compensation method.
    #[arg(long, value_enum, default_value_t = MethodKind::Proposed)]
    pub method: MethodKind,
    /// The camera.
    #[arg(long, value_enum, default_value_t = CameraMode::Orbit)]
    pub camera: CameraMode,
    /// Hide the panels.
    #[arg(long)]
    pub hide_ui: bool,
    /// With --screenshot: frames to render once the solution is shown.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub frames: u32,
    /// Save a screenshot (PNG, JPEG or BMP) after --frames frames and exit.
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
    /// Open a projector output window: `[NAME=]fullscreen[:MONITOR]` or `[NAME=]windowed`
    /// (without NAME: the first projector); repeat it for several projectors.
    #[arg(long, value_parser = window_request)]
    pub projector_window: Vec<WindowRequest>,
    /// With --screenshot: also save the projector window there (with several windows,
    /// `_NAME` is added before the extension for each).
    #[arg(long)]
    pub projector_screenshot: Option<PathBuf>,
    /// Let the screenshots replace files already there (without it, an existing file is
    /// refused: a screenshot never replaces a file unasked).
    #[arg(long)]
    pub overwrite: bool,
    /// Serial port of the LED driver: every new solution is sent to it.
    #[arg(long)]
    pub port: Option<String>,
    /// How the form factors are stored (default: the scene's choice).
    #[arg(long, value_enum)]
    pub operator: Option<OperatorKind>,
    /// Play a movie written by `interreflect movie` for this scene on a timeline (its
    /// frames' light, reflectance and UV on the screens).
    #[arg(long)]
    pub movie: Option<PathBuf>,
    /// With --movie: start paused at this frame.
    #[arg(long, requires = "movie")]
    pub movie_frame: Option<usize>,
    /// Play these frames live (a folder, a GIF or APNG, or one image), each compensated as
    /// it comes, and show whether the compensation keeps up.
    #[arg(long, conflicts_with = "movie")]
    pub live: Option<PathBuf>,
    /// With --live: frames per second (at most 1000).
    #[arg(long, default_value_t = 30.0, value_parser = frame_rate)]
    pub live_fps: f64,
    /// Start the walk-through camera at this point (`X,Y,Z`, metres) instead of the
    /// viewer's pose.
    #[arg(long, value_parser = point, requires = "walk_to", allow_hyphen_values = true)]
    pub walk_from: Option<[f32; 3]>,
    /// With --walk-from: the point the walk-through camera looks at.
    #[arg(long, value_parser = point, requires = "walk_from", allow_hyphen_values = true)]
    pub walk_to: Option<[f32; 3]>,
    /// Run a study in the Design panel once the first solution is shown:
    /// `PATH=FROM..TO:STEPS` (`material.r_min=0.2..0.6:5`), with --method on the current
    /// target. With --screenshot, the screenshot waits for the study to finish.
    #[arg(long, allow_hyphen_values = true)]
    pub design_study: Option<String>,
    #[command(flatten)]
    pub proposed: MethodSettings,
}

#[derive(Subcommand)]
pub enum HardwareCommand {
    /// List the serial ports.
    Ports,
    /// Send the drive values of a leds.csv (from `simulate`) as one frame.
    Send {
        /// Serial port.
        #[arg(long)]
        port: Option<String>,
        /// leds.csv with `index,screen,x,y,z,value`.
        #[arg(long)]
        leds: PathBuf,
        /// Print the frame in hex instead of sending it.
        #[arg(long)]
        dry_run: bool,
        /// Milliseconds to wait for the reply before resending.
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=60_000))]
        timeout_ms: u64,
    },
    /// Optimise a scene for a target, send the LED frame, write the projector image; or,
    /// with --movie, play a movie's LED schedule in step with its frames.
    Run {
        /// Scene file (RON).
        #[arg(required_unless_present = "movie")]
        scene: Option<PathBuf>,
        /// Target image.
        #[arg(long, required_unless_present = "movie")]
        target: Option<PathBuf>,
        /// An `interreflect movie` output directory: its `leds.csv` is played at its frames'
        /// times, each change sent when its frame is shown.
        /// With --show, the movie's images play in the projector windows and the LEDs
        /// follow them (SCENE is the movie's scene).
        #[arg(long, conflicts_with = "target")]
        movie: Option<PathBuf>,
        /// Serial port.
        #[arg(long)]
        port: Option<String>,
        /// Print the frame in hex instead of sending it.
        #[arg(long)]
        dry_run: bool,
        /// Where to write the simulation's outputs (projector.png among them).
        #[arg(long, default_value = "hardware-run")]
        out: PathBuf,
        /// Milliseconds to wait for the reply before resending.
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=60_000))]
        timeout_ms: u64,
        /// Then open the projector window (`fullscreen`, `fullscreen:N` or `windowed`) and
        /// keep the LEDs in step with the app.
        #[arg(long, value_parser = placement)]
        show: Option<Placement>,
    },
}

/// Settings of the iterative methods. Left out, each takes the method's default (shown in
/// its help); given with a method it is not a setting of, it is ignored with a warning.
#[derive(clap::Args, Clone, Debug)]
pub struct MethodSettings {
    /// Reflectance update of `proposed`: eq15 (multiplicative, the default) or eq16
    /// (additive).
    #[arg(long, value_enum)]
    pub rule: Option<UpdateRule>,
    /// Step size phi of `proposed` (positive; default 1).
    #[arg(long, value_parser = positive)]
    pub phi: Option<f64>,
    /// Iteration limit M of `proposed` (default 30).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub iterations: Option<u64>,
    /// Stop `proposed` when the MSE changes by less than this (0-255 scale; default the
    /// paper's 1.0), times `--phi` where it is below 1 (a smaller step moves the MSE less).
    #[arg(long, value_parser = non_negative)]
    pub epsilon: Option<f64>,
    /// Also stop when the MSE changes by less than this fraction of itself (below 1).
    #[arg(long, value_parser = fraction)]
    pub relative_tolerance: Option<f64>,
    /// Gradient steps at most of `joint` (default 40, after `proposed`'s iterations) and
    /// of `projection-qp` (default 80).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub joint_iterations: Option<u64>,
    /// What `joint` and `projection-qp` minimise: `patches`, the per-patch error as the
    /// paper measures it (`projection-qp`'s default), or `image`, the image's error within
    /// each patch, counting the target's detail finer than the patches that a patch's
    /// light leaves no headroom for (`joint`'s default: a lower `image_mse`, a slightly
    /// higher per-patch `mse`).
    #[arg(long, value_enum)]
    pub objective: Option<Objective>,
}

impl MethodSettings {
    /// The method of `kind` with those of these settings that are its own; a warning names
    /// the settings it ignores.
    pub fn method(&self, kind: MethodKind) -> Method {
        let mut ignored: Vec<&str> = Vec::new();
        let method = match Method::defaults(kind) {
            Method::Proposed(mut options) => {
                options.rule = self.rule.unwrap_or(options.rule);
                options.phi = self.phi.unwrap_or(options.phi);
                options.max_iterations = self
                    .iterations
                    .map_or(options.max_iterations, |m| m as usize);
                options.epsilon = self.epsilon.unwrap_or(options.epsilon);
                options.relative_tolerance = self.relative_tolerance;
                Method::Proposed(options)
            }
            other => {
                ignored.extend(
                    [
                        ("--rule", self.rule.is_some()),
                        ("--phi", self.phi.is_some()),
                        ("--iterations", self.iterations.is_some()),
                        ("--epsilon", self.epsilon.is_some()),
                        ("--relative-tolerance", self.relative_tolerance.is_some()),
                    ]
                    .into_iter()
                    .filter_map(|(flag, set)| set.then_some(flag)),
                );
                other
            }
        };
        // `proposed`'s own settings, the only ones ignored so far.
        let proposed_ignored = !ignored.is_empty();
        let method = match method {
            Method::Joint(options) => Method::Joint(self.gradient_options(options)),
            Method::ProjectionQp(options) => Method::ProjectionQp(self.gradient_options(options)),
            other => {
                ignored.extend(
                    [
                        ("--joint-iterations", self.joint_iterations.is_some()),
                        ("--objective", self.objective.is_some()),
                    ]
                    .into_iter()
                    .filter_map(|(flag, set)| set.then_some(flag)),
                );
                other
            }
        };
        if !ignored.is_empty() {
            let why = if kind == MethodKind::Joint && proposed_ignored {
                " (`joint` starts from `proposed` at its defaults)"
            } else {
                ""
            };
            eprintln!(
                "warning: {} {} of `{kind}`: ignored{why}",
                ignored.join(", "),
                if ignored.len() == 1 {
                    "is not a setting"
                } else {
                    "are not settings"
                },
            );
        }
        method
    }

    /// `options` of `joint` or `projection-qp` with these settings' step cap and objective.
    fn gradient_options(&self, mut options: JointOptions) -> JointOptions {
        if let Some(steps) = self.joint_iterations {
            options.max_iterations = steps as usize;
        }
        options.objective = self.objective.unwrap_or(options.objective);
        options
    }
}

fn number(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    if value.is_finite() {
        Ok(value)
    } else {
        Err(format!("`{text}` is not a finite number"))
    }
}

fn positive(text: &str) -> Result<f64, String> {
    let value = number(text)?;
    if value > 0.0 {
        Ok(value)
    } else {
        Err(format!(
            "must be positive, got {}",
            interreflect::input::shown(value)
        ))
    }
}

/// A frame rate: within [`MIN_FPS`](interreflect::movie::MIN_FPS) and
/// [`MAX_FPS`](interreflect::movie::MAX_FPS).
fn frame_rate(text: &str) -> Result<f64, String> {
    let value = positive(text)?;
    use interreflect::movie::{MAX_FPS, MIN_FPS};
    if value > MAX_FPS {
        Err(format!(
            "at most {MAX_FPS} frames per second (a projector shows at most a few hundred), got {}",
            interreflect::input::shown(value)
        ))
    } else if value < MIN_FPS {
        Err(format!(
            "at least {MIN_FPS} frames per second (a frame every quarter of an hour), got {}",
            interreflect::input::shown(value)
        ))
    } else {
        Ok(value)
    }
}

/// A fraction in [0, 1): a change of the MSE by its whole or more is no tolerance.
fn fraction(text: &str) -> Result<f64, String> {
    let value = number(text)?;
    if (0.0..1.0).contains(&value) {
        Ok(value)
    } else {
        Err(format!(
            "must be a fraction in [0, 1), got {}",
            interreflect::input::shown(value)
        ))
    }
}

fn non_negative(text: &str) -> Result<f64, String> {
    let value = number(text)?;
    if value >= 0.0 {
        Ok(value)
    } else {
        Err(format!(
            "must not be negative, got {}",
            interreflect::input::shown(value)
        ))
    }
}

/// Parses `[NAME=]PLACEMENT`.
fn window_request(text: &str) -> Result<WindowRequest, String> {
    match text.rsplit_once('=') {
        Some((name, placement_text)) if !name.trim().is_empty() => Ok(WindowRequest {
            projector: Some(name.to_string()),
            placement: placement(placement_text)?,
        }),
        Some(_) => Err(format!(
            "`{text}`: the projector's name before `=` is empty"
        )),
        None => Ok(WindowRequest {
            projector: None,
            placement: placement(text)?,
        }),
    }
}

/// Parses `windowed`, `fullscreen` or `fullscreen:N`.
fn placement(text: &str) -> Result<Placement, String> {
    match text {
        "windowed" => Ok(Placement::Windowed),
        "fullscreen" => Ok(Placement::Fullscreen(0)),
        other => other
            .strip_prefix("fullscreen:")
            .and_then(|m| m.parse().ok())
            .map(Placement::Fullscreen)
            .ok_or_else(|| format!("`{other}` is not `windowed`, `fullscreen` or `fullscreen:N`")),
    }
}
