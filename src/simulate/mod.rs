//! `interreflect simulate`: map a target image onto the screen through the viewer, run a
//! compensation method, and write what it did: images as the viewer and the projector see
//! them, arrays for checking, and a JSON report.
//!
//! * [`target`]: reading target images and mapping them onto the patches;
//! * [`Simulator`]: a scene's light transport plus its cameras' ray hits, ready to run any
//!   method on any target;
//! * [`images`]: 8-bit encodings, difference and pseudo-colour maps;
//! * [`design`]: the maps a designer reads an installation by (luminance at white and the
//!   contrast reachable, bounced light included; pixel density);
//! * [`outputs`]: the files of a run.

pub mod design;
pub mod images;
pub mod outputs;
pub mod target;

use anyhow::Result;
use rayon::prelude::*;

use std::time::Instant;

use crate::model::RgbField;
use crate::model::delivery::{
    self, DeliveredLight, Delivery, DeliveryInputs, LightScene, ProjectorFootprints,
};
use crate::model::devices::{CoatingField, UvField};
use crate::model::imaging::Camera;
use crate::model::imaging::metrics::{patch_mse, ssim_rgb};
use crate::model::imaging::render::{self, Hit, ScreenRaycaster};
use crate::model::optimisation::{
    self, Method, Objective, Problem, Solution, SubPatchDetail, median_positive,
};
use crate::model::progress::Progress;
use crate::model::transport::visibility::OcclusionScene;
use crate::pipeline::SceneTransport;
use crate::scene::Installation;

pub use images::{difference_image, pseudo_colour};
pub use outputs::{ProjectorSummary, planned_files, save, write_outputs};
pub use target::{
    TargetImage, TargetSampling, check_target, image_files, images_at, load_target, resample, stem,
    target_radiosity,
};

/// The white scale: the scene's, or [`reachable_white`].
pub fn white_scale(transport: &SceneTransport, gain: &[f64]) -> f64 {
    let installation = &transport.installation;
    installation
        .white_scale
        .unwrap_or_else(|| reachable_white(installation, gain))
}

/// The white the projectors can show: `r_max * median G` over lit patches.
pub fn reachable_white(installation: &Installation, gain: &[f64]) -> f64 {
    let r = installation.material.r_max;
    (r[0] + r[1] + r[2]) / 3.0 * median_positive(gain)
}

/// How far a scene's white scale may be from the white the projectors can show (`r_max *
/// median G`): a target a million times darker sits under the projectors' black level,
/// one a million times brighter is out of their reach, and neither is compensation; the
/// MSE on the 0–255 scale of such a white reaches 1e40.
const WHITE_SCALE_REACH: f64 = 1e6;

/// Refuses a scene `white_scale` more than [`WHITE_SCALE_REACH`] times away from the white
/// its projectors can show (`gain`: `G_x`, all projectors summed), naming both.
fn check_white_scale(installation: &Installation, gain: &[f64]) -> Result<()> {
    let Some(given) = installation.white_scale else {
        return Ok(());
    };
    let reachable = reachable_white(installation, gain);
    let ratio = given / reachable;
    if !(1.0 / WHITE_SCALE_REACH..=WHITE_SCALE_REACH).contains(&ratio) {
        anyhow::bail!(
            "{}: white_scale: {} is {} times the white its projectors show (r_max x median irradiance = {}); give one within a million times of it, or leave it out",
            installation.origin,
            crate::input::shown(given),
            crate::input::shown(ratio),
            crate::input::shown(reachable)
        );
    }
    Ok(())
}

/// Refuses a viewer none of whose pixels (`hits`) sees the screen: there is no image to
/// judge.
fn check_seen(installation: &Installation, hits: &[Option<Hit>]) -> Result<()> {
    if hits.iter().all(Option::is_none) {
        return Err(no_pixel_sees(installation));
    }
    Ok(())
}

/// That no pixel of the viewer sees the screen.
fn no_pixel_sees(installation: &Installation) -> anyhow::Error {
    let (w, h) = installation.viewer.resolution;
    anyhow::anyhow!(
        "{}: viewer: no pixel of its {w} x {h} sees the screen (every pixel centre misses it), so there is no image to judge; give the viewer a resolution and projection that cover the screen",
        installation.origin
    )
}

