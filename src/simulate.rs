//! `interreflect simulate`: map a target image onto the screen through the viewer, run a
//! compensation method, and write what it did (DESIGN.md §4): images as the viewer and the
//! projector see them, arrays for checking, and a JSON report.

use anyhow::{Context, Result, bail};
use image::{Rgb32FImage, RgbImage, imageops::FilterType};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::export::write_npy_f32;
use crate::model::camera::{Camera, Projection};
use crate::model::compensation::{self, Method, Problem, Solution, Timings};
use crate::model::metrics::ssim_rgb;
use crate::model::phc::PhcMaterial;
use crate::model::progress::Progress;
use crate::model::radiosity::SolveReport;
use crate::model::render::{self, Hit, ScreenRaycaster};
use crate::model::{Rgb, compensation::median_positive};
use crate::pipeline::Prepared;
use crate::scene::{MaterialDef, ProjectionDef, ViewerDef};

/// A target image, RGB on the 0–255 scale (16-bit and grey inputs converted).
#[derive(Clone, Debug)]
pub struct TargetImage {
    /// Where it came from.
    pub name: String,
    /// The image.
    pub pixels: Rgb32FImage,
}

/// Reads any image the `image` crate decodes (PNG, JPEG; 8 or 16 bit; grey or colour).
pub fn load_target(path: &Path) -> Result<TargetImage> {
    let reader = image::ImageReader::open(path)
        .with_context(|| format!("{}: cannot open the target image", path.display()))?
        .with_guessed_format()
        .with_context(|| format!("{}: cannot read the target image", path.display()))?;
    let decoded = reader.decode().with_context(|| {
        format!(
            "{}: not a readable image (PNG or JPEG expected)",
            path.display()
        )
    })?;
    if decoded.width() == 0 || decoded.height() == 0 {
        bail!(
            "{}: the image is empty ({} x {})",
            path.display(),
            decoded.width(),
            decoded.height()
        );
    }
    Ok(TargetImage {
        name: path.display().to_string(),
        pixels: decoded.to_rgb32f(),
    })
}

/// The viewer's camera.
pub fn viewer_camera(viewer: &ViewerDef) -> Camera {
    let projection = match viewer.projection {
        ProjectionDef::Orthographic { height } => Projection::Orthographic { height },
        ProjectionDef::Perspective { fov_y_deg } => Projection::Perspective {
            fov_y: fov_y_deg.to_radians(),
        },
    };
    Camera::looking_at(
        glam::DVec3::from_array(viewer.position),
        glam::DVec3::from_array(viewer.look_at),
        glam::DVec3::from_array(viewer.up),
        projection,
        viewer.resolution,
    )
}

/// The model's photochromic material from the scene's.
pub fn material(def: &MaterialDef) -> PhcMaterial {
    PhcMaterial {
        r_max: def.r_max,
        r_min: def.r_min,
        sensitivity: def.sensitivity,
        // Switching fully takes about three time constants.
        recovery_rate: def.switching_time_s.map_or(1.0 / 20.0, |t| 3.0 / t),
    }
}

/// The target resampled to the viewer's resolution (Lanczos), 0–255.
pub fn resample(target: &TargetImage, width: u32, height: u32) -> Vec<[f64; 3]> {
    let resized = image::imageops::resize(&target.pixels, width, height, FilterType::Lanczos3);
    resized
        .pixels()
        .map(|p| std::array::from_fn(|c| f64::from(p[c].clamp(0.0, 1.0)) * 255.0))
        .collect()
}

