//! The `interreflect` command line.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Duration;

use interreflect::model::compensation::{Method, UpdateRule};
use interreflect::model::progress::Progress;
use interreflect::pipeline::{self, Prepared};
use interreflect::scene::{self, Installation};
use interreflect::simulate;
use interreflect::{bench, export, reproduce};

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
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Open the 3D viewer (the default command).
    View {
        /// Scene file (default: the embedded corner).
        scene: Option<PathBuf>,
        /// Target image (default: the embedded camera image).
        #[arg(long)]
        target: Option<PathBuf>,
        /// direct, projection, projection-qp, proposed or joint.
        #[arg(long, default_value = "proposed")]
        method: String,
        /// viewer, orbit, walk or compare.
        #[arg(long, default_value = "orbit")]
        camera: String,
        /// Hide the panels.
        #[arg(long)]
        hide_ui: bool,
        /// With --screenshot: frames to render once the solution is shown.
        #[arg(long, default_value_t = 5)]
        frames: u32,
        /// Save a screenshot after --frames frames and exit.
        #[arg(long)]
        screenshot: Option<PathBuf>,
        /// Open the projector output window: `fullscreen[:MONITOR]` or `windowed`.
        #[arg(long)]
        projector_window: Option<String>,
        /// With --screenshot: also save the projector window there.
        #[arg(long)]
        projector_screenshot: Option<PathBuf>,
        /// Serial port of the LED driver: every new solution is sent to it.
        #[arg(long)]
        port: Option<String>,
        #[command(flatten)]
        proposed: ProposedArgs,
    },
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
    /// Write patches.csv, form_factors.npy and led_weights.npy.
    Export {
        /// Scene file (RON).
        scene: PathBuf,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
    /// Compensate a target image with a method and write images, arrays and a report.
    Simulate {
        /// Scene file (RON).
        scene: PathBuf,
        /// Target image (PNG or JPEG, 8 or 16 bit, grey or colour).
        #[arg(long)]
        target: PathBuf,
        /// direct, projection, projection-qp, proposed or joint.
        #[arg(long, default_value = "proposed")]
        method: String,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        proposed: ProposedArgs,
    },
    /// Rerun the paper's simulation study: corner, cylinder, dome (and the corner with a
    /// 30:1 coating) x six images x three methods.
    Reproduce {
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Also run `joint` (ours) on every screen and image.
        #[arg(long)]
        with_joint: bool,
    },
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
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Multiply every patch count by this (2: 84 x 60 becomes 168 x 120).
        #[arg(long, default_value_t = 1)]
        scale: u32,
    },
}

#[derive(Subcommand)]
enum HardwareCommand {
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
        #[arg(long, default_value_t = 200)]
        timeout_ms: u64,
    },
    /// Optimise a scene for a target, send the LED frame, write the projector image.
    Run {
        /// Scene file (RON).
        scene: PathBuf,
        /// Target image.
        #[arg(long)]
        target: PathBuf,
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
        #[arg(long, default_value_t = 200)]
        timeout_ms: u64,
        /// Then open the projector window (`fullscreen`, `fullscreen:N` or `windowed`) and
        /// keep the LEDs in step with the app.
        #[arg(long)]
        show: Option<String>,
    },
}

/// The viewer's exit as a result.
fn viewer_result(exit: bevy::app::AppExit) -> Result<()> {
    match exit {
        bevy::app::AppExit::Error(code) => {
            anyhow::bail!("the viewer stopped with an error (code {code})")
        }
        bevy::app::AppExit::Success => Ok(()),
    }
}

/// Parses `windowed`, `fullscreen` or `fullscreen:N`.
fn placement(text: &str) -> Result<interreflect::hardware::projector_output::Placement> {
    use interreflect::hardware::projector_output::Placement;
    match text {
        "windowed" => Ok(Placement::Windowed),
        "fullscreen" => Ok(Placement::Fullscreen(0)),
        other => other
            .strip_prefix("fullscreen:")
            .and_then(|m| m.parse().ok())
            .map(Placement::Fullscreen)
            .with_context(|| format!("the projector window is `windowed`, `fullscreen` or `fullscreen:N`, not `{other}`")),
    }
}

/// Sends one frame (or prints it with `dry_run`).
fn send_frame(values: &[f64], port: Option<&str>, dry_run: bool, timeout_ms: u64) -> Result<()> {
    use interreflect::hardware::{self, link, protocol};
    let duties = hardware::duties(values);
    if dry_run {
        println!("{}", protocol::hex(&protocol::encode_frame(1, &duties)));
        return Ok(());
    }
    let port = port.context(
        "--port is required unless --dry-run is given (see `interreflect hardware ports`)",
    )?;
    let mut config = link::LinkConfig::new(port);
    config.timeout = Duration::from_millis(timeout_ms);
    let mut led_link = link::LedLink::new(config);
    let sequence = led_link.send(&duties)?;
    println!(
        "frame {sequence} with {} LEDs acknowledged by {port} ({} retries)",
        duties.len(),
        led_link.stats.retries
    );
    Ok(())
}