/// Refuses what leaves a scene no simulation to run, as every simulation would, without
/// its light transport (what `check` asks): a white scale out of the projectors' reach,
/// and a viewer that sees no screen.
pub fn check_views(installation: &Installation) -> Result<()> {
    let gain: Vec<f64> = (0..installation.patches.len())
        .map(|x| installation.gains.iter().map(|g| g[x]).sum())
        .collect();
    check_white_scale(installation, &gain)?;
    // Rays are cast only until one finds the screen: the simulation casts them all later.
    let caster = ScreenRaycaster::new(&installation.patches);
    let occlusion = installation.occlusion.as_ref();
    if !any_pixel_sees(installation, &caster, &installation.viewer, occlusion) {
        return Err(no_pixel_sees(installation));
    }
    // A frustum that holds patches can still have every pixel's ray miss the screen (a
    // projector of one pixel aimed past it): its images would deliver nothing.
    for (i, projector) in installation.projectors.iter().enumerate() {
        let camera = Camera::of_projector(projector);
        let (w, h) = camera.resolution;
        if !any_pixel_sees(installation, &caster, &camera, None) {
            anyhow::bail!(
                "{}: projectors[{i}] (`{}`): none of its {w} x {h} pixels' rays meets the screen, so its images would deliver nothing; aim it at the screen or give it more pixels",
                installation.origin,
                crate::input::excerpt(&projector.name)
            );
        }
    }
    Ok(())
}

/// Whether any pixel of `camera` sees the screen, past `occlusion` where one is given (the
/// viewer's eye); rays are cast, in parallel, until one does.
fn any_pixel_sees(
    installation: &Installation,
    caster: &ScreenRaycaster,
    camera: &Camera,
    occlusion: Option<&OcclusionScene>,
) -> bool {
    let width = u64::from(camera.resolution.0);
    (0..width * u64::from(camera.resolution.1))
        .into_par_iter()
        .any(|k| {
            let (px, py) = ((k % width) as f64 + 0.5, (k / width) as f64 + 0.5);
            caster.hit_at(camera, px, py).is_some_and(|hit| {
                occlusion.is_none_or(|occlusion| {
                    seen_past(installation, occlusion, camera.ray(px, py).0, &hit)
                })
            })
        })
}

/// Whether the screen point of `hit` is seen from `origin` (a pixel's ray origin): no
/// occluder stands on the segment between them.
fn seen_past(
    installation: &Installation,
    occlusion: &OcclusionScene,
    origin: glam::DVec3,
    hit: &Hit,
) -> bool {
    let surface = &installation.patches.surfaces[hit.surface as usize].surface;
    !occlusion.blocked(origin, surface.point(hit.u, hit.v).position)
}

/// The viewer's `hits` less those an occluder (a visitor, furniture) hides from the eye:
/// the segment from the pixel's ray origin to the screen point passes through one. The
/// perceived and target images are black there, as where no screen is seen, and the image
/// metrics leave those pixels out; the 3D view draws the occluder itself. The content shown
/// is not changed (targets are mapped through the occluders).
fn unoccluded(installation: &Installation, hits: Vec<Option<Hit>>) -> Vec<Option<Hit>> {
    let Some(occlusion) = installation.occlusion.as_ref() else {
        return hits;
    };
    let viewer = &installation.viewer;
    let width = viewer.resolution.0 as usize;
    hits.into_par_iter()
        .enumerate()
        .map(|(i, hit)| {
            let hit = hit?;
            let (origin, _) = viewer.ray((i % width) as f64 + 0.5, (i / width) as f64 + 0.5);
            seen_past(installation, occlusion, origin, &hit).then_some(hit)
        })
        .collect()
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
    /// The screen point each viewer pixel sees: `None` where it sees no screen, or an
    /// occluder stands in front of it. The images are rendered from these.
    pub viewer_hits: Vec<Option<Hit>>,
    /// The screen point under each viewer pixel, through the occluders: targets are mapped
    /// onto the screen from these, so a visitor who hides part of the screen from the eye
    /// does not change the content shown there.
    pub target_hits: Vec<Option<Hit>>,
    /// What each pixel of each projector lights.
    pub projector_hits: Vec<Vec<Option<Hit>>>,
    /// Where each projector pixel's light lands and how it divides among the patches.
    pub footprints: Vec<ProjectorFootprints>,
    /// How targets are mapped onto the patches.
    pub sampling: TargetSampling,
}

