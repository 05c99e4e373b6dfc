//! `interreflect hardware ...`: list ports, send a `leds.csv`, or optimise a scene and
//! drive the installation with the result.

use anyhow::Result;
use std::path::Path;
use std::time::Duration;

use super::SimulationRun;
use super::args::HardwareCommand;
use super::view::{check_display, open_viewer};
use interreflect::hardware::projector_output::{Placement, WindowRequest};
use interreflect::hardware::{self, link, movie, protocol};
use interreflect::model::optimisation::{Method, MethodKind};
use interreflect::scene;
use interreflect::simulate::TargetSampling;
use interreflect::view::{CameraMode, ViewOptions};

/// Runs a hardware command.
pub fn run(command: HardwareCommand) -> Result<()> {
    match command {
        HardwareCommand::Ports => {
            let ports = link::ports();
            if ports.is_empty() {
                say!("no serial ports found");
            }
            for port in ports {
                say!("{port}");
            }
            Ok(())
        }
        HardwareCommand::Send {
            port,
            leds,
            dry_run,
            timeout_ms,
        } => {
            let port = required_port(port.as_deref(), dry_run)?;
            let values = hardware::read_leds_csv(&leds)?;
            send_frame(&values, open_link(port, timeout_ms)?.as_mut())
        }
        HardwareCommand::Run {
            scene,
            target,
            movie,
            port,
            dry_run,
            out,
            timeout_ms,
            show,
        } => {
            let port = required_port(port.as_deref(), dry_run)?;
            match (movie, scene, target) {
                (Some(movie), Some(scene), _) if show.is_some() => {
                    show_movie(&scene, &movie, port, show.expect("checked"))
                }
                (Some(_), None, _) if show.is_some() => {
                    anyhow::bail!("hardware run --movie DIR --show needs the movie's SCENE")
                }
                (Some(movie), scene, _) => play_movie(&movie, scene.as_deref(), port, timeout_ms),
                (None, Some(scene), Some(target)) => {
                    drive(&scene, &target, port, &out, timeout_ms, show)
                }
                _ => anyhow::bail!("hardware run needs SCENE and --target, or --movie DIR"),
            }
        }
    }
}

/// The port to send to: `None` for a dry run; an error, before any work, when neither
/// was given.
fn required_port(port: Option<&str>, dry_run: bool) -> Result<Option<&str>> {
    match (port, dry_run) {
        (_, true) => Ok(None),
        (Some(port), false) => Ok(Some(port)),
        (None, false) => anyhow::bail!(
            "--port is required unless --dry-run is given (see `interreflect hardware ports`)"
        ),
    }
}

/// One window per projector of `file`: windowed, or full screen on consecutive monitors
/// from the one `placement` names.
fn every_projector(file: &scene::SceneFile, placement: Placement) -> Vec<WindowRequest> {
    file.projectors
        .iter()
        .enumerate()
        .map(|(i, p)| WindowRequest {
            projector: Some(p.name.clone()),
            placement: match placement {
                Placement::Fullscreen(monitor) => Placement::Fullscreen(monitor + i),
                Placement::Windowed => Placement::Windowed,
            },
        })
        .collect()
}

