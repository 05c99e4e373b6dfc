//! Error measures between what the viewer perceives and the target.
//!
//! * Per-patch MSE on the 0–255 scale (paper Table 1): mean over patches and channels of
//!   `(255 (B - B~) / s)^2`.
//! * SSIM (Wang, Bovik, Sheikh, Simoncelli 2004) between two images: Gaussian window
//!   sigma 1.5 truncated at 3.5 sigma (11 x 11), K1 = 0.01, K2 = 0.03, population
//!   covariances, borders mirrored, the map's 5-pixel border excluded from the mean, and
//!   colour channels averaged: the conventions of scikit-image's `structural_similarity(
//!   gaussian_weights=True, sigma=1.5, use_sample_covariance=False)`, against which the
//!   tests check it.

use rayon::prelude::*;

use crate::field::RgbField;

/// Per-patch MSE on the 0–255 scale of radiosity `b` against target `target`, with white at
/// radiosity `white`.
pub fn patch_mse(b: &RgbField, target: &RgbField, white: f64) -> f64 {
    let n = b[0].len();
    if n == 0 {
        return 0.0;
    }
    let scale = 255.0 / white;
    let sum: f64 = (0..3)
        .map(|c| {
            b[c].iter()
                .zip(&target[c])
                .map(|(x, t)| {
                    let e = (x - t) * scale;
                    e * e
                })
                .sum::<f64>()
        })
        .sum();
    sum / (3 * n) as f64
}

/// A single-channel image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Values, row-major from the top-left.
    pub data: Vec<f64>,
}

fn gaussian_kernel(sigma: f64, truncate: f64) -> Vec<f64> {
    let radius = (truncate * sigma + 0.5) as i64;
    let mut k: Vec<f64> = (-radius..=radius)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    k
}

/// Index into [0, n) mirrored with the edge repeated (`d c b a | a b c d | d c b a`).
fn reflect(i: i64, n: i64) -> usize {
    let period = 2 * n;
    let m = i.rem_euclid(period);
    (if m < n { m } else { period - 1 - m }) as usize
}

/// `plane` convolved with `kernel` along rows, then along columns, mirrored at the borders.
/// Away from the left and right borders, and in the column pass everywhere, each tap is
/// added to a whole run of pixels at once: contiguous memory for the SIMD units, and per
/// pixel the same additions in the same order as a tap-by-tap sum (which starts at -0.0),
/// so the result is that sum's to the bit.
fn filter(plane: &Plane, kernel: &[f64]) -> Vec<f64> {
    let (w, h) = (plane.width, plane.height);
    let (taps, r) = (kernel.len(), kernel.len() / 2);
    let mirrored = |x: usize, k: usize, n: usize| reflect(x as i64 + k as i64 - r as i64, n as i64);
    let mut rows = vec![0.0; plane.data.len()];
    rows.par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let source = &plane.data[y * w..(y + 1) * w];
            let interior = if w >= taps { r..w - r } else { 0..0 };
            for (x, out) in row.iter_mut().enumerate() {
                if !interior.contains(&x) {
                    *out = kernel
                        .iter()
                        .enumerate()
                        .map(|(k, kv)| kv * source[mirrored(x, k, w)])
                        .sum();
                }
            }
            if interior.is_empty() {
                return;
            }
            let inside = &mut row[interior];
            inside.fill(-0.0);
            for (k, kv) in kernel.iter().enumerate() {
                for (out, v) in inside.iter_mut().zip(&source[k..]) {
                    *out += kv * v;
                }
            }
        });
    let mut out = vec![-0.0; plane.data.len()];
    out.par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            for (k, kv) in kernel.iter().enumerate() {
                let j = mirrored(y, k, h);
                for (value, v) in row.iter_mut().zip(&rows[j * w..(j + 1) * w]) {
                    *value += kv * v;
                }
            }
        });
    out
}

/// SSIM's Gaussian window: sigma 1.5 pixels, truncated at 3.5 sigma.
const SSIM_SIGMA: f64 = 1.5;
const SSIM_TRUNCATE: f64 = 3.5;

