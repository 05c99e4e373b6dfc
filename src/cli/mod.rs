//! The `interreflect` command line: one function per command, each checking everything it
//! can before any work starts (arguments, input files, the scene, the output directory),
//! then running, then writing its files in one step.

/// Prints to standard output as `print!` does, but a standard output that cannot be
/// written (a full disk behind `> file`) ends the command with an error naming it, not a
/// panic. (A closed pipe ends it quietly: `main` restores SIGPIPE.)
macro_rules! say_text {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        anyhow::Context::context(
            write!(std::io::stdout().lock(), $($arg)*),
            "cannot write to the standard output",
        )?
    }};
}

/// [`say_text!`] with the line's end, as `println!`.
macro_rules! say {
    ($($arg:tt)*) => {
        say_text!("{}\n", format_args!($($arg)*))
    };
}

mod args;
mod hardware;
mod view;

use anyhow::{Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use interreflect::progress_lines::PipedProgress;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use interreflect::model::optimisation::{Method, MethodKind};
use interreflect::model::progress::Progress;
use interreflect::model::temporal::{LookaheadOptions, Planner};
use interreflect::output::OutputDir;
use interreflect::pipeline::{self, SceneTransport};
use interreflect::scene::{self, BlendKind, Installation, OperatorKind, SceneFile};
use interreflect::simulate::{self, Simulation, Simulator, TargetImage, TargetSampling};
use interreflect::{bench, export, movie, reproduce};

pub use args::Cli;
use args::{Command, MovieArgs, PlaceLedsArgs, PlannerKind, StudyArgs, StudyCommand};

/// Runs the command line.
pub fn run(cli: Cli) -> Result<()> {
    // No command means `view` with its defaults: let clap fill them in, so they are
    // written down once, in the argument definitions.
    let command = match cli.command {
        Some(command) => command,
        None => <Cli as clap::Parser>::parse_from(["interreflect", "view"])
            .command
            .expect("`view` parses"),
    };
    match command {
        Command::View(arguments) => view::view(arguments),
        Command::Run { scene } => summary(scene.as_deref()),
        Command::Check { scene } => check(&scene),
        Command::Export {
            scene,
            out,
            apply,
            operator,
            mpcdi,
        } => export_scene(&scene, &out, apply.as_deref(), operator, mpcdi.as_deref()),
        Command::Simulate {
            scene,
            target,
            method,
            out,
            target_sampling,
            operator,
            blend,
            proposed,
        } => simulate_to(
            &scene,
            &target,
            proposed.method(method),
            (target_sampling, operator, blend),
            &out,
        ),
        Command::Reproduce {
            out,
            with_joint,
            rooms,
        } => {
            if rooms {
                rooms_study(&out)
            } else {
                reproduce_study(&out, with_joint)
            }
        }
        Command::Movie(args) => movie(args),
        Command::Study(args) => study(args),
        Command::PlaceLeds(args) => place_leds(args),
        Command::Hardware { command } => hardware::run(command),
        Command::Bench {
            scene,
            json,
            repeats,
            scale,
            operator,
        } => run_bench(scene.as_deref(), json, repeats as usize, (scale, operator)),
    }
}

fn summary(scene: Option<&Path>) -> Result<()> {
    let transport = prepare(load(scene)?)?;
    say_text!("{}", pipeline::summary(&transport)?);
    Ok(())
}

fn check(scene: &Path) -> Result<()> {
    let (file, origin) = scene::load_or_default(Some(scene))?;
    let installation = build_scene(&file, &origin)?;
    interreflect::simulate::check_views(&installation)?;
    say!("{}: ok", installation.origin);
    for s in &installation.patches.surfaces {
        say!(
            "  surface {:<16} {} x {} patches",
            s.name,
            s.columns,
            s.rows
        );
    }
    say!(
        "  {} patches, {} projector(s), {} UV LEDs, {} occluder(s)",
        installation.patches.len(),
        installation.projectors.len(),
        installation.led_count(),
        installation.occluders.len()
    );
    say!(
        "  memory: {}",
        file.estimated_memory(&origin, Some(&installation.patches))?
    );
    Ok(())
}

fn export_scene(
    scene: &Path,
    out: &Path,
    apply: Option<&Path>,
    operator: Option<OperatorKind>,
    mpcdi: Option<&Path>,
) -> Result<()> {
    if let Some(path) = mpcdi {
        export::mpcdi::check_replaceable(path)?;
    }
    let (mut file, origin) = scene::load_or_default(Some(scene))?;
    file.override_operator(operator);
    let installation = build_scene(&file, &origin)?;
    let memory = scene::memory_available().unwrap_or(u64::MAX);
    let plan = export::ExportPlan::new(installation.patches.len(), memory, apply)?;
    let files = plan.files();
    let inputs: Vec<&Path> = std::iter::once(scene).chain(apply).collect();
    let output = OutputDir::create("export", out, &files, &inputs)?;
    if let Some(path) = mpcdi {
        output.refuse_own_path(path, "--mpcdi")?;
        export::mpcdi::check_folder(path)?;
    }
    let transport = prepare(installation)?;
    export::export(&transport, &plan, output)?;
    say!("wrote {} to {}", files.join(", "), out.display());
    if let Some(path) = mpcdi {
        export::mpcdi::write_mpcdi(&transport, path)?;
        say!(
            "wrote {} ({} projector regions, VESA MPCDI profile 3d)",
            path.display(),
            transport.installation.projectors.len()
        );
    }
    Ok(())
}

/// A finished simulation: the lit scene, the solution, and the files written.
type Finished = (Arc<Simulator>, Arc<Simulation>, Vec<PathBuf>);

/// A simulation checked and ready to run: the target read, the scene validated, the
/// output directory locked.
struct SimulationRun {
    file: SceneFile,
    origin: String,
    target: TargetImage,
    output: OutputDir,
}

impl SimulationRun {
    /// Checks everything a simulation by `command` of `scene` for `target` into `out`
    /// needs, with the operator `--operator` and the blend `--blend` name (the scene's when
    /// `None`).
    fn prepare(
        command: &str,
        scene: &Path,
        target: &Path,
        out: &Path,
        (operator, blend): (Option<OperatorKind>, Option<BlendKind>),
    ) -> Result<Self> {
        let image = simulate::load_target(target)?;
        let (mut file, origin) = scene::load_or_default(Some(scene))?;
        file.override_operator(operator);
        file.override_blend(blend);
        let installation = build_scene(&file, &origin)?;
        simulate::check_views(&installation)?;
        let output = OutputDir::create(
            command,
            out,
            &simulate::planned_files(&installation),
            &[scene, target],
        )?;
        Ok(Self {
            file,
            origin,
            target: image,
            output,
        })
    }

    /// Runs `method` through the simulation plugin, targets mapped as `sampling` says, and
    /// writes the outputs.
    fn run(self, method: Method, sampling: TargetSampling) -> Result<Finished> {
        let bar = ProgressBar::new(1000).with_style(
            ProgressStyle::with_template("{msg:32} {bar:40} {percent:>3}% {elapsed}")
                .expect("valid template"),
        );
        // A dense LED array's fits take minutes an iteration: the time shows it is alive.
        bar.enable_steady_tick(Duration::from_millis(250));
        let piped = PipedProgress::new();
        let shown = |status: &interreflect::sim::SimStatus| {
            piped.tick(|| {
                format!(
                    "{}: {} % ({} s so far)",
                    bar.message(),
                    bar.position() / 10,
                    bar.elapsed().as_secs()
                )
            });
            if let Some(progress) = &status.form_factor_progress {
                bar.set_message("form factors");
                bar.set_position((progress.fraction() * 1000.0) as u64);
            } else if let Some(progress) = &status.solve_progress {
                let (done, total) = progress.counts();
                bar.set_message(format!(
                    "{}: step {} of at most {total}",
                    method.name(),
                    (done + 1).min(total)
                ));
                bar.set_position((progress.fraction() * 1000.0) as u64);
            }
        };
        let solved = interreflect::sim::headless::simulate_sampled(
            self.file,
            &self.origin,
            self.target,
            method,
            sampling,
            shown,
        );
        bar.finish_and_clear();
        let (simulator, simulation) = solved?;
        simulate::write_outputs(&simulator, &simulation, &self.output)?;
        let written = self.output.commit()?;
        Ok((simulator, simulation, written))
    }
}

fn simulate_to(
    scene: &Path,
    target: &Path,
    method: Method,
    (sampling, operator, blend): (TargetSampling, Option<OperatorKind>, Option<BlendKind>),
    out: &Path,
) -> Result<()> {
    method.validate()?;
    let (simulator, simulation, _) =
        SimulationRun::prepare("simulate", scene, target, out, (operator, blend))?
            .run(method, sampling)?;
    warn_about_the_view(&simulator, target);
    let s = &simulation.solution;
    if let Some(split) = s.split
        && !split.converged
    {
        eprintln!(
            "warning: the optimal blend did not converge in {} sweeps: every patch gets its light, but the split is not the least misregistration-prone one",
            split.sweeps
        );
    }
    if !s.converged {
        let how = match s.method {
            MethodKind::Proposed => {
                "raise --iterations, or --epsilon / --relative-tolerance to stop sooner"
            }
            MethodKind::Joint | MethodKind::ProjectionQp => "raise --joint-iterations",
            _ => "its iteration cap is fixed",
        };
        eprintln!(
            "warning: {} did not converge: it stopped at its iteration cap ({} iteration(s) in all) while the MSE was still changing; the best iterate is kept (iteration {}, MSE {:.2}); {how}",
            s.method, s.iterations, s.best_iteration, s.mse
        );
    }
    if !simulation.delivers_method() {
        eprintln!(
            "warning: the projector images deliver a per-patch MSE of {:.2}, not the {:.2} the method reached: their pixels cannot give every patch the light the solution asks (a projector coarser than the patches, light clipped at full white, or 8-bit steps too coarse near black under a gamma below 1; see report.json's delivery)",
            simulation.delivered_mse, s.mse
        );
    }
    say!(
        "{}: {} on {}: MSE {:.2}, SSIM {:.4}, {} iteration(s) (best {}), {:.0} ms; image MSE {:.1}, image SSIM {:.3}, delivered MSE {:.2}; wrote {}",
        simulator.transport.installation.name,
        s.method,
        simulation.target_name,
        s.mse,
        simulation.ssim,
        s.iterations,
        s.best_iteration,
        s.timings_ms.total,
        simulation.image_mse,
        simulation.image_ssim,
        simulation.delivered_mse,
        out.display()
    );
    Ok(())
}

/// Warns about the frames the viewer will show out of proportion: stretched to its
/// shape (each size once: a folder's frames need not all share the first one's), or of
/// several shapes between them.
fn warn_about_the_frames(
    args: &MovieArgs,
    source: &movie::FrameSource,
    shown: std::ops::Range<usize>,
    viewer: (u32, u32),
) -> Result<()> {
    let mut sizes = std::collections::BTreeSet::new();
    let still = movie::frames::is_still(&args.frames)?;
    for frame in shown {
        let size = source.size_of(frame)?;
        if sizes.insert(size) {
            let image = if still {
                format!("the still {}", args.frames.display())
            } else {
                format!("frame {frame} of {}", args.frames.display())
            };
            warn_if_stretched(&image, size, viewer);
        }
    }
    // Each frame fills the viewer's image: of one shape, they differ only in sharpness.
    let aspects: Vec<f64> = sizes
        .iter()
        .map(|&(w, h)| f64::from(w) / f64::from(h))
        .collect();
    let (narrowest, widest) = aspects
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), &a| {
            (lo.min(a), hi.max(a))
        });
    if widest > 1.01 * narrowest {
        let listed: Vec<String> = sizes
            .iter()
            .take(5)
            .map(|(w, h)| format!("{w} x {h}"))
            .collect();
        eprintln!(
            "warning: the frames of {} are of {} shapes ({}{}): each is stretched to fill the viewer's {} x {} on its own, so the picture changes proportions between them",
            args.frames.display(),
            sizes.len(),
            listed.join(", "),
            if sizes.len() > 5 { ", ..." } else { "" },
            viewer.0,
            viewer.1
        );
    }
    Ok(())
}

