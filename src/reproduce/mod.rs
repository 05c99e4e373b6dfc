//! `interreflect reproduce`: the paper's simulation study (Sec. 4) — corner, cylinder and
//! dome at 84 x 60 patches, six natural images, three methods — plus the corner with a
//! future 30:1 photochromic coating. Prints a table in the shape of the paper's Table 1
//! beside its figures, writes a montage per screen in the manner of its Fig. 6, a plot of
//! MSE per iteration per screen (its Fig. 8) and a JSON with every number.

pub mod rooms;

use anyhow::{Context, Result};
use image::{RgbImage, imageops};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;
use serde::Serialize;
use std::path::Path;

use crate::model::optimisation::{JointOptions, Method, MethodKind, Objective};
use crate::model::progress::Progress;
use crate::output::OutputDir;
use crate::pipeline::SceneTransport;
use crate::scene;
use crate::simulate::images::to_rgb_image;
use crate::simulate::{self, Simulation, Simulator, TargetImage, TargetSampling};

/// The study's screens: name, scene text, and the paper's averaged MSE (direct,
/// projection only, proposed) where it reports one.
pub const SCREENS: [(&str, &str, Option<[f64; 3]>); 4] = [
    (
        "corner",
        include_str!("../../scenes/corner.ron"),
        Some([1272.6, 105.9, 53.2]),
    ),
    (
        "cylinder",
        include_str!("../../scenes/cylinder.ron"),
        Some([209.6, 21.0, 13.4]),
    ),
    (
        "dome",
        include_str!("../../scenes/dome.ron"),
        Some([270.5, 38.8, 18.8]),
    ),
    (
        "corner-30to1",
        include_str!("../../scenes/corner-30to1.ron"),
        None,
    ),
];

/// The six target images (assets/targets, licences in LICENSES.md beside them).
pub const IMAGES: [(&str, &[u8]); 6] = [
    (
        "astronaut",
        include_bytes!("../../assets/targets/astronaut.png"),
    ),
    ("camera", include_bytes!("../../assets/targets/camera.png")),
    (
        "chelsea",
        include_bytes!("../../assets/targets/chelsea.png"),
    ),
    ("coffee", include_bytes!("../../assets/targets/coffee.png")),
    ("rocket", include_bytes!("../../assets/targets/rocket.jpg")),
    ("ihc", include_bytes!("../../assets/targets/ihc.png")),
];

const METHODS: [MethodKind; 3] = [
    MethodKind::Direct,
    MethodKind::Projection,
    MethodKind::Proposed,
];

pub(crate) static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// One run's numbers.
#[derive(Clone, Debug, Serialize)]
pub struct RunRecord {
    /// Screen.
    pub screen: String,
    /// Image.
    pub image: String,
    /// Method.
    pub method: String,
    /// Per-patch MSE (0–255).
    pub mse: f64,
    /// SSIM of the patch solution's image against the patch-level target's.
    pub ssim: f64,
    /// MSE of the delivered perceived image against the original target (viewer pixels).
    pub image_mse: f64,
    /// SSIM of the same two images.
    pub image_ssim: f64,
    /// Per-patch MSE of the light the projector image delivers.
    pub delivered_mse: f64,
    /// Iterations.
    pub iterations: usize,
    /// MSE per iteration.
    pub mse_history: Vec<f64>,
    /// Milliseconds for the whole method.
    pub total_ms: f64,
    /// Milliseconds per iteration.
    pub per_iteration_ms: Vec<f64>,
}

impl RunRecord {
    fn of(screen: &str, image: &str, simulation: &Simulation) -> Self {
        let s = &simulation.solution;
        Self {
            screen: screen.to_string(),
            image: image.to_string(),
            method: s.method.name().to_string(),
            mse: s.mse,
            ssim: simulation.ssim,
            image_mse: simulation.image_mse,
            image_ssim: simulation.image_ssim,
            delivered_mse: simulation.delivered_mse,
            iterations: s.iterations,
            mse_history: s.mse_history.clone(),
            total_ms: s.timings_ms.total,
            per_iteration_ms: s.timings_ms.per_iteration.clone(),
        }
    }
}

