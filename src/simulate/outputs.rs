//! The files `simulate` writes: images as the viewer and the projector see them, the
//! per-patch arrays for checking (`.npy`), the LED drive values and `report.json`.
//!
//! The file names are known from the scene before the run ([`planned_files`]), so the
//! output directory is checked and locked before any work ([`OutputDir::create`]), and
//! every file is moved into place only when all of them are written.

use crate::model::transport::OperatorInfo;
use anyhow::Result;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

use super::images::{difference_image, pseudo_colour, save_rgb};
use super::{Simulation, Simulator};
use crate::export::write_npy_f32;
use crate::model::RgbField;
use crate::model::delivery::ProjectorImage;
use crate::model::optimisation::{MethodKind, Timings};
use crate::model::transport::SolveReport;
use crate::output::OutputDir;
use crate::scene::Installation;

/// The viewer-pose images, in the order they are written.
const VIEWER_IMAGES: [&str; 6] = [
    "perceived.png",
    "target.png",
    "difference.png",
    "intensity.png",
    "reflectance.png",
    "uv.png",
];

/// The per-patch arrays, N x 3 float32.
const ARRAYS: [&str; 7] = [
    "radiosity.npy",
    "emission.npy",
    "target_radiosity.npy",
    "reflectance.npy",
    "projector_input.npy",
    "delivered_emission.npy",
    "delivered_radiosity.npy",
];

/// The image file of projector `index` (the first is `projector.png`).
pub fn projector_file(index: usize, name: &str) -> String {
    if index == 0 {
        "projector.png".to_string()
    } else {
        format!("projector-{name}.png")
    }
}

/// Every file a simulation of `installation` writes.
pub fn planned_files(installation: &Installation) -> Vec<String> {
    let mut files: Vec<String> = VIEWER_IMAGES.iter().map(|s| s.to_string()).collect();
    files.extend(
        installation
            .projectors
            .iter()
            .enumerate()
            .map(|(i, p)| projector_file(i, &p.name)),
    );
    files.extend(ARRAYS.iter().map(|s| s.to_string()));
    files.push("leds.csv".into());
    files.push("report.json".into());
    files
}

/// `report.json`.
#[derive(Serialize)]
struct Report<'a> {
    scene: &'a str,
    target: &'a str,
    method: MethodKind,
    mse: f64,
    ssim: f64,
    image_mse: f64,
    image_ssim: f64,
    delivered_mse: f64,
    delivery: DeliverySummary,
    iterations: usize,
    best_iteration: usize,
    mse_history: &'a [f64],
    timings_ms: &'a Timings,
    solver: SolverSummary<'a>,
    operator: OperatorSummary,
    white_scale: f64,
    patches: usize,
    leds: usize,
    projector_clipped_fraction: f64,
}

/// How the projector images were brought into agreement with the patch solution.
#[derive(Serialize)]
struct DeliverySummary {
    passes: usize,
    disagreement: f64,
    /// The images and the patch solution agreed to 8-bit precision.
    agreed: bool,
    /// The last radiosity solve of the delivered light converged.
    converged: bool,
    milliseconds: f64,
}

/// Which light-transport operator ran, what it holds, and how long it took to build.
#[derive(Serialize)]
struct OperatorSummary {
    #[serde(flatten)]
    info: OperatorInfo,
    build_ms: f64,
}

#[derive(Serialize)]
struct SolverSummary<'a> {
    method: &'static str,
    tolerance: f64,
    converged: bool,
    last: &'a SolveReport,
    per_iteration: &'a [SolveReport],
}

fn write_npy_rgb(path: &Path, field: &RgbField, scale: f64) -> Result<()> {
    write_npy_f32(path, field.len(), 3, &field.interleaved_f32(scale))
}

/// Writes every output of a simulation into `dir` (checked, locked, and moved into place
/// when complete); returns the files.
pub fn save(simulator: &Simulator, simulation: &Simulation, dir: &Path) -> Result<Vec<PathBuf>> {
    let out = OutputDir::create(dir, &planned_files(&simulator.transport.installation), &[])?;
    write_outputs(simulator, simulation, &out)?;
    out.commit()
}