/// The smallest image side SSIM is defined on: its window (11 pixels) must fit whole.
pub const SSIM_MIN_SIDE: usize = 2 * (SSIM_TRUNCATE * SSIM_SIGMA + 0.5) as usize + 1;

/// Mean SSIM of two same-sized single-channel images with the given data range; NaN when
/// a side is shorter than [`SSIM_MIN_SIDE`] (the window fits nowhere, so SSIM says nothing;
/// scenes refuse such viewers).
///
/// # Panics
/// If the sizes differ.
pub fn ssim_plane(a: &Plane, b: &Plane, data_range: f64) -> f64 {
    assert_eq!(
        (a.width, a.height),
        (b.width, b.height),
        "SSIM needs equal sizes"
    );
    let kernel = gaussian_kernel(SSIM_SIGMA, SSIM_TRUNCATE);
    let product = |p: &Plane, q: &Plane| Plane {
        width: p.width,
        height: p.height,
        data: p.data.iter().zip(&q.data).map(|(x, y)| x * y).collect(),
    };
    let (ua, ub) = (filter(a, &kernel), filter(b, &kernel));
    let uaa = filter(&product(a, a), &kernel);
    let ubb = filter(&product(b, b), &kernel);
    let uab = filter(&product(a, b), &kernel);
    let c1 = (0.01 * data_range).powi(2);
    let c2 = (0.03 * data_range).powi(2);
    let pad = kernel.len() / 2;
    let (w, h) = (a.width, a.height);
    let mut sum = 0.0;
    let mut count = 0usize;
    for y in pad..h.saturating_sub(pad) {
        for x in pad..w.saturating_sub(pad) {
            let i = y * w + x;
            let (ma, mb) = (ua[i], ub[i]);
            let va = uaa[i] - ma * ma;
            let vb = ubb[i] - mb * mb;
            let cov = uab[i] - ma * mb;
            sum += ((2.0 * ma * mb + c1) * (2.0 * cov + c2))
                / ((ma * ma + mb * mb + c1) * (va + vb + c2));
            count += 1;
        }
    }
    if count == 0 {
        f64::NAN
    } else {
        sum / count as f64
    }
}