/// Settings of the `proposed` method.
#[derive(clap::Args, Clone, Debug)]
struct ProposedArgs {
    /// Reflectance update: eq15 (multiplicative) or eq16 (additive).
    #[arg(long, default_value = "eq15")]
    rule: String,
    /// Step size phi.
    #[arg(long, default_value_t = 1.0)]
    phi: f64,
    /// Iteration limit M.
    #[arg(long, default_value_t = 30)]
    iterations: usize,
    /// Stop when the MSE changes by less than this (0-255 scale; the paper's 1.0).
    #[arg(long, default_value_t = 1.0)]
    epsilon: f64,
    /// Also stop when the MSE changes by less than this fraction of itself.
    #[arg(long)]
    relative_tolerance: Option<f64>,
}

impl ProposedArgs {
    fn apply(&self, method: Method) -> Result<Method> {
        Ok(match method {
            Method::Proposed(mut options) => {
                options.rule = match self.rule.as_str() {
                    "eq15" => UpdateRule::Eq15,
                    "eq16" => UpdateRule::Eq16,
                    other => anyhow::bail!("unknown update rule `{other}`; choose eq15 or eq16"),
                };
                options.phi = self.phi;
                options.max_iterations = self.iterations;
                options.epsilon = self.epsilon;
                options.relative_tolerance = self.relative_tolerance;
                Method::Proposed(options)
            }
            other => other,
        })
    }
}

