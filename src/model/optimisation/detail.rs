//! The target's detail finer than the patches, as a patch-level objective can weigh it.
//!
//! The projector images carry the target's detail on top of each patch's light (see
//! [`crate::delivery`]): a pixel at a point `y` gets the direct irradiance of the patch
//! solution there plus `d(y) / r(y)`, where `d(y) = T(y) - T~(y)` (radiosity) is the sharp
//! target less its patch-level interpolation and `r(y)` the coating's reflectance there.
//! In radiosity, the pixel can add at most its headroom above, `r(y) (G1(y) - D(y))` (its
//! light at full white, less the direct irradiance `D` the patch solution puts there), and
//! take away at most its headroom below, `r(y) (D(y) - G0(y))` (down to black); `r`, `D`,
//! `G1` and `G0` are interpolated between patch centres, as the images are composed.
//! Detail beyond the headroom is clipped, and the image loses it. So a patch-level solution
//! that spends the headroom on its mean light (a dark coating, the projector near full
//! white) can reach a lower per-patch MSE and deliver a worse image.
//!
//! [`SubPatchDetail`] keeps the detail of every viewer pixel that sees a patch, with the
//! pixel's interpolation weights, so that the clipped detail
//! `P = sum_x (1/n_x) sum_{y in x} [max(0, d(y) - h+(y))^2 + max(0, -d(y) - h-(y))^2]`
//! (the mean over each patch's `n_x` pixels, summed over the patches) and its slopes in
//! every patch's `r` and `D` cost one pass over the pixels. Added to the per-patch squared
//! error, it makes the objective the image's squared error within each patch, but for the
//! light the patch balance moves from the clipped pixels to the others so that the patch
//! keeps its mean (at most `P k / (n - k)` with `k` of a patch's `n` pixels clipped: of
//! second order in the clipped fraction, left out). The balance is also why there is no
//! cross term with the patch's own error: the clipped light does not change its mean.

use rayon::prelude::*;

use crate::field::RgbField;

/// The detail of the viewer pixels that see a patch, with each pixel's interpolation
/// weights (radiosity units).
#[derive(Clone, Debug)]
pub struct SubPatchDetail {
    pixels: Vec<DetailPixel>,
    /// Viewer pixels that see each patch.
    counts: Vec<usize>,
}

/// One viewer pixel: the patch it sees, the four patches its point interpolates between
/// with their weights, and the target's detail there.
#[derive(Clone, Copy, Debug)]
struct DetailPixel {
    patch: u32,
    taps: [(u32, f32); 4],
    detail: [f32; 3],
}

/// The patch solution's fields the clipped detail depends on, per patch and channel.
#[derive(Clone, Copy)]
pub struct PatchLight<'a> {
    /// The coating's reflectance `r`.
    pub reflectance: &'a RgbField,
    /// The direct irradiance `D = E / r`.
    pub irradiance: &'a RgbField,
    /// The direct irradiance at black, `G0`, per patch.
    pub black: &'a [f64],
    /// The irradiance above black the projectors can add, `G1 - G0`, per patch.
    pub span: &'a [f64],
}

/// The clipped detail at a patch solution, with its slopes.
#[derive(Clone, Debug)]
pub struct ClippedDetail {
    /// `P`.
    pub penalty: f64,
    /// `dP/dr` per patch and channel, at fixed `D`.
    pub by_reflectance: RgbField,
    /// `dP/dD` per patch and channel, at fixed `r`.
    pub by_irradiance: RgbField,
}

impl SubPatchDetail {
    /// Collects the detail of every viewer pixel that sees a patch, for `n` patches: the
    /// patch, the bilinear taps of its point (as [`taps`](crate::imaging::render::taps)
    /// gives them) and the detail `d`. Non-finite detail is left out.
    pub fn new(
        n: usize,
        pixels: impl IntoIterator<Item = (usize, [(usize, f64); 4], [f64; 3])>,
    ) -> Self {
        let pixels: Vec<DetailPixel> = pixels
            .into_iter()
            .filter(|(x, taps, detail)| {
                *x < n && taps.iter().all(|&(i, _)| i < n) && detail.iter().all(|d| d.is_finite())
            })
            .map(|(x, taps, detail)| DetailPixel {
                patch: x as u32,
                taps: taps.map(|(i, w)| (i as u32, w as f32)),
                detail: detail.map(|d| d as f32),
            })
            .collect();
        let mut counts = vec![0; n];
        for pixel in &pixels {
            counts[pixel.patch as usize] += 1;
        }
        Self { pixels, counts }
    }