/// Warns where the image-level figures mean less than they seem: a target stretched to
/// the viewer's shape, or a viewer that sees the screen in a few pixels.
fn warn_about_the_view(simulator: &interreflect::simulate::Simulator, target: &Path) {
    if let Ok(size) = interreflect::simulate::target::check_target(target) {
        warn_if_stretched(
            &format!("the target {}", target.display()),
            size,
            simulator.transport.installation.viewer.resolution,
        );
    }
    let seen = simulator.viewer_hits.iter().flatten().count();
    if seen < MOST_PIXELS_WARNED {
        eprintln!(
            "warning: the viewer sees the screen in {seen} of its {} pixels: the image MSE and SSIM are of those alone",
            simulator.viewer_hits.len()
        );
    }
}

/// Warns when `image` (what the message calls it: "the target X", "frame 3 of X") of
/// `(w, h)` pixels is stretched by more than 5 % to fill a viewer of `(width, height)`.
fn warn_if_stretched(image: &str, (w, h): (u32, u32), (width, height): (u32, u32)) {
    let (target_aspect, viewer_aspect) = (
        f64::from(w) / f64::from(h),
        f64::from(width) / f64::from(height),
    );
    // Symmetric: a target 5 % too tall is as stretched as one 5 % too wide.
    if (target_aspect / viewer_aspect).max(viewer_aspect / target_aspect) > 1.05 {
        // Three significant digits, however thin the image (1 x 8192 is 0.000122).
        let aspect = if target_aspect >= 0.1 {
            format!("{target_aspect:.3}")
        } else {
            format!("{target_aspect:.2e}")
        };
        eprintln!(
            "warning: {image} ({w} x {h}) is stretched to the viewer's {width} x {height}: the screen shows it out of proportion (give the viewer its aspect ratio, {aspect})"
        );
    }
}

