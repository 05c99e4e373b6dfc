//! A movie's frames: a folder of PNG/JPEG files (sorted by name, one per frame), an
//! animated GIF or APNG (each frame held for its delay, sampled at the movie's rate), or one
//! still held for `--duration` seconds. Frames are resampled to the viewer's resolution as
//! they are read, and identical frames share one content (a held still is one content). A
//! run indexes its frames first (which content each shows), holding none, and reads a
//! frame again when it needs its pixels.

use anyhow::{Context, Result, bail};
use image::{AnimationDecoder, Rgb32FImage, RgbaImage};
use std::collections::HashMap;
use std::io::BufReader;
use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::simulate::{TargetImage, image_files, load_target, resample};

/// The most output frames a movie may have: about 9 hours at 30 fps. A frame count beyond
/// it is almost certainly a mistaken `--fps` or `--duration`.
pub const MAX_FRAMES: usize = 1_000_000;

/// A movie's frames indexed at the viewer's resolution, none held: what the live playback
/// plays, reading a content's first frame again when it first comes up.
pub struct IndexedFrames {
    /// Where the frames are read from.
    pub source: FrameSource,
    /// Which content every frame shows.
    pub index: FrameIndex,
    /// The resolution they are read at.
    pub size: (u32, u32),
}

/// Opens and indexes every frame at `source` for a movie at `fps`, resampled to
/// `width x height`. `duration` holds a still (or loops an animation) for that many seconds.
pub fn index_frames(
    source: &Path,
    fps: f64,
    duration: Option<f64>,
    size: (u32, u32),
) -> Result<IndexedFrames> {
    let source = FrameSource::open(source, fps, duration)?;
    let index = source.index(0..source.len(), size)?;
    Ok(IndexedFrames {
        source,
        index,
        size,
    })
}

/// A movie's frames opened and counted, not yet read: a folder's file names, or an
/// animation's (or a held still's) images and which one each output frame shows.
pub struct FrameSource {
    path: PathBuf,
    shown: Shown,
}

enum Shown {
    /// One file per output frame.
    Files(Vec<PathBuf>),
    /// Each output frame shows one of `images`.
    Timed {
        images: Vec<Rgb32FImage>,
        frames: Vec<usize>,
    },
}

impl FrameSource {
    /// Opens the frames at `source` for a movie at `fps`; `duration` holds a still (or loops
    /// an animation) for that many seconds. Refuses what cannot be a movie.
    pub fn open(source: &Path, fps: f64, duration: Option<f64>) -> Result<Self> {
        let path = source.to_path_buf();
        if source.is_dir() {
            if duration.is_some() {
                bail!(
                    "{}: --duration holds a single image or loops an animation; a folder has one frame per file",
                    source.display()
                );
            }
            let shown = Shown::Files(frame_files(source)?);
            return Ok(Self { path, shown });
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
        for (_, seconds) in &timed {
            starts.push(at);
            at += seconds;
        }
        let frames = (0..count as usize)
            .map(|k| {
                // The middle of output frame k, in the (looped) animation's time.
                let t = ((k as f64 + 0.5) / fps) % total;
                starts.partition_point(|&s| s <= t).saturating_sub(1)
            })
            .collect();
        let images = timed.into_iter().map(|(image, _)| image).collect();
        Ok(Self {
            path,
            shown: Shown::Timed { images, frames },
        })
    }

    /// Output frames in the movie.
    pub fn len(&self) -> usize {
        match &self.shown {
            Shown::Files(files) => files.len(),
            Shown::Timed { frames, .. } => frames.len(),
        }
    }

    /// Whether the movie has no frames (never: opening refuses that).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// What the frames were read from.
    pub fn name(&self) -> String {
        self.path.display().to_string()
    }

    /// Which content every output frame of `window` shows, at `width x height`, holding
    /// none of them: each frame is decoded once here and again when [`frame`](Self::frame)
    /// reads it, so that a movie of any length needs the memory of a few frames.
    pub fn index(&self, window: Range<usize>, (width, height): (u32, u32)) -> Result<FrameIndex> {
        let mut index = FrameIndex {
            first: window.start,
            content: Vec::with_capacity(window.len()),
            first_shown: Vec::new(),
            names: Vec::new(),
        };
        // Contents by the hash of their pixels; a hit is compared pixel for pixel with the
        // content's first frame, read again, so two different frames are never taken for
        // one.
        let mut seen: HashMap<u64, Vec<usize>> = HashMap::new();
        // An animation's image, once resampled, is its content wherever it is shown.
        let mut of_image: HashMap<usize, usize> = HashMap::new();
        for frame in window {
            if let Shown::Timed { frames, .. } = &self.shown
                && let Some(&content) = of_image.get(&frames[frame])
            {
                index.content.push(content);
                continue;
            }
            let (name, pixels, image) = self.image(frame)?;
            let pixels = resample(
                &TargetImage {
                    name: name.clone(),
                    pixels,
                },
                width,
                height,
            );
            let candidates = seen.entry(fingerprint(&pixels)).or_default();
            let mut found = None;
            for &candidate in candidates.iter() {
                if self.frame(index.first_shown[candidate], (width, height))? == pixels {
                    found = Some(candidate);
                    break;
                }
            }
            let content = found.unwrap_or_else(|| {
                candidates.push(index.first_shown.len());
                index.first_shown.push(frame);
                index.names.push(name);
                index.first_shown.len() - 1
            });
            if let Some(image) = image {
                of_image.insert(image, content);
            }
            index.content.push(content);
        }
        Ok(index)
    }

    /// Output frame `frame` (within `0..len()`), resampled to `width x height`.
    pub fn frame(&self, frame: usize, (width, height): (u32, u32)) -> Result<Vec<[f64; 3]>> {
        let (name, pixels, _) = self.image(frame)?;
        Ok(resample(&TargetImage { name, pixels }, width, height))
    }

    /// Output frame `frame` as read, with its name and, in an animation or a held still,
    /// which of its images it is.
    fn image(&self, frame: usize) -> Result<(String, Rgb32FImage, Option<usize>)> {
        Ok(match &self.shown {
            Shown::Files(files) => {
                let image = load_target(&files[frame])?;
                (image.name, image.pixels, None)
            }
            Shown::Timed { images, frames } => {
                let image = frames[frame];
                let name = format!("{}#{image}", self.path.display());
                (name, images[image].clone(), Some(image))
            }
        })
    }
}

/// Which content every output frame of a window of a movie shows.
pub struct FrameIndex {
    /// The first output frame indexed.
    pub first: usize,
    /// For every output frame from `first` on, its content.
    pub content: Vec<usize>,
    /// Per content, the first frame of the window that shows it.
    pub first_shown: Vec<usize>,
    /// A name per content (the file or the animation's image it first appeared as).
    pub names: Vec<String>,
}

impl FrameIndex {
    /// The content of output frame `frame` (one that was indexed).
    pub fn content_of(&self, frame: usize) -> usize {
        self.content[frame - self.first]
    }