    /// The number of patches.
    pub fn n(&self) -> usize {
        self.counts.len()
    }

    /// The clipped detail `P` at the patch solution `light`; with `slopes`, also its
    /// slopes (else they are zero).
    pub fn clipped(&self, light: &PatchLight, slopes: bool) -> ClippedDetail {
        let n = self.n();
        let interpolate = |taps: &[(u32, f32); 4], field: &[f64]| -> f64 {
            taps.iter()
                .map(|&(i, w)| f64::from(w) * field[i as usize])
                .sum()
        };
        let zeros = || {
            (
                0.0,
                RgbField::zeros(if slopes { n } else { 0 }),
                RgbField::zeros(if slopes { n } else { 0 }),
            )
        };
        // Summed in fixed chunks, then in their order: the result does not depend on how the
        // threads split the work. A few chunks per thread at a time, so that the partial
        // slopes (two fields of every patch per chunk) are not all held at once.
        const CHUNK: usize = 1 << 14;
        let group = CHUNK * 2 * rayon::current_num_threads().max(1);
        let (mut penalty, mut by_reflectance, mut by_irradiance) = zeros();
        for pixels in self.pixels.chunks(group) {
            let parts: Vec<(f64, RgbField, RgbField)> = pixels
                .par_chunks(CHUNK)
                .map(|chunk| {
                    let (mut penalty, mut by_r, mut by_d) = zeros();
                    for pixel in chunk {
                        let weight = 1.0 / self.counts[pixel.patch as usize] as f64;
                        let black = interpolate(&pixel.taps, light.black);
                        let white = black + interpolate(&pixel.taps, light.span);
                        for c in 0..3 {
                            let r = interpolate(&pixel.taps, &light.reflectance[c]);
                            let d_y = interpolate(&pixel.taps, &light.irradiance[c]);
                            let detail = f64::from(pixel.detail[c]);
                            let above = (detail - r * (white - d_y)).max(0.0);
                            let below = (-detail - r * (d_y - black)).max(0.0);
                            if above == 0.0 && below == 0.0 {
                                continue;
                            }
                            penalty += weight * (above * above + below * below);
                            if slopes {
                                let dr =
                                    -2.0 * weight * (above * (white - d_y) + below * (d_y - black));
                                let dd = 2.0 * weight * r * (above - below);
                                for &(i, w) in &pixel.taps {
                                    by_r[c][i as usize] += f64::from(w) * dr;
                                    by_d[c][i as usize] += f64::from(w) * dd;
                                }
                            }
                        }
                    }
                    (penalty, by_r, by_d)
                })
                .collect();
            for (p, r, d) in parts {
                penalty += p;
                if slopes {
                    add_to(&mut by_reflectance, &r);
                    add_to(&mut by_irradiance, &d);
                }
            }
        }
        ClippedDetail {
            penalty,
            by_reflectance,
            by_irradiance,
        }
    }
}

