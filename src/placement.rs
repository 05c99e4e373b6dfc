//! `interreflect place-leds`: the LED positions behind a scene's screens that give the
//! lowest mean MSE over a set of training images, against the even honeycomb of the same
//! count, on those images and on images the search never saw.
//!
//! For each count: the scene's arrays (or the one behind `--surface`) get the even
//! honeycomb of that many LEDs, the search of
//! [`placement`](crate::model::optimisation::placement) moves them, and both layouts are
//! scored by the method on the training and the validation images. Writes `scene.ron` (the
//! scene with the placed LEDs as an explicit layout; with a range of counts, the largest,
//! and `scene_<K>.ron` for each), `report.json`, and `mse_against_count.png` for a range.

use anyhow::{Context, Result, anyhow, bail};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use crate::model::RgbField;
use crate::model::devices::LedSpread;
use crate::model::optimisation::placement::{
    self, Placement, PlacementOptions, PlacementProblem, PlacementRound,
};
use crate::model::optimisation::{Method, MethodKind};
use crate::model::progress::Progress;
use crate::output::OutputDir;
use crate::pipeline::SceneTransport;
use crate::scene::{LedLayoutDef, LedSpreadDef, SceneFile};
use crate::simulate::{Simulator, TargetImage, images_at, load_target, stem};
use crate::study::outputs::{finite_peak, legend, marked_line, mse_chart};

/// What to place and how.
#[derive(Clone, Debug)]
pub struct PlaceOptions {
    /// LEDs per array, one run per count.
    pub counts: Vec<u32>,
    /// Only the arrays behind this surface move (all when `None`).
    pub surface: Option<String>,
    /// The method minimised (`proposed` or `joint`).
    pub method: MethodKind,
    /// Also choose each placed array's spread (Gaussian arrays).
    pub spread: bool,
    /// The search's settings.
    pub search: PlacementOptions,
}

/// One count's result.
#[derive(Clone, Debug, Serialize)]
pub struct CountReport {
    /// LEDs per placed array.
    pub count: u32,
    /// The honeycomb's mean MSE on the training images.
    pub honeycomb_training_mse: f64,
    /// The placed layout's.
    pub placed_training_mse: f64,
    /// `placed / honeycomb` on the training images.
    pub training_ratio: f64,
    /// The honeycomb's mean MSE on the validation images.
    pub honeycomb_validation_mse: Option<f64>,
    /// The placed layout's.
    pub placed_validation_mse: Option<f64>,
    /// `placed / honeycomb` on the validation images.
    pub validation_ratio: Option<f64>,
    /// Per training image: (name, honeycomb, placed).
    pub training: Vec<(String, f64, f64)>,
    /// Per validation image: (name, honeycomb, placed).
    pub validation: Vec<(String, f64, f64)>,
    /// Each placed array's Gaussian spread afterwards, metres (the scene's unless
    /// `--spread`).
    pub sigma: Vec<Option<f64>>,
    /// Rounds of the search: (candidate MSE, kept, trust radius in metres).
    pub rounds: Vec<(f64, bool, f64)>,
    /// Seconds the search took.
    pub seconds: f64,
}

/// Everything `report.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct PlaceReport {
    /// The scene's name.
    pub scene: String,
    /// The method minimised.
    pub method: String,
    /// How the search works.
    pub search: &'static str,
    /// The arrays placed (scene entries).
    pub arrays: Vec<usize>,
    /// One entry per count.
    pub counts: Vec<CountReport>,
}

const SEARCH: &str = "trust-region gradient descent on a per-round surrogate: each training image's MSE modelled to second order in the reflectance at the method's solution (adjoint gradient, Gauss-Newton curvature), displayed by a weighted LED fit; the fit's gradient in the LED positions by the envelope theorem with central differences of each LED's spread; a round's layout kept only if the method's true mean MSE falls";

/// The image files of `source` (a folder or one image).
fn images(source: &Path) -> Result<Vec<TargetImage>> {
    images_at(source)?.iter().map(|f| load_target(f)).collect()
}