/// Writes every output of a simulation into the staging area of `out`.
pub fn write_outputs(
    simulator: &Simulator,
    simulation: &Simulation,
    out: &OutputDir,
) -> Result<()> {
    write_viewer_images(simulator, simulation, out)?;
    let installation = &simulator.transport.installation;
    let solution = &simulation.solution;
    for (i, projector) in installation.projectors.iter().enumerate() {
        let image = &simulation.delivery.images[i];
        out.write(&projector_file(i, &projector.name), |path| {
            save_projector_image(path, image)
        })?;
    }
    let scale = 255.0 / simulator.white;
    let arrays: [(&str, &RgbField, f64); 7] = [
        ("radiosity.npy", &solution.radiosity, scale),
        ("emission.npy", &solution.emission, scale),
        ("target_radiosity.npy", &simulation.target, scale),
        ("reflectance.npy", &solution.reflectance, 1.0),
        ("projector_input.npy", &solution.projector_input, 1.0),
        (
            "delivered_emission.npy",
            &simulation.delivery.emission,
            scale,
        ),
        (
            "delivered_radiosity.npy",
            &simulation.delivery.radiosity,
            scale,
        ),
    ];
    for (name, field, scale) in arrays {
        out.write(name, |path| write_npy_rgb(path, field, scale))?;
    }
    out.write("leds.csv", |path| {
        write_leds_csv(path, installation, &solution.led_values)
    })?;
    out.write("report.json", |path| {
        let report = report(simulator, simulation);
        Ok(std::fs::write(
            path,
            serde_json::to_string_pretty(&report)?,
        )?)
    })
}

/// Saves a projector image exactly as composed (8 bits, gamma-encoded once).
fn save_projector_image(path: &Path, image: &ProjectorImage) -> Result<()> {
    let (w, h) = image.resolution;
    let data: Vec<u8> = image.pixels.iter().flatten().copied().collect();
    Ok(image::RgbImage::from_raw(w, h, data)
        .expect("buffer matches size")
        .save(path)?)
}

fn write_viewer_images(
    simulator: &Simulator,
    simulation: &Simulation,
    out: &OutputDir,
) -> Result<()> {
    let (w, h) = simulator.transport.installation.viewer.resolution;
    let solution = &simulation.solution;
    let points = simulator
        .delivered_light(simulation)
        .render(&simulator.viewer_hits);
    let uv_peak = solution.uv.iter().cloned().fold(0.0, f64::max).max(1e-12);
    let reflectance: Vec<[f64; 3]> = points
        .iter()
        .map(|p| p.map_or([0.0; 3], |l| l.reflectance.map(|r| 255.0 * r)))
        .collect();
    let uv: Vec<[f64; 3]> = points
        .iter()
        .map(|p| p.map_or([0.0; 3], |l| [255.0 * l.uv / uv_peak; 3]))
        .collect();
    let images: [(&str, Vec<[f64; 3]>); 6] = [
        ("perceived.png", simulation.perceived.clone()),
        ("target.png", simulation.seen_target.clone()),
        (
            "difference.png",
            difference_image(&simulation.perceived, &simulation.seen_target),
        ),
        ("intensity.png", pseudo_colour(&simulation.perceived)),
        ("reflectance.png", reflectance),
        ("uv.png", uv),
    ];
    for (name, pixels) in &images {
        out.write(name, |path| save_rgb(path, pixels, w, h))?;
    }
    Ok(())
}

/// `leds.csv`: `index,screen,x,y,z,value`, LED positions in metres.
fn write_leds_csv(path: &Path, installation: &Installation, values: &[f64]) -> Result<()> {
    let mut leds = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(leds, "index,screen,x,y,z,value")?;
    for (index, (led, surface)) in installation.leds().enumerate() {
        let p = led.position;
        writeln!(
            leds,
            "{index},{surface},{},{},{},{}",
            p.x, p.y, p.z, values[index]
        )?;
    }
    leds.flush()?;
    Ok(())
}

fn report<'a>(simulator: &'a Simulator, simulation: &'a Simulation) -> Report<'a> {
    let installation = &simulator.transport.installation;
    let solution = &simulation.solution;
    let n = installation.patches.len();
    let clipped = solution
        .projector_input
        .values()
        .filter(|&p| p <= 0.0 || p >= 1.0)
        .count() as f64
        / (3 * n).max(1) as f64;
    let last = solution.solver_reports.last().expect("at least one solve");
    Report {
        scene: &installation.name,
        target: &simulation.target_name,
        method: solution.method,
        mse: solution.mse,
        ssim: simulation.ssim,
        image_mse: simulation.image_mse,
        image_ssim: simulation.image_ssim,
        delivered_mse: simulation.delivered_mse,
        delivery: DeliverySummary {
            passes: simulation.delivery.passes,
            disagreement: simulation.delivery.disagreement,
            agreed: simulation.delivery.agreed(),
            converged: simulation.delivery.report.converged,
            milliseconds: simulation.delivery_ms,
        },
        iterations: solution.iterations,
        best_iteration: solution.best_iteration,
        mse_history: &solution.mse_history,
        timings_ms: &solution.timings_ms,
        solver: SolverSummary {
            method: last.method,
            tolerance: last.tolerance,
            converged: solution.solver_reports.iter().all(|r| r.converged),
            last,
            per_iteration: &solution.solver_reports,
        },
        operator: OperatorSummary {
            info: simulator.transport.form_factors.info(),
            build_ms: simulator.transport.form_factor_time.as_secs_f64() * 1e3,
        },
        white_scale: simulator.white,
        patches: n,
        leds: installation.led_count(),
        projector_clipped_fraction: clipped,
    }
}