/// Optimises `scene` for `target`, writes the outputs (every projector's image), sends
/// the LED frame, and with `show` opens one projector window per projector, kept in step
/// with the app.
fn drive(
    scene: &Path,
    target: &Path,
    port: Option<&str>,
    out: &Path,
    timeout_ms: u64,
    show: Option<Placement>,
) -> Result<()> {
    if show.is_some() {
        check_display()?;
    }
    // A port that cannot be opened is found before any work (or output).
    let mut link = open_link(port, timeout_ms)?;
    let prepared = SimulationRun::prepare("hardware run", scene, target, out, (None, None))?;
    // `hardware send` refuses a schedule of no LED; so does this, before the work.
    if prepared.file.leds.is_empty() {
        anyhow::bail!(
            "{}: the scene has no LED array, so there is nothing to drive (`view --projector-window` shows its projector image alone)",
            prepared.origin
        );
    }
    let (file, origin, image) = (
        prepared.file.clone(),
        prepared.origin.clone(),
        prepared.target.clone(),
    );
    let method = Method::defaults(MethodKind::Proposed);
    let (simulator, simulation, _) = prepared.run(method, TargetSampling::default())?;
    super::warn_about_the_view(&simulator, target);
    send_frame(&simulation.solution.led_values, link.as_mut())?;
    drop(link);
    let images: Vec<String> = file
        .projectors
        .iter()
        .map(|p| {
            out.join(format!("projector_{}.png", p.name))
                .display()
                .to_string()
        })
        .collect();
    say!(
        "MSE {:.2}; projector images: {}",
        simulation.solution.mse,
        images.join(", ")
    );
    if let Some(placement) = show {
        let windows = every_projector(&file, placement);
        // The app solves the same scene with the same systems and keeps the LEDs and the
        // projector in step with any edit.
        open_viewer(installation_view(
            (file, origin, scene),
            (image, method),
            windows,
            port,
        ))?;
    }
    Ok(())
}

/// Opens the projector windows (from the one `placement` names) playing the movie in
/// `dir` on a timeline, with the LEDs on `port` following its schedule frame by frame.
fn show_movie(scene: &Path, dir: &Path, port: Option<&str>, placement: Placement) -> Result<()> {
    check_display()?;
    let (file, origin) = scene::load_or_default(Some(scene))?;
    let timeline = interreflect::sim::timeline::MovieTimeline::load(dir)?;
    let patches = super::build_scene(&file, &origin)?.patches.len();
    if timeline.patches != patches {
        anyhow::bail!(
            "{}: the movie has {} patches per frame, {} has {patches}: it was made for another scene",
            dir.display(),
            timeline.patches,
            scene.display()
        );
    }
    let windows = every_projector(&file, placement);
    let target = interreflect::reproduce::embedded_target("camera")?;
    let method = Method::defaults(MethodKind::Proposed);
    open_viewer(ViewOptions {
        movie: Some((timeline, None)),
        ..installation_view((file, origin, scene), (target, method), windows, port)
    })
}

/// The viewer as the installation runs it: the scene (its file watched) seen from the
/// viewer's pose, solving `target` with `method`, the projector windows, and the LED
/// driver on `port`.
fn installation_view(
    (file, origin, path): (scene::SceneFile, String, &Path),
    (target, method): (interreflect::simulate::TargetImage, Method),
    windows: Vec<WindowRequest>,
    port: Option<&str>,
) -> ViewOptions {
    ViewOptions {
        scene: file,
        origin,
        path: Some(path.to_path_buf()),
        target,
        method,
        camera: CameraMode::Viewer,
        hide_ui: false,
        frames: 5,
        screenshot: None,
        projector_window: windows,
        projector_screenshot: None,
        port: port.map(String::from),
        operator: None,
        movie: None,
        live: None,
        walk_start: None,
        design_study: None,
    }
}

