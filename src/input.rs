//! Reading the user's input. Files: only regular ones (a FIFO waits for a writer that may
//! never come, a device such as `/dev/zero` never ends), and no larger than a file of that
//! kind can sensibly be, so that a wrong path is an error, not a machine out of memory.
//! Numbers: echoed in messages in a form that can be read ([`shown`]).

use std::io::{Error, ErrorKind, Read};
use std::path::Path;

/// The largest scene file read: far above any scene (an explicit layout of 100,000 LEDs
/// is about 10 MB).
pub const MAX_SCENE_BYTES: u64 = 256 << 20;
/// The largest study spec read.
pub const MAX_SPEC_BYTES: u64 = 64 << 20;
/// The largest `leds.csv` of one frame read (65,535 LEDs take about 5 MB).
pub const MAX_LEDS_CSV_BYTES: u64 = 64 << 20;
/// The largest image file read whole (a JPEG checked for its end, a frame hashed): 8192 x
/// 8192 pixels of 16-bit RGBA, uncompressed.
pub const MAX_IMAGE_BYTES: u64 = 8192 * 8192 * 8 + (1 << 20);
/// The largest movie state read: a million patches with every field take about 300 MB.
pub const MAX_STATE_BYTES: u64 = 4 << 30;
/// The largest report (`report.json`) read.
pub const MAX_REPORT_BYTES: u64 = 1 << 30;

/// What an image decoder may allocate beyond the pixels it decodes: its own buffers and the
/// metadata it parses on the way. Real ICC profiles and text chunks are kilobytes; a small
/// PNG whose compressed profile inflates to gigabytes then has that chunk passed over (the
/// PNG decoder drops an ancillary chunk over its budget) instead of exhausting memory.
pub const IMAGE_METADATA_BYTES: u64 = 64 << 20;

/// Decoder limits for an image whose decoded buffers take `pixel_bytes` (0 to read only its
/// header): the pixels and [`IMAGE_METADATA_BYTES`], no more. The pixel count itself is
/// checked by the caller against what it accepts, with a message that says so.
pub fn image_limits(pixel_bytes: u64) -> image::Limits {
    let mut limits = image::Limits::no_limits();
    limits.max_alloc = Some(pixel_bytes.saturating_add(IMAGE_METADATA_BYTES));
    limits
}

/// Refuses `path` unless it is a regular file of at most `limit` bytes; returns its size.
pub fn check_regular(path: &Path, limit: u64) -> std::io::Result<u64> {
    let metadata = std::fs::metadata(path)?;
    if !metadata.is_file() {
        let kind = if metadata.is_dir() {
            "a folder"
        } else {
            "a pipe, socket or device"
        };
        return Err(Error::new(
            ErrorKind::InvalidInput,
            format!("not a regular file ({kind})"),
        ));
    }
    if metadata.len() > limit {
        return Err(too_large(metadata.len(), limit));
    }
    Ok(metadata.len())
}

/// The bytes of the regular file `path`, of at most `limit` bytes.
pub fn read_bytes(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    let size = check_regular(path, limit)?;
    let mut bytes = Vec::with_capacity(size as usize);
    // Read at most one byte past the limit: a file that grows meanwhile is caught too.
    std::fs::File::open(path)?
        .take(limit.saturating_add(1))
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_large(bytes.len() as u64, limit));
    }
    Ok(bytes)
}

/// The text of the regular file `path` (UTF-8), of at most `limit` bytes.
pub fn read_text(path: &Path, limit: u64) -> std::io::Result<String> {
    String::from_utf8(read_bytes(path, limit)?)
        .map_err(|_| Error::new(ErrorKind::InvalidData, "not UTF-8 text"))
}

fn too_large(size: u64, limit: u64) -> Error {
    Error::new(
        ErrorKind::InvalidData,
        format!(
            "{} MB, more than the {} MB such a file can be (is it the right file?)",
            size.div_ceil(1_000_000),
            limit / 1_000_000
        ),
    )
}

/// A number as a message echoes it: in plain decimals at everyday magnitudes, in
/// scientific notation beyond them (`1e308`, not 309 digits; `1e-12`, not 13 zeros).
pub fn shown(value: f64) -> String {
    let magnitude = value.abs();
    if magnitude == 0.0 || (1e-4..1e9).contains(&magnitude) || !value.is_finite() {
        format!("{value}")
    } else {
        format!("{value:e}")
    }
}

