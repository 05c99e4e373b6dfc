//! `interreflect view`: the checks a window needs before it opens (a display to open it
//! on, a screenshot path that can be written), then the viewer.

use anyhow::{Result, bail};
use std::path::Path;

use super::args::ViewArgs;
use interreflect::hardware::projector_output::WindowRequest;
use interreflect::reproduce;
use interreflect::scene::{self, Installation};
use interreflect::sim::design::StudyRequest;
use interreflect::sim::timeline::MovieTimeline;
use interreflect::simulate;
use interreflect::view::{ViewOptions, WalkStart};

/// Opens the viewer.
pub fn view(arguments: ViewArgs) -> Result<()> {
    let method = arguments.proposed.method(arguments.method);
    method.validate()?;
    let target = match &arguments.target {
        Some(path) => simulate::load_target(path)?,
        None => reproduce::embedded_target("camera")?,
    };
    let (mut file, origin) = scene::load_or_default(arguments.scene.as_deref())?;
    file.override_operator(arguments.operator);
    let installation = super::build_scene(&file, &origin)?;
    check_screenshots(&arguments)?;
    let windows = projector_windows(&file, &arguments.projector_window)?;
    if !arguments.overwrite {
        refuse_existing_screenshots(&arguments, &windows)?;
    }
    let movie = arguments
        .movie
        .as_deref()
        .map(|dir| movie_for(dir, &installation, arguments.movie_frame))
        .transpose()?;
    drop(installation);
    let live = match &arguments.live {
        Some(source) => {
            // A still is shown for ten seconds, then again.
            let duration = interreflect::movie::is_still(source)?.then_some(10.0);
            let frames = interreflect::movie::index_frames(
                source,
                arguments.live_fps,
                duration,
                file.viewer.resolution,
            )?;
            Some((frames, arguments.live_fps))
        }
        None => None,
    };
    let design_study = arguments
        .design_study
        .as_deref()
        .map(|text| {
            StudyRequest::parse(text, arguments.method)
                .and_then(|request| request.points(&file).map(|_| request))
                .map_err(|error| anyhow::anyhow!("--design-study: {error}"))
        })
        .transpose()?;
    check_display()?;
    open_viewer(ViewOptions {
        scene: file,
        origin,
        path: arguments.scene,
        target,
        method,
        camera: arguments.camera,
        hide_ui: arguments.hide_ui,
        frames: arguments.frames,
        screenshot: arguments.screenshot,
        projector_window: windows,
        projector_screenshot: arguments.projector_screenshot,
        port: arguments.port,
        operator: arguments.operator,
        movie,
        live,
        walk_start: arguments
            .walk_from
            .zip(arguments.walk_to)
            .map(|(from, to)| WalkStart {
                from: from.into(),
                to: to.into(),
            }),
        design_study,
    })
}

/// Refuses screenshot paths that cannot be written, that are one of the run's inputs, or
/// that are one file for both screenshots (or a projector screenshot without its window),
/// before the window opens.
fn check_screenshots(arguments: &ViewArgs) -> Result<()> {
    if arguments.projector_screenshot.is_some() && arguments.projector_window.is_empty() {
        bail!("--projector-screenshot needs --projector-window");
    }
    let inputs: Vec<&Path> = [
        arguments.scene.as_deref(),
        arguments.target.as_deref(),
        arguments.movie.as_deref(),
        arguments.live.as_deref(),
    ]
    .into_iter()
    .flatten()
    .collect();
    for (path, what) in [
        (&arguments.screenshot, "--screenshot"),
        (&arguments.projector_screenshot, "--projector-screenshot"),
    ] {
        if let Some(path) = path {
            check_screenshot_path(path)?;
            interreflect::output::refuse_input(path, &inputs, what)?;
        }
    }
    if let (Some(screenshot), Some(projector)) =
        (&arguments.screenshot, &arguments.projector_screenshot)
        && interreflect::output::resolve(screenshot) == interreflect::output::resolve(projector)
    {
        bail!(
            "--projector-screenshot {} is the --screenshot file too; give each its own file",
            projector.display()
        );
    }
    Ok(())
}

/// Refuses screenshot files already there (the main one, and each projector window's as
/// the viewer names it): a user's image of the same name would be lost.
fn refuse_existing_screenshots(arguments: &ViewArgs, windows: &[WindowRequest]) -> Result<()> {
    let mut files: Vec<(std::path::PathBuf, &str)> = Vec::new();
    if let Some(path) = &arguments.screenshot {
        files.push((path.clone(), "--screenshot"));
    }
    if let Some(path) = &arguments.projector_screenshot {
        match windows {
            [_, _, ..] => files.extend(windows.iter().filter_map(|w| {
                let name = w.projector.as_deref()?;
                Some((
                    interreflect::view::with_suffix(path, name),
                    "--projector-screenshot",
                ))
            })),
            _ => files.push((path.clone(), "--projector-screenshot")),
        }
    }
    for (path, what) in files {
        if path.symlink_metadata().is_ok() {
            bail!(
                "{what}: {} exists; pass --overwrite to replace it, or name another file",
                path.display()
            );
        }
    }
    Ok(())
}