/// Bilinear sample of a row-major image at pixel coordinates (centres at +0.5), clamped.
fn bilinear(image: &[[f64; 3]], width: u32, height: u32, px: f64, py: f64) -> [f64; 3] {
    let (w, h) = (i64::from(width), i64::from(height));
    let (gx, gy) = (px - 0.5, py - 0.5);
    let (x0, y0) = (gx.floor() as i64, gy.floor() as i64);
    let (fx, fy) = (gx - x0 as f64, gy - y0 as f64);
    let at = |x: i64, y: i64| image[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
    std::array::from_fn(|c| {
        (1.0 - fx) * (1.0 - fy) * at(x0, y0)[c]
            + fx * (1.0 - fy) * at(x0 + 1, y0)[c]
            + (1.0 - fx) * fy * at(x0, y0 + 1)[c]
            + fx * fy * at(x0 + 1, y0 + 1)[c]
    })
}

/// Target radiosity `B~_x = s T(project(x)) / 255`.
pub fn target_radiosity(
    prepared: &Prepared,
    camera: &Camera,
    image: &[[f64; 3]],
    white: f64,
) -> Rgb {
    let patches = &prepared.installation.patches;
    let (w, h) = camera.resolution;
    let samples: Vec<[f64; 3]> = patches
        .centres
        .iter()
        .map(|&c| match camera.project(c) {
            Some((px, py)) => bilinear(image, w, h, px, py),
            None => [0.0; 3],
        })
        .collect();
    std::array::from_fn(|c| samples.iter().map(|s| white * s[c] / 255.0).collect())
}

/// The white scale: the scene's, or `r_max * median G` over lit patches.
pub fn white_scale(prepared: &Prepared, gain: &[f64]) -> f64 {
    prepared.installation.file.white_scale.unwrap_or_else(|| {
        let r = prepared.installation.file.material.r_max;
        (r[0] + r[1] + r[2]) / 3.0 * median_positive(gain)
    })
}

/// A scene ready for simulations: the prepared pipeline plus the viewer's and projectors'
/// ray hits (computed once, reused for every image).
pub struct Stage {
    /// The pipeline's results.
    pub prepared: Prepared,
    /// `G_x`, all projectors summed.
    pub gain: Vec<f64>,
    /// The white scale `s`.
    pub white: f64,
    /// The viewer camera.
    pub viewer: Camera,
    /// What each viewer pixel sees.
    pub viewer_hits: Vec<Option<Hit>>,
    /// What each pixel of each projector lights.
    pub projector_hits: Vec<Vec<Option<Hit>>>,
    /// The photochromic material.
    pub material: PhcMaterial,
}

impl Stage {
    /// Prepares the cameras of a prepared scene.
    pub fn new(prepared: Prepared) -> Self {
        Self::reusing(prepared, None)
    }

    /// Like [`new`](Self::new), but takes from `previous` whatever the change between the
    /// two scenes left valid: the camera hits when the screens and that camera are
    /// unchanged (the LED influence is reused by [`Prepared::reusing`]).
    pub fn reusing(prepared: Prepared, previous: Option<&Stage>) -> Self {
        let file = &prepared.installation.file;
        let same_geometry = previous.filter(|p| {
            let old = &p.prepared.installation.file;
            old.screens == file.screens
        });
        let viewer = viewer_camera(&file.viewer);
        let mut caster: Option<ScreenRaycaster> = None;
        let mut cast = |camera: &Camera| {
            caster
                .get_or_insert_with(|| ScreenRaycaster::new(&prepared.installation.patches))
                .hits(camera)
        };
        let viewer_hits = match same_geometry {
            Some(p) if p.prepared.installation.file.viewer == file.viewer => p.viewer_hits.clone(),
            _ => cast(&viewer),
        };
        let projector_hits = prepared
            .installation
            .projectors
            .iter()
            .enumerate()
            .map(|(i, projector)| {
                let camera = Camera::of_projector(projector);
                match same_geometry.and_then(|p| {
                    let old = p.prepared.installation.projectors.get(i)?;
                    (Camera::of_projector(old) == camera).then(|| p.projector_hits[i].clone())
                }) {
                    Some(hits) => hits,
                    None => cast(&camera),
                }
            })
            .collect();
        let gain = prepared.total_gain();
        let white = white_scale(&prepared, &gain);
        let material = material(&prepared.installation.file.material);
        Self {
            prepared,
            gain,
            white,
            viewer,
            viewer_hits,
            projector_hits,
            material,
        }
    }

    /// Renders a per-patch field (already on the 0–255 scale) as the viewer sees it.
    pub fn render_viewer(&self, field: &Rgb) -> Vec<[f64; 3]> {
        render::shade(
            &self.prepared.installation.patches,
            &self.viewer_hits,
            field,
            [0.0; 3],
        )
    }

    /// Runs `method` for a target image.
    pub fn simulate(
        &self,
        target: &TargetImage,
        method: &Method,
        progress: &Progress,
    ) -> Result<Simulation> {
        let (w, h) = self.viewer.resolution;
        let image = resample(target, w, h);
        let target_radiosity = target_radiosity(&self.prepared, &self.viewer, &image, self.white);
        self.simulate_radiosity(&target.name, target_radiosity, method, progress)
    }

    /// Runs `method` for a given target radiosity `B~`.
    pub fn simulate_radiosity(
        &self,
        target_name: &str,
        target: Rgb,
        method: &Method,
        progress: &Progress,
    ) -> Result<Simulation> {
        let installation = &self.prepared.installation;
        let problem = Problem {
            form_factors: &self.prepared.form_factors,
            projector: &installation.projectors[0],
            gain: &self.gain,
            material: &self.material,
            led_weights: &self.prepared.led_weights,
            target: &target,
            white: self.white,
            solver: installation.solver,
        };
        let solution = compensation::solve(&problem, method, progress)?;
        let scale = 255.0 / self.white;
        let perceived = self.render_viewer(&scaled(&solution.radiosity, scale));
        let seen_target = self.render_viewer(&scaled(&target, scale));
        let (w, h) = self.viewer.resolution;
        let ssim = ssim_rgb(&perceived, &seen_target, w as usize, h as usize);
        Ok(Simulation {
            target_name: target_name.to_string(),
            target,
            solution,
            perceived,
            seen_target,
            ssim,
        })
    }
}

/// A field multiplied by `factor` (e.g. radiosity to the 0–255 display scale).
pub fn scaled(field: &Rgb, factor: f64) -> Rgb {
    std::array::from_fn(|c| field[c].iter().map(|v| v * factor).collect())
}

/// The outcome of one simulation.
#[derive(Clone)]
pub struct Simulation {
    /// The target's name.
    pub target_name: String,
    /// `B~` per patch.
    pub target: Rgb,
    /// What the method produced.
    pub solution: Solution,
    /// The perceived image (0–255, viewer resolution).
    pub perceived: Vec<[f64; 3]>,
    /// The target as the viewer sees it (0–255, same size).
    pub seen_target: Vec<[f64; 3]>,
    /// SSIM of the two.
    pub ssim: f64,
}

/// `report.json`.
#[derive(Serialize)]
struct Report<'a> {
    scene: &'a str,
    target: &'a str,
    method: &'a str,
    mse: f64,
    ssim: f64,
    iterations: usize,
    best_iteration: usize,
    mse_history: &'a [f64],
    timings_ms: &'a Timings,
    solver: SolverSummary<'a>,
    white_scale: f64,
    patches: usize,
    leds: usize,
    projector_clipped_fraction: f64,
}

