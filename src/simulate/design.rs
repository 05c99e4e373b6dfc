//! The maps a designer reads an installation by, whatever it shows: how bright each patch
//! can be, how much contrast it can reach, and how fine the projectors' pixels are there.
//! Unlike the planning tools in use, the brightness and contrast include the light the
//! screens throw onto each other.
//!
//! * luminance at full white: every projector at white, no UV, radiosity solved, `B / pi`
//!   (cd/m^2 when the projectors are given in lumens; foot-lamberts are cd/m^2 / 3.426);
//! * contrast: that white against the darkest the patch can be while the rest of the
//!   screen stays white — the projectors at black on it, and the light the white screen
//!   throws onto it (`r (F B_white + black)`): what washes a dark region out. Without the
//!   coating the patch reflects with `r_max`, with it with `r_min` (fully darkened: the
//!   most the coating can add). (All projectors at white against all at black is `1 / b`
//!   on every patch when the projectors share a black level `b`, bounces and all, since the
//!   light is linear: it says nothing about the room.)
//! * pixel density: the finest projector's pixels per centimetre on the patch (its pixels'
//!   footprints on the patch, summed), and per degree seen from the viewer (one degree spans
//!   `d pi / 180` at distance `d`, stretched by `1 / sqrt(cos)` for a surface seen
//!   obliquely: the geometric mean of the two directions).

use anyhow::Result;
use serde::Serialize;

use super::Simulator;
use crate::model::RgbField;
use crate::model::transport::{LightTransport, radiosity};

/// Per-patch design maps.
#[derive(Clone, Debug)]
pub struct DesignMaps {
    /// Luminance with every projector at full white, bounced light included.
    pub white_luminance: Vec<f64>,
    /// White against a black patch amid white, no coating.
    pub contrast_uncoated: Vec<f64>,
    /// The same with the black patch's coating fully darkened.
    pub contrast_coated: Vec<f64>,
    /// The finest projector's pixels per centimetre (0 where none lands).
    pub pixels_per_cm: Vec<f64>,
    /// The same per degree of the viewer's field (0 where the viewer does not see it).
    pub pixels_per_degree: Vec<f64>,
}

/// Minimum, median and maximum of a map over the patches where it is defined.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Range {
    /// Smallest value.
    pub min: f64,
    /// Median.
    pub median: f64,
    /// Largest value.
    pub max: f64,
}

impl Range {
    /// The range of the positive, finite `values` (all zero when there are none).
    pub fn of(values: &[f64]) -> Self {
        let mut v: Vec<f64> = values
            .iter()
            .copied()
            .filter(|x| x.is_finite() && *x > 0.0)
            .collect();
        if v.is_empty() {
            return Self {
                min: 0.0,
                median: 0.0,
                max: 0.0,
            };
        }
        v.sort_by(f64::total_cmp);
        Self {
            min: v[0],
            median: v[v.len() / 2],
            max: v[v.len() - 1],
        }
    }
}

/// What `report.json` says of the design maps.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct DesignSummary {
    /// Luminance at full white (cd/m^2 when the scene's projectors are in lumens).
    pub white_luminance: Range,
    /// Contrast without the coating.
    pub contrast_uncoated: Range,
    /// Contrast with a fully darkened coating.
    pub contrast_coated: Range,
    /// Pixels per centimetre.
    pub pixels_per_cm: Range,
    /// Pixels per degree from the viewer.
    pub pixels_per_degree: Range,
}

