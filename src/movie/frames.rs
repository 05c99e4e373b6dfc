//! A movie's frames: a folder of PNG/JPEG files (sorted by name, numbers by value, one per
//! frame), an animated GIF or APNG (each frame held for its delay, sampled at the movie's
//! rate), or one still held for `--duration` seconds. Frames are resampled to the viewer's
//! resolution as they are read, and identical frames share one content (a held still is
//! one content). A run indexes its frames first (which content each shows), decoding and
//! holding none, and decodes a frame when it needs its pixels.

use anyhow::{Context, Result, bail};
use image::{AnimationDecoder, Rgb32FImage, RgbaImage};
use std::collections::HashMap;
use std::io::BufReader;
use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::input::shown;
use crate::simulate::target::check_size;
use crate::simulate::{TargetImage, check_target, image_files, load_target, resample};

/// The most output frames a movie may have: about 9 hours at 30 fps. A frame count beyond
/// it is almost certainly a mistaken `--fps` or `--duration`.
pub const MAX_FRAMES: usize = 1_000_000;

/// A movie's frames indexed at the viewer's resolution, none held: what the live playback
/// plays, decoding a content's first frame when the content first comes up.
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
    let index = source.index(0..source.len())?;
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
    /// Each output frame shows one of `images` (an animation's distinct frames, or a held
    /// still).
    Timed {
        images: Vec<Held>,
        frames: Vec<usize>,
    },
}

/// An image a movie holds for its frames.
enum Held {
    /// An animation's frame composed onto its canvas, as decoded.
    Animation(RgbaImage),
    /// A still at the precision it was read with (a 16-bit still keeps its levels).
    Still(Rgb32FImage),
}

impl Held {
    /// The image as RGB on the 0–1 scale (an animation's frame composed over black).
    fn pixels(&self) -> Rgb32FImage {
        match self {
            Held::Animation(image) => crate::simulate::target::rgba8_over_black(image),
            Held::Still(image) => image.clone(),
        }
    }
}