    /// One past the last frame indexed.
    pub fn end(&self) -> usize {
        self.first + self.content.len()
    }
}

/// A hash of a frame's pixels, bit for bit.
fn fingerprint(pixels: &[[f64; 3]]) -> u64 {
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    for p in pixels {
        for v in p {
            std::hash::Hash::hash(&v.to_bits(), &mut hasher);
        }
    }
    std::hash::Hasher::finish(&hasher)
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

#[cfg(test)]
mod tests {
    use super::*;

    fn grey(path: &Path, level: u8) {
        image::RgbImage::from_pixel(8, 6, image::Rgb([level; 3]))
            .save(path)
            .unwrap();
    }

    #[test]
    fn a_window_of_a_folder_reads_only_its_own_files() {
        let dir = tempfile::tempdir().unwrap();
        // Frame 0 is not an image: only an index that includes it finds out.
        std::fs::write(dir.path().join("f0.png"), b"not a png").unwrap();
        for (k, level) in [(1, 10), (2, 200), (3, 10), (4, 90)] {
            grey(&dir.path().join(format!("f{k}.png")), level);
        }
        let source = FrameSource::open(dir.path(), 30.0, None).unwrap();
        assert_eq!(source.len(), 5);
        let index = source.index(1..4, (4, 3)).unwrap();
        assert_eq!(index.first, 1);
        assert_eq!(index.content, [0, 1, 0], "frames 1 and 3 are one content");
        assert_eq!(index.content_of(3), 0);
        assert_eq!(index.first_shown, [1, 2]);
        let error = source.index(0..5, (4, 3)).err().unwrap();
        assert!(format!("{error:#}").contains("f0.png"), "{error:#}");
    }

    #[test]
    fn equal_frames_are_one_content_and_read_again_as_they_were() {
        let dir = tempfile::tempdir().unwrap();
        let levels = [10, 200, 10, 90, 200];
        for (k, level) in levels.into_iter().enumerate() {
            grey(&dir.path().join(format!("f{k}.png")), level);
        }
        let source = FrameSource::open(dir.path(), 30.0, None).unwrap();
        let index = source.index(1..5, (4, 3)).unwrap();
        assert_eq!(index.content, [0, 1, 2, 0]);
        assert_eq!(index.first_shown, [1, 2, 3]);
        assert_eq!((index.content_of(4), index.end()), (0, 5));
        assert!(index.names[0].ends_with("f1.png"), "{:?}", index.names);
        for (frame, level) in levels.into_iter().enumerate() {
            let pixels = source.frame(frame, (4, 3)).unwrap();
            assert_eq!(pixels.len(), 12);
            assert!(
                pixels
                    .iter()
                    .flatten()
                    .all(|&v| (v - f64::from(level)).abs() < 1e-3)
            );
        }
    }

    #[test]
    fn a_window_of_a_held_still_is_its_frames_of_one_content() {
        let dir = tempfile::tempdir().unwrap();
        let still = dir.path().join("still.png");
        grey(&still, 128);
        assert!(
            FrameSource::open(&still, 10.0, None).is_err(),
            "a still needs a duration"
        );
        let indexed = index_frames(&still, 10.0, Some(2.0), (4, 3)).unwrap();
        assert_eq!(indexed.source.len(), 20);
        assert_eq!(indexed.index.first_shown, [0]);
        let index = indexed.source.index(5..10, (4, 3)).unwrap();
        assert_eq!((index.content, index.first_shown), (vec![0; 5], vec![5]));
        let pixels = indexed.source.frame(7, (4, 3)).unwrap();
        assert!(
            pixels.iter().flatten().all(|v| (v - 128.0).abs() < 1e-3),
            "{pixels:?}"
        );
    }
}
