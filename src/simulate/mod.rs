//! `interreflect simulate`: map a target image onto the screen through the viewer, run a
//! compensation method, and write what it did: images as the viewer and the projector see
//! them, arrays for checking, and a JSON report.
//!
//! * [`target`]: reading target images and mapping them onto the patches;
//! * [`Simulator`]: a scene's light transport plus its cameras' ray hits, ready to run any
//!   method on any target;
//! * [`images`]: 8-bit encodings, difference and pseudo-colour maps;
//! * [`outputs`]: the files of a run.

pub mod images;
pub mod outputs;
pub mod target;

use anyhow::Result;

use crate::model::RgbField;
use crate::model::imaging::Camera;
use crate::model::imaging::metrics::ssim_rgb;
use crate::model::imaging::render::{self, Hit, ScreenRaycaster};
use crate::model::optimisation::{self, Method, Problem, Solution, median_positive};
use crate::model::progress::Progress;
use crate::pipeline::SceneTransport;

pub use images::{difference_image, pseudo_colour};
pub use outputs::{planned_files, save, write_outputs};
pub use target::{TargetImage, load_target, resample, target_radiosity};

/// The white scale: the scene's, or `r_max * median G` over lit patches.
pub fn white_scale(transport: &SceneTransport, gain: &[f64]) -> f64 {
    let installation = &transport.installation;
    installation.white_scale.unwrap_or_else(|| {
        let r = installation.material.r_max;
        (r[0] + r[1] + r[2]) / 3.0 * median_positive(gain)
    })
}

/// A scene ready for simulations: its light transport plus the viewer's and projectors'
/// ray hits (computed once, reused for every image).
pub struct Simulator {
    /// The scene and its light transport.
    pub transport: SceneTransport,
    /// `G_x`, all projectors summed.
    pub gain: Vec<f64>,
    /// The white scale `s`.
    pub white: f64,
    /// What each viewer pixel sees.
    pub viewer_hits: Vec<Option<Hit>>,
    /// What each pixel of each projector lights.
    pub projector_hits: Vec<Vec<Option<Hit>>>,
}

impl Simulator {
    /// Casts the cameras' rays of a scene.
    pub fn new(transport: SceneTransport) -> Self {
        Self::reusing(transport, None)
    }

    /// Like [`new`](Self::new), but takes from `previous` whatever the change between the
    /// two scenes left valid: the camera hits when the screens and that camera are
    /// unchanged (the LED influence is reused by [`SceneTransport::reusing`]).
    pub fn reusing(transport: SceneTransport, previous: Option<&Simulator>) -> Self {
        let installation = &transport.installation;
        let same_geometry =
            previous.filter(|p| p.transport.installation.screens == installation.screens);
        let mut caster: Option<ScreenRaycaster> = None;
        let mut cast = |camera: &Camera| {
            caster
                .get_or_insert_with(|| ScreenRaycaster::new(&installation.patches))
                .hits(camera)
        };
        let viewer_hits = match same_geometry {
            Some(p) if p.transport.installation.viewer == installation.viewer => {
                p.viewer_hits.clone()
            }
            _ => cast(&installation.viewer),
        };
        let projector_hits = installation
            .projectors
            .iter()
            .enumerate()
            .map(|(i, projector)| {
                let camera = Camera::of_projector(projector);
                match same_geometry.and_then(|p| {
                    let old = p.transport.installation.projectors.get(i)?;
                    (Camera::of_projector(old) == camera).then(|| p.projector_hits[i].clone())
                }) {
                    Some(hits) => hits,
                    None => cast(&camera),
                }
            })
            .collect();
        let gain = transport.total_gain();
        let white = white_scale(&transport, &gain);
        Self {
            transport,
            gain,
            white,
            viewer_hits,
            projector_hits,
        }
    }

    /// The viewer camera.
    pub fn viewer(&self) -> &Camera {
        &self.transport.installation.viewer
    }

    /// Renders a per-patch field (already on the 0–255 scale) as the viewer sees it.
    pub fn render_viewer(&self, field: &RgbField) -> Vec<[f64; 3]> {
        render::shade(
            &self.transport.installation.patches,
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
        let viewer = self.viewer();
        let (w, h) = viewer.resolution;
        let image = resample(target, w, h);
        let target_radiosity = target_radiosity(
            &self.transport.installation.patches,
            viewer,
            &image,
            self.white,
        );
        self.simulate_radiosity(&target.name, target_radiosity, method, progress)
    }

    /// Runs `method` for a given target radiosity `B~`.
    pub fn simulate_radiosity(
        &self,
        target_name: &str,
        target: RgbField,
        method: &Method,
        progress: &Progress,
    ) -> Result<Simulation> {
        let installation = &self.transport.installation;
        let problem = Problem {
            transport: self.transport.form_factors.as_ref(),
            projector: &installation.projectors[0],
            gain: &self.gain,
            material: &installation.material,
            led_weights: &self.transport.led_weights,
            target: &target,
            white: self.white,
            solver: installation.solver,
        };
        let solution = optimisation::solve(&problem, method, progress)?;
        let scale = 255.0 / self.white;
        let perceived = self.render_viewer(&solution.radiosity.scaled(scale));
        let seen_target = self.render_viewer(&target.scaled(scale));
        let (w, h) = self.viewer().resolution;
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

/// The outcome of one simulation.
#[derive(Clone)]
pub struct Simulation {
    /// The target's name.
    pub target_name: String,
    /// `B~` per patch.
    pub target: RgbField,
    /// What the method produced.
    pub solution: Solution,
    /// The perceived image (0–255, viewer resolution).
    pub perceived: Vec<[f64; 3]>,
    /// The target as the viewer sees it (0–255, same size).
    pub seen_target: Vec<[f64; 3]>,
    /// SSIM of the two.
    pub ssim: f64,
}