impl Simulator {
    /// Casts the cameras' rays of a scene.
    pub fn new(transport: SceneTransport) -> Self {
        Self::reusing(transport, None)
    }

    /// Like [`new`](Self::new), but takes from `previous` whatever the change between the
    /// two scenes left valid: the camera hits when the screens and that camera (and, for
    /// the viewer, the occluders) are unchanged (the LED influence is reused by
    /// [`SceneTransport::reusing`]).
    pub fn reusing(transport: SceneTransport, previous: Option<&Simulator>) -> Self {
        let installation = &transport.installation;
        let same_geometry =
            previous.filter(|p| p.transport.installation.screens == installation.screens);
        let caster = std::sync::OnceLock::new();
        let caster = || caster.get_or_init(|| ScreenRaycaster::new(&installation.patches));
        let (target_hits, viewer_hits) = match same_geometry {
            Some(p) if p.transport.installation.viewer == installation.viewer => {
                let seen = if p.transport.installation.occluders == installation.occluders {
                    p.viewer_hits.clone()
                } else {
                    unoccluded(installation, p.target_hits.clone())
                };
                (p.target_hits.clone(), seen)
            }
            _ => {
                let hits = caster().hits(&installation.viewer);
                (hits.clone(), unoccluded(installation, hits))
            }
        };
        let mut projector_hits = Vec::new();
        let mut footprints = Vec::new();
        for (i, projector) in installation.projectors.iter().enumerate() {
            let camera = Camera::of_projector(projector);
            let same_camera = same_geometry.filter(|p| {
                p.transport
                    .installation
                    .projectors
                    .get(i)
                    .is_some_and(|old| Camera::of_projector(old) == camera)
            });
            let hits = match same_camera {
                Some(p) => p.projector_hits[i].clone(),
                None => caster().hits(&camera),
            };
            // The footprints also carry the pixels' flux and the occluders' shadows.
            let same_light = same_camera.filter(|p| {
                p.transport.installation.projectors[i] == *projector
                    && p.transport.installation.occluders == installation.occluders
            });
            footprints.push(match same_light {
                Some(p) => p.footprints[i].clone(),
                None => ProjectorFootprints::new(
                    &installation.patches,
                    caster(),
                    projector,
                    installation.occlusion.as_ref(),
                    &hits,
                ),
            });
            projector_hits.push(hits);
        }
        let gain = transport.total_gain();
        let white = white_scale(&transport, &gain);
        Self {
            transport,
            gain,
            white,
            viewer_hits,
            target_hits,
            projector_hits,
            footprints,
            sampling: TargetSampling::default(),
        }
    }