/// Fewer viewer pixels on the screen than this (32 x 32) make the image-level figures
/// noise.
const MOST_PIXELS_WARNED: usize = 1024;

fn place_leds(args: PlaceLedsArgs) -> Result<()> {
    use interreflect::model::optimisation::placement::PlacementOptions;
    use interreflect::placement::{self, PlaceOptions};
    let (scene, origin) = scene::load_or_default(Some(&args.scene))?;
    let options = PlaceOptions {
        counts: args
            .count
            .counts(args.count_step)
            .map_err(anyhow::Error::msg)?,
        surface: args.surface,
        method: args.method,
        spread: args.spread,
        search: PlacementOptions {
            rounds: args.rounds as usize,
            ..PlacementOptions::default()
        },
    };
    let report = placement::run(
        &scene,
        &origin,
        &args.targets,
        args.validate.as_deref(),
        &options,
        &args.out,
    )?;
    for c in &report.counts {
        let validation = match (
            c.honeycomb_validation_mse,
            c.placed_validation_mse,
            c.validation_ratio,
        ) {
            (Some(h), Some(p), Some(r)) => {
                format!("; unseen images: honeycomb {h:.3}, placed {p:.3} ({r:.3}x)")
            }
            _ => String::new(),
        };
        say!(
            "{} LEDs per array: mean {} MSE on the training images: honeycomb {:.3}, placed {:.3} ({:.3}x){validation}; {} rounds in {:.0} s",
            c.count,
            report.method,
            c.honeycomb_training_mse,
            c.placed_training_mse,
            c.training_ratio,
            c.rounds.len(),
            c.seconds
        );
    }
    say!("wrote {}", args.out.join("scene.ron").display());
    Ok(())
}