/// Text as a message echoes it: whole when short, else its first 60 characters and its
/// length (a 50 MB string in a spec made a 150 MB message), with every character that a
/// terminal would act on or not show escaped (`\u{1b}`, `\u{202e}`).
pub fn excerpt(text: &str) -> String {
    const SHOWN: usize = 60;
    let count = text.chars().count();
    if count <= SHOWN + 20 {
        text.chars().map(shown_char).collect()
    } else {
        let head: String = text.chars().take(SHOWN).map(shown_char).collect();
        format!("{head}... ({count} characters)")
    }
}

/// `c` as a message shows it: itself, or `\u{...}` when it is [hidden](is_hidden) (its
/// Debug form would show some, such as the Hangul filler, as they are) or a space other
/// than the plain one (a no-break space would read as the space a message allows).
pub fn shown_char(c: char) -> String {
    if is_hidden(c) || (c.is_whitespace() && c != ' ') {
        format!("\\u{{{:x}}}", u32::from(c))
    } else {
        c.to_string()
    }
}

/// Whether `c` is a control character (which a terminal acts on) or one that shows as
/// nothing: zero-width spaces and joiners, the bidirectional marks, embeddings, overrides
/// and isolates (which reorder the text around them), line and paragraph separators,
/// variation selectors and tags, the Hangul and Khmer fillers, the soft hyphen, the
/// combining grapheme joiner and the byte-order mark. A name holding one reads as another
/// name.
pub fn is_hidden(c: char) -> bool {
    c.is_control()
        || matches!(
            c,
            '\u{ad}'
                | '\u{34f}'
                | '\u{61c}'
                | '\u{115f}'..='\u{1160}'
                | '\u{17b4}'..='\u{17b5}'
                | '\u{180b}'..='\u{180f}'
                | '\u{200b}'..='\u{200f}'
                | '\u{2028}'..='\u{202e}'
                | '\u{2060}'..='\u{206f}'
                | '\u{3164}'
                | '\u{fe00}'..='\u{fe0f}'
                | '\u{feff}'
                | '\u{ffa0}'
                | '\u{fff0}'..='\u{fffb}'
                | '\u{e0000}'..='\u{e0fff}'
        )
}

/// Opens `.npy` bytes, refusing a header whose shape counts more elements than can be
/// counted (npyz multiplies the shape out unchecked, which panics or wraps) or than the
/// bytes could hold.
pub fn npy_file(bytes: &[u8]) -> anyhow::Result<npyz::NpyFile<&[u8]>> {
    let header = npy_header(bytes);
    if let Some((shape, _)) = &header {
        let elements = shape
            .iter()
            .try_fold(1u64, |product, &d| product.checked_mul(d));
        match elements {
            Some(elements) if elements <= bytes.len() as u64 => {}
            _ => anyhow::bail!(
                "its header's shape {shape:?} is more values than the file's {} bytes hold",
                bytes.len()
            ),
        }
    }
    // The decoder quotes the header it could not parse, which may be a megabyte of it.
    let npy = npyz::NpyFile::new(bytes).map_err(|error| {
        const MOST: usize = 300;
        let text = error.to_string();
        match text.char_indices().nth(MOST) {
            Some((cut, _)) => anyhow::anyhow!(
                "{} ... ({} characters more)",
                &text[..cut],
                text[cut..].chars().count()
            ),
            None => anyhow::anyhow!(text),
        }
    })?;
    if let (Some((shape, offset)), Some(size)) = (header, npy.dtype().num_bytes()) {
        let data = (bytes.len() - offset) as u64;
        // The product does not overflow: the check above refused that shape.
        let expected = shape.iter().product::<u64>().saturating_mul(size as u64);
        if data != expected {
            let (difference, what) = if data > expected {
                (data - expected, "more than")
            } else {
                (expected - data, "fewer than")
            };
            anyhow::bail!(
                "its data is {data} bytes, {difference} {what} the {expected} its header's shape {shape:?} of {}-byte values takes ({})",
                size,
                if data > expected {
                    "something follows the array"
                } else {
                    "the file is cut short"
                }
            );
        }
    }
    Ok(npy)
}