/// The movie in `dir`, checked to be one of `installation`'s scene, to start at `frame`.
fn movie_for(
    dir: &Path,
    installation: &Installation,
    frame: Option<usize>,
) -> Result<(MovieTimeline, Option<usize>)> {
    let timeline = MovieTimeline::load(dir)?;
    if let Some(name) = &timeline.scene
        && *name != installation.name
    {
        bail!(
            "{}: the movie was made for the scene `{name}`, this is `{}`",
            dir.display(),
            installation.name
        );
    }
    if let Some(digest) = &timeline.scene_digest
        && *digest != installation.digest()
    {
        bail!(
            "{}: the movie was made for another version of the scene `{}` (its screens, projectors, viewer, coating, LEDs or occluders differ)",
            dir.display(),
            installation.name
        );
    }
    let leds = installation.led_count();
    if let Some((first, drive)) = timeline.track.changes.first()
        && drive.len() != leds
    {
        bail!(
            "{}: the movie drives {} LEDs (from frame {first}), the scene has {leds}: it was made for another scene",
            dir.display(),
            drive.len()
        );
    }
    let patches = installation.patches.len();
    if timeline.patches != patches {
        bail!(
            "{}: the movie has {} patches per frame, the scene {patches}: it was made for another scene",
            dir.display(),
            timeline.patches
        );
    }
    if let Some(frame) = frame
        && !timeline.frames().contains(&frame)
    {
        bail!(
            "--movie-frame {frame}: the movie has frames {}..{}",
            timeline.frames().start,
            timeline.frames().end
        );
    }
    Ok((timeline, frame))
}

/// Runs the viewer until it is closed (or its screenshot is taken).
pub fn open_viewer(options: ViewOptions) -> Result<()> {
    match interreflect::view::run(options) {
        bevy::app::AppExit::Error(code) => {
            bail!("the viewer stopped with an error (code {code})")
        }
        bevy::app::AppExit::Success => Ok(()),
    }
}

/// Refuses to open a window where there is no display to open it on, with the way out,
/// instead of letting the windowing library panic.
pub fn check_display() -> Result<()> {
    const HELP: &str = "the viewer needs an X11 display; without one, run it under a virtual \
        display (`xvfb-run -a interreflect view ...`) or use the headless commands \
        (`simulate`, `export`, `reproduce`, `bench`)";
    let display = std::env::var("DISPLAY").unwrap_or_default();
    if display.is_empty() {
        bail!("no display found (DISPLAY is not set): {HELP}");
    }
    // A local display `:N` or `:N.S` is a socket; a remote one (`host:N`) is not checked.
    if let Some(number) = display
        .strip_prefix(':')
        .and_then(|rest| rest.split('.').next())
        .filter(|n| !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()))
    {
        let socket = Path::new("/tmp/.X11-unix").join(format!("X{number}"));
        if !socket.exists() {
            bail!(
                "no display found: DISPLAY is {display}, but no X server listens at {}: {HELP}",
                socket.display()
            );
        }
    }
    Ok(())
}

/// Refuses a screenshot path that cannot be written, before the window opens.
fn check_screenshot_path(path: &Path) -> Result<()> {
    if path.is_dir() {
        bail!(
            "--screenshot {} is a directory; give a file name such as {}",
            path.display(),
            path.join("screenshot.png").display()
        );
    }
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    if !matches!(extension.as_deref(), Some("png" | "jpg" | "jpeg" | "bmp")) {
        bail!(
            "--screenshot {}: the file must end in .png, .jpg, .jpeg or .bmp (the format is taken from it)",
            path.display()
        );
    }
    interreflect::output::check_writable(path, "--screenshot")
}

/// The projector windows asked for, each naming its projector: an unnamed one is the
/// scene's first; a name the scene does not have, or a projector asked for twice, is
/// refused with the names there are.
pub fn projector_windows(
    file: &interreflect::scene::SceneFile,
    requests: &[WindowRequest],
) -> Result<Vec<WindowRequest>> {
    let names: Vec<&str> = file.projectors.iter().map(|p| p.name.as_str()).collect();
    let mut windows: Vec<WindowRequest> = Vec::new();
    for request in requests {
        let name = match &request.projector {
            Some(name) if names.contains(&name.as_str()) => name.clone(),
            Some(name) => bail!(
                "--projector-window {name}=...: the scene has no projector `{name}`; it has {}",
                names.join(", ")
            ),
            None => match names.first() {
                Some(first) => first.to_string(),
                None => bail!("--projector-window: the scene has no projector"),
            },
        };
        if windows
            .iter()
            .any(|w| w.projector.as_deref() == Some(name.as_str()))
        {
            bail!("--projector-window: projector `{name}` is asked for twice");
        }
        windows.push(WindowRequest {
            projector: Some(name),
            placement: request.placement,
        });
    }
    Ok(windows)
}