fn study(args: StudyArgs) -> Result<()> {
    use interreflect::study::{self, Shard, outputs};
    let record = match args.command {
        Some(StudyCommand::Merge { dirs, out }) => {
            let record = study::merge(&dirs, &out)?;
            say!(
                "{}: merged {} shard(s), {} points, {} rows into {}",
                record.name,
                dirs.len(),
                record.points.len(),
                record.rows.len(),
                out.display()
            );
            record
        }
        None => {
            let (Some(spec), Some(out)) = (args.spec, args.out) else {
                bail!("study needs a spec and --out (clap requires both)");
            };
            let spec = study::spec::load(&spec)?;
            let mut viewers: Vec<(u32, u32)> =
                spec.scenes.iter().map(|s| s.viewer.resolution).collect();
            viewers.sort_unstable();
            viewers.dedup();
            for target in &spec.targets {
                if let Ok(size) = interreflect::simulate::target::check_target(target) {
                    for &viewer in &viewers {
                        warn_if_stretched(
                            &format!("the target {}", target.display()),
                            size,
                            viewer,
                        );
                    }
                }
            }
            let shard = args.shard.unwrap_or(Shard::ALL);
            let started = Instant::now();
            let record = study::run(&spec, &out, shard)?;
            say!(
                "{}: {} of {} point(s) x {} target(s) x {} method(s) in {:.1} s ({} resumed, {} form factor operator(s) built); wrote {}",
                record.name,
                record.computed_points().len(),
                record.points.len(),
                record.targets.len(),
                record.methods.len(),
                started.elapsed().as_secs_f64(),
                record.points_resumed,
                record.operators_built,
                out.join(outputs::STUDY_CSV).display()
            );
            record
        }
    };
    if let Some(best) = &record.best {
        say!(
            "  best: point {} ({}), mean {} MSE {:.3}",
            best.point,
            study::spec::describe_values(&record, best.point),
            record.objective,
            best.mean_mse
        );
    }
    Ok(())
}

