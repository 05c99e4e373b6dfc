//! The target image: read from any PNG or JPEG, resampled to the viewer's resolution, and
//! mapped onto the patches through the viewer camera (`B~_x = s T(project(x)) / 255`).

use anyhow::{Context, Result, bail};
use image::{Rgb32FImage, imageops::FilterType};
use std::path::Path;

use crate::model::RgbField;
use crate::model::geometry::PatchTable;
use crate::model::imaging::Camera;
use crate::model::imaging::render::{Hit, bilinear};

/// The largest target accepted, in pixels: 8192 x 8192. Decoded as 32-bit float RGB and
/// resampled, a larger image takes gigabytes for no visible gain at any viewer resolution.
pub const MAX_TARGET_PIXELS: u64 = 8192 * 8192;

/// A target image, RGB on the 0–255 scale (16-bit and grey inputs converted).
#[derive(Clone, Debug)]
pub struct TargetImage {
    /// Where it came from.
    pub name: String,
    /// The image.
    pub pixels: Rgb32FImage,
}

/// Reads any image the `image` crate decodes (PNG, JPEG; 8 or 16 bit; grey or colour).
pub fn load_target(path: &Path) -> Result<TargetImage> {
    let (width, height) = check_target(path)?;
    let mut reader = open_target(path)?;
    if reader.format() == Some(image::ImageFormat::Jpeg) {
        let bytes = crate::input::read_bytes(path, crate::input::MAX_IMAGE_BYTES)
            .with_context(|| format!("{}: cannot read the target image", path.display()))?;
        if !jpeg_is_complete(&bytes) {
            bail!(
                "{}: the JPEG ends before its end-of-image marker (the file is cut short)",
                path.display()
            );
        }
    }
    // The size is checked above, with a message that says what is accepted; the limit is
    // the pixels at their widest (16-bit RGBA) and what the metadata may take.
    let limits = crate::input::image_limits(u64::from(width) * u64::from(height) * 8);
    reader.limits(limits.clone());
    // The decoder's message already holds its cause: as a context it would be said twice.
    let unreadable = |error: image::ImageError| {
        anyhow::anyhow!(
            "{}: not a readable image (PNG or JPEG expected): {error}",
            path.display()
        )
    };
    let mut decoder = reader.into_decoder().map_err(unreadable)?;
    // What the decoder may hold besides the image it returns (as `ImageReader::decode`
    // leaves it): the pixel buffer counts against the limit too.
    let mut left = limits;
    left.reserve(image::ImageDecoder::total_bytes(&decoder))
        .map_err(unreadable)?;
    image::ImageDecoder::set_limits(&mut decoder, left).map_err(unreadable)?;
    let orientation = shown_orientation(&mut decoder);
    let mut decoded = image::DynamicImage::from_decoder(decoder).map_err(unreadable)?;
    // As every viewer shows it: a camera's portrait is stored sideways, with its EXIF
    // orientation saying how to turn it.
    decoded.apply_orientation(orientation);
    Ok(TargetImage {
        name: path.display().to_string(),
        pixels: over_black(&decoded),
    })
}

/// The image's colours, with any transparency laid over black: where a target is
/// transparent the projector is to show nothing, not the colour the file keeps there.
pub(crate) fn over_black(image: &image::DynamicImage) -> Rgb32FImage {
    if !image.color().has_alpha() {
        return image.to_rgb32f();
    }
    if let Some(rgba) = image.as_rgba8() {
        return rgba8_over_black(rgba);
    }
    let rgba = image.to_rgba32f();
    Rgb32FImage::from_fn(rgba.width(), rgba.height(), |x, y| {
        let [r, g, b, a] = rgba.get_pixel(x, y).0;
        image::Rgb([r * a, g * a, b * a])
    })
}

/// An 8-bit RGBA image laid over black, as RGB on the 0–1 scale (an animation's frames).
pub(crate) fn rgba8_over_black(image: &image::RgbaImage) -> Rgb32FImage {
    Rgb32FImage::from_fn(image.width(), image.height(), |x, y| {
        let p = image.get_pixel(x, y).0;
        let a = f32::from(p[3]) / 255.0;
        image::Rgb([0, 1, 2].map(|c| f32::from(p[c]) / 255.0 * a))
    })
}

