//! `export --mpcdi FILE.mpcdi`: the installation in VESA MPCDI (Multiple Projection Common
//! Data Interchange, v2.0, profile `3d`), so that media servers and tools that read it can
//! play the compensated images on the real projectors.
//!
//! The file is a zip archive holding `mpcdi.xml` and, per projector (one buffer with one
//! region, named after the projector):
//!
//! * the region's frustum (yaw, pitch, roll of its optical axis and the four edge angles,
//!   lens shift included, degrees) and coordinate frame (the lens position, metres, in the
//!   scene's frame: Y up, the screens' audience toward +Z);
//! * `<name>_warp.pfm`: the geometry warp, a grid of 3-D surface points (metres) every
//!   [`WARP_STEP`] pixels, rows from the bottom as PFM stores them, NaN where the pixel
//!   lights no screen;
//! * `<name>_alpha.png`: the default blend's weight of the projector at every pixel (the
//!   per-patch weights interpolated to the pixel's point, so that the maps of the projectors
//!   lighting a point sum to 1), 8-bit grey with gamma 2.2 embedded;
//! * `<name>_beta.png`: the black-level lift that evens out the black where fewer
//!   projectors overlap, as a fraction of the projector's range above its black, the same
//!   encoding.
//!
//! Orientation convention: a projector with yaw = pitch = roll = 0 looks along -Z with +Y
//! up; the angles are applied about Y (yaw), then X (pitch), then Z (roll), as the scene's
//! screen poses are.

use anyhow::{Context, Result};
use glam::{DVec3, EulerRot};
use quick_xml::Writer;
use quick_xml::events::{BytesDecl, BytesText, Event};
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;

use crate::model::delivery::reached_taps;
use crate::model::devices::ProjectorModel;
use crate::model::imaging::Camera;
use crate::model::imaging::render::ScreenRaycaster;
use crate::pipeline::SceneTransport;

/// Pixels between the geometry warp's grid points.
pub const WARP_STEP: u32 = 16;
/// The gamma the alpha and beta maps are encoded with.
const MAP_GAMMA: f64 = 2.2;

/// One projector's region: frustum, warp grid and blend maps.
struct Region {
    name: String,
    resolution: (u32, u32),
    frustum: Frustum,
    position: DVec3,
    warp: (u32, u32, Vec<f32>),
    alpha: Vec<u8>,
    beta: Vec<u8>,
}

/// A region's frustum, degrees.
struct Frustum {
    yaw: f64,
    pitch: f64,
    roll: f64,
    left: f64,
    right: f64,
    up: f64,
    down: f64,
}

impl Frustum {
    fn of(projector: &ProjectorModel) -> Self {
        let (yaw, pitch, roll) = projector.rotation.to_euler(EulerRot::YXZ);
        let [left, right, up, down] = projector.edge_tangents().map(|t| t.atan().to_degrees());
        Self {
            yaw: yaw.to_degrees(),
            pitch: pitch.to_degrees(),
            roll: roll.to_degrees(),
            left,
            right,
            up,
            down,
        }
    }
}

/// The archive comment that marks an MPCDI file as ours, and so replaceable by a later run.
const WRITTEN_BY: &str = "written by interreflect";

/// Writes the MPCDI file of `transport`'s installation to `path` (through a temporary
/// file beside it, renamed into place when complete). An existing file is replaced only
/// when it is an MPCDI archive itself.
pub fn write_mpcdi(transport: &SceneTransport, path: &Path) -> Result<()> {
    check_replaceable(path)?;
    let installation = &transport.installation;
    let caster = ScreenRaycaster::new(&installation.patches);
    let regions: Vec<Region> = installation
        .projectors
        .iter()
        .enumerate()
        .map(|(p, projector)| region(transport, &caster, p, projector))
        .collect();
    let xml = mpcdi_xml(&regions)?;
    let directory = path.parent().filter(|d| !d.as_os_str().is_empty());
    let staging = tempfile::NamedTempFile::new_in(directory.unwrap_or(Path::new(".")))
        .with_context(|| format!("cannot write beside {}", path.display()))?;
    {
        let mut zip = zip::ZipWriter::new(staging.as_file());
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        zip.start_file("mpcdi.xml", options)?;
        zip.write_all(&xml)?;
        for region in &regions {
            zip.start_file(format!("{}_warp.pfm", region.name), options)?;
            zip.write_all(&pfm(&region.warp))?;
            for (suffix, map) in [("alpha", &region.alpha), ("beta", &region.beta)] {
                zip.start_file(format!("{}_{suffix}.png", region.name), options)?;
                zip.write_all(&grey_png(region.resolution, map)?)?;
            }
        }
        zip.set_comment(WRITTEN_BY)?;
        zip.finish()?;
    }
    // A temporary file is private to its owner; the MPCDI file is for the media server too.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(staging.path(), std::fs::Permissions::from_mode(0o644))?;
    }
    staging.persist(path).with_context(|| {
        format!(
            "cannot move the MPCDI file into place at {}",
            path.display()
        )
    })?;
    Ok(())
}