    /// The same simulator with targets mapped onto the patches as `sampling` says.
    pub fn with_sampling(mut self, sampling: TargetSampling) -> Self {
        self.sampling = sampling;
        self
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

    /// Refuses a scene `white_scale` more than [`WHITE_SCALE_REACH`] times away from the
    /// white its projectors can show, naming both.
    pub fn check_white_scale(&self) -> Result<()> {
        check_white_scale(&self.transport.installation, &self.gain)
    }

    /// Runs `method` for a target image.
    pub fn simulate(
        &self,
        target: &TargetImage,
        method: &Method,
        progress: &Progress,
    ) -> Result<Simulation> {
        let (image, target_radiosity) = self.map_target(target);
        self.simulate_image(&target.name, target_radiosity, image, method, progress)
    }

    /// `target` at the viewer's resolution (0–255) and mapped onto the patches as `B~`.
    pub fn map_target(&self, target: &TargetImage) -> (Vec<[f64; 3]>, RgbField) {
        let viewer = self.viewer();
        let (w, h) = viewer.resolution;
        let image = resample(target, w, h);
        let radiosity = target_radiosity(
            &self.transport.installation.patches,
            viewer,
            &self.target_hits,
            &image,
            self.white,
            self.sampling,
        );
        (image, radiosity)
    }

    /// Runs `method` for a given target radiosity `B~` (the viewer's image of it is the
    /// sharp target: there is no detail finer than the patches).
    pub fn simulate_radiosity(
        &self,
        target_name: &str,
        target: RgbField,
        method: &Method,
        progress: &Progress,
    ) -> Result<Simulation> {
        let image = self.render_viewer(&target.scaled(255.0 / self.white));
        self.simulate_image(target_name, target, image, method, progress)
    }

    /// Runs `method` for the patch-level target `target` and its sharp image `image`
    /// (0–255, viewer resolution), then composes the projector images and measures what
    /// they deliver.
    fn simulate_image(
        &self,
        target_name: &str,
        target: RgbField,
        image: Vec<[f64; 3]>,
        method: &Method,
        progress: &Progress,
    ) -> Result<Simulation> {
        self.check_white_scale()?;
        let installation = &self.transport.installation;
        check_seen(installation, &self.viewer_hits)?;
        // Only an objective that weighs it needs the detail: it takes about a third as much
        // memory again as the viewer's images.
        let detail = (method.objective() == Objective::Image)
            .then(|| self.sub_patch_detail(&target, &image));
        let problem = Problem {
            detail: detail.as_ref(),
            ..self.problem(&target)
        };
        let solution = optimisation::solve(&problem, method, progress)?;
        let scale = 255.0 / self.white;
        let (w, h) = self.viewer().resolution;
        // The paper's SSIM: the patch solution and the target, both through the patches.
        let ssim = ssim_rgb(
            &self.render_viewer(&solution.radiosity.scaled(scale)),
            &self.render_viewer(&target.scaled(scale)),
            w as usize,
            h as usize,
        );
        let started = Instant::now();
        let uv = self.uv_field(&solution.led_values);
        let coating = CoatingField::steady(&installation.material, &uv);
        let sharp: Vec<[f64; 3]> = image.iter().map(|p| p.map(|v| v / scale)).collect();
        let shares = self
            .transport
            .blend
            .shares_of(&solution.projector_fractions);
        let inputs = DeliveryInputs {
            scene: self.light_scene(&uv, &coating),
            solver: installation.solver,
            shares: &shares,
            target: &target,
            viewer: self.viewer(),
            image: &sharp,
        };
        let delivery = delivery::deliver(
            &inputs,
            &solution.reflectance,
            &solution.emission,
            &solution.radiosity,
        )?;
        let light = DeliveredLight::new(inputs.scene, &delivery);
        let seen: Vec<bool> = self.viewer_hits.iter().map(Option::is_some).collect();
        let perceived: Vec<[f64; 3]> = light
            .render(&self.viewer_hits)
            .into_iter()
            .map(|p| p.map_or([0.0; 3], |l| l.radiosity.map(|v| v * scale)))
            .collect();
        // The original target where the viewer sees a screen; black where it does not, as
        // the perceived image is there.
        let seen_target: Vec<[f64; 3]> = image
            .iter()
            .zip(&seen)
            .map(|(t, &s)| if s { *t } else { [0.0; 3] })
            .collect();
        let image_mse = image_mse(&perceived, &seen_target, &seen);
        let image_ssim = ssim_rgb(&perceived, &seen_target, w as usize, h as usize);
        let delivered_mse = patch_mse(&delivery.radiosity, &target, self.white);
        let projectors = outputs::projector_summaries(self, &solution);
        Ok(Simulation {
            target_name: target_name.to_string(),
            target,
            solution,
            uv,
            coating,
            delivery,
            perceived,
            seen_target,
            ssim,
            image_mse,
            image_ssim,
            delivered_mse,
            delivery_ms: started.elapsed().as_secs_f64() * 1e3,
            projectors,
        })
    }

    /// The detail of the sharp target `image` (0–255, viewer resolution) finer than the
    /// patch-level target `target`, at every viewer pixel that sees a patch: the image less
    /// its patch-level interpolation, in radiosity units, with the pixel's interpolation
    /// taps.
    fn sub_patch_detail(&self, target: &RgbField, image: &[[f64; 3]]) -> SubPatchDetail {
        let patches = &self.transport.installation.patches;
        let scale = self.white / 255.0;
        let pixels = self
            .viewer_hits
            .iter()
            .zip(image)
            .filter_map(|(hit, sharp)| {
                let hit = hit.as_ref()?;
                let patch = patches.patch_at(hit.surface as usize, hit.u, hit.v);
                let taps = render::taps(patches, hit);
                let smooth = render::interpolate(&taps, target);
                Some((
                    patch,
                    taps,
                    std::array::from_fn(|c| sharp[c] * scale - smooth[c]),
                ))
            });
        SubPatchDetail::new(patches.len(), pixels)
    }

    /// The problem of making the screens show `target`: this scene's light transport,
    /// projectors, coating, LEDs, white scale and solver.
    pub fn problem<'a>(&'a self, target: &'a RgbField) -> Problem<'a> {
        let installation = &self.transport.installation;
        Problem {
            transport: self.transport.form_factors.as_ref(),
            blend: &self.transport.blend,
            material: &installation.material,
            led_weights: &self.transport.led_weights,
            target,
            white: self.white,
            solver: installation.solver,
            detail: None,
        }
    }

    /// The LEDs' illuminance for drive values `values`, sampled finer than the patches
    /// (up to 4 nodes per patch edge, fewer on large scenes).
    pub fn uv_field(&self, values: &[f64]) -> UvField {
        let installation = &self.transport.installation;
        let n = installation.patches.len().max(1) as f64;
        let oversampling = (200_000.0 / n).sqrt().clamp(1.0, 4.0) as u32;
        UvField::new(
            &installation.patches,
            &installation.led_arrays,
            values,
            oversampling,
        )
    }

    /// The scene's light for the LED illuminance `uv` and the coating's reflectance
    /// `coating`.
    pub fn light_scene<'a>(&'a self, uv: &'a UvField, coating: &'a CoatingField) -> LightScene<'a> {
        let installation = &self.transport.installation;
        LightScene {
            patches: &installation.patches,
            transport: self.transport.form_factors.as_ref(),
            projectors: &installation.projectors,
            footprints: &self.footprints,
            uv,
            coating,
            occlusion: installation.occlusion.as_ref(),
        }
    }

    /// The light `simulation`'s projector images deliver, at any point.
    pub fn delivered_light<'a>(&'a self, simulation: &'a Simulation) -> DeliveredLight<'a> {
        DeliveredLight::new(
            self.light_scene(&simulation.uv, &simulation.coating),
            &simulation.delivery,
        )
    }
}

