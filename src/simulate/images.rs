//! The images a simulation writes and the viewer shows: 8-bit encodings, difference maps
//! (paper Fig. 6) and pseudo-colour intensity maps.

use anyhow::Result;
use image::RgbImage;
use std::path::Path;

/// An 8-bit image of row-major 0–255 pixels (rounded, clamped).
///
/// # Panics
/// If `pixels` does not hold `width * height` pixels.
pub fn to_rgb_image(pixels: &[[f64; 3]], width: u32, height: u32) -> RgbImage {
    let data: Vec<u8> = pixels
        .iter()
        .flat_map(|p| p.map(|v| v.round().clamp(0.0, 255.0) as u8))
        .collect();
    RgbImage::from_raw(width, height, data).expect("buffer matches size")
}

/// Saves row-major 0–255 pixels as an image (the format from the extension).
pub fn save_rgb(path: &Path, pixels: &[[f64; 3]], width: u32, height: u32) -> Result<()> {
    Ok(to_rgb_image(pixels, width, height).save(path)?)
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