/// Refuses to replace a file that is not an MPCDI archive (checked before any work, and
/// again when writing).
pub fn check_replaceable(path: &Path) -> Result<()> {
    // `newdir/` names a folder, existing or not: the file would have no name.
    let names_folder = path
        .as_os_str()
        .to_string_lossy()
        .ends_with(std::path::MAIN_SEPARATOR)
        || path.file_name().is_none();
    if names_folder && !path.is_dir() {
        anyhow::bail!(
            "{} names a folder; name the MPCDI file to write (e.g. {}installation.mpcdi)",
            path.display(),
            path.display()
        );
    }
    if path.is_dir() {
        anyhow::bail!(
            "{} is a directory; name the MPCDI file to write (e.g. {}/installation.mpcdi)",
            path.display(),
            path.display()
        );
    }
    if !path.exists() {
        return Ok(());
    }
    // Opening a pipe would wait for a writer that may never come.
    anyhow::ensure!(
        path.metadata().is_ok_and(|m| m.is_file()),
        "{} exists and is not a regular file (a pipe, socket or device): not replaced (choose another name)",
        path.display()
    );
    let archive = std::fs::File::open(path)
        .ok()
        .and_then(|f| zip::ZipArchive::new(f).ok());
    let Some(archive) = archive.filter(|a| a.index_for_name("mpcdi.xml").is_some()) else {
        anyhow::bail!(
            "{} exists and is not an MPCDI file: not replaced (choose another name)",
            path.display()
        );
    };
    // Another tool's file is an installation's calibration, which no run may replace.
    anyhow::ensure!(
        archive.comment() == WRITTEN_BY.as_bytes(),
        "{} is an MPCDI file interreflect did not write: not replaced (choose another name)",
        path.display()
    );
    Ok(())
}

/// Refuses a path whose folder does not exist (checked once the output directory, which
/// may hold it, is made).
pub fn check_folder(path: &Path) -> Result<()> {
    let folder = match path.parent() {
        Some(folder) if !folder.as_os_str().is_empty() => folder,
        _ => Path::new("."),
    };
    anyhow::ensure!(
        folder.is_dir(),
        "{}: the folder {} does not exist",
        path.display(),
        folder.display()
    );
    Ok(())
}

/// Projector `p`'s region: its warp grid and its blend maps at its own resolution.
fn region(
    transport: &SceneTransport,
    caster: &ScreenRaycaster,
    p: usize,
    projector: &ProjectorModel,
) -> Region {
    let installation = &transport.installation;
    let patches = &installation.patches;
    let blend = &transport.blend;
    let camera = Camera::of_projector(projector);
    let lights = |px: f64, py: f64| {
        let hit = caster.hit_at(&camera, px, py)?;
        let point = patches.surfaces[hit.surface as usize]
            .surface
            .point(hit.u, hit.v);
        let blocked = installation
            .occlusion
            .as_ref()
            .is_some_and(|scene| scene.blocked(projector.position, point.position));
        let gain = projector.irradiance_at(point.position, point.normal);
        (!blocked && gain > 0.0).then_some((hit, point.position, gain))
    };
    let (w, h) = projector.resolution;
    let (grid_w, grid_h) = (w.div_ceil(WARP_STEP) + 1, h.div_ceil(WARP_STEP) + 1);
    // PFM rows run from the bottom of the image.
    let warp: Vec<f32> = (0..grid_h)
        .rev()
        .flat_map(|j| (0..grid_w).map(move |i| (i, j)))
        .flat_map(|(i, j)| {
            let (px, py) = (
                f64::from((i * WARP_STEP).min(w)),
                f64::from((j * WARP_STEP).min(h)),
            );
            lights(px, py).map_or([f32::NAN; 3], |(_, q, _)| q.as_vec3().to_array())
        })
        .collect();
    let n = patches.len();
    let reached: Vec<bool> = (0..n).map(|x| blend.reaching(x) > 0).collect();
    let floor: Vec<f64> = (0..n).map(|x| blend.irradiance(x, 0.0)).collect();
    let even_black = even_black_level(&floor, &reached);
    let maps: Vec<(u8, u8)> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (px, py) = (f64::from(i % w) + 0.5, f64::from(i / w) + 0.5);
            let Some((hit, _, gain)) = lights(px, py) else {
                return (0, 0);
            };
            let own = patches.patch_at(hit.surface as usize, hit.u, hit.v);
            let taps = reached_taps(patches, &reached, own, &hit);
            let weight: f64 = taps.iter().map(|&(x, t)| t * blend.weights()[p][x]).sum();
            let black: f64 = taps.iter().map(|&(x, t)| t * floor[x]).sum();
            let range = gain * (1.0 - projector.black_level);
            let lift = if range > 0.0 {
                (weight * (even_black - black).max(0.0) / range).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (encode(weight), encode(lift))
        })
        .collect();
    Region {
        name: projector.name.clone(),
        resolution: projector.resolution,
        frustum: Frustum::of(projector),
        position: projector.position,
        warp: (grid_w, grid_h, warp),
        alpha: maps.iter().map(|m| m.0).collect(),
        beta: maps.iter().map(|m| m.1).collect(),
    }
}