/// Refuses options that contradict each other (a saved state and another start), and says
/// which given option the run will not use.
fn check_movie_options(args: &MovieArgs) -> Result<()> {
    if args.state.as_deref().is_some_and(Path::exists) {
        if args.warmup > 0.0 {
            bail!(
                "--warmup and a saved --state both say where the screen starts; the state is exact, so leave --warmup out"
            );
        }
        if let Some(start) = args.start {
            bail!(
                "--start {} and a saved --state both say where the screen starts; the state is exact, so leave --start out",
                clap::ValueEnum::to_possible_value(&start)
                    .map_or_else(String::new, |v| v.get_name().to_string())
            );
        }
    }
    if args.horizon.is_some() && args.planner == PlannerKind::Greedy {
        // Not refused: a script may pass one set of options to both planners.
        eprintln!(
            "--horizon is how far the lookahead planner plans; the greedy planner ignores it"
        );
    }
    if let Some(state) = &args.state {
        interreflect::output::refuse_input(state, &[&args.scene, &args.frames], "--state")?;
        OutputDir::refuse_output_dir(state, &args.out, "--state")?;
    }
    Ok(())
}

/// The planner `args` ask for, for a coating of `material` and a movie of `seconds`.
fn movie_planner(
    args: &MovieArgs,
    material: &interreflect::model::devices::PhcMaterial,
    seconds: f64,
) -> Result<Planner> {
    Ok(match args.planner {
        PlannerKind::Greedy => Planner::Greedy,
        PlannerKind::Lookahead => {
            let options = LookaheadOptions::for_material(material, args.horizon);
            // The plan covers whole control intervals: a shorter horizon would be planned
            // as one interval while the report said otherwise.
            if options.horizon_s < options.control_interval_s {
                bail!(
                    "--horizon {} s is shorter than one control interval of the plan ({} s, an eighth of the coating's switching time); give at least that",
                    interreflect::input::shown(options.horizon_s),
                    interreflect::input::shown(options.control_interval_s)
                );
            }
            // Each plan optimises every interval of its horizon up to the movie's end; far
            // beyond the coating's memory (a few switching times) that is work for nothing,
            // hours of it.
            let intervals = options.horizon_s.min(seconds) / options.control_interval_s;
            if intervals > MAX_PLAN_INTERVALS {
                bail!(
                    "--horizon {} s has each plan cover {} control intervals of {} s (up to the movie's end); at most {MAX_PLAN_INTERVALS:.0} are planned ({} s, 125 switching times of this coating, which forgets within a few)",
                    interreflect::input::shown(options.horizon_s),
                    interreflect::input::shown(intervals.round()),
                    interreflect::input::shown(options.control_interval_s),
                    interreflect::input::shown(MAX_PLAN_INTERVALS * options.control_interval_s)
                );
            }
            Planner::Lookahead(options)
        }
    })
}