/// Checks from its header that `path` is an image of a size we accept, without decoding
/// it (what a movie's index asks of every frame before the run starts); its width and
/// height as it is shown (turned as its EXIF orientation says).
pub fn check_target(path: &Path) -> Result<(u32, u32)> {
    let mut reader = open_target(path)?;
    let png = reader.format() == Some(image::ImageFormat::Png);
    reader.limits(crate::input::image_limits(0));
    let (width, height, turned) = match reader.into_decoder() {
        Ok(mut decoder) => {
            use image::ImageDecoder;
            let (width, height) = decoder.dimensions();
            let turned = matches!(
                shown_orientation(&mut decoder),
                image::metadata::Orientation::Rotate90
                    | image::metadata::Orientation::Rotate270
                    | image::metadata::Orientation::Rotate90FlipH
                    | image::metadata::Orientation::Rotate270FlipH
            );
            (width, height, turned)
        }
        // A header the decoder will not even set up for (a PNG row of two billion pixels)
        // is refused for its size, as any image too large is.
        Err(image::ImageError::Limits(error)) => match png_size(path) {
            Some((width, height)) => {
                check_size(path, width, height)?;
                bail!(
                    "{}: its rows of {width} pixels are too long to decode ({error}); scale it down first",
                    path.display()
                )
            }
            None => bail!(
                "{}: the image is too large to read ({error}); scale it down first",
                path.display()
            ),
        },
        Err(error) => bail!(
            "{}: not a readable image (PNG or JPEG expected): {error}",
            path.display()
        ),
    };
    check_size(path, width, height)?;
    // Refused from the header too, so that an animation among a movie's frames stops the
    // run before it starts, not when its frame comes up.
    if png && is_apng(path) {
        bail!(
            "{}: an animated PNG (APNG), where one image is expected (play an animation with `movie --frames` on the file itself, or save the frame you want as a PNG)",
            path.display()
        );
    }
    Ok(if turned {
        (height, width)
    } else {
        (width, height)
    })
}

/// Whether the image at `path` is turned to be shown (its EXIF orientation is not the
/// identity): what it shows differs from what a reader blind to the orientation saw, so
/// results kept from before it was applied are not this image's.
pub fn is_turned(path: &Path) -> bool {
    open_target(path)
        .ok()
        .and_then(|reader| reader.into_decoder().ok())
        .is_some_and(|mut decoder| {
            shown_orientation(&mut decoder) != image::metadata::Orientation::NoTransforms
        })
}

/// How the image is to be turned to be seen as it was taken (its EXIF orientation; none
/// where it has none, or one that cannot be read: the pixels are still the image).
fn shown_orientation(decoder: &mut impl image::ImageDecoder) -> image::metadata::Orientation {
    decoder
        .orientation()
        .unwrap_or(image::metadata::Orientation::NoTransforms)
}

/// The width and height a PNG's header declares: the first chunk, `IHDR`, right after
/// the signature (`None` for anything else).
fn png_size(path: &Path) -> Option<(u32, u32)> {
    use std::io::Read;
    let mut head = [0u8; 24];
    std::fs::File::open(path).ok()?.read_exact(&mut head).ok()?;
    let is_png = head[..8] == *b"\x89PNG\r\n\x1a\n" && head[12..16] == *b"IHDR";
    let number = |at: usize| u32::from_be_bytes(head[at..at + 4].try_into().expect("4 bytes"));
    is_png.then(|| (number(16), number(20)))
}

fn open_target(path: &Path) -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>> {
    // Opening a pipe would wait for a writer; a device would be read without end.
    crate::input::check_regular(path, u64::MAX)
        .with_context(|| format!("{}: cannot open the target image", path.display()))?;
    let reader = image::ImageReader::open(path)
        .with_context(|| format!("{}: cannot open the target image", path.display()))?
        .with_guessed_format()
        .with_context(|| format!("{}: cannot read the target image", path.display()))?;
    match reader.format() {
        // Without a known format the decoder says what is wrong.
        None | Some(image::ImageFormat::Png | image::ImageFormat::Jpeg) => Ok(reader),
        // The decoder reads a GIF, for a movie's frames; as a target it would silently be
        // its first frame.
        Some(image::ImageFormat::Gif) => bail!(
            "{}: a GIF; a target is a PNG or JPEG image (an animated GIF plays with `movie --frames`)",
            path.display()
        ),
        Some(format) => bail!(
            "{}: a {} image; a target is a PNG or JPEG image",
            path.display(),
            format
                .extensions_str()
                .first()
                .map_or("other", |e| e)
                .to_uppercase()
        ),
    }
}

/// Whether the PNG at `path` is an animation (an APNG, whose default image is all an
/// image decoder shows); a PNG whose header cannot be read is left to the decoder.
fn is_apng(path: &Path) -> bool {
    std::fs::File::open(path)
        .ok()
        .and_then(|file| {
            image::codecs::png::PngDecoder::with_limits(
                std::io::BufReader::new(file),
                crate::input::image_limits(0),
            )
            .ok()
        })
        .and_then(|decoder| decoder.is_apng().ok())
        .unwrap_or(false)
}