/// One row of the summary table.
#[derive(Clone, Debug, Serialize)]
pub struct ScreenSummary {
    /// Screen.
    pub screen: String,
    /// Averaged MSE per method (direct, projection, proposed).
    pub mse: [f64; 3],
    /// Averaged SSIM per method.
    pub ssim: [f64; 3],
    /// Averaged image-level MSE per method (delivered light against the original target).
    pub image_mse: [f64; 3],
    /// Averaged image-level SSIM per method.
    pub image_ssim: [f64; 3],
    /// Averaged per-patch MSE of the delivered light per method.
    pub delivered_mse: [f64; 3],
    /// `mse[2] / mse[1]`.
    pub ratio: f64,
    /// With `--with-joint`: averaged MSE of the `joint` method.
    pub joint_mse: Option<f64>,
    /// The paper's averaged MSE, where it has them.
    pub paper_mse: Option<[f64; 3]>,
    /// Median milliseconds per `proposed` iteration (after the first).
    pub proposed_iteration_ms: f64,
}

/// Everything the study produced.
#[derive(Clone, Debug, Serialize)]
pub struct Study {
    /// Every run.
    pub runs: Vec<RunRecord>,
    /// Per-screen averages.
    pub summary: Vec<ScreenSummary>,
}

/// One of the six embedded target images by name.
pub fn embedded_target(name: &str) -> Result<TargetImage> {
    let (_, bytes) = IMAGES
        .iter()
        .find(|(n, _)| *n == name)
        .with_context(|| format!("no embedded target called {name}"))?;
    decode(name, bytes)
}

fn decode(name: &str, bytes: &[u8]) -> Result<TargetImage> {
    let image = image::load_from_memory(bytes).with_context(|| format!("embedded image {name}"))?;
    Ok(TargetImage {
        name: name.to_string(),
        pixels: image.to_rgb32f(),
    })
}

/// The files the study writes.
pub fn planned_files() -> Vec<String> {
    let mut files: Vec<String> = SCREENS
        .iter()
        .flat_map(|(screen, ..)| [format!("fig6_{screen}.png"), format!("fig8_{screen}.png")])
        .collect();
    files.push("reproduce.json".into());
    files
}

/// Runs the study, writing pictures and `reproduce.json` into `out` (checked and locked
/// before anything runs).
pub fn run(out: &Path, with_joint: bool) -> Result<Study> {
    let out = OutputDir::create("reproduce", out, &planned_files(), &[])?;
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    let images = IMAGES
        .iter()
        .map(|(name, bytes)| decode(name, bytes))
        .collect::<Result<Vec<_>>>()?;
    let per_image = METHODS.len() + usize::from(with_joint);
    let total = (SCREENS.len() * IMAGES.len() * per_image) as u64;
    let bar = ProgressBar::new(total).with_style(
        ProgressStyle::with_template("{msg:28} {bar:40} {pos}/{len} {elapsed}").expect("template"),
    );
    // A screen's form factors and each run take seconds to minutes without a step between.
    bar.enable_steady_tick(std::time::Duration::from_millis(250));
    let lines = crate::progress_lines::BarLines::new(&bar);
    let mut runs = Vec::new();
    let mut summary = Vec::new();
    for (screen, text, paper) in SCREENS {
        bar.set_message(format!("{screen}: form factors"));
        let installation = scene::parse(text, screen)?.build(screen)?;
        // The paper's protocol: the target sampled at the patch centres.
        let simulator = Simulator::new(SceneTransport::new(installation, &Progress::new())?)
            .with_sampling(TargetSampling::Point);
        let mut simulations: Vec<Vec<Simulation>> = Vec::new();
        let mut joint_mse = Vec::new();
        for image in &images {
            let mut per_method = Vec::new();
            for kind in METHODS {
                bar.set_message(format!("{screen}: {} {kind}", image.name));
                let simulation =
                    simulator.simulate(image, &Method::defaults(kind), &Progress::new())?;
                runs.push(RunRecord::of(screen, &image.name, &simulation));
                per_method.push(simulation);
                bar.inc(1);
            }
            if with_joint {
                bar.set_message(format!("{screen}: {} joint", image.name));
                // The paper's study measures the per-patch error: `joint` minimises it here.
                let joint = Method::Joint(JointOptions {
                    objective: Objective::Patches,
                    ..JointOptions::default()
                });
                let simulation = simulator.simulate(image, &joint, &Progress::new())?;
                joint_mse.push(simulation.solution.mse);
                runs.push(RunRecord::of(screen, &image.name, &simulation));
                bar.inc(1);
            }
            simulations.push(per_method);
        }
        summary.push(summarise(screen, paper, &simulations, &joint_mse));
        out.write(&format!("fig6_{screen}.png"), |path| {
            write_montage(path, &simulator, &images, &simulations, &METHODS)
        })?;
        out.write(&format!("fig8_{screen}.png"), |path| {
            write_history_plot(path, screen, &images, &simulations)
        })?;
    }
    bar.finish_and_clear();
    drop(lines);
    let study = Study { runs, summary };
    out.write("reproduce.json", |path| {
        Ok(std::fs::write(path, serde_json::to_string_pretty(&study)?)?)
    })?;
    out.commit()?;
    Ok(study)
}