impl DesignMaps {
    /// Computes the maps of `simulator`'s scene.
    pub fn new(simulator: &Simulator) -> Result<Self> {
        let transport = &simulator.transport;
        let installation = &transport.installation;
        let blend = &transport.blend;
        let n = installation.patches.len();
        let material = &installation.material;
        let luminance = |v: [f64; 3]| 0.2126 * v[0] + 0.7152 * v[1] + 0.0722 * v[2];
        let uncoated = RgbField::filled(n, material.r_max);
        let emission = RgbField::from_fn(n, |c, x| uncoated[c][x] * blend.irradiance(x, 1.0));
        let (white, _) = radiosity::forward(
            transport.form_factors.as_ref(),
            &uncoated,
            &emission,
            None,
            &installation.solver,
        )?;
        let bounced = LightTransport::product(transport.form_factors.as_ref(), &white);
        let black = |x: usize, r: [f64; 3]| {
            let floor = blend.irradiance(x, 0.0);
            luminance(std::array::from_fn(|c| r[c] * (bounced[c][x] + floor)))
        };
        let white: Vec<f64> = (0..n)
            .map(|x| luminance(std::array::from_fn(|c| white[c][x])))
            .collect();
        let ratio = |w: f64, b: f64| if b > 0.0 { w / b } else { 0.0 };
        let black_uncoated: Vec<f64> = (0..n).map(|x| black(x, material.r_max)).collect();
        let black_coated: Vec<f64> = (0..n).map(|x| black(x, material.r_min)).collect();
        // Pixels per patch: each pixel's footprint shared among the patches it covers (a
        // count of pixel centres would alias between the two grids).
        let mut pixels = vec![vec![0.0f64; n]; simulator.footprints.len()];
        for (p, footprints) in simulator.footprints.iter().enumerate() {
            for (i, footprint) in footprints.pixels.iter().enumerate() {
                if footprint.is_some() {
                    for &(x, share) in footprints.shares(i) {
                        pixels[p][x as usize] += f64::from(share);
                    }
                }
            }
        }
        let patches = &installation.patches;
        let pixels_per_cm: Vec<f64> = (0..n)
            .map(|x| {
                let area_cm2 = patches.areas[x] * 1e4;
                pixels
                    .iter()
                    .map(|count| (count[x] / area_cm2).sqrt())
                    .fold(0.0, f64::max)
            })
            .collect();
        let viewer = &installation.viewer;
        let pixels_per_degree = (0..n)
            .map(|x| {
                let (centre, normal) = (patches.centres[x], patches.normals[x]);
                if !viewer.sees_front(centre, normal) {
                    return 0.0;
                }
                let to_eye = viewer.position - centre;
                let distance_cm = to_eye.length() * 100.0;
                let cosine = normal.dot(to_eye.normalize()).max(1e-3);
                pixels_per_cm[x] * distance_cm * std::f64::consts::PI / 180.0 / cosine.sqrt()
            })
            .collect();
        Ok(Self {
            white_luminance: white.iter().map(|b| b / std::f64::consts::PI).collect(),
            contrast_uncoated: (0..n).map(|x| ratio(white[x], black_uncoated[x])).collect(),
            contrast_coated: (0..n).map(|x| ratio(white[x], black_coated[x])).collect(),
            pixels_per_cm,
            pixels_per_degree,
        })
    }

    /// The maps' ranges.
    pub fn summary(&self) -> DesignSummary {
        DesignSummary {
            white_luminance: Range::of(&self.white_luminance),
            contrast_uncoated: Range::of(&self.contrast_uncoated),
            contrast_coated: Range::of(&self.contrast_coated),
            pixels_per_cm: Range::of(&self.pixels_per_cm),
            pixels_per_degree: Range::of(&self.pixels_per_degree),
        }
    }

    /// The maps on the 0–255 scale their images use (luminance and pixel density from 0 to
    /// their largest value, both contrasts on one log scale from 1 to the largest), as
    /// fields to interpolate: white luminance, contrast coated and uncoated, pixel density.
    pub fn display_fields(&self) -> [RgbField; 4] {
        let n = self.white_luminance.len();
        let linear = |values: &[f64]| {
            let peak = values
                .iter()
                .cloned()
                .fold(0.0, f64::max)
                .max(f64::MIN_POSITIVE);
            RgbField::from_fn(n, |_, x| 255.0 * values[x] / peak)
        };
        let contrast_peak = self
            .contrast_coated
            .iter()
            .chain(&self.contrast_uncoated)
            .cloned()
            .fold(1.0, f64::max);
        let log = |values: &[f64]| {
            let top = contrast_peak.ln().max(f64::MIN_POSITIVE);
            RgbField::from_fn(n, |_, x| 255.0 * values[x].max(1.0).ln() / top)
        };
        [
            linear(&self.white_luminance),
            log(&self.contrast_coated),
            log(&self.contrast_uncoated),
            linear(&self.pixels_per_cm),
        ]
    }

    /// The maps as named per-patch columns, in the order of `design_maps.npy`.
    pub fn columns(&self) -> [(&'static str, &[f64]); 5] {
        [
            ("white_luminance", &self.white_luminance),
            ("contrast_uncoated", &self.contrast_uncoated),
            ("contrast_coated", &self.contrast_coated),
            ("pixels_per_cm", &self.pixels_per_cm),
            ("pixels_per_degree", &self.pixels_per_degree),
        ]
    }
}