/// Whether a JPEG's data reaches the end-of-image marker after its last scan. A file cut
/// short decodes without an error, its missing rows grey. Neither marker can occur inside
/// a scan's entropy-coded data (a 0xFF there is followed by 0x00 or a restart marker).
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    const START_OF_SCAN: [u8; 2] = [0xFF, 0xDA];
    const END_OF_IMAGE: [u8; 2] = [0xFF, 0xD9];
    bytes
        .windows(2)
        .rposition(|w| w == START_OF_SCAN)
        .is_some_and(|scan| bytes[scan..].windows(2).any(|w| w == END_OF_IMAGE))
}

/// The PNG and JPEG files of a folder, sorted by name (possibly none). Hidden files are
/// left out: `._frame.png` is the metadata macOS writes beside a copied `frame.png`.
pub fn image_files(folder: &Path) -> Result<Vec<std::path::PathBuf>> {
    let listing = || format!("{}: cannot list the folder", folder.display());
    let mut files = Vec::new();
    for entry in std::fs::read_dir(folder).with_context(listing)? {
        let path = entry.with_context(listing)?.path();
        let hidden = path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with('.'));
        let image = path.extension().is_some_and(|e| {
            let e = e.to_string_lossy().to_ascii_lowercase();
            e == "png" || e == "jpg" || e == "jpeg"
        });
        if hidden || !image {
            continue;
        }
        // An image's name that leads to nothing readable (a broken or looping link) is a
        // missing frame or target, not a file to pass over.
        let metadata = std::fs::metadata(&path)
            .with_context(|| format!("{}: cannot read this image", path.display()))?;
        if metadata.is_dir() {
            // Passed over, it would be a frame or target missing without a word.
            bail!(
                "{}: a folder with an image's name, where images are read; rename it or move it out",
                path.display()
            );
        } else if !metadata.is_file() {
            bail!("{}: not a regular file", path.display());
        }
        files.push(path);
    }
    files.sort_by(|a, b| natural_order(a, b));
    Ok(files)
}

/// File names in the order a person numbers them: runs of digits compare by value, so
/// `frame2.png` comes before `frame10.png` (padded names keep their plain order); names
/// equal so are ordered as plain text.
fn natural_order(a: &Path, b: &Path) -> std::cmp::Ordering {
    let (a, b) = (a.to_string_lossy(), b.to_string_lossy());
    let chunks = |s: &str| -> Vec<(bool, String)> {
        let mut chunks: Vec<(bool, String)> = Vec::new();
        for c in s.chars() {
            let digit = c.is_ascii_digit();
            match chunks.last_mut() {
                Some((d, chunk)) if *d == digit => chunk.push(c),
                _ => chunks.push((digit, c.to_string())),
            }
        }
        chunks
    };
    let by_value = |x: &str, y: &str| {
        let (x, y) = (x.trim_start_matches('0'), y.trim_start_matches('0'));
        x.len().cmp(&y.len()).then_with(|| x.cmp(y))
    };
    let (ca, cb) = (chunks(&a), chunks(&b));
    for ((da, xa), (db, xb)) in ca.iter().zip(&cb) {
        let order = if *da && *db {
            by_value(xa, xb)
        } else {
            xa.cmp(xb)
        };
        if order.is_ne() {
            return order;
        }
    }
    ca.len().cmp(&cb.len()).then_with(|| a.cmp(&b))
}

/// The images `source` names: a folder's PNG and JPEG files (at least one), or the file.
pub fn images_at(source: &Path) -> Result<Vec<std::path::PathBuf>> {
    if source.is_dir() {
        let files = image_files(source)?;
        if files.is_empty() {
            bail!("{}: holds no PNG or JPEG image", source.display());
        }
        Ok(files)
    } else if source.is_file() {
        Ok(vec![source.to_path_buf()])
    } else if !source.exists() {
        bail!("{}: no such file or folder", source.display())
    } else {
        bail!("{} is neither an image nor a folder", source.display())
    }
}

/// How reports name a target: its file name without the extension.
pub fn stem(path: &Path) -> String {
    path.file_stem().map_or_else(
        || path.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    )
}