fn main() {
    if let Err(error) = run(Cli::parse()) {
        eprintln!("error: {error:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    // No command means `view` with its defaults: let clap fill them in, so they are
    // written down once, in the argument definitions.
    let command = match cli.command {
        Some(command) => command,
        None => Cli::parse_from(["interreflect", "view"])
            .command
            .expect("`view` parses"),
    };
    match command {
        Command::View {
            scene,
            target,
            method,
            camera,
            hide_ui,
            frames,
            screenshot,
            projector_window,
            projector_screenshot,
            port,
            proposed,
        } => {
            let projector_window = projector_window.as_deref().map(placement).transpose()?;
            let method = proposed.apply(simulate::parse_method(&method)?)?;
            let camera = interreflect::view::CameraMode::from_name(&camera).with_context(|| {
                format!("unknown camera `{camera}`; choose one of: viewer, orbit, walk, compare")
            })?;
            let target = match target {
                Some(path) => simulate::load_target(&path)?,
                None => reproduce::embedded_target("camera")?,
            };
            let (file, origin) = scene::load_or_default(scene.as_deref())?;
            file.build(&origin)?;
            let exit = interreflect::view::run(interreflect::view::ViewOptions {
                scene: file,
                origin,
                path: scene,
                target,
                method,
                camera,
                hide_ui,
                frames,
                screenshot,
                projector_window,
                projector_screenshot,
                port,
            });
            viewer_result(exit)?;
        }
        Command::Run { scene } => {
            let installation = load(scene.as_deref())?;
            let prepared = prepare(installation)?;
            print!("{}", pipeline::summary(&prepared)?);
        }
        Command::Check { scene } => {
            let installation = load(Some(&scene))?;
            println!("{}: ok", installation.origin);
            for s in &installation.patches.surfaces {
                println!(
                    "  surface {:<16} {} x {} patches",
                    s.name, s.columns, s.rows
                );
            }
            println!(
                "  {} patches, {} projector(s), {} UV LEDs, {} occluder(s)",
                installation.patches.len(),
                installation.projectors.len(),
                installation.led_count(),
                installation.occluders.len()
            );
        }
        Command::Export { scene, out } => {
            let installation = load(Some(&scene))?;
            let prepared = prepare(installation)?;
            std::fs::create_dir_all(&out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            let patches = &prepared.installation.patches;
            export::write_patches_csv(&out.join("patches.csv"), patches)?;
            export::write_form_factors(&out.join("form_factors.npy"), &prepared.form_factors)?;
            export::write_npy_f32(
                &out.join("led_weights.npy"),
                prepared.installation.led_count(),
                patches.len(),
                &prepared.led_weights,
            )?;
            println!(
                "wrote patches.csv, form_factors.npy ({n} x {n}), led_weights.npy ({} x {n}) to {}",
                prepared.installation.led_count(),
                out.display(),
                n = patches.len()
            );
        }
        Command::Simulate {
            scene,
            target,
            method,
            out,
            proposed,
        } => {
            let method = proposed.apply(simulate::parse_method(&method)?)?;
            let image = simulate::load_target(&target)?;
            let (file, origin) = scene::load_or_default(Some(&scene))?;
            // Validate before starting the app, so a bad scene fails with its own message.
            file.build(&origin)?;
            let (stage, simulation) =
                interreflect::sim::headless::simulate(file, &origin, image.clone(), method)?;
            simulate::write_outputs(&stage, &simulation, &out)?;
            let s = &simulation.solution;
            println!(
                "{}: {} on {}: MSE {:.2}, SSIM {:.4}, {} iteration(s) (best {}), {:.0} ms; wrote {}",
                stage.prepared.installation.name,
                s.method,
                image.name,
                s.mse,
                simulation.ssim,
                s.iterations,
                s.best_iteration,
                s.timings_ms.total,
                out.display()
            );
        }
        Command::Reproduce { out, with_joint } => {
            let study = reproduce::run(&out, with_joint)?;
            print!("{}", reproduce::table(&study));
            println!(
                "wrote fig6_*.png, fig8_*.png and reproduce.json to {}",
                out.display()
            );
        }
        Command::Hardware { command } => match command {
            HardwareCommand::Ports => {
                let ports = interreflect::hardware::link::ports();
                if ports.is_empty() {
                    println!("no serial ports found");
                }
                for port in ports {
                    println!("{port}");
                }
            }
            HardwareCommand::Send {
                port,
                leds,
                dry_run,
                timeout_ms,
            } => {
                let values = interreflect::hardware::read_leds_csv(&leds)?;
                send_frame(&values, port.as_deref(), dry_run, timeout_ms)?;
            }
            HardwareCommand::Run {
                scene,
                target,
                port,
                dry_run,
                out,
                timeout_ms,
                show,
            } => {
                let show = show.as_deref().map(placement).transpose()?;
                let image = simulate::load_target(&target)?;
                let (file, origin) = scene::load_or_default(Some(&scene))?;
                file.build(&origin)?;
                let method = Method::from_name("proposed").expect("known method");
                let (stage, simulation) = interreflect::sim::headless::simulate(
                    file.clone(),
                    &origin,
                    image.clone(),
                    method,
                )?;
                simulate::write_outputs(&stage, &simulation, &out)?;
                send_frame(
                    &simulation.solution.led_values,
                    port.as_deref(),
                    dry_run,
                    timeout_ms,
                )?;
                println!(
                    "MSE {:.2}; projector image in {}",
                    simulation.solution.mse,
                    out.join("projector.png").display()
                );
                if let Some(placement) = show {
                    // The app solves the same scene with the same systems and keeps the
                    // LEDs and the projector in step with any edit.
                    let exit = interreflect::view::run(interreflect::view::ViewOptions {
                        scene: file,
                        origin,
                        path: Some(scene),
                        target: image,
                        method,
                        camera: interreflect::view::CameraMode::Viewer,
                        hide_ui: false,
                        frames: 5,
                        screenshot: None,
                        projector_window: Some(placement),
                        projector_screenshot: None,
                        port: if dry_run { None } else { port },
                    });
                    viewer_result(exit)?;
                }
            }
        },
        Command::Bench {
            scene,
            json,
            repeats,
            scale,
        } => {
            let (mut file, origin) = scene::load_or_default(scene.as_deref())?;
            anyhow::ensure!(scale >= 1, "--scale must be at least 1");
            bench::scale_patches(&mut file, scale);
            let result = bench::run(&file, &origin, repeats)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&result)?);
            } else {
                println!(
                    "scene           {} ({} patches, {} threads)",
                    result.scene, result.patches, result.threads
                );
                println!(
                    "form factors    {:8.1} ms (median of {})",
                    result.form_factors_ms, result.repeats
                );
                println!(
                    "forward RGB     {:8.1} ms ({} iterations)",
                    result.forward_rgb_ms, result.forward_iterations
                );
                println!("reverse RGB     {:8.1} ms", result.reverse_rgb_ms);
                println!(
                    "proposed        {:8.1} ms per iteration, {:.1} ms per run ({} iterations, camera target)",
                    result.proposed_iteration_ms,
                    result.proposed_run_ms,
                    result.proposed_iterations
                );
            }
        }
    }
    Ok(())
}

fn load(path: Option<&Path>) -> Result<Installation> {
    let (file, origin) = scene::load_or_default(path)?;
    Ok(file.build(&origin)?)
}

/// Runs the pipeline with a progress bar on the terminal.
fn prepare(installation: Installation) -> Result<Prepared> {
    let progress = Progress::new();
    let bar = ProgressBar::new(1000).with_style(
        ProgressStyle::with_template("form factors {bar:40} {percent:>3}% {elapsed}")
            .expect("valid template"),
    );
    let prepared = std::thread::scope(|scope| {
        let worker = scope.spawn(|| Prepared::new(installation, &progress));
        while !worker.is_finished() {
            bar.set_position((progress.fraction() * 1000.0) as u64);
            std::thread::sleep(Duration::from_millis(50));
        }
        worker.join().expect("pipeline thread panicked")
    });
    bar.finish_and_clear();
    prepared
}
