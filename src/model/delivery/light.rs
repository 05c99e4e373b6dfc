//! The light the projector images deliver, at any point of the screens: what the viewer's
//! perceived image, the 3D view's textures and the comparison view show.
//!
//! At a point `y`: the direct light of the projector pixel that covers it (its flux
//! through the projector's response, as irradiance at `y`: intensity, cosine, inverse
//! square, and nothing where an occluder casts its shadow), the inter-reflected light
//! `H = F B` of the delivered patch radiosity interpolated between patch centres, and the
//! coating's reflectance from the LEDs' illuminance at `y`:
//! `B(y) = r(y) (sum_p G_p(y) resp_p(input_p) + H(y))`.

use rayon::prelude::*;

use super::compose::{Delivery, LightScene, response_table};
use super::footprint::ProjectorFootprints;
use crate::devices::{CoatingField, ProjectorModel, UvField};
use crate::field::RgbField;
use crate::geometry::PatchTable;
use crate::imaging::Camera;
use crate::imaging::render::{Hit, sample};
use crate::transport::visibility::OcclusionScene;

/// The delivered light at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointLight {
    /// Radiosity, in the units of the patch solution.
    pub radiosity: [f64; 3],
    /// The coating's reflectance.
    pub reflectance: [f64; 3],
    /// UV illuminance from the LEDs.
    pub uv: f64,
    /// The input of the first projector's pixel that covers the point, in [0, 1] (0 where
    /// none does).
    pub input: [f64; 3],
}

/// Evaluates the delivered light at points of the screens.
pub struct DeliveredLight<'a> {
    patches: &'a PatchTable,
    projectors: &'a [ProjectorModel],
    cameras: Vec<Camera>,
    footprints: &'a [ProjectorFootprints],
    /// Per projector and pixel: the fraction of full white per channel, and the input.
    light: Vec<Vec<([f64; 3], [f64; 3])>>,
    occlusion: Option<&'a OcclusionScene>,
    uv: &'a UvField,
    coating: &'a CoatingField,
    indirect: RgbField,
}

impl<'a> DeliveredLight<'a> {
    /// The light of `delivery` (its images and delivered radiosity) in `scene`.
    pub fn new(scene: LightScene<'a>, delivery: &Delivery) -> Self {
        let light = delivery
            .images
            .iter()
            .zip(scene.projectors)
            .map(|(image, projector)| {
                let response = response_table(projector);
                (0..image.pixels.len())
                    .map(|i| {
                        (
                            image.light(&response, i),
                            image.pixels[i].map(|v| f64::from(v) / 255.0),
                        )
                    })
                    .collect()
            })
            .collect();
        Self {
            patches: scene.patches,
            projectors: scene.projectors,
            cameras: scene.projectors.iter().map(Camera::of_projector).collect(),
            footprints: scene.footprints,
            light,
            occlusion: scene.occlusion,
            uv: scene.uv,
            coating: scene.coating,
            indirect: scene.transport.product(&delivery.radiosity),
        }
    }

    /// The delivered light at a surface point.
    pub fn at(&self, hit: &Hit) -> PointLight {
        let point = self.patches.surfaces[hit.surface as usize]
            .surface
            .point(hit.u, hit.v);
        let mut direct = [0.0; 3];
        let mut input = [0.0; 3];
        for (p, projector) in self.projectors.iter().enumerate() {
            let Some(i) = self.footprints[p].pixel_at(&self.cameras[p], point.position) else {
                continue;
            };
            if self
                .occlusion
                .is_some_and(|scene| scene.blocked(projector.position, point.position))
            {
                continue;
            }
            let gain = projector.irradiance_at(point.position, point.normal);
            let (fraction, value) = self.light[p][i];
            for c in 0..3 {
                direct[c] += gain * fraction[c];
            }
            if p == 0 {
                input = value;
            }
        }
        let uv = self.uv.at(hit.surface as usize, hit.u, hit.v);
        let indirect = sample(self.patches, &self.indirect, hit);
        let reflectance = self.coating.at(hit.surface as usize, hit.u, hit.v);
        PointLight {
            radiosity: std::array::from_fn(|c| reflectance[c] * (direct[c] + indirect[c])),
            reflectance,
            uv,
            input,
        }
    }

    /// The delivered light at every hit (`None` where a pixel sees no screen).
    pub fn render(&self, hits: &[Option<Hit>]) -> Vec<Option<PointLight>> {
        hits.par_iter()
            .map(|hit| hit.as_ref().map(|h| self.at(h)))
            .collect()
    }
}