/// Refuses an empty image or one over [`MAX_TARGET_PIXELS`], saying how large it is.
pub(crate) fn check_size(path: &Path, width: u32, height: u32) -> Result<()> {
    if width == 0 || height == 0 {
        bail!(
            "{}: the image is empty ({width} x {height})",
            path.display()
        );
    }
    let pixels = u64::from(width) * u64::from(height);
    if pixels > MAX_TARGET_PIXELS {
        bail!(
            "{}: the image is too large: {width} x {height} pixels ({:.0} megapixels, {:.1} GiB decoded); at most {:.0} megapixels (8192 x 8192) are accepted, so scale it down first",
            path.display(),
            pixels as f64 / 1e6,
            pixels as f64 * 12.0 / f64::from(1u32 << 30),
            MAX_TARGET_PIXELS as f64 / 1e6
        );
    }
    Ok(())
}

/// The target resampled to the viewer's resolution (Lanczos), 0–255.
pub fn resample(target: &TargetImage, width: u32, height: u32) -> Vec<[f64; 3]> {
    let resized = image::imageops::resize(&target.pixels, width, height, FilterType::Lanczos3);
    resized
        .pixels()
        .map(|p| std::array::from_fn(|c| f64::from(p[c].clamp(0.0, 1.0)) * 255.0))
        .collect()
}

/// How a patch's target radiosity is taken from the target image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetSampling {
    /// The mean of the image over the viewer pixels that see the patch (the patch's
    /// radiosity is a mean over its area, and a projector image that shows the target
    /// sharply delivers exactly that); patches no pixel sees are sampled at their centre.
    #[default]
    Area,
    /// The image at the patch centre (the paper's protocol, `B~_x = s T(project(x)) / 255`;
    /// it aliases detail finer than the patches).
    Point,
}

/// Target radiosity per patch of a target already resampled to the camera's resolution:
/// `s T / 255`, sampled as `sampling` says (`hits` are the camera's pixels' hits).
pub fn target_radiosity(
    patches: &PatchTable,
    camera: &Camera,
    hits: &[Option<Hit>],
    image: &[[f64; 3]],
    white: f64,
    sampling: TargetSampling,
) -> RgbField {
    let mut point = point_samples(patches, camera, image);
    if sampling == TargetSampling::Area {
        let mut sums = vec![([0.0f64; 3], 0usize); patches.len()];
        for (hit, pixel) in hits.iter().zip(image) {
            if let Some(hit) = hit {
                let x = patches.patch_at(hit.surface as usize, hit.u, hit.v);
                for (sum, value) in sums[x].0.iter_mut().zip(pixel) {
                    *sum += value;
                }
                sums[x].1 += 1;
            }
        }
        for (sample, (sum, count)) in point.iter_mut().zip(sums) {
            if count > 0 {
                *sample = sum.map(|s| s / count as f64);
            }
        }
    }
    RgbField::from_fn(point.len(), |c, x| white * point[x][c] / 255.0)
}