/// The scene with `count` LEDs spread evenly behind each placed array.
fn with_even(scene: &SceneFile, arrays: &[usize], count: u32) -> SceneFile {
    let mut scene = scene.clone();
    for &a in arrays {
        scene.leds[a].layout = LedLayoutDef::Even { count };
    }
    scene
}

/// Runs the placement for every count; writes into `out` (checked and locked first).
pub fn run(
    scene: &SceneFile,
    origin: &str,
    training: &Path,
    validation: Option<&Path>,
    options: &PlaceOptions,
    out: &Path,
) -> Result<PlaceReport> {
    let arrays = checked_arrays(scene, origin, options)?;
    // The paths first: refused, they cost no image decoded.
    OutputDir::refuse_output_dir(training, out, "--targets")?;
    if let Some(validation) = validation {
        OutputDir::refuse_output_dir(validation, out, "--validate")?;
        let same = match (validation.canonicalize(), training.canonicalize()) {
            (Ok(v), Ok(t)) => v == t,
            _ => false,
        };
        if same {
            bail!(
                "--validate {} is --targets too: validation images are images the placement never sees",
                validation.display()
            );
        }
    }
    // Outputs beside a target given as a file would be read as targets by a run on its
    // folder (the plot of MSE against the count was).
    for (source, what) in
        std::iter::once((training, "--targets")).chain(validation.map(|v| (v, "--validate")))
    {
        if !source.is_file() {
            continue;
        }
        // The folder it is named in, and the one it lies in behind a link.
        let named = source.parent().map(Path::to_path_buf);
        let lies = source
            .canonicalize()
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf));
        for folder in [named, lies].into_iter().flatten() {
            let folder = if folder.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                folder
            };
            OutputDir::refuse_output_dir(
                &folder,
                out,
                &format!("the folder of {what} {}:", source.display()),
            )?;
        }
    }
    let images = (
        images(training).context("--targets")?,
        validation
            .map(images)
            .transpose()
            .context("--validate")?
            .unwrap_or_default(),
    );
    // An image in both sets (by path or by its pixels) is not one the placement never saw.
    for unseen in &images.1 {
        if let Some(seen) = images.0.iter().find(|seen| {
            let same_file = match (
                Path::new(&seen.name).canonicalize(),
                Path::new(&unseen.name).canonicalize(),
            ) {
                (Ok(a), Ok(b)) => a == b,
                _ => false,
            };
            same_file || seen.pixels == unseen.pixels
        }) {
            bail!(
                "--validate's {} is --targets' {}: validation images are images the placement never sees",
                unseen.name,
                seen.name
            );
        }
    }
    let mut folders = vec![training];
    folders.extend(validation);
    let dir = output_dir(out, origin, options, &images, &folders)?;

    let bar = ProgressBar::new((options.counts.len() * options.search.rounds) as u64).with_style(
        ProgressStyle::with_template("{msg:44} {bar:30} {pos}/{len} {elapsed}").expect("template"),
    );
    // Rounds of a dense array take minutes: the time shows the run is alive between them.
    bar.enable_steady_tick(std::time::Duration::from_millis(250));
    let lines = crate::progress_lines::BarLines::new(&bar);
    bar.set_message("form factors");
    let first = with_even(scene, &arrays, options.counts[0]).build(origin)?;
    let form_factors = Arc::new(first.form_factors(&Progress::new())?);
    let mut previous: Option<Simulator> = None;
    let mut report = PlaceReport {
        scene: scene.name.clone(),
        method: options.method.name().to_string(),
        search: SEARCH,
        arrays: arrays.clone(),
        counts: Vec::new(),
    };
    let mut placed_scenes = Vec::new();
    for &count in &options.counts {
        let installation = with_even(scene, &arrays, count).build(origin)?;
        let transport = SceneTransport::reusing(
            installation,
            form_factors.clone(),
            previous.as_ref().map(|p| &p.transport),
        );
        // The old simulator goes once the new one has copied what it reuses.
        let simulator = Simulator::reusing(transport, previous.take().as_ref());
        simulator.check_white_scale()?;
        let (entry, placement) = place_count(&simulator, count, &arrays, &images, options, &bar)?;
        report.counts.push(entry);
        placed_scenes.push((count, placed_scene(scene, &arrays, &placement)));
        previous = Some(simulator);
    }
    bar.finish_and_clear();
    drop(lines);
    write_outputs(dir, &report, &placed_scenes)?;
    Ok(report)
}