impl FrameSource {
    /// Opens the frames at `source` for a movie at `fps`; `duration` holds a still (or loops
    /// an animation) for that many seconds. Refuses what cannot be a movie.
    pub fn open(source: &Path, fps: f64, duration: Option<f64>) -> Result<Self> {
        let path = source.to_path_buf();
        if !source.exists() {
            bail!(
                "{}: no such file or folder (a movie's frames are a folder of images, an animated GIF or APNG, or one image held for --duration)",
                source.display()
            );
        }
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
        // Played once, an animation longer than the most frames is refused as it is read.
        let longest = duration
            .is_none()
            .then_some((MAX_FRAMES as f64 + 0.5) / fps);
        let (images, timed) = match animation(source, longest)? {
            Some(Animation { images, shown }) => {
                // One frame is a still, whatever its file: played as an animation it would
                // last its delay (0.1 s where it has none), a few frames.
                if shown.len() == 1 && duration.is_none() {
                    bail!(
                        "{}: the animation has a single frame, a still: it needs --duration SECONDS (how long it is shown)",
                        source.display()
                    );
                }
                (images.into_iter().map(Held::Animation).collect(), shown)
            }
            None => {
                let image = load_target(source)?;
                let Some(duration) = duration else {
                    bail!(
                        "{}: a single image needs --duration SECONDS (how long it is shown)",
                        source.display()
                    );
                };
                (vec![Held::Still(image.pixels)], vec![(0, duration)])
            }
        };
        let total: f64 = timed.iter().map(|(_, seconds)| seconds).sum();
        let length = duration.unwrap_or(total);
        let count = (length * fps).round();
        if !(count >= 1.0 && count <= MAX_FRAMES as f64) {
            // Summed delays (0.2 + 0.2 + 0.2) to the microsecond, not 0.6000000000000001;
            // a length given as 1e308 or 1e-9 as it was given.
            let rounded = (length * 1e6).round() / 1e6;
            let seconds = if rounded.is_finite() && rounded != 0.0 {
                rounded
            } else {
                length
            };
            let frames = if count.is_finite() {
                shown(count)
            } else {
                format!("more than {MAX_FRAMES}")
            };
            bail!(
                "{}: {} s at {} fps is {frames} frames; between 1 and {MAX_FRAMES} are possible",
                source.display(),
                shown(seconds),
                shown(fps),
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
                timed[starts.partition_point(|&s| s <= t).saturating_sub(1)].0
            })
            .collect();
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

    /// Which content every output frame of `window` shows, holding none of them and
    /// decoding none: a folder's frames are one content when their files are equal byte
    /// for byte (each file is checked from its header to be an image we accept), an
    /// animation's when its images are equal pixel for pixel. A frame is decoded when
    /// [`frame`](Self::frame) reads it, so a movie of any length needs the memory of a
    /// few frames and decodes each distinct one about once.
    pub fn index(&self, window: Range<usize>) -> Result<FrameIndex> {
        let mut index = FrameIndex {
            first: window.start,
            content: Vec::with_capacity(window.len()),
            first_shown: Vec::new(),
        };
        match &self.shown {
            Shown::Files(files) => {
                // Contents by a hash of their bytes; a hit is compared in full, so two
                // different frames are never taken for one.
                let mut seen: HashMap<u64, Vec<usize>> = HashMap::new();
                let read = |path: &Path| {
                    crate::input::read_bytes(path, crate::input::MAX_IMAGE_BYTES)
                        .with_context(|| format!("{}: cannot read the frame", path.display()))
                };
                for frame in window {
                    let path = &files[frame];
                    check_target(path)?;
                    let bytes = read(path)?;
                    let candidates = seen.entry(fingerprint(&bytes)).or_default();
                    let mut found = None;
                    for &candidate in candidates.iter() {
                        if read(&files[index.first_shown[candidate]])? == bytes {
                            found = Some(candidate);
                            break;
                        }
                    }
                    let content = found.unwrap_or_else(|| {
                        candidates.push(index.first_shown.len());
                        index.first_shown.push(frame);
                        index.first_shown.len() - 1
                    });
                    index.content.push(content);
                }
            }
            Shown::Timed { frames, .. } => {
                // The images are distinct already: they were told apart as they were decoded.
                let mut of_image: HashMap<usize, usize> = HashMap::new();
                for frame in window {
                    let content = *of_image.entry(frames[frame]).or_insert_with(|| {
                        index.first_shown.push(frame);
                        index.first_shown.len() - 1
                    });
                    index.content.push(content);
                }
            }
        }
        Ok(index)
    }

    /// A checksum of what output frame `frame` shows (its file's bytes, or its image's
    /// pixels), the same in every run and on every machine: what a movie's state keeps to
    /// tell its movie from another.
    pub fn checksum_of(&self, frame: usize) -> Result<u32> {
        let crc = crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISO_HDLC);
        Ok(match &self.shown {
            Shown::Files(files) => {
                let path = &files[frame];
                let bytes = crate::input::read_bytes(path, crate::input::MAX_IMAGE_BYTES)
                    .with_context(|| format!("{}: cannot read the frame", path.display()))?;
                crc.checksum(&bytes)
            }
            Shown::Timed { images, frames } => match &images[frames[frame]] {
                Held::Animation(image) => crc.checksum(image.as_raw()),
                Held::Still(image) => {
                    let mut digest = crc.digest();
                    for value in image.as_raw() {
                        digest.update(&value.to_le_bytes());
                    }
                    digest.finalize()
                }
            },
        })
    }

    /// The size of output frame `frame`'s image as read (from a file's header).
    pub fn size_of(&self, frame: usize) -> Result<(u32, u32)> {
        Ok(match &self.shown {
            Shown::Files(files) => check_target(&files[frame])?,
            Shown::Timed { images, frames } => match &images[frames[frame]] {
                Held::Animation(image) => image.dimensions(),
                Held::Still(image) => image.dimensions(),
            },
        })
    }

    /// Output frame `frame` (within `0..len()`), resampled to `width x height`.
    pub fn frame(&self, frame: usize, (width, height): (u32, u32)) -> Result<Vec<[f64; 3]>> {
        Ok(resample(&self.image(frame)?, width, height))
    }

