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

use super::design::{DesignMaps, DesignSummary};
use super::images::{difference_image, pseudo_colour, save_rgb};
use super::{Simulation, Simulator};
use crate::export::{write_npy_f32, write_npy_f32_shaped};
use crate::model::RgbField;
use crate::model::delivery::ProjectorImage;
use crate::model::devices::BlendMode;
use crate::model::optimisation::{MethodKind, Objective, Solution, Timings};
use crate::model::transport::SolveReport;
use crate::output::OutputDir;
use crate::scene::Installation;

/// The viewer-pose images, in the order they are written.
const VIEWER_IMAGES: [&str; 10] = [
    "perceived.png",
    "target.png",
    "difference.png",
    "intensity.png",
    "reflectance.png",
    "uv.png",
    "luminance.png",
    "contrast.png",
    "contrast_uncoated.png",
    "pixel_density.png",
];

/// The per-patch arrays, N x 3 float32 (`projector_input.npy`: P x N x 3, one N x 3 slab
/// per projector in scene order).
const ARRAYS: [&str; 7] = [
    "radiosity.npy",
    "emission.npy",
    "target_radiosity.npy",
    "reflectance.npy",
    "projector_input.npy",
    "delivered_emission.npy",
    "delivered_radiosity.npy",
];

/// The image file of the projector called `name`.
pub fn projector_file(name: &str) -> String {
    format!("projector_{name}.png")
}

/// The first projector's image under the name single-projector tools expect.
pub const FIRST_PROJECTOR_FILE: &str = "projector.png";

/// Every file a simulation of `installation` writes.
pub fn planned_files(installation: &Installation) -> Vec<String> {
    let mut files: Vec<String> = VIEWER_IMAGES.iter().map(|s| s.to_string()).collect();
    files.push(FIRST_PROJECTOR_FILE.into());
    files.extend(
        installation
            .projectors
            .iter()
            .map(|p| projector_file(&p.name)),
    );
    files.extend(ARRAYS.iter().map(|s| s.to_string()));
    files.push("design_maps.npy".into());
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
    /// What the method minimised (`patches` but for `--objective image`).
    objective: Objective,
    mse: f64,
    ssim: f64,
    image_mse: f64,
    image_ssim: f64,
    delivered_mse: f64,
    delivery: DeliverySummary,
    iterations: usize,
    best_iteration: usize,
    /// Whether the method's iteration met its stopping test before its cap.
    converged: bool,
    mse_history: &'a [f64],
    timings_ms: &'a Timings,
    solver: SolverSummary<'a>,
    operator: OperatorSummary,
    white_scale: f64,
    patches: usize,
    leds: usize,
    projector_clipped_fraction: f64,
    projectors: Vec<ProjectorSummary>,
    /// How the light was split among the projectors.
    blend: BlendSummary,
    /// The ranges of the design maps (`luminance.png` and the others span them).
    design: DesignSummary,
}

/// What one projector does in a solution (`report.json` and the viewer's projector
/// panel).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProjectorSummary {
    /// The projector's name.
    pub name: String,
    /// Its image file.
    pub image: String,
    /// Patches it reaches.
    pub patches_reached: usize,
    /// Of those, the patches another projector reaches too.
    pub overlap_patches: usize,
    /// Its share of the direct light on the screens (flux, all channels).
    pub share_of_light: f64,
    /// The fraction of its reached patches and channels whose input is at 0 or 1.
    pub clipped_fraction: f64,
}

/// How the light was split among the projectors (`--blend`).
#[derive(Serialize)]
struct BlendSummary {
    /// `feathered` or `optimal`.
    mode: &'static str,
    /// The misregistration the optimal split is made for, projector pixels rms.
    #[serde(skip_serializing_if = "Option::is_none")]
    misregistration_px: Option<f64>,
    /// The per-patch MSE (0–255) that misregistration by that much is expected to add to
    /// the direct light at `r_max`, under the feathered split and under this one.
    #[serde(skip_serializing_if = "Option::is_none")]
    misregistration_mse_feathered: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    misregistration_mse: Option<f64>,
    /// Block sweeps of the optimal split, and whether they converged.
    #[serde(skip_serializing_if = "Option::is_none")]
    sweeps: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    converged: Option<bool>,
}