/// Mean SSIM over the three channels of two RGB images (`[r, g, b]` per pixel, row-major),
/// on the 0–255 scale.
pub fn ssim_rgb(a: &[[f64; 3]], b: &[[f64; 3]], width: usize, height: usize) -> f64 {
    (0..3)
        .map(|c| {
            let plane = |img: &[[f64; 3]]| Plane {
                width,
                height,
                data: img.iter().map(|p| p[c]).collect(),
            };
            ssim_plane(&plane(a), &plane(b), 255.0)
        })
        .sum::<f64>()
        / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(name: &str) -> image::DynamicImage {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../assets/targets")
            .join(name);
        image::open(path).unwrap()
    }

    /// The filter against a per-pixel sum over mirrored taps, on sizes narrower than the
    /// kernel, as wide as it and wider.
    #[test]
    fn the_filter_is_the_mirrored_convolution() {
        let kernel = gaussian_kernel(1.5, 3.5);
        let r = (kernel.len() / 2) as i64;
        for (w, h) in [(1, 1), (3, 5), (11, 11), (12, 7), (40, 13)] {
            let data: Vec<f64> = (0..w * h).map(|i| ((i * 37) % 101) as f64 - 50.0).collect();
            let plane = Plane {
                width: w,
                height: h,
                data: data.clone(),
            };
            let filtered = filter(&plane, &kernel);
            for y in 0..h {
                for x in 0..w {
                    let mut expected = 0.0;
                    for (i, ki) in kernel.iter().enumerate() {
                        let yy = reflect(y as i64 + i as i64 - r, h as i64);
                        let row: f64 = kernel
                            .iter()
                            .enumerate()
                            .map(|(k, kv)| {
                                kv * data[yy * w + reflect(x as i64 + k as i64 - r, w as i64)]
                            })
                            .sum();
                        expected += ki * row;
                    }
                    let got = filtered[y * w + x];
                    assert!(
                        (got - expected).abs() <= 1e-12 * expected.abs().max(1.0),
                        "{w} x {h} at ({x}, {y}): {got} vs {expected}"
                    );
                }
            }
        }
    }

    /// Reference values from scikit-image 0.26 `structural_similarity(x, y,
    /// gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=255)` on the
    /// same crops and distortions.
    #[test]
    fn ssim_is_undefined_where_its_window_does_not_fit() {
        let plane = |w: usize, h: usize| Plane {
            width: w,
            height: h,
            data: (0..w * h).map(|i| (i % 7) as f64 * 30.0).collect(),
        };
        assert_eq!(SSIM_MIN_SIDE, 11);
        let (short, fits) = (plane(40, 10), plane(40, 11));
        let darker = |p: &Plane| Plane {
            data: p.data.iter().map(|v| v * 0.5).collect(),
            ..p.clone()
        };
        assert!(ssim_plane(&short, &darker(&short), 255.0).is_nan());
        let s = ssim_plane(&fits, &darker(&fits), 255.0);
        assert!(s.is_finite() && s < 1.0, "{s}");
    }

    #[test]
    fn ssim_matches_scikit_image() {
        let camera = load("camera.png").to_luma8();
        let (w, h) = (128usize, 96usize);
        let x: Vec<f64> = (0..h)
            .flat_map(|i| (0..w).map(move |j| (i, j)))
            .map(|(i, j)| f64::from(camera.get_pixel(200 + j as u32, 100 + i as u32)[0]))
            .collect();
        let y: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(k, &v)| {
                let (i, j) = ((k / w) as f64, (k % w) as f64);
                (v * 0.7 + 30.0 + 20.0 * (i / 7.0).sin() * (j / 5.0).cos())
                    .round_ties_even()
                    .clamp(0.0, 255.0)
            })
            .collect();
        let inverted: Vec<f64> = x.iter().map(|v| 255.0 - v).collect();
        let plane = |data: Vec<f64>| Plane {
            width: w,
            height: h,
            data,
        };
        let s = ssim_plane(&plane(x.clone()), &plane(y), 255.0);
        assert!((s - 0.8590286491644131).abs() < 1e-9, "{s}");
        let s = ssim_plane(&plane(x.clone()), &plane(inverted), 255.0);
        assert!((s - -0.2945160565028967).abs() < 1e-9, "{s}");
        assert!((ssim_plane(&plane(x.clone()), &plane(x), 255.0) - 1.0).abs() < 1e-12);

        let coffee = load("coffee.png").to_rgb8();
        let (w, h) = (100usize, 64usize);
        let mut a = Vec::new();
        let mut b = Vec::new();
        for i in 0..h {
            for j in 0..w {
                let p = coffee.get_pixel(80 + j as u32, 50 + i as u32);
                let original: [f64; 3] = std::array::from_fn(|c| f64::from(p[c]));
                a.push(original);
                b.push(std::array::from_fn(|c| {
                    (original[c] * 0.9 + 10.0 * (i as f64 / 3.0 + c as f64).sin())
                        .round_ties_even()
                        .clamp(0.0, 255.0)
                }));
            }
        }
        let s = ssim_rgb(&a, &b, w, h);
        assert!((s - 0.9315316668896632).abs() < 1e-9, "{s}");
    }

    #[test]
    fn mse_is_on_the_0_255_scale() {
        let b = RgbField::from_fn(2, |_, x| [1.0, 2.0][x]);
        let t = RgbField::filled(2, [1.0; 3]);
        // Errors of 0 and 1 radiosity unit with white = 2: 0 and 127.5 on the 0-255 scale.
        assert!((patch_mse(&b, &t, 2.0) - 127.5 * 127.5 / 2.0).abs() < 1e-9);
    }
}