/// The scene entries to place, after refusing what cannot be placed: a method that does not
/// use the LEDs, a scene without LEDs, or a count whose honeycomb fails validation.
fn checked_arrays(scene: &SceneFile, origin: &str, options: &PlaceOptions) -> Result<Vec<usize>> {
    if !matches!(options.method, MethodKind::Proposed | MethodKind::Joint) {
        bail!(
            "--method: place-leds minimises `proposed` or `joint` (the methods that use the LEDs)"
        );
    }
    if scene.leds.is_empty() {
        bail!("{origin}: leds: the scene has no LED array to place");
    }
    let arrays = placed_arrays(scene, options.surface.as_deref())?;
    if options.spread
        && !arrays
            .iter()
            .any(|&a| matches!(scene.leds[a].spread, LedSpreadDef::Gaussian { .. }))
    {
        bail!(
            "--spread chooses a Gaussian spread's sigma, and the placed arrays ({}) have point-source spreads: leave --spread out, or give them `spread: Gaussian(sigma: ..)`",
            arrays
                .iter()
                .map(|&a| format!("leds[{a}]"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    // Every count's scene is validated before any work, the largest first (it is the one
    // that does not fit).
    for &count in options.counts.iter().rev() {
        let material = with_even(scene, &arrays, count)
            .build(origin)
            .with_context(|| format!("--count {count}"))?
            .material;
        // A coating that does not darken makes every layout the same.
        if material.sensitivity == 0.0 || material.r_min == material.r_max {
            bail!(
                "{origin}: material: the coating's reflectance cannot change (sensitivity {}, r_min {:?}, r_max {:?}), so no LED layout changes anything; place LEDs on a scene whose coating darkens",
                crate::input::shown(material.sensitivity),
                material.r_min,
                material.r_max
            );
        }
    }
    Ok(arrays)
}

/// The output directory, checked and locked, with the files a run of `options` writes.
fn output_dir(
    out: &Path,
    origin: &str,
    options: &PlaceOptions,
    (training, validation): &(Vec<TargetImage>, Vec<TargetImage>),
    image_sources: &[&Path],
) -> Result<OutputDir> {
    let mut planned: Vec<String> = vec!["scene.ron".into()];
    if options.counts.len() > 1 {
        planned.extend(options.counts.iter().map(|k| format!("scene_{k}.ron")));
        planned.push("mse_against_count.png".into());
    }
    planned.push("report.json".into());
    let mut inputs: Vec<PathBuf> = training
        .iter()
        .chain(validation)
        .map(|i| PathBuf::from(&i.name))
        .collect();
    inputs.push(PathBuf::from(origin));
    inputs.extend(image_sources.iter().map(|p| p.to_path_buf()));
    let input_refs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    OutputDir::create("place-leds", out, &planned, &input_refs)
}

/// Searches one count's layout from `simulator`'s honeycomb, and scores both layouts on
/// the training and the validation images.
fn place_count(
    simulator: &Simulator,
    count: u32,
    arrays: &[usize],
    (training_images, validation_images): &(Vec<TargetImage>, Vec<TargetImage>),
    options: &PlaceOptions,
    bar: &ProgressBar,
) -> Result<(CountReport, Placement)> {
    let method = Method::defaults(options.method);
    let targets = |images: &[TargetImage]| -> Vec<RgbField> {
        images
            .iter()
            .map(|image| simulator.map_target(image).1)
            .collect()
    };
    let (train, validate) = (targets(training_images), targets(validation_images));
    let installation = &simulator.transport.installation;
    let movable: Vec<bool> = (0..installation.led_arrays.len())
        .map(|a| arrays.contains(&a))
        .collect();
    let started = Instant::now();
    bar.set_message(format!("{count} LEDs per array: searching"));
    let placement: Placement = placement::place(
        &problem_for(simulator, (&movable, options.spread), method, &train),
        &installation.led_arrays,
        &options.search,
        &Progress::new(),
        |round: &PlacementRound, _| {
            if round.accepted {
                bar.set_message(format!(
                    "{count} LEDs per array: mean MSE {:.3}",
                    round.candidate_mse
                ));
            }
            bar.inc(1);
        },
    )?;
    let seconds = started.elapsed().as_secs_f64();
    let honeycomb_weights = &simulator.transport.led_weights;
    let placed_weights = placement::weights_of(&installation.patches, &placement.arrays);
    let score = |targets: &[RgbField], weights| -> Result<Vec<f64>> {
        let problem = problem_for(simulator, (&movable, options.spread), method, targets);
        Ok(
            placement::evaluate_layout(&problem, weights, &Progress::new())?
                .1
                .iter()
                .map(|s| s.mse)
                .collect(),
        )
    };
    let scores = Scores {
        honeycomb_train: score(&train, honeycomb_weights)?,
        honeycomb_validate: score(&validate, honeycomb_weights)?,
        placed_validate: score(&validate, &placed_weights)?,
    };
    let entry = count_report(
        count,
        &placement,
        arrays,
        (training_images, validation_images),
        &scores,
        seconds,
    );
    Ok((entry, placement))
}

/// Writes the placed scenes (the last count's as `scene.ron`; with several counts each as
/// `scene_<K>.ron`, and the curve), then the report, and commits them.
fn write_outputs(
    dir: OutputDir,
    report: &PlaceReport,
    placed_scenes: &[(u32, SceneFile)],
) -> Result<()> {
    let (_, last) = placed_scenes.last().expect("at least one count");
    dir.write("scene.ron", |path| Ok(crate::scene::save(last, path)?))?;
    if placed_scenes.len() > 1 {
        for (count, placed) in placed_scenes {
            dir.write(&format!("scene_{count}.ron"), |path| {
                Ok(crate::scene::save(placed, path)?)
            })?;
        }
        dir.write("mse_against_count.png", |path| plot(path, report))?;
    }
    dir.write("report.json", |path| {
        Ok(std::fs::write(path, serde_json::to_string_pretty(report)?)?)
    })?;
    dir.commit()?;
    Ok(())
}

/// The scene entries whose arrays are placed: all, or those behind `surface`.
fn placed_arrays(scene: &SceneFile, surface: Option<&str>) -> Result<Vec<usize>> {
    let Some(surface) = surface else {
        return Ok((0..scene.leds.len()).collect());
    };
    let named: Vec<usize> = (0..scene.leds.len())
        .filter(|&a| scene.leds[a].surface == surface)
        .collect();
    if named.is_empty() {
        let known: Vec<&str> = scene.leds.iter().map(|l| l.surface.as_str()).collect();
        bail!(
            "--surface: no LED array sits behind `{surface}`; the scene's arrays are behind: {}",
            known.join(", ")
        );
    }
    Ok(named)
}

/// Per image, the MSE of the layouts that the search itself did not measure.
struct Scores {
    honeycomb_train: Vec<f64>,
    honeycomb_validate: Vec<f64>,
    placed_validate: Vec<f64>,
}

/// One count's entry of the report.
fn count_report(
    count: u32,
    placement: &Placement,
    arrays: &[usize],
    (training, validation): (&[TargetImage], &[TargetImage]),
    scores: &Scores,
    seconds: f64,
) -> CountReport {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let pair = |images: &[TargetImage], a: &[f64], b: &[f64]| -> Vec<(String, f64, f64)> {
        images
            .iter()
            .zip(a.iter().zip(b))
            .map(|(i, (a, b))| (stem(Path::new(&i.name)), *a, *b))
            .collect()
    };
    let validated = !validation.is_empty();
    let (honeycomb_validation, placed_validation) = (
        mean(&scores.honeycomb_validate),
        mean(&scores.placed_validate),
    );
    CountReport {
        count,
        honeycomb_training_mse: mean(&scores.honeycomb_train),
        placed_training_mse: placement.mse,
        training_ratio: placement.mse / mean(&scores.honeycomb_train),
        honeycomb_validation_mse: validated.then_some(honeycomb_validation),
        placed_validation_mse: validated.then_some(placed_validation),
        validation_ratio: validated.then(|| placed_validation / honeycomb_validation),
        training: pair(training, &scores.honeycomb_train, &placement.per_target),
        validation: pair(
            validation,
            &scores.honeycomb_validate,
            &scores.placed_validate,
        ),
        sigma: arrays
            .iter()
            .map(|&a| match placement.arrays[a].spread {
                LedSpread::Gaussian { sigma } => Some(sigma),
                LedSpread::PointSource { .. } => None,
            })
            .collect(),
        rounds: placement
            .rounds
            .iter()
            .map(|r| (r.candidate_mse, r.accepted, r.trust))
            .collect(),
        seconds,
    }
}

/// `scene` with the placed arrays' LEDs as explicit layouts (and their chosen spreads).
fn placed_scene(scene: &SceneFile, arrays: &[usize], placement: &Placement) -> SceneFile {
    let mut placed = scene.clone();
    for &a in arrays {
        placed.leds[a].layout = LedLayoutDef::Explicit {
            positions: placement.arrays[a]
                .leds
                .iter()
                .map(|l| l.coordinates)
                .collect(),
        };
        if let LedSpread::Gaussian { sigma } = placement.arrays[a].spread {
            placed.leds[a].spread = LedSpreadDef::Gaussian { sigma };
        }
    }
    placed
}

/// The placement problem of `simulator`'s scene for `targets`: the arrays `movable` may
/// move, and with `spread` their spreads change too.
pub fn problem_for<'a>(
    simulator: &'a Simulator,
    (movable, spread): (&'a [bool], bool),
    method: Method,
    targets: &'a [RgbField],
) -> PlacementProblem<'a> {
    let installation = &simulator.transport.installation;
    PlacementProblem {
        patches: &installation.patches,
        transport: simulator.transport.form_factors.as_ref(),
        blend: &simulator.transport.blend,
        material: &installation.material,
        targets,
        white: simulator.white,
        solver: installation.solver,
        method,
        movable,
        spread,
    }
}

/// Mean MSE against the LED count: honeycomb and placed, training and validation.
fn plot(path: &Path, report: &PlaceReport) -> Result<()> {
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, crate::reproduce::FONT);
    let counts: Vec<f64> = report.counts.iter().map(|c| f64::from(c.count)).collect();
    let (x0, x1) = (counts[0], *counts.last().expect("counts"));
    type Figure = fn(&CountReport) -> Option<f64>;
    let series: [(&str, RGBColor, Figure); 4] = [
        ("honeycomb, training", RGBColor(60, 60, 60), |c| {
            Some(c.honeycomb_training_mse)
        }),
        ("placed, training", RGBColor(200, 40, 40), |c| {
            Some(c.placed_training_mse)
        }),
        ("honeycomb, unseen images", RGBColor(120, 120, 120), |c| {
            c.honeycomb_validation_mse
        }),
        ("placed, unseen images", RGBColor(40, 90, 200), |c| {
            c.placed_validation_mse
        }),
    ];
    let peak = finite_peak(
        report
            .counts
            .iter()
            .flat_map(|c| series.iter().filter_map(move |(_, _, f)| f(c))),
        1e-9,
    );
    let root = BitMapBackend::new(path, (900, 520)).into_drawing_area();
    let caption = format!(
        "{}: mean {} MSE against LEDs per array",
        report.scene, report.method
    );
    let mut chart = mse_chart(&root, &caption, x0 - 1.0..x1 + 1.0, peak)?;
    chart
        .configure_mesh()
        .x_desc("LEDs per array")
        .y_desc("mean MSE (0-255 scale)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (label, colour, figure) in series {
        let points: Vec<(f64, f64)> = report
            .counts
            .iter()
            .filter_map(|c| figure(c).map(|v| (f64::from(c.count), v)))
            .collect();
        if points.is_empty() {
            continue;
        }
        marked_line(&mut chart, label, colour, &points)?;
    }
    legend(&mut chart)?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}