#[derive(Serialize)]
struct SolverSummary<'a> {
    method: &'static str,
    tolerance: f64,
    converged: bool,
    last: &'a SolveReport,
    per_iteration: &'a [SolveReport],
}

fn to_u8(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

fn save_rgb(path: &Path, pixels: &[[f64; 3]], width: u32, height: u32) -> Result<()> {
    let data: Vec<u8> = pixels.iter().flat_map(|p| p.map(to_u8)).collect();
    RgbImage::from_raw(width, height, data)
        .expect("buffer matches size")
        .save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

fn luminance(p: &[f64; 3]) -> f64 {
    0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]
}

/// Difference map: red where brighter than the target, green where darker (paper Fig. 6);
/// full colour at 64 levels of error.
pub fn difference_image(perceived: &[[f64; 3]], target: &[[f64; 3]]) -> Vec<[f64; 3]> {
    perceived
        .iter()
        .zip(target)
        .map(|(p, t)| {
            let d = 4.0 * (luminance(p) - luminance(t));
            [d.max(0.0), (-d).max(0.0), 0.0]
        })
        .collect()
}

/// Pseudo-colour intensity map (viridis) of an image's luminance on 0–255.
pub fn pseudo_colour(image: &[[f64; 3]]) -> Vec<[f64; 3]> {
    const VIRIDIS: [[f64; 3]; 9] = [
        [68.0, 1.0, 84.0],
        [71.0, 44.0, 122.0],
        [59.0, 81.0, 139.0],
        [44.0, 113.0, 142.0],
        [33.0, 144.0, 141.0],
        [39.0, 173.0, 129.0],
        [92.0, 200.0, 99.0],
        [170.0, 220.0, 50.0],
        [253.0, 231.0, 37.0],
    ];
    image
        .iter()
        .map(|p| {
            let t = (luminance(p) / 255.0).clamp(0.0, 1.0) * 8.0;
            let i = (t.floor() as usize).min(7);
            let f = t - i as f64;
            std::array::from_fn(|c| VIRIDIS[i][c] * (1.0 - f) + VIRIDIS[i + 1][c] * f)
        })
        .collect()
}

fn write_npy_rgb(path: &Path, field: &Rgb, scale: f64) -> Result<()> {
    let n = field[0].len();
    let data: Vec<f32> = (0..n)
        .flat_map(|x| (0..3).map(move |c| (field[c][x] * scale) as f32))
        .collect();
    write_npy_f32(path, n, 3, &data)
}

/// Writes every output of a simulation into `dir`.
pub fn write_outputs(stage: &Stage, simulation: &Simulation, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let installation = &stage.prepared.installation;
    let (w, h) = stage.viewer.resolution;
    let solution = &simulation.solution;
    let mut written = Vec::new();
    let mut out = |name: &str| {
        let p = dir.join(name);
        written.push(p.clone());
        p
    };
    save_rgb(&out("perceived.png"), &simulation.perceived, w, h)?;
    save_rgb(&out("target.png"), &simulation.seen_target, w, h)?;
    save_rgb(
        &out("difference.png"),
        &difference_image(&simulation.perceived, &simulation.seen_target),
        w,
        h,
    )?;
    save_rgb(
        &out("intensity.png"),
        &pseudo_colour(&simulation.perceived),
        w,
        h,
    )?;
    save_rgb(
        &out("reflectance.png"),
        &stage.render_viewer(&scaled(&solution.reflectance, 255.0)),
        w,
        h,
    )?;
    let uv_peak = solution.uv.iter().cloned().fold(0.0, f64::max).max(1e-12);
    let uv: Rgb =
        std::array::from_fn(|_| solution.uv.iter().map(|l| 255.0 * l / uv_peak).collect());
    save_rgb(&out("uv.png"), &stage.render_viewer(&uv), w, h)?;
    let input = scaled(&solution.projector_input, 255.0);
    for (i, projector) in installation.projectors.iter().enumerate() {
        let name = if i == 0 {
            "projector.png".to_string()
        } else {
            format!("projector-{}.png", projector.name)
        };
        let (pw, ph) = projector.resolution;
        let image = render::shade(
            &installation.patches,
            &stage.projector_hits[i],
            &input,
            [0.0; 3],
        );
        save_rgb(&out(&name), &image, pw, ph)?;
    }

    let scale = 255.0 / stage.white;
    write_npy_rgb(&out("radiosity.npy"), &solution.radiosity, scale)?;
    write_npy_rgb(&out("emission.npy"), &solution.emission, scale)?;
    write_npy_rgb(&out("target_radiosity.npy"), &simulation.target, scale)?;
    write_npy_rgb(&out("reflectance.npy"), &solution.reflectance, 1.0)?;
    write_npy_rgb(&out("projector_input.npy"), &solution.projector_input, 1.0)?;

    let leds_path = out("leds.csv");
    let mut leds = std::io::BufWriter::new(
        std::fs::File::create(&leds_path)
            .with_context(|| format!("cannot create {}", leds_path.display()))?,
    );
    writeln!(leds, "index,screen,x,y,z,value")?;
    let mut index = 0;
    for (array, info) in installation.led_arrays.iter().zip(&installation.led_info) {
        for led in &array.leds {
            let p = led.position;
            writeln!(
                leds,
                "{index},{},{},{},{},{}",
                info.surface, p.x, p.y, p.z, solution.led_values[index]
            )?;
            index += 1;
        }
    }
    leds.flush()?;

    let n = installation.patches.len();
    let clipped = (0..3)
        .map(|c| {
            solution.projector_input[c]
                .iter()
                .filter(|&&p| p <= 0.0 || p >= 1.0)
                .count()
        })
        .sum::<usize>() as f64
        / (3 * n).max(1) as f64;
    let last = solution.solver_reports.last().expect("at least one solve");
    let report = Report {
        scene: &installation.name,
        target: &simulation.target_name,
        method: solution.method,
        mse: solution.mse,
        ssim: simulation.ssim,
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
        white_scale: stage.white,
        patches: n,
        leds: installation.led_count(),
        projector_clipped_fraction: clipped,
    };
    let report_path = out("report.json");
    std::fs::write(&report_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", report_path.display()))?;
    Ok(written)
}

/// Parses a method name, listing the known ones when it is not one of them.
pub fn parse_method(name: &str) -> Result<Method> {
    Method::from_name(name).with_context(|| {
        format!(
            "unknown method `{name}`; choose one of: {}",
            Method::NAMES.join(", ")
        )
    })
}