/// `sum += part`, patch by patch.
fn add_to(sum: &mut RgbField, part: &RgbField) {
    for c in 0..3 {
        for (a, b) in sum[c].iter_mut().zip(&part[c]) {
            *a += b;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three patches in a row; pixels on patches 0 and 2 interpolate towards patch 1.
    /// Its patches' black irradiance and span.
    fn setup() -> (SubPatchDetail, Vec<f64>, Vec<f64>) {
        let values = [0.3, -0.2, 0.05, 0.0, 0.7, -0.9, 0.12];
        let pixels = values
            .iter()
            .enumerate()
            .map(|(k, &d)| {
                let w = 0.1 * k as f64;
                (
                    0,
                    [(0, 1.0 - w), (1, w), (0, 0.0), (1, 0.0)],
                    [d, 2.0 * d, -d],
                )
            })
            .chain(
                [0.4, 0.4, -0.1]
                    .iter()
                    .map(|&d| (2, [(2, 0.8), (1, 0.2), (2, 0.0), (2, 0.0)], [d; 3])),
            );
        (
            SubPatchDetail::new(3, pixels),
            vec![0.01, 0.012, 0.009],
            vec![0.99, 1.188, 0.891],
        )
    }

    fn light_at<'a>(
        r: &'a RgbField,
        d: &'a RgbField,
        black: &'a [f64],
        span: &'a [f64],
    ) -> PatchLight<'a> {
        PatchLight {
            reflectance: r,
            irradiance: d,
            black,
            span,
        }
    }

    #[test]
    fn the_clipped_detail_is_its_definition_with_its_slopes() {
        let (detail, black, span) = setup();
        let r = RgbField::from_fn(3, |c, x| 0.5 + 0.1 * c as f64 + 0.05 * x as f64);
        let d = RgbField::from_fn(3, |c, x| 0.7 + 0.05 * c as f64 - 0.1 * x as f64);
        let at = detail.clipped(&light_at(&r, &d, &black, &span), true);
        // The definition, pixel by pixel: patch 0's first pixel (weight 0 on patch 1) in
        // channel 0, detail 0.3, headroom above 0.5 (1.0 - 0.7) = 0.15: 0.15 clipped of 7.
        let first_above = (0.3f64 - 0.5 * (1.0 - 0.7)).max(0.0);
        assert!(first_above > 0.0);
        assert!(at.penalty >= first_above * first_above / 7.0);
        // Slopes against central differences.
        let h = 1e-7;
        for c in 0..3 {
            for x in 0..3 {
                let moved = |field: &RgbField, by: f64| {
                    let mut f = field.clone();
                    f[c][x] += by;
                    f
                };
                let numeric_r = (detail
                    .clipped(&light_at(&moved(&r, h), &d, &black, &span), false)
                    .penalty
                    - detail
                        .clipped(&light_at(&moved(&r, -h), &d, &black, &span), false)
                        .penalty)
                    / (2.0 * h);
                let numeric_d = (detail
                    .clipped(&light_at(&r, &moved(&d, h), &black, &span), false)
                    .penalty
                    - detail
                        .clipped(&light_at(&r, &moved(&d, -h), &black, &span), false)
                        .penalty)
                    / (2.0 * h);
                assert!(
                    (at.by_reflectance[c][x] - numeric_r).abs() < 1e-6,
                    "dr[{c}][{x}]: {} vs {numeric_r}",
                    at.by_reflectance[c][x]
                );
                assert!(
                    (at.by_irradiance[c][x] - numeric_d).abs() < 1e-6,
                    "dD[{c}][{x}]: {} vs {numeric_d}",
                    at.by_irradiance[c][x]
                );
            }
        }
        assert!(at.by_irradiance.values().any(|v| v != 0.0));
    }

    #[test]
    fn a_pixel_takes_what_the_memory_estimate_counts() {
        // `scene::memory` counts 48 bytes per viewer pixel for the detail.
        assert_eq!(std::mem::size_of::<DetailPixel>(), 48);
    }

    #[test]
    fn the_clipped_detail_sums_each_patch_s_mean_over_its_pixels() {
        // One patch, its pixels at its centre: headroom above r (G1 - D), below r (D - G0).
        let detail = SubPatchDetail::new(
            1,
            [0.4, -0.5, 0.1, 0.0].map(|d| (0, [(0, 1.0), (0, 0.0), (0, 0.0), (0, 0.0)], [d; 3])),
        );
        let r = RgbField::filled(1, [0.5; 3]);
        let d = RgbField::filled(1, [0.6; 3]);
        let (black, span) = ([0.0], [1.0]);
        let at = detail.clipped(&light_at(&r, &d, &black, &span), false);
        // Above: 0.4 - 0.2 = 0.2; below: 0.5 - 0.3 = 0.2; of four pixels, per channel.
        let expected = 3.0 * (0.2f64 * 0.2 + 0.2 * 0.2) / 4.0;
        assert!(
            (at.penalty - expected).abs() < 1e-6,
            "{} vs {expected}",
            at.penalty
        );
        // Headroom beyond the largest detail clips nothing.
        let d = RgbField::filled(1, [0.5; 3]);
        let r = RgbField::filled(1, [1.2; 3]);
        assert_eq!(
            detail
                .clipped(&light_at(&r, &d, &black, &span), false)
                .penalty,
            0.0
        );
    }
}
