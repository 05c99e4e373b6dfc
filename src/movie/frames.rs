//! A movie's frames: a folder of PNG/JPEG files (sorted by name, one per frame), an
//! animated GIF or APNG (each frame held for its delay, sampled at the movie's rate), or one
//! still held for `--duration` seconds. Frames are resampled to the viewer's resolution as
//! they are read, and identical frames share one content (a held still is one content).

use anyhow::{Context, Result, bail};
use image::{AnimationDecoder, Rgb32FImage, RgbaImage};
use std::collections::HashMap;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use crate::simulate::{TargetImage, image_files, load_target, resample};

/// The most output frames a movie may have: about 9 hours at 30 fps. A frame count beyond
/// it is almost certainly a mistaken `--fps` or `--duration`.
pub const MAX_FRAMES: usize = 1_000_000;

/// A movie's frames at the viewer's resolution.
pub struct Frames {
    /// What the frames were read from.
    pub source: String,
    /// Every distinct content, 0–255 RGB at the viewer's resolution.
    pub contents: Vec<Vec<[f64; 3]>>,
    /// A name per content (the file or the frame it first appeared as).
    pub names: Vec<String>,
    /// For every output frame, its content.
    pub content: Vec<usize>,
}

/// Reads the frames at `source` for a movie at `fps`, resampled to `width x height`.
/// `duration` holds a still (or loops an animation) for that many seconds.
pub fn read_frames(
    source: &Path,
    fps: f64,
    duration: Option<f64>,
    (width, height): (u32, u32),
) -> Result<Frames> {
    let mut frames = Frames {
        source: source.display().to_string(),
        contents: Vec::new(),
        names: Vec::new(),
        content: Vec::new(),
    };
    // Contents by the hash of their pixels; a hit is compared pixel for pixel, so two
    // different frames are never taken for one.
    let mut seen: HashMap<u64, Vec<usize>> = HashMap::new();
    let mut add = |frames: &mut Frames, name: String, image: Rgb32FImage| -> usize {
        let target = TargetImage {
            name: name.clone(),
            pixels: image,
        };
        let pixels = resample(&target, width, height);
        let mut hasher = std::collections::hash_map::DefaultHasher::new();
        for p in &pixels {
            for v in p {
                std::hash::Hash::hash(&v.to_bits(), &mut hasher);
            }
        }
        let candidates = seen.entry(std::hash::Hasher::finish(&hasher)).or_default();
        if let Some(&index) = candidates.iter().find(|&&i| frames.contents[i] == pixels) {
            return index;
        }
        frames.contents.push(pixels);
        frames.names.push(name);
        candidates.push(frames.contents.len() - 1);
        frames.contents.len() - 1
    };
    if source.is_dir() {
        if duration.is_some() {
            bail!(
                "{}: --duration holds a single image or loops an animation; a folder has one frame per file",
                source.display()
            );
        }
        for path in frame_files(source)? {
            let image = load_target(&path)?;
            let index = add(&mut frames, image.name, image.pixels);
            frames.content.push(index);
        }
        return Ok(frames);
    }
    let timed = match animation(source)? {
        Some(timed) => timed,
        None => {
            let image = load_target(source)?;
            let Some(duration) = duration else {
                bail!(
                    "{}: a single image needs --duration SECONDS (how long it is shown)",
                    source.display()
                );
            };
            vec![(image.pixels, duration)]
        }
    };
    let total: f64 = timed.iter().map(|(_, seconds)| seconds).sum();
    let length = duration.unwrap_or(total);
    let count = (length * fps).round();
    if !(count >= 1.0 && count <= MAX_FRAMES as f64) {
        bail!(
            "{}: {length} s at {fps} fps is {count} frames; between 1 and {MAX_FRAMES} are possible",
            source.display()
        );
    }
    let mut starts = Vec::with_capacity(timed.len());
    let mut at = 0.0;
    let mut indices = Vec::with_capacity(timed.len());
    for (k, (image, seconds)) in timed.into_iter().enumerate() {
        starts.push(at);
        at += seconds;
        indices.push(add(&mut frames, format!("{}#{k}", source.display()), image));
    }
    for k in 0..count as usize {
        // The middle of output frame k, in the (looped) animation's time.
        let t = ((k as f64 + 0.5) / fps) % total;
        let shown = starts.partition_point(|&s| s <= t).saturating_sub(1);
        frames.content.push(indices[shown]);
    }
    Ok(frames)
}

/// Whether `source` is a single still image (not a folder, GIF or APNG animation).
pub fn is_still(source: &Path) -> Result<bool> {
    Ok(!source.is_dir() && animation(source)?.is_none())
}

/// The frames of a folder: its PNG and JPEG files, sorted by name.
fn frame_files(folder: &Path) -> Result<Vec<PathBuf>> {
    let files = image_files(folder)?;
    if files.is_empty() {
        bail!("{}: no PNG or JPEG frames in this folder", folder.display());
    }
    if files.len() > MAX_FRAMES {
        bail!(
            "{}: {} frames; at most {MAX_FRAMES} are possible",
            folder.display(),
            files.len()
        );
    }
    Ok(files)
}

/// The frames of an animated GIF or APNG with the seconds each is shown; `None` for a
/// still image.
fn animation(path: &Path) -> Result<Option<Vec<(Rgb32FImage, f64)>>> {
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let open = || {
        std::fs::File::open(path)
            .map(BufReader::new)
            .with_context(|| format!("{}: cannot open the frames", path.display()))
    };
    let decoded: Vec<image::Frame> = match extension.as_str() {
        "gif" => image::codecs::gif::GifDecoder::new(open()?)
            .and_then(|d| d.into_frames().collect_frames())
            .with_context(|| format!("{}: not a readable GIF", path.display()))?,
        "png" | "apng" => {
            let decoder = image::codecs::png::PngDecoder::new(open()?)
                .with_context(|| format!("{}: not a readable PNG", path.display()))?;
            if !decoder.is_apng().unwrap_or(false) {
                return Ok(None);
            }
            decoder
                .apng()
                .and_then(|d| d.into_frames().collect_frames())
                .with_context(|| format!("{}: not a readable APNG", path.display()))?
        }
        _ => return Ok(None),
    };
    if decoded.is_empty() {
        bail!("{}: the animation has no frames", path.display());
    }
    let frames: Vec<(Rgb32FImage, f64)> = decoded
        .into_iter()
        .map(|frame| {
            let (numerator, denominator) = frame.delay().numer_denom_ms();
            let seconds = f64::from(numerator) / f64::from(denominator.max(1)) / 1e3;
            (rgb(frame.into_buffer()), seconds)
        })
        .collect();
    // Browsers show a frame without a delay for 0.1 s; so do we.
    Ok(Some(
        frames
            .into_iter()
            .map(|(image, seconds)| (image, if seconds > 0.0 { seconds } else { 0.1 }))
            .collect(),
    ))
}

/// RGBA composed over black, as a 0–255 float RGB image.
fn rgb(image: RgbaImage) -> Rgb32FImage {
    let (w, h) = image.dimensions();
    Rgb32FImage::from_fn(w, h, |x, y| {
        let p = image.get_pixel(x, y).0;
        let a = f32::from(p[3]) / 255.0;
        image::Rgb([0, 1, 2].map(|c| f32::from(p[c]) / 255.0 * a))
    })
}