/// One screen's row of the table: averages over the images per method.
fn summarise(
    screen: &str,
    paper: Option<[f64; 3]>,
    simulations: &[Vec<Simulation>],
    joint_mse: &[f64],
) -> ScreenSummary {
    let average = |f: &dyn Fn(&Simulation) -> f64, m: usize| {
        simulations.iter().map(|row| f(&row[m])).sum::<f64>() / simulations.len() as f64
    };
    let mse: [f64; 3] = std::array::from_fn(|m| average(&|s| s.solution.mse, m));
    let ssim: [f64; 3] = std::array::from_fn(|m| average(&|s| s.ssim, m));
    let image_mse: [f64; 3] = std::array::from_fn(|m| average(&|s| s.image_mse, m));
    let image_ssim: [f64; 3] = std::array::from_fn(|m| average(&|s| s.image_ssim, m));
    let delivered_mse: [f64; 3] = std::array::from_fn(|m| average(&|s| s.delivered_mse, m));
    let mut iteration_ms: Vec<f64> = simulations
        .iter()
        .flat_map(|row| {
            row[2]
                .solution
                .timings_ms
                .per_iteration
                .iter()
                .skip(1)
                .copied()
        })
        .collect();
    iteration_ms.sort_by(f64::total_cmp);
    ScreenSummary {
        screen: screen.to_string(),
        mse,
        ssim,
        image_mse,
        image_ssim,
        delivered_mse,
        ratio: mse[2] / mse[1],
        joint_mse: (!joint_mse.is_empty())
            .then(|| joint_mse.iter().sum::<f64>() / joint_mse.len() as f64),
        paper_mse: paper,
        proposed_iteration_ms: iteration_ms
            .get(iteration_ms.len() / 2)
            .copied()
            .unwrap_or(0.0),
    }
}

/// The summary in the shape of the paper's Table 1, with its figures beside ours.
pub fn table(study: &Study) -> String {
    let mut text = String::new();
    use std::fmt::Write;
    let _ = writeln!(
        text,
        "{:<14} {:>10} {:>10} {:>10} {:>7} | {:>6} {:>6} {:>6} | paper: {:>7} {:>7} {:>7} {:>6}",
        "screen",
        "direct",
        "proj.only",
        "proposed",
        "ratio",
        "SSIM d",
        "SSIM p",
        "SSIM x",
        "direct",
        "proj.",
        "prop.",
        "ratio"
    );
    for s in &study.summary {
        let paper = match s.paper_mse {
            Some(p) => format!(
                "{:>7.1} {:>7.1} {:>7.1} {:>6.2}",
                p[0],
                p[1],
                p[2],
                p[2] / p[1]
            ),
            None => format!("{:>7} {:>7} {:>7} {:>6}", "-", "-", "-", "-"),
        };
        let _ = writeln!(
            text,
            "{:<14} {:>10.1} {:>10.1} {:>10.1} {:>7.2} | {:>6.3} {:>6.3} {:>6.3} |        {paper}",
            s.screen, s.mse[0], s.mse[1], s.mse[2], s.ratio, s.ssim[0], s.ssim[1], s.ssim[2]
        );
    }
    let _ = writeln!(
        text,
        "(averaged per-patch MSE on the 0-255 scale over six images; SSIM averaged likewise)"
    );
    let _ = writeln!(
        text,
        "\nWhat the projector images deliver, at the viewer's resolution:\n{:<14} {:>27} | {:>20} | {:>27}",
        "screen", "image MSE d / p / x", "image SSIM d/p/x", "delivered patch MSE d/p/x"
    );
    for s in &study.summary {
        let _ = writeln!(
            text,
            "{:<14} {:>8.1} {:>8.1} {:>8.1} | {:>6.3} {:>6.3} {:>6.3} | {:>8.1} {:>8.1} {:>8.1}",
            s.screen,
            s.image_mse[0],
            s.image_mse[1],
            s.image_mse[2],
            s.image_ssim[0],
            s.image_ssim[1],
            s.image_ssim[2],
            s.delivered_mse[0],
            s.delivered_mse[1],
            s.delivered_mse[2]
        );
    }
    for s in &study.summary {
        if let Some(joint) = s.joint_mse {
            let _ = writeln!(
                text,
                "{}: joint (ours) {:.1}, joint / projection only {:.2}",
                s.screen,
                joint,
                joint / s.mse[1]
            );
        }
    }
    for s in &study.summary {
        let _ = writeln!(
            text,
            "{}: median {:.0} ms per proposed iteration",
            s.screen, s.proposed_iteration_ms
        );
    }
    text
}