/// The most control intervals one lookahead plan covers: 125 switching times (the default
/// horizon is two, 16 intervals).
const MAX_PLAN_INTERVALS: f64 = 1000.0;

fn movie(args: MovieArgs) -> Result<()> {
    check_movie_options(&args)?;
    let _held = match &args.state {
        Some(path) => movie::state::hold(path)?,
        None => None,
    };
    let resume = match &args.state {
        Some(path) if path.exists() => Some(movie::ScreenState::load(path)?),
        _ => None,
    };
    let installation = load(Some(&args.scene))?;
    simulate::check_views(&installation)?;
    let source = movie::FrameSource::open(&args.frames, args.fps, args.duration)?;
    let total = source.len();
    let range = movie_frames(&args, total)?;
    let shown = range.clone().unwrap_or(0..total);
    if let Some(path) = &args.state
        && resume.is_none()
        && shown.start > 0
    {
        eprintln!(
            "warning: {} does not exist yet: this piece starts at frame {} on a fresh screen (or --start's), not on the screen the piece before it left; run the pieces in order, one after the other",
            path.display(),
            shown.start
        );
    }
    warn_about_the_frames(
        &args,
        &source,
        shown.clone(),
        installation.viewer.resolution,
    )?;
    let planner = movie_planner(&args, &installation.material, total as f64 / args.fps)?;
    let options = movie::MovieOptions {
        fps: args.fps,
        start: args.start.unwrap_or(movie::Start::Fresh),
        planner,
        method: args.method,
        range,
        warmup_s: args.warmup,
        images: !args.no_images,
    };
    let mut inputs: Vec<&Path> = vec![&args.scene, &args.frames];
    inputs.extend(args.state.as_deref());
    OutputDir::refuse_output_dir(&args.frames, &args.out, "--frames")?;
    refuse_too_large_movie(&args.out, &installation, shown.len(), options.images)?;
    let output = OutputDir::create(
        "movie",
        &args.out,
        &movie::outputs::planned_files(&installation, &shown, options.images),
        &inputs,
    )?;
    output.refuse_own_path(&args.frames, "--frames")?;
    if let Some(state) = &args.state {
        output.refuse_own_path(state, "--state")?;
        interreflect::output::check_writable(state, "--state")?;
    }
    let started = Instant::now();
    let simulator = Simulator::new(prepare(installation)?);
    let bar = ProgressBar::new(shown.len() as u64).with_style(
        ProgressStyle::with_template("frames {bar:40} {pos}/{len} {elapsed} (eta {eta})")
            .expect("valid template"),
    );
    let piped = PipedProgress::new();
    let mut writer =
        movie::outputs::FrameWriter::new(&output, &simulator.transport.installation, shown.len())?;
    let resumed = resume.is_some();
    let result = movie::run(
        &simulator,
        &source,
        &options,
        resume,
        &|done, _| {
            bar.set_position(done as u64);
            piped.tick(|| {
                format!(
                    "frame {done} of {} ({} s so far)",
                    shown.len(),
                    bar.elapsed().as_secs()
                )
            });
        },
        &mut |frame| writer.write(frame),
    )?;
    bar.finish_and_clear();
    writer.finish(options.fps, options.images)?;
    let total_ms = started.elapsed().as_secs_f64() * 1e3;
    movie::outputs::write_movie(
        &simulator,
        &result,
        &options,
        (&source.name(), resumed, total_ms),
        &output,
    )?;
    // The state goes first: a run whose state could not be saved leaves no outputs either.
    if let Some(path) = &args.state {
        result.state.save(path, resumed)?;
    }
    output.commit()?;
    let n = result.records.len().max(1) as f64;
    let mean =
        |f: &dyn Fn(&movie::FrameRecord) -> f64| result.records.iter().map(f).sum::<f64>() / n;
    say!(
        "{}: {} frames at {} fps ({} planner, {}): mean MSE {:.2} (projection only {:.2}, instant-switching screen {:.2}), mean SSIM {:.4}; {:.1} s; wrote {}",
        simulator.transport.installation.name,
        result.records.len(),
        options.fps,
        options.planner.name(),
        options.method.name(),
        mean(&|r| r.mse),
        mean(&|r| r.projection_mse),
        mean(&|r| r.instant_mse),
        mean(&|r| r.ssim),
        total_ms / 1e3,
        args.out.display()
    );
    Ok(())
}