/// The black level the beta maps lift every point to: the 95th percentile of the black
/// the projectors give the patches they reach (the brightest few, next to a lens, are
/// left above it rather than lifting the whole screen).
fn even_black_level(floor: &[f64], reached: &[bool]) -> f64 {
    let mut levels: Vec<f64> = floor
        .iter()
        .zip(reached)
        .filter(|&(_, &r)| r)
        .map(|(&f, _)| f)
        .collect();
    if levels.is_empty() {
        return 0.0;
    }
    levels.sort_by(f64::total_cmp);
    levels[(levels.len() - 1) * 95 / 100]
}

/// A fraction in [0, 1] as an 8-bit value with [`MAP_GAMMA`] embedded.
fn encode(fraction: f64) -> u8 {
    (fraction.clamp(0.0, 1.0).powf(1.0 / MAP_GAMMA) * 255.0).round() as u8
}

/// A PFM (Portable Float Map) of 3-channel little-endian float32.
fn pfm((width, height, data): &(u32, u32, Vec<f32>)) -> Vec<u8> {
    let mut bytes = format!("PF\n{width} {height}\n-1.0\n").into_bytes();
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    bytes
}

/// An 8-bit grey PNG.
fn grey_png((width, height): (u32, u32), pixels: &[u8]) -> Result<Vec<u8>> {
    let image =
        image::GrayImage::from_raw(width, height, pixels.to_vec()).context("blend map size")?;
    let mut bytes = Vec::new();
    image.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )?;
    Ok(bytes)
}

/// `mpcdi.xml`.
fn mpcdi_xml(regions: &[Region]) -> Result<Vec<u8>> {
    let mut xml = Writer::new_with_indent(Vec::new(), b' ', 2);
    xml.write_event(Event::Decl(BytesDecl::new("1.0", Some("UTF-8"), None)))?;
    xml.create_element("MPCDI")
        .with_attributes([
            ("profile", "3d"),
            ("geometry", "1"),
            ("color", "1"),
            ("version", "2.0"),
        ])
        .write_inner_content(|xml| {
            xml.create_element("display").write_inner_content(|xml| {
                for region in regions {
                    write_buffer(xml, region)?;
                }
                Ok(())
            })?;
            xml.create_element("files").write_inner_content(|xml| {
                for region in regions {
                    write_fileset(xml, region)?;
                }
                Ok(())
            })?;
            Ok(())
        })?;
    Ok(xml.into_inner())
}

fn write_value<W: Write>(xml: &mut Writer<W>, name: &str, value: f64) -> std::io::Result<()> {
    xml.create_element(name)
        .write_text_content(BytesText::new(&format!("{value}")))?;
    Ok(())
}