/// Plays the LED schedule of the movie in `dir` on `port` (or prints each frame in hex
/// with its time, a dry run), paced by the movie's frame rate; refused when `scene` is not
/// the scene the movie was made for.
fn play_movie(dir: &Path, scene: Option<&Path>, port: Option<&str>, timeout_ms: u64) -> Result<()> {
    let track = movie::MovieTrack::read(dir)?;
    match (scene, &track.scene_digest) {
        (Some(scene), Some(digest)) => {
            let installation = super::load(Some(scene))?;
            if installation.digest() != *digest {
                anyhow::bail!(
                    "the movie in {} was made for another scene than {} (its report's scene_digest differs): its LED schedule would drive the wrong LEDs",
                    dir.display(),
                    scene.display()
                );
            }
        }
        (Some(scene), None) => {
            // A movie from before the digest: its LED count is all there is to compare.
            let installation = super::load(Some(scene))?;
            let leds = track.changes.first().map_or(0, |(_, drive)| drive.len());
            if leds != installation.led_count() {
                anyhow::bail!(
                    "the movie in {} drives {leds} LEDs, {} has {}: it was made for another scene",
                    dir.display(),
                    scene.display(),
                    installation.led_count()
                );
            }
            eprintln!(
                "warning: the movie in {} has no scene_digest in its report (it predates it): only its LED count is checked against {}",
                dir.display(),
                scene.display()
            );
        }
        (None, _) => eprintln!(
            "warning: no scene named: the movie's LED schedule is played without a check that it was made for the LEDs on {} (name the scene: hardware run SCENE --movie DIR)",
            port.unwrap_or("the dry run")
        ),
    }
    let mut link = open_link(port, timeout_ms)?;
    let projector_frames: Vec<String> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .filter(|e| e.path().is_dir())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|name| name.starts_with("projector"))
                .collect()
        })
        .unwrap_or_default();
    let frames_note = if projector_frames.is_empty() {
        eprintln!(
            "warning: {} holds no projector frames (a movie made with --no-images, or its projector folders moved): only the LEDs play",
            dir.display()
        );
        String::new()
    } else {
        format!(
            "; the projector frames are in {}/{} (play them from the same clock)",
            dir.display(),
            projector_frames.join(", ")
        )
    };
    say!(
        "playing {} frames at {} fps, {} LED changes{frames_note}",
        track.frames.len(),
        track.fps,
        track.changes.len(),
    );
    let frame = std::cell::Cell::new(track.frames.start);
    let playback = movie::play(
        &track,
        std::time::Instant::now(),
        &mut |k| {
            frame.set(k);
            Ok(())
        },
        &mut |drive| {
            let duties = hardware::duties(drive);
            match link.as_mut() {
                Some(link) => {
                    link.send(&duties)?;
                }
                None => say!(
                    "{:.3} s: {}",
                    frame.get() as f64 / track.fps,
                    protocol::hex(&protocol::encode_frame(1, &duties)?)
                ),
            }
            Ok(())
        },
    )?;
    say!(
        "{} changes on time, {} late, {} dropped",
        playback.on_time,
        playback.late.len(),
        playback.dropped.len()
    );
    for (frame, ms) in &playback.late {
        say!("  frame {frame}: applied {ms:.1} ms after its frame ended");
    }
    for (frame, why) in &playback.dropped {
        say!("  frame {frame}: dropped ({why})");
    }
    if !playback.dropped.is_empty() {
        anyhow::bail!(
            "{} of the movie's {} LED changes were not delivered (listed above): the coating did not follow its schedule",
            playback.dropped.len(),
            track.changes.len()
        );
    }
    Ok(())
}

/// The link to the LED array on `port`, opened now so that a port that cannot be opened is
/// named before any work; `None` for a dry run.
fn open_link(port: Option<&str>, timeout_ms: u64) -> Result<Option<link::LedLink>> {
    let Some(port) = port else {
        return Ok(None);
    };
    let mut config = link::LinkConfig::new(port);
    config.timeout = Duration::from_millis(timeout_ms);
    let mut link = link::LedLink::new(config);
    link.connect()?;
    Ok(Some(link))
}

/// Sends one frame on `link`, or prints it in hex without one (a dry run).
fn send_frame(values: &[f64], link: Option<&mut link::LedLink>) -> Result<()> {
    let duties = hardware::duties(values);
    let Some(link) = link else {
        say!("{}", protocol::hex(&protocol::encode_frame(1, &duties)?));
        return Ok(());
    };
    let sequence = link.send(&duties)?;
    say!(
        "frame {sequence} with {} LEDs acknowledged by {} ({} retries)",
        duties.len(),
        link.config().port,
        link.stats.retries
    );
    Ok(())
}