/// Refuses, before any work, a movie whose outputs would not fit on the disk holding `out`.
fn refuse_too_large_movie(
    out: &Path,
    installation: &Installation,
    frames: usize,
    images: bool,
) -> Result<()> {
    let Some(free) = interreflect::output::free_space(out) else {
        return Ok(());
    };
    let needed = movie::outputs::estimated_bytes(installation, frames, images);
    if needed > free {
        // In the unit that shows the two apart: 260 kB, not 0.0 GB.
        let shown = |bytes: u64| match bytes as f64 {
            b if b < 1e6 => format!("{:.0} kB", (b / 1e3).ceil()),
            b if b < 1e9 => format!("{:.1} MB", b / 1e6),
            b => format!("{:.1} GB", b / 1e9),
        };
        bail!(
            "{frames} frames would write about {} into {} (reflectance.npy and radiosity.npy{}), and {} are free there; render fewer frames (--frames-range, a lower --fps){}",
            shown(needed),
            out.display(),
            if images { ", the frames' images" } else { "" },
            shown(free),
            if images { ", or add --no-images" } else { "" }
        );
    }
    Ok(())
}

/// The frames a movie run renders, of its `total`: `--frames-range` (cut at the end when it
/// reaches past it, as the last piece of a job array may), or all of them (`None`). Says
/// when `--warmup` asks for more than the movie has before them.
fn movie_frames(args: &MovieArgs, total: usize) -> Result<Option<std::ops::Range<usize>>> {
    let mut range = args
        .frames_range
        .clone()
        .map(|r| r.start..if r.end == usize::MAX { total } else { r.end });
    if let Some(range) = &mut range
        && range.start < total
        && range.end > total
    {
        eprintln!(
            "--frames-range {}..{}: the movie ends at frame {total}; rendering {}..{total}",
            range.start, range.end, range.start
        );
        range.end = total;
    }
    let shown = range.clone().unwrap_or(0..total);
    if shown.start >= total {
        bail!(
            "--frames-range starts at frame {}, but the movie has {total} frames (0..{total})",
            shown.start
        );
    }
    if shown.start >= shown.end || shown.end > total {
        bail!(
            "--frames-range {}..{}: the movie has {total} frames (0..{total})",
            shown.start,
            shown.end
        );
    }
    let before = shown.start as f64 / args.fps;
    if args.warmup > before {
        // The first piece of a job array gets the same --warmup as the others.
        eprintln!(
            "--warmup {} s: the movie has {} s before frame {}; simulating those",
            interreflect::input::shown(args.warmup),
            interreflect::input::shown(before),
            shown.start
        );
    }
    Ok(range)
}

fn reproduce_study(out: &Path, with_joint: bool) -> Result<()> {
    let study = reproduce::run(out, with_joint)?;
    say_text!("{}", reproduce::table(&study));
    say!(
        "wrote fig6_*.png, fig8_*.png and reproduce.json to {}",
        out.display()
    );
    Ok(())
}