impl BlendSummary {
    fn of(simulator: &Simulator, solution: &Solution) -> Self {
        let Some(split) = solution.split else {
            return Self {
                mode: "feathered",
                misregistration_px: None,
                misregistration_mse_feathered: None,
                misregistration_mse: None,
                sweeps: None,
                converged: None,
            };
        };
        let installation = &simulator.transport.installation;
        // `J` is the squared irradiance error per channel summed over patches; times the
        // channel's `r_max` squared it is the radiosity's, per patch on the 0–255 scale.
        let material = &installation.material;
        let scale =
            (255.0 / simulator.white).powi(2) / (3 * installation.patches.len()).max(1) as f64;
        let mse = |errors: [f64; 3]| -> f64 {
            (0..3)
                .map(|c| errors[c] * material.r_max[c].powi(2))
                .sum::<f64>()
                * scale
        };
        let misregistration_px = match simulator.transport.blend.mode() {
            BlendMode::Optimal { misregistration_px } => Some(misregistration_px),
            BlendMode::Feathered => None,
        };
        Self {
            mode: "optimal",
            misregistration_px,
            misregistration_mse_feathered: Some(mse(split.feathered_error)),
            misregistration_mse: Some(mse(split.optimal_error)),
            sweeps: Some(split.sweeps),
            converged: Some(split.converged),
        }
    }
}

/// How the projector images were brought into agreement with the patch solution.
#[derive(Serialize)]
struct DeliverySummary {
    passes: usize,
    /// How far the last images are from the light they were composed for.
    disagreement: f64,
    /// The last images delivered the light they were composed for, to 8-bit precision.
    agreed: bool,
    /// How far the delivered emission is from the method's, relative to its largest.
    departure: f64,
    /// The delivered per-patch MSE is within 10 % (+1) of the method's `mse`.
    delivers_method: bool,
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
    let out = OutputDir::create(
        "simulate",
        dir,
        &planned_files(&simulator.transport.installation),
        &[],
    )?;
    write_outputs(simulator, simulation, &out)?;
    out.commit()
}

/// Writes every output of a simulation into the staging area of `out`.
pub fn write_outputs(
    simulator: &Simulator,
    simulation: &Simulation,
    out: &OutputDir,
) -> Result<()> {
    let design = DesignMaps::new(simulator)?;
    write_viewer_images(simulator, simulation, out)?;
    write_design_maps(simulator, &design, out)?;
    let installation = &simulator.transport.installation;
    let solution = &simulation.solution;
    for (i, projector) in installation.projectors.iter().enumerate() {
        let image = &simulation.delivery.images[i];
        out.write(&projector_file(&projector.name), |path| {
            save_projector_image(path, image)
        })?;
        if i == 0 {
            out.write(FIRST_PROJECTOR_FILE, |path| {
                save_projector_image(path, image)
            })?;
        }
    }
    let scale = 255.0 / simulator.white;
    out.write("projector_input.npy", |path| {
        let data: Vec<f32> = solution
            .projector_inputs
            .iter()
            .flat_map(|field| field.interleaved_f32(1.0))
            .collect();
        write_npy_f32_shaped(
            path,
            &[solution.projector_inputs.len(), solution.light.len(), 3],
            &data,
        )
    })?;
    let arrays: [(&str, &RgbField, f64); 6] = [
        ("radiosity.npy", &solution.radiosity, scale),
        ("emission.npy", &solution.emission, scale),
        ("target_radiosity.npy", &simulation.target, scale),
        ("reflectance.npy", &solution.reflectance, 1.0),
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
        let report = report(simulator, simulation, design.summary());
        Ok(std::fs::write(
            path,
            serde_json::to_string_pretty(&report)?,
        )?)
    })
}