/// MSE on the 0–255 scale over the pixels that see a screen.
fn image_mse(perceived: &[[f64; 3]], target: &[[f64; 3]], seen: &[bool]) -> f64 {
    let (sum, count) = perceived
        .iter()
        .zip(target)
        .zip(seen)
        .filter(|(_, s)| **s)
        .fold((0.0, 0usize), |(sum, count), ((p, t), _)| {
            let e: f64 = (0..3).map(|c| (p[c] - t[c]).powi(2)).sum();
            (sum + e, count + 3)
        });
    if count == 0 { 0.0 } else { sum / count as f64 }
}

impl std::fmt::Debug for Simulation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Simulation")
            .field("target", &self.target_name)
            .field("method", &self.solution.method)
            .field("mse", &self.solution.mse)
            .field("image_mse", &self.image_mse)
            .finish_non_exhaustive()
    }
}

/// The outcome of one simulation.
#[derive(Clone)]
pub struct Simulation {
    /// The target's name.
    pub target_name: String,
    /// `B~` per patch.
    pub target: RgbField,
    /// What the method produced (the patch-level solution).
    pub solution: Solution,
    /// The LEDs' illuminance of the solution, between patch centres.
    pub uv: UvField,
    /// The coating's reflectance between patch centres (the steady state under `uv`).
    pub coating: CoatingField,
    /// The projector images and the light they deliver.
    pub delivery: Delivery,
    /// The perceived image of the delivered light (0–255, viewer resolution).
    pub perceived: Vec<[f64; 3]>,
    /// The original target at the viewer's resolution (0–255), black where the viewer
    /// sees no screen.
    pub seen_target: Vec<[f64; 3]>,
    /// The paper's SSIM: patch solution against target, both interpolated over the patches.
    pub ssim: f64,
    /// MSE of `perceived` against `seen_target` (0–255 scale, pixels that see a screen).
    pub image_mse: f64,
    /// SSIM of `perceived` against `seen_target`.
    pub image_ssim: f64,
    /// Per-patch MSE of the radiosity the projector images deliver.
    pub delivered_mse: f64,
    /// Milliseconds to compose the images and measure what they deliver.
    pub delivery_ms: f64,
    /// What each projector does in the solution, in scene order.
    pub projectors: Vec<ProjectorSummary>,
}

impl Simulation {
    /// Whether the projector images deliver what the method reached: a delivered per-patch
    /// MSE within 10 % (+1) of the method's, the bound issue 13 holds them to.
    pub fn delivers_method(&self) -> bool {
        (self.delivered_mse - self.solution.mse).abs() <= 0.1 * self.solution.mse + 1.0
    }
}