    /// Output frame `frame` as read, with its name.
    fn image(&self, frame: usize) -> Result<TargetImage> {
        Ok(match &self.shown {
            Shown::Files(files) => load_target(&files[frame])?,
            Shown::Timed { images, frames } => TargetImage {
                name: format!("{}#{}", self.path.display(), frames[frame]),
                pixels: images[frames[frame]].pixels(),
            },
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

/// A hash of what identifies a frame: its file's bytes, or its image's pixels' bits.
fn fingerprint(bytes: &[u8]) -> u64 {
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    std::hash::Hash::hash(bytes, &mut hasher);
    std::hash::Hasher::finish(&hasher)
}

/// Whether `source` is a single still image (not a folder, GIF or APNG animation). Reads
/// only the file's header.
pub fn is_still(source: &Path) -> Result<bool> {
    Ok(!source.is_dir() && animation_format(source)?.is_none())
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

/// The most bytes an animation's distinct frames may take as decoded (8-bit RGBA at the
/// animation's canvas size): 4 GiB, 500 distinct frames of 1920 x 1080. A movie longer than
/// that is read from a folder of frames, one frame at a time.
pub const MAX_ANIMATION_BYTES: u64 = 4 << 30;

/// How an animation is stored.
enum AnimationFormat {
    Gif,
    /// With its canvas, from the header that told it apart from a still PNG.
    Apng {
        width: u32,
        height: u32,
    },
}

/// Whether `path` is an animated GIF or APNG, from its name and header.
fn animation_format(path: &Path) -> Result<Option<AnimationFormat>> {
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    Ok(match extension.as_str() {
        "gif" => Some(AnimationFormat::Gif),
        "png" | "apng" => {
            use image::ImageDecoder;
            let decoder = image::codecs::png::PngDecoder::with_limits(
                open_frames(path)?,
                crate::input::image_limits(0),
            )
            .map_err(|e| unreadable(path, "not a readable PNG", &e))?;
            let (width, height) = decoder.dimensions();
            // An animation control the decoder refuses (four billion frames) is no still.
            decoder
                .is_apng()
                .map_err(|e| unreadable(path, "not a readable APNG", &e))?
                .then_some(AnimationFormat::Apng { width, height })
        }
        _ => None,
    })
}

fn open_frames(path: &Path) -> Result<BufReader<std::fs::File>> {
    crate::input::check_regular(path, u64::MAX)
        .and_then(|_| std::fs::File::open(path))
        .map(BufReader::new)
        .with_context(|| format!("{}: cannot open the frames", path.display()))
}

/// The decoder's error for the animation at `path`, which is `what`: as the decoder says it
/// once (its message already holds its causes, which a chain would repeat).
fn unreadable(path: &Path, what: &str, error: &image::ImageError) -> anyhow::Error {
    anyhow::anyhow!("{}: {what}: {error}", path.display())
}

/// An animation as decoded.
struct Animation {
    /// Its distinct frames, composed onto its canvas.
    images: Vec<RgbaImage>,
    /// Per frame in order, which of `images` it is and the seconds it is shown.
    shown: Vec<(usize, f64)>,
}

/// The animated GIF or APNG at `path`; `None` for a still image. The canvas size is
/// checked from the header before anything is decoded, and frames are decoded one at a
/// time, equal ones kept once. Decoding stops with an error at the frame that takes the
/// animation past `longest` seconds, or past [`MAX_FRAMES`] frames of its own.
fn animation(path: &Path, longest: Option<f64>) -> Result<Option<Animation>> {
    use image::ImageDecoder;
    let not_readable = || match path.extension() {
        Some(e) if e.eq_ignore_ascii_case("gif") => "not a readable GIF",
        _ => "not a readable APNG",
    };
    let decoded: image::Frames = match animation_format(path)? {
        None => return Ok(None),
        Some(AnimationFormat::Gif) => {
            let mut decoder = image::codecs::gif::GifDecoder::new(open_frames(path)?)
                .map_err(|e| unreadable(path, not_readable(), &e))?;
            let (width, height) = decoder.dimensions();
            check_size(path, width, height)?;
            // The canvas, a frame and the frame composed onto a canvas: a frame whose
            // header claims more than twice the canvas is refused before it is allocated.
            let canvas = u64::from(width) * u64::from(height) * 4;
            decoder
                .set_limits(crate::input::image_limits(4 * canvas))
                .map_err(|e| unreadable(path, not_readable(), &e))?;
            decoder.into_frames()
        }
        Some(AnimationFormat::Apng { width, height }) => {
            check_size(path, width, height)?;
            // The decoder holds the canvas twice, and a frame of at most its size as read
            // and as RGBA: four canvases of RGBA at the most.
            let canvas = u64::from(width) * u64::from(height) * 4;
            let decoder = image::codecs::png::PngDecoder::with_limits(
                open_frames(path)?,
                crate::input::image_limits(4 * canvas),
            )
            .map_err(|e| unreadable(path, not_readable(), &e))?;
            decoder
                .apng()
                .map_err(|e| unreadable(path, not_readable(), &e))?
                .into_frames()
        }
    };
    let mut images: Vec<RgbaImage> = Vec::new();
    let mut by_fingerprint: HashMap<u64, Vec<usize>> = HashMap::new();
    let mut held: u64 = 0;
    let mut shown = Vec::new();
    let mut total = 0.0;
    for frame in decoded {
        if shown.len() == MAX_FRAMES {
            bail!(
                "{}: the animation has more than {MAX_FRAMES} frames; at most {MAX_FRAMES} are possible",
                path.display()
            );
        }
        let frame = frame.map_err(|e| match e {
            image::ImageError::Limits(_) => anyhow::anyhow!(
                "{}: frame {} claims a size far beyond the animation's canvas ({e}); the file is damaged or not meant to be played",
                path.display(),
                shown.len()
            ),
            e => unreadable(path, not_readable(), &e),
        })?;
        let (numerator, denominator) = frame.delay().numer_denom_ms();
        let seconds = f64::from(numerator) / f64::from(denominator.max(1)) / 1e3;
        // Browsers show a frame without a delay for 0.1 s; so do we.
        let seconds = if seconds > 0.0 { seconds } else { 0.1 };
        total += seconds;
        if let Some(longest) = longest
            && total > longest
        {
            bail!(
                "{}: the animation runs longer than {} s (its first {} frames), more than {MAX_FRAMES} frames at this --fps; give a lower --fps, or a --duration to play part of it",
                path.display(),
                crate::input::shown((longest * 1e3).floor() / 1e3),
                shown.len() + 1
            );
        }
        let buffer = frame.into_buffer();
        let candidates = by_fingerprint.entry(fingerprint(&buffer)).or_default();
        let image = match candidates.iter().find(|&&i| images[i] == buffer) {
            Some(&i) => i,
            None => {
                held += buffer.len() as u64;
                if held > MAX_ANIMATION_BYTES {
                    bail!(
                        "{}: the animation's distinct frames take more than {} GiB decoded ({} frames of {} x {} so far); write its frames into a folder (for example `ffmpeg -i {} frames/%05d.png`) and pass the folder, which is read one frame at a time",
                        path.display(),
                        MAX_ANIMATION_BYTES >> 30,
                        images.len() + 1,
                        buffer.width(),
                        buffer.height(),
                        path.display()
                    );
                }
                candidates.push(images.len());
                images.push(buffer);
                images.len() - 1
            }
        };
        shown.push((image, seconds));
    }
    if shown.is_empty() {
        bail!("{}: the animation has no frames", path.display());
    }
    Ok(Some(Animation { images, shown }))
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
        let index = source.index(1..4).unwrap();
        assert_eq!(index.first, 1);
        assert_eq!(index.content, [0, 1, 0], "frames 1 and 3 are one content");
        assert_eq!(index.content_of(3), 0);
        assert_eq!(index.first_shown, [1, 2]);
        let error = source.index(0..5).err().unwrap();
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
        let index = source.index(1..5).unwrap();
        assert_eq!(index.content, [0, 1, 2, 0]);
        assert_eq!(index.first_shown, [1, 2, 3]);
        assert_eq!((index.content_of(4), index.end()), (0, 5));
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
    fn a_frame_cut_short_is_named_when_it_is_decoded() {
        let dir = tempfile::tempdir().unwrap();
        grey(&dir.path().join("f0.png"), 10);
        let whole = dir.path().join("f1.png");
        image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([(x * 4) as u8, (y * 5) as u8, 7]))
            .save(&whole)
            .unwrap();
        let bytes = std::fs::read(&whole).unwrap();
        std::fs::write(&whole, &bytes[..bytes.len() / 2]).unwrap();
        let source = FrameSource::open(dir.path(), 30.0, None).unwrap();
        // Its header is whole: the index (which decodes nothing) takes it.
        assert_eq!(source.index(0..2).unwrap().content, [0, 1]);
        assert!(source.frame(0, (4, 3)).is_ok());
        let error = source.frame(1, (4, 3)).err().unwrap();
        assert!(format!("{error:#}").contains("f1.png"), "{error:#}");
    }

    #[test]
    fn an_animations_equal_images_are_one_content() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("aba.gif");
        let mut encoder =
            image::codecs::gif::GifEncoder::new(std::fs::File::create(&path).unwrap());
        for level in [40, 220, 40] {
            let rgba = image::RgbaImage::from_pixel(8, 6, image::Rgba([level, level, level, 255]));
            let delay = image::Delay::from_numer_denom_ms(100, 1);
            encoder
                .encode_frame(image::Frame::from_parts(rgba, 0, 0, delay))
                .unwrap();
        }
        drop(encoder);
        let source = FrameSource::open(&path, 10.0, None).unwrap();
        assert_eq!(source.len(), 3);
        let index = source.index(0..3).unwrap();
        assert_eq!(
            (index.content, index.first_shown),
            (vec![0, 1, 0], vec![0, 1])
        );
        // At 4 million fps its 0.3 s are 1.2 million frames: refused at the third frame,
        // before the rest of a longer file would be decoded.
        let error = FrameSource::open(&path, 4e6, None).err().unwrap();
        let error = format!("{error:#}");
        assert!(
            error.contains("runs longer than 0.25 s (its first 3 frames)"),
            "{error}"
        );
        // Played in part, it is read whole.
        assert_eq!(
            FrameSource::open(&path, 4e6, Some(0.1)).unwrap().len(),
            400_000
        );
    }

    #[test]
    fn a_one_frame_animation_is_a_still_and_needs_a_duration() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("still.gif");
        let mut encoder =
            image::codecs::gif::GifEncoder::new(std::fs::File::create(&path).unwrap());
        let rgba = image::RgbaImage::from_pixel(8, 6, image::Rgba([90, 90, 90, 255]));
        encoder.encode_frame(image::Frame::new(rgba)).unwrap();
        drop(encoder);
        let error = format!("{:#}", FrameSource::open(&path, 30.0, None).err().unwrap());
        assert!(
            error.contains(
                "still.gif: the animation has a single frame, a still: it needs --duration"
            ),
            "{error}"
        );
        assert_eq!(FrameSource::open(&path, 30.0, Some(2.0)).unwrap().len(), 60);
    }

    /// A 35-byte GIF whose 40 x 30 canvas holds a frame claiming 65535 x 65535 pixels
    /// (17 GB as RGBA): refused from the frame's header, nothing allocated for it.
    #[test]
    fn a_gif_frame_claiming_more_than_its_canvas_is_refused_before_it_is_allocated() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge-frame.gif");
        let mut bytes = b"GIF89a".to_vec();
        bytes.extend(40u16.to_le_bytes());
        bytes.extend(30u16.to_le_bytes());
        // A two-colour global palette, black and black.
        bytes.extend([0x80, 0, 0, 0, 0, 0, 0, 0, 0]);
        bytes.push(0x2C);
        for field in [0u16, 0, 65535, 65535] {
            bytes.extend(field.to_le_bytes());
        }
        bytes.extend([0x00, 0x02, 0x02, 0x44, 0x01, 0x00, 0x3B]);
        std::fs::write(&path, bytes).unwrap();
        let error = format!("{:#}", FrameSource::open(&path, 10.0, None).err().unwrap());
        assert!(
            error.contains(
                "huge-frame.gif: frame 0 claims a size far beyond the animation's canvas"
            ),
            "{error}"
        );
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
        let index = indexed.source.index(5..10).unwrap();
        assert_eq!((index.content, index.first_shown), (vec![0; 5], vec![5]));
        let pixels = indexed.source.frame(7, (4, 3)).unwrap();
        assert!(
            pixels.iter().flatten().all(|v| (v - 128.0).abs() < 1e-3),
            "{pixels:?}"
        );
    }
}