/// Saves a projector image exactly as composed (8 bits, gamma-encoded once).
pub(crate) fn save_projector_image(path: &Path, image: &ProjectorImage) -> Result<()> {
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

fn report<'a>(
    simulator: &'a Simulator,
    simulation: &'a Simulation,
    design: DesignSummary,
) -> Report<'a> {
    let installation = &simulator.transport.installation;
    let solution = &simulation.solution;
    let n = installation.patches.len();
    let clipped = solution
        .light
        .values()
        .filter(|&q| q <= 0.0 || q >= 1.0)
        .count() as f64
        / (3 * n).max(1) as f64;
    let last = solution.solver_reports.last().expect("at least one solve");
    Report {
        scene: &installation.name,
        target: &simulation.target_name,
        method: solution.method,
        objective: solution.objective,
        mse: solution.mse,
        ssim: simulation.ssim,
        image_mse: simulation.image_mse,
        image_ssim: simulation.image_ssim,
        delivered_mse: simulation.delivered_mse,
        delivery: DeliverySummary {
            passes: simulation.delivery.passes,
            disagreement: simulation.delivery.disagreement,
            agreed: simulation.delivery.agreed(),
            departure: simulation.delivery.departure,
            delivers_method: simulation.delivers_method(),
            converged: simulation.delivery.report.converged,
            milliseconds: simulation.delivery_ms,
        },
        iterations: solution.iterations,
        best_iteration: solution.best_iteration,
        converged: solution.converged,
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
        projectors: simulation.projectors.clone(),
        blend: BlendSummary::of(simulator, solution),
        design,
    }
}

/// The design maps as the viewer sees them (pseudo-colour: luminance and pixel density
/// from 0 to their largest value, contrast on a log scale from 1 to its largest value with
/// the coating, so the two contrast images compare) and as `design_maps.npy` (N x 5
/// float32, the columns of [`DesignMaps::columns`]).
fn write_design_maps(simulator: &Simulator, design: &DesignMaps, out: &OutputDir) -> Result<()> {
    let (w, h) = simulator.transport.installation.viewer.resolution;
    let n = design.white_luminance.len();
    let names = [
        "luminance.png",
        "contrast.png",
        "contrast_uncoated.png",
        "pixel_density.png",
    ];
    for (name, field) in names.iter().zip(design.display_fields()) {
        let pixels = pseudo_colour(&simulator.render_viewer(&field));
        let seen: Vec<[f64; 3]> = pixels
            .iter()
            .zip(&simulator.viewer_hits)
            .map(|(p, hit)| if hit.is_some() { *p } else { [0.0; 3] })
            .collect();
        out.write(name, |path| save_rgb(path, &seen, w, h))?;
    }
    let columns = design.columns();
    let data: Vec<f32> = (0..n)
        .flat_map(|x| columns.iter().map(move |(_, c)| c[x] as f32))
        .collect();
    out.write("design_maps.npy", |path| {
        write_npy_f32(path, n, columns.len(), &data)
    })
}

/// Per projector: what it reaches, its share of the light, how much of it clips.
pub fn projector_summaries(simulator: &Simulator, solution: &Solution) -> Vec<ProjectorSummary> {
    let installation = &simulator.transport.installation;
    let blend = &simulator.transport.blend;
    let areas = &installation.patches.areas;
    let n = installation.patches.len();
    let fractions = &solution.projector_fractions;
    let flux = |p: usize| -> f64 {
        (0..n)
            .map(|x| {
                areas[x]
                    * (0..3)
                        .map(|c| blend.projector_light(p, x, fractions[p][c][x]))
                        .sum::<f64>()
            })
            .sum()
    };
    let fluxes: Vec<f64> = (0..installation.projectors.len()).map(flux).collect();
    let total: f64 = fluxes.iter().sum();
    let reaching: Vec<usize> = (0..n).map(|x| blend.reaching(x)).collect();
    installation
        .projectors
        .iter()
        .enumerate()
        .map(|(p, projector)| {
            let reached: Vec<usize> = (0..n).filter(|&x| blend.gains()[p][x] > 0.0).collect();
            let input = &solution.projector_inputs[p];
            let clipped = reached
                .iter()
                .flat_map(|&x| (0..3).map(move |c| input[c][x]))
                .filter(|&v| v <= 0.0 || v >= 1.0)
                .count();
            ProjectorSummary {
                name: projector.name.clone(),
                image: projector_file(&projector.name),
                patches_reached: reached.len(),
                overlap_patches: reached.iter().filter(|&&x| reaching[x] > 1).count(),
                share_of_light: if total > 0.0 { fluxes[p] / total } else { 0.0 },
                clipped_fraction: clipped as f64 / (3 * reached.len()).max(1) as f64,
            }
        })
        .collect()
}