/// Fig. 6 style: a row per image; columns target, each method's perceived image, and
/// their difference maps.
fn write_montage(
    path: &Path,
    simulator: &Simulator,
    images: &[TargetImage],
    simulations: &[Vec<Simulation>],
    methods: &[MethodKind],
) -> Result<()> {
    let (vw, vh) = simulator.viewer().resolution;
    let cell_h = 180u32;
    let cell_w = (f64::from(cell_h) * f64::from(vw) / f64::from(vh)).round() as u32;
    let (header, gap) = (28u32, 4u32);
    let mut columns: Vec<String> = vec!["target".into()];
    columns.extend(methods.iter().map(|m| m.name().to_string()));
    columns.extend(methods.iter().map(|m| format!("diff {}", m.name())));
    let width = columns.len() as u32 * (cell_w + gap) + gap;
    let height = header + images.len() as u32 * (cell_h + gap) + gap;
    let mut canvas = RgbImage::from_pixel(width, height, image::Rgb([255, 255, 255]));
    for (row, per_method) in simulations.iter().enumerate() {
        let mut cells = vec![to_rgb_image(&per_method[0].seen_target, vw, vh)];
        cells.extend(
            per_method
                .iter()
                .map(|s| to_rgb_image(&s.perceived, vw, vh)),
        );
        cells.extend(per_method.iter().map(|s| {
            to_rgb_image(
                &simulate::difference_image(&s.perceived, &s.seen_target),
                vw,
                vh,
            )
        }));
        for (column, cell) in cells.iter().enumerate() {
            let resized = imageops::resize(cell, cell_w, cell_h, imageops::FilterType::Triangle);
            let x = gap + column as u32 * (cell_w + gap);
            let y = header + gap + row as u32 * (cell_h + gap);
            imageops::replace(&mut canvas, &resized, i64::from(x), i64::from(y));
        }
    }
    let mut buffer = canvas.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (width, height)).into_drawing_area();
        let style = ("sans-serif", 16).into_font().color(&BLACK);
        for (column, label) in columns.iter().enumerate() {
            let x = (gap + column as u32 * (cell_w + gap) + 4) as i32;
            root.draw_text(label, &style, (x, 6))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        for (row, image) in images.iter().enumerate() {
            let y = (header + gap + row as u32 * (cell_h + gap) + 4) as i32;
            root.draw_text(
                &image.name,
                &("sans-serif", 14).into_font().color(&YELLOW),
                (gap as i32 + 4, y),
            )
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(RgbImage::from_raw(width, height, buffer)
        .expect("size")
        .save(path)?)
}

/// Fig. 8 style: MSE per iteration of the proposed method, one line per image.
fn write_history_plot(
    path: &Path,
    screen: &str,
    images: &[TargetImage],
    simulations: &[Vec<Simulation>],
) -> Result<()> {
    let histories: Vec<&[f64]> = simulations
        .iter()
        .map(|row| row[2].solution.mse_history.as_slice())
        .collect();
    let longest = histories.iter().map(|h| h.len()).max().unwrap_or(1).max(2);
    let peak =
        crate::study::outputs::finite_peak(histories.iter().flat_map(|h| h.iter()).copied(), 1.0);
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{screen}: MSE per iteration (proposed)"),
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0usize..longest - 1, 0.0..peak * 1.05)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("iteration (0 = uniform r_max: projection only)")
        .y_desc("MSE (0-255 scale)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    for (k, (history, image)) in histories.iter().zip(images).enumerate() {
        let colour = Palette99::pick(k).to_rgba();
        chart
            .draw_series(LineSeries::new(
                history
                    .iter()
                    .copied()
                    .enumerate()
                    .filter(|(_, v)| v.is_finite()),
                colour.stroke_width(2),
            ))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label(image.name.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}