/// The `shape` in the header of the regular `.npy` file at `path`, from its first MiB
/// alone: `None` when there is no readable header there (reading the file whole then says
/// what is wrong). Lets a reader refuse an array of the wrong shape as such before it
/// refuses it for its size.
pub fn npy_file_shape(path: &Path) -> Option<Vec<u64>> {
    check_regular(path, u64::MAX).ok()?;
    let mut prefix = Vec::new();
    std::fs::File::open(path)
        .ok()?
        .take(1 << 20)
        .read_to_end(&mut prefix)
        .ok()?;
    npy_header(&prefix).map(|(shape, _)| shape)
}

/// The `shape` of a `.npy` header and where its data starts, `None` when there is no
/// readable one (npyz then says what is wrong).
fn npy_header(bytes: &[u8]) -> Option<(Vec<u64>, usize)> {
    let rest = bytes.strip_prefix(b"\x93NUMPY")?;
    let (&major, rest) = rest.split_first()?;
    let (_minor, rest) = rest.split_first()?;
    let (length, rest) = if major == 1 {
        let (length, rest) = rest.split_at_checked(2)?;
        (
            usize::from(u16::from_le_bytes([length[0], length[1]])),
            rest,
        )
    } else {
        let (length, rest) = rest.split_at_checked(4)?;
        (u32::from_le_bytes(length.try_into().ok()?) as usize, rest)
    };
    let offset = bytes.len() - rest.len() + length;
    let header = std::str::from_utf8(rest.get(..length)?).ok()?;
    let after = &header[header.find("'shape'")? + "'shape'".len()..];
    let inside = &after[after.find('(')? + 1..];
    let inside = &inside[..inside.find(')')?];
    let shape = inside
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| d.trim_end_matches('L').parse().ok())
        .collect::<Option<Vec<u64>>>()?;
    Some((shape, offset))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 16 x 16 PNG whose ICC profile is `profile_bytes` zeros, compressed.
    fn png_with_profile(profile_bytes: usize) -> Vec<u8> {
        let mut png = Vec::new();
        image::RgbImage::from_pixel(16, 16, image::Rgb([200, 100, 50]))
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        let mut data = b"profile\0\0".to_vec();
        data.extend(fdeflate::compress_to_vec(&vec![0; profile_bytes]));
        let mut chunk = (data.len() as u32).to_be_bytes().to_vec();
        let typed: Vec<u8> = b"iCCP".iter().chain(&data).copied().collect();
        chunk.extend(&typed);
        let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&typed);
        chunk.extend(crc.to_be_bytes());
        // After the signature (8 bytes) and the header chunk (25).
        png.splice(33..33, chunk);
        png
    }

    fn profile_read(png: &[u8], limits: image::Limits) -> Option<usize> {
        use image::ImageDecoder;
        let mut decoder =
            image::codecs::png::PngDecoder::with_limits(std::io::Cursor::new(png), limits).unwrap();
        decoder.icc_profile().unwrap().map(|profile| profile.len())
    }

    #[test]
    fn a_profile_that_inflates_past_the_metadata_budget_is_passed_over() {
        let bomb = png_with_profile(IMAGE_METADATA_BYTES as usize + (1 << 20));
        assert!(bomb.len() < 1 << 20, "{} bytes", bomb.len());
        assert_eq!(profile_read(&bomb, image_limits(0)), None);
        // Without the limits the decoder inflates it whole: what a file of 10 MB made
        // 10 GiB of before.
        assert_eq!(
            profile_read(&bomb, image::Limits::no_limits()),
            Some(IMAGE_METADATA_BYTES as usize + (1 << 20))
        );
        assert_eq!(
            profile_read(&png_with_profile(3000), image_limits(0)),
            Some(3000)
        );

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bomb.png");
        std::fs::write(&path, &bomb).unwrap();
        let target = crate::simulate::target::load_target(&path).unwrap();
        assert_eq!(target.pixels.dimensions(), (16, 16));
        assert!((target.pixels.get_pixel(3, 3).0[0] - 200.0 / 255.0).abs() < 1e-6);
    }

    #[test]
    fn quoted_text_shows_control_and_invisible_characters_escaped() {
        assert_eq!(excerpt("wall 1"), "wall 1");
        assert_eq!(excerpt("a\u{1b}[2Jb"), "a\\u{1b}[2Jb");
        assert_eq!(excerpt("ab\u{202e}cd\u{200b}"), "ab\\u{202e}cd\\u{200b}");
        let long = "\u{7}".repeat(100);
        assert!(
            excerpt(&long).starts_with("\\u{7}\\u{7}")
                && excerpt(&long).ends_with("(100 characters)")
        );
        assert!(!is_hidden('é') && !is_hidden('-') && !is_hidden('한'));
        assert_eq!(excerpt("a\u{3164}b"), "a\\u{3164}b");
        for c in [
            '\u{2066}',
            '\u{3164}',
            '\u{e0041}',
            '\u{fe0f}',
            '\u{2028}',
            '\u{34f}',
        ] {
            assert!(is_hidden(c), "{c:?}");
        }
    }

    #[test]
    fn an_npy_header_with_an_overflowing_shape_is_refused() {
        let header = |shape: &str| {
            let mut dict =
                format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
            while (10 + dict.len() + 1) % 64 != 0 {
                dict.push(' ');
            }
            dict.push('\n');
            let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
            bytes.extend((dict.len() as u16).to_le_bytes());
            bytes.extend(dict.as_bytes());
            bytes.extend([0u8; 64]);
            bytes
        };
        let error = npy_file(&header("(160, 4611686018427387904)"))
            .err()
            .unwrap()
            .to_string();
        assert!(error.contains("[160, 4611686018427387904]"), "{error}");
        assert!(npy_file(&header("(18446744073709551615, 2)")).is_err());
        // A header the decoder cannot parse is quoted in part, not whole.
        let unparsable = header(&format!("(4,), 'x': {}", "[".repeat(20_000)));
        let error = format!("{:#}", npy_file(&unparsable).err().unwrap());
        assert!(
            error.len() < 1000 && error.contains("characters more"),
            "{error}"
        );
        assert!(npy_file(&header("(1000,)")).is_err());
        let fine = header("(4, 4)");
        assert_eq!(npy_file(&fine).unwrap().shape(), &[4, 4]);
        // The data is exactly what the shape takes: no more, no less.
        let mut long = fine.clone();
        long.extend([0u8; 1000]);
        let error = npy_file(&long).err().unwrap().to_string();
        assert!(
            error.contains("1064 bytes, 1000 more than the 64"),
            "{error}"
        );
        let error = npy_file(&fine[..fine.len() - 4]).err().unwrap().to_string();
        assert!(error.contains("4 fewer than the 64"), "{error}");
    }

    #[test]
    fn only_regular_files_within_the_limit_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("scene.ron");
        std::fs::write(&file, "Scene()").unwrap();
        assert_eq!(read_text(&file, 7).unwrap(), "Scene()");
        let error = read_text(&file, 6).unwrap_err().to_string();
        assert!(error.contains("more than"), "{error}");
        let error = read_text(dir.path(), 1 << 20).unwrap_err().to_string();
        assert!(error.contains("a folder"), "{error}");
        let error = read_bytes(Path::new("/dev/zero"), 1 << 20)
            .unwrap_err()
            .to_string();
        assert!(error.contains("device"), "{error}");
        std::fs::write(&file, [0xFF, 0xFE]).unwrap();
        assert!(
            read_text(&file, 10)
                .unwrap_err()
                .to_string()
                .contains("UTF-8")
        );
    }

    #[test]
    fn long_text_is_echoed_as_its_start_and_length() {
        assert_eq!(excerpt("corner"), "corner");
        let long = "x".repeat(1_000_000);
        let shown = excerpt(&long);
        assert!(shown.starts_with("xxxx") && shown.ends_with("... (1000000 characters)"));
        assert!(shown.len() < 100);
    }

    #[test]
    fn numbers_are_echoed_readably_at_any_magnitude() {
        assert_eq!(shown(30.0), "30");
        assert_eq!(shown(0.25), "0.25");
        assert_eq!(shown(-2.5), "-2.5");
        assert_eq!(shown(0.0), "0");
        assert_eq!(shown(1e308), "1e308");
        assert_eq!(shown(-1.5e20), "-1.5e20");
        assert_eq!(shown(1e-12), "1e-12");
        assert_eq!(shown(123_456_789.0), "123456789");
        assert_eq!(shown(f64::INFINITY), "inf");
    }
}