fn write_buffer<W: Write>(xml: &mut Writer<W>, region: &Region) -> std::io::Result<()> {
    let (w, h) = (
        region.resolution.0.to_string(),
        region.resolution.1.to_string(),
    );
    xml.create_element("buffer")
        .with_attributes([
            ("id", region.name.as_str()),
            ("Xresolution", w.as_str()),
            ("Yresolution", h.as_str()),
        ])
        .write_inner_content(|xml| {
            xml.create_element("region")
                .with_attributes([
                    ("id", region.name.as_str()),
                    ("Xresolution", w.as_str()),
                    ("Yresolution", h.as_str()),
                    ("x", "0"),
                    ("y", "0"),
                    ("xsize", "1"),
                    ("ysize", "1"),
                ])
                .write_inner_content(|xml| {
                    let f = &region.frustum;
                    xml.create_element("frustum").write_inner_content(|xml| {
                        for (name, value) in [
                            ("yaw", f.yaw),
                            ("pitch", f.pitch),
                            ("roll", f.roll),
                            ("rightAngle", f.right),
                            ("leftAngle", f.left),
                            ("upAngle", f.up),
                            ("downAngle", f.down),
                        ] {
                            write_value(xml, name, value)?;
                        }
                        Ok(())
                    })?;
                    let p = region.position;
                    xml.create_element("coordinateFrame")
                        .write_inner_content(|xml| {
                            for (name, value) in [
                                ("posx", p.x),
                                ("posy", p.y),
                                ("posz", p.z),
                                ("yawx", 0.0),
                                ("yawy", 1.0),
                                ("yawz", 0.0),
                                ("pitchx", 1.0),
                                ("pitchy", 0.0),
                                ("pitchz", 0.0),
                                ("rollx", 0.0),
                                ("rolly", 0.0),
                                ("rollz", 1.0),
                            ] {
                                write_value(xml, name, value)?;
                            }
                            Ok(())
                        })?;
                    Ok(())
                })?;
            Ok(())
        })?;
    Ok(())
}

fn write_fileset<W: Write>(xml: &mut Writer<W>, region: &Region) -> std::io::Result<()> {
    let text = |xml: &mut Writer<W>, name: &str, value: &str| -> std::io::Result<()> {
        xml.create_element(name)
            .write_text_content(BytesText::new(value))?;
        Ok(())
    };
    xml.create_element("fileset")
        .with_attribute(("region", region.name.as_str()))
        .write_inner_content(|xml| {
            xml.create_element("geometryWarpFile")
                .write_inner_content(|xml| {
                    text(xml, "path", &format!("{}_warp.pfm", region.name))?;
                    text(xml, "interpolation", "linear")
                })?;
            for (element, suffix) in [("alphaMap", "alpha"), ("betaMap", "beta")] {
                xml.create_element(element).write_inner_content(|xml| {
                    text(xml, "path", &format!("{}_{suffix}.png", region.name))?;
                    text(xml, "componentDepth", "1")?;
                    text(xml, "bitDepth", "8")?;
                    text(xml, "gammaEmbedded", &format!("{MAP_GAMMA}"))
                })?;
            }
            Ok(())
        })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_an_mpcdi_file_interreflect_wrote_is_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let archive = |name: &str, comment: Option<&str>| {
            let path = dir.path().join(name);
            let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
            zip.start_file("mpcdi.xml", zip::write::SimpleFileOptions::default())
                .unwrap();
            zip.write_all(b"<MPCDI profile=\"3d\"/>").unwrap();
            if let Some(comment) = comment {
                zip.set_comment(comment).unwrap();
            }
            zip.finish().unwrap();
            path
        };
        let calibration = archive("calibration.mpcdi", None);
        let error = check_replaceable(&calibration).unwrap_err().to_string();
        assert!(error.contains("interreflect did not write"), "{error}");
        let other = archive("other.mpcdi", Some("made by a media server"));
        assert!(check_replaceable(&other).is_err());
        // Ours once, then edited by a calibration tool that kept our comment in its own.
        let edited = archive(
            "edited.mpcdi",
            Some(&format!("{WRITTEN_BY}; edited by CalibTool")),
        );
        assert!(check_replaceable(&edited).is_err());
        let ours = archive("ours.mpcdi", Some(WRITTEN_BY));
        check_replaceable(&ours).unwrap();
        check_replaceable(&dir.path().join("new.mpcdi")).unwrap();
    }

    #[test]
    fn the_frustum_of_a_shifted_lens_is_asymmetric() {
        let projector = ProjectorModel {
            name: "p".into(),
            position: DVec3::ZERO,
            rotation: glam::DQuat::IDENTITY,
            fov_y: 2.0 * 0.5f64.atan(),
            resolution: (1000, 1000),
            gamma: 2.2,
            black_level: 0.0,
            power: 1.0,
            intensity: crate::model::devices::Intensity::FlatField,
            uniformity: 1.0,
            lens_shift: (0.0, 0.5),
        };
        let f = Frustum::of(&projector);
        // Half-tangent 0.5; shifted up by half the image: from 0 to 1 (45 degrees) up.
        assert!(f.down.abs() < 1e-12 && (f.up - 45.0).abs() < 1e-12);
        assert!((f.right + f.left).abs() < 1e-12 && (f.right - 26.565).abs() < 1e-3);
        assert!(f.yaw.abs() + f.pitch.abs() + f.roll.abs() < 1e-12);
    }
}