fn rooms_study(out: &Path) -> Result<()> {
    let study = reproduce::rooms::run(out)?;
    say_text!("{}", reproduce::rooms::table(&study));
    say!("wrote rooms_*.png and rooms.json to {}", out.display());
    Ok(())
}

fn run_bench(
    scene: Option<&Path>,
    json: bool,
    repeats: usize,
    (scale, operator): (u32, Option<OperatorKind>),
) -> Result<()> {
    let (mut file, origin) = scene::load_or_default(scene)?;
    bench::scale_patches(&mut file, scale)?;
    file.override_operator(operator);
    let result = bench::run(&file, &origin, repeats)?;
    if json {
        say!("{}", serde_json::to_string_pretty(&result)?);
        return Ok(());
    }
    say!(
        "scene           {} ({} patches, {} threads)",
        result.scene,
        result.patches,
        result.threads
    );
    let operator = &result.operator;
    say!(
        "form factors    {:8.1} ms (median of {}): {} operator, {:.1} MiB{}",
        result.form_factors_ms,
        result.repeats,
        operator.kind,
        operator.bytes as f64 / f64::from(1u32 << 20),
        match operator.tolerance {
            Some(tolerance) => format!(
                ", tolerance {tolerance:.0e}, {} exact and {} low-rank blocks (mean rank {:.1})",
                operator.near_blocks, operator.far_blocks, operator.mean_rank
            ),
            None => String::new(),
        }
    );
    say!(
        "forward RGB     {:8.1} ms ({} iterations)",
        result.forward_rgb_ms,
        result.forward_iterations
    );
    say!("reverse RGB     {:8.1} ms", result.reverse_rgb_ms);
    say!(
        "proposed        {:8.1} ms per iteration, {:.1} ms per run ({} iterations, camera target)",
        result.proposed_iteration_ms,
        result.proposed_run_ms,
        result.proposed_iterations
    );
    say!(
        "delivery        {:8.1} ms (projector images composed and integrated back)",
        result.delivery_ms
    );
    say!(
        "image SSIM      {:8.1} ms (at the viewer's resolution)",
        result.image_ssim_ms
    );
    say!(
        "movie frame     {:8.1} ms compensation, {:.1} ms with its forward solve; a lookahead plan {:.1} ms",
        result.movie_frame_ms,
        result.movie_frame_evaluated_ms,
        result.movie_plan_ms
    );
    if let (Some(ms), Some(sweeps)) = (result.optimal_split_ms, result.optimal_split_sweeps) {
        say!("optimal blend   {ms:8.1} ms ({sweeps} sweeps, 1 pixel misregistration)");
    }
    Ok(())
}

/// Loads and validates a scene (the embedded corner when `None`).
fn load(path: Option<&Path>) -> Result<Installation> {
    let (file, origin) = scene::load_or_default(path)?;
    build_scene(&file, &origin)
}

/// Validates and builds a scene, and shows what its checks found odd but not wrong.
pub(crate) fn build_scene(file: &SceneFile, origin: &str) -> Result<Installation> {
    let installation = file.build(origin)?;
    for warning in &installation.warnings {
        eprintln!("warning: {origin}: {warning}");
    }
    Ok(installation)
}

/// Runs the pipeline with a progress bar on the terminal.
fn prepare(installation: Installation) -> Result<SceneTransport> {
    let progress = Progress::new();
    let bar = ProgressBar::new(1000).with_style(
        ProgressStyle::with_template("form factors {bar:40} {percent:>3}% {elapsed}")
            .expect("valid template"),
    );
    let transport = std::thread::scope(|scope| {
        let worker = scope.spawn(|| SceneTransport::new(installation, &progress));
        let piped = PipedProgress::new();
        while !worker.is_finished() {
            bar.set_position((progress.fraction() * 1000.0) as u64);
            piped.tick(|| {
                format!(
                    "form factors: {} % ({} s so far)",
                    bar.position() / 10,
                    bar.elapsed().as_secs()
                )
            });
            std::thread::sleep(Duration::from_millis(50));
        }
        worker.join().expect("pipeline thread panicked")
    });
    bar.finish_and_clear();
    transport
}