/// The image at every patch centre, bilinear (0 where the centre is behind the camera).
fn point_samples(patches: &PatchTable, camera: &Camera, image: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let (w, h) = camera.resolution;
    patches
        .centres
        .iter()
        .map(|&c| match camera.project(c) {
            Some((px, py)) => bilinear(image, w, h, px, py),
            None => [0.0; 3],
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbered_names_sort_by_their_numbers() {
        let mut names: Vec<&Path> = [
            "f/frame10.png",
            "f/frame2.png",
            "f/frame1.png",
            "f/frame02.png",
            "f/a.png",
            "f/frame1b.png",
        ]
        .into_iter()
        .map(Path::new)
        .collect();
        names.sort_by(|a, b| natural_order(a, b));
        let sorted: Vec<&str> = names.iter().map(|p| p.to_str().unwrap()).collect();
        assert_eq!(
            sorted,
            [
                "f/a.png",
                "f/frame1.png",
                "f/frame1b.png",
                "f/frame02.png",
                "f/frame2.png",
                "f/frame10.png"
            ]
        );
    }

    /// The largest sizes a PNG header can claim are called too large, not overflowed.
    #[test]
    fn any_header_size_is_named_too_large() {
        let error = check_size(Path::new("h.png"), u32::MAX, u32::MAX)
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("h.png: the image is too large: 4294967295 x 4294967295"),
            "{error}"
        );
    }

    #[test]
    fn transparent_pixels_are_black_and_opaque_ones_keep_their_colour() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("half.png");
        image::RgbaImage::from_fn(3, 1, |x, _| {
            image::Rgba([255, 128, 0, [255, 0, 51][x as usize]])
        })
        .save(&path)
        .unwrap();
        let target = load_target(&path).unwrap();
        let pixel = |x| target.pixels.get_pixel(x, 0).0;
        assert_eq!(pixel(0), [1.0, 128.0 / 255.0, 0.0]);
        assert_eq!(pixel(1), [0.0, 0.0, 0.0]);
        assert!((pixel(2)[0] - 0.2).abs() < 1e-6, "{:?}", pixel(2));
    }

    #[test]
    fn a_photo_is_turned_as_its_exif_orientation_says() {
        use image::ImageEncoder;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("portrait.jpg");
        // Stored 32 x 16 and sideways, its left half white; orientation 6 (turn 90 degrees
        // clockwise to show it): shown 16 x 32, its top half white.
        let stored =
            image::RgbImage::from_fn(32, 16, |x, _| image::Rgb([if x < 16 { 255 } else { 0 }; 3]));
        let file = std::fs::File::create(&path).unwrap();
        let mut encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(file, 95);
        // A big-endian TIFF header and one IFD entry: Orientation (0x0112), a SHORT, 6.
        let exif = vec![
            b'M', b'M', 0, 42, 0, 0, 0, 8, 0, 1, 0x01, 0x12, 0, 3, 0, 0, 0, 1, 0, 6, 0, 0, 0, 0, 0,
            0,
        ];
        encoder.set_exif_metadata(exif).unwrap();
        encoder
            .write_image(&stored, 32, 16, image::ExtendedColorType::Rgb8)
            .unwrap();
        assert_eq!(check_target(&path).unwrap(), (16, 32));
        assert!(is_turned(&path));
        let plain = dir.path().join("plain.png");
        stored.save(&plain).unwrap();
        assert!(!is_turned(&plain));
        assert_eq!(check_target(&plain).unwrap(), (32, 16));
        let target = load_target(&path).unwrap();
        assert_eq!(target.pixels.dimensions(), (16, 32));
        assert!(target.pixels.get_pixel(8, 4).0[0] > 0.9, "top");
        assert!(target.pixels.get_pixel(8, 28).0[0] < 0.1, "bottom");
    }

    #[test]
    fn an_animation_or_a_gif_is_no_target() {
        let dir = tempfile::tempdir().unwrap();
        let frame = image::RgbaImage::from_pixel(4, 3, image::Rgba([90, 90, 90, 255]));
        // A GIF, even one named as a PNG: the decoder would show its first frame.
        let gif = dir.path().join("clip.png");
        let mut encoder = image::codecs::gif::GifEncoder::new(std::fs::File::create(&gif).unwrap());
        encoder
            .encode_frame(image::Frame::new(frame.clone()))
            .unwrap();
        drop(encoder);
        let error = format!("{:#}", load_target(&gif).unwrap_err());
        assert!(
            error.contains("clip.png: a GIF; a target is a PNG or JPEG"),
            "{error}"
        );
        // An APNG: a PNG with an animation control chunk after its header.
        let png = dir.path().join("still.png");
        frame.save(&png).unwrap();
        assert!(load_target(&png).is_ok());
        let mut bytes = std::fs::read(&png).unwrap();
        let header_end = 8 + 8 + 13 + 4;
        let mut chunk = b"acTL".to_vec();
        chunk.extend_from_slice(&[0, 0, 0, 1, 0, 0, 0, 0]);
        let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&chunk);
        let mut actl = 8u32.to_be_bytes().to_vec();
        actl.extend_from_slice(&chunk);
        actl.extend_from_slice(&crc.to_be_bytes());
        bytes.splice(header_end..header_end, actl);
        let apng = dir.path().join("moving.png");
        std::fs::write(&apng, bytes).unwrap();
        // From its header alone, as a movie's index checks each frame of a folder.
        for error in [
            load_target(&apng).unwrap_err(),
            check_target(&apng).unwrap_err(),
        ] {
            let error = format!("{error:#}");
            assert!(
                error.contains("moving.png: an animated PNG (APNG)"),
                "{error}"
            );
        }
    }

    #[test]
    fn a_folders_images_are_its_visible_png_and_jpeg_files_by_name() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "b.JPG",
            "a.png",
            "._a.png",
            ".hidden.jpg",
            "notes.txt",
            "c.jpeg",
        ] {
            std::fs::write(dir.path().join(name), b"").unwrap();
        }
        std::fs::create_dir(dir.path().join("d")).unwrap();
        let names: Vec<String> = image_files(dir.path())
            .unwrap()
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["a.png", "b.JPG", "c.jpeg"]);
    }

    #[test]
    fn a_folder_named_as_an_image_is_refused_not_passed_over() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("frame1.png"), b"").unwrap();
        std::fs::create_dir(dir.path().join("frame2.png")).unwrap();
        let error = format!("{:#}", image_files(dir.path()).unwrap_err());
        assert!(
            error.contains("frame2.png: a folder with an image's name"),
            "{error}"
        );
    }
}
