//! Several projectors on one screen, checked from the files `simulate` and `export` write:
//! the emission is every projector's own light through its own response, splitting a
//! projector in two changes nothing, a second projector fills a visitor's shadow, and the
//! default blend has no seams.

use std::path::{Path, PathBuf};

use interreflect::scene;

use crate::{interreflect, scene_file};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn scene_text(name: &str) -> String {
    std::fs::read_to_string(repo(&format!("scenes/{name}.ron"))).expect("shipped scene")
}

/// A `.npy` file of little-endian float32 read without the crate's own reader: its shape
/// and data.
fn read_npy(path: &Path) -> (Vec<usize>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..6], b"\x93NUMPY", "{}", path.display());
    let (header_len, start) = if bytes[6] == 1 {
        (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
    } else {
        (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        )
    };
    let header = std::str::from_utf8(&bytes[start..start + header_len]).unwrap();
    assert!(header.contains("'descr': '<f4'"), "{header}");
    assert!(header.contains("'fortran_order': False"), "{header}");
    let shape_text = header
        .split("'shape': (")
        .nth(1)
        .and_then(|rest| rest.split(')').next())
        .unwrap();
    let shape: Vec<usize> = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    let data: Vec<f32> = bytes[start + header_len..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    assert_eq!(data.len(), shape.iter().product::<usize>());
    (shape, data)
}

/// Runs `simulate` on `scene` for `target` with `method` and the `extra` arguments into
/// `out`.
fn simulate(scene: &Path, target: &Path, method: &str, extra: &[&str], out: &Path) {
    let mut args = vec![
        "simulate",
        scene.to_str().unwrap(),
        "--target",
        target.to_str().unwrap(),
        "--method",
        method,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (ok, _, stderr) = interreflect(&args);
    assert!(ok, "simulate {} {extra:?}: {stderr}", scene.display());
}

/// Runs `export` on `scene` into `out`.
fn export(scene: &Path, out: &Path) {
    let (ok, _, stderr) = interreflect(&[
        "export",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "export {}: {stderr}", scene.display());
}

/// Runs `simulate` and `export` on `scene` into `dir/sim` and `dir/export`.
fn simulate_and_export(scene: &Path, dir: &Path, method: &str, target: &str) -> (PathBuf, PathBuf) {
    let sim = dir.join("sim");
    let export_dir = dir.join("export");
    let target = repo(&format!("assets/targets/{target}"));
    simulate(scene, &target, method, &[], &sim);
    export(scene, &export_dir);
    (sim, export_dir)
}

fn report(sim: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(sim.join("report.json")).unwrap()).unwrap()
}

/// Checks `emission.npy = reflectance.npy * sum_p G_p * resp_p(input_p)` with each
/// projector's gamma and black level as the scene file gives them.
fn check_emission_adds_up(scene_path: &Path, sim: &Path, export: &Path) {
    let text = std::fs::read_to_string(scene_path).unwrap();
    let file = scene::parse(&text, "scene").unwrap();
    let (shape, emission) = read_npy(&sim.join("emission.npy"));
    let n = shape[0];
    let (_, reflectance) = read_npy(&sim.join("reflectance.npy"));
    let (input_shape, input) = read_npy(&sim.join("projector_input.npy"));
    let (gain_shape, gains) = read_npy(&export.join("projector_gains.npy"));
    let projectors = file.projectors.len();
    assert_eq!(input_shape, vec![projectors, n, 3]);
    assert_eq!(gain_shape, vec![projectors, n]);
    let peak = emission.iter().cloned().fold(0.0f32, f32::max) as f64;
    let mut worst = 0.0f64;
    for x in 0..n {
        for c in 0..3 {
            let light: f64 = file
                .projectors
                .iter()
                .enumerate()
                .map(|(p, def)| {
                    let value = f64::from(input[(p * n + x) * 3 + c]);
                    let response =
                        def.black_level + (1.0 - def.black_level) * value.powf(def.gamma);
                    f64::from(gains[p * n + x]) * response
                })
                .sum();
            let expected = f64::from(reflectance[x * 3 + c]) * light;
            let got = f64::from(emission[x * 3 + c]);
            let error = (got - expected).abs() / got.abs().max(1e-6 * peak);
            worst = worst.max(error);
        }
    }
    println!(
        "{}: emission vs files, worst relative error {worst:.2e}",
        scene_path.display()
    );
    assert!(worst <= 1e-4, "{}: {worst:.2e}", scene_path.display());
}

#[test]
fn emission_is_every_projector_s_light_through_its_own_response_on_every_shipped_scene() {
    for (name, method) in [
        ("corner-two-projectors", "proposed"),
        ("immersive-room", "projection"),
        ("dome-blended", "direct"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let path = repo(&format!("scenes/{name}.ron"));
        let (sim, export) = simulate_and_export(&path, dir.path(), method, "camera.png");
        check_emission_adds_up(&path, &sim, &export);
        // Every projector has its own image, and the report accounts for each.
        let report = report(&sim);
        let listed = report["projectors"].as_array().unwrap();
        let file = scene::parse(&std::fs::read_to_string(&path).unwrap(), name).unwrap();
        assert_eq!(listed.len(), file.projectors.len());
        let mut share = 0.0;
        for (entry, def) in listed.iter().zip(&file.projectors) {
            assert_eq!(entry["name"], def.name.as_str());
            let image = image::open(sim.join(format!("projector_{}.png", def.name)))
                .unwrap()
                .to_rgb8();
            assert_eq!(image.dimensions(), def.resolution);
            assert!(entry["patches_reached"].as_u64().unwrap() > 0);
            share += entry["share_of_light"].as_f64().unwrap();
        }
        assert!((share - 1.0).abs() < 1e-9, "{name}: shares sum to {share}");
    }
}

/// The shipped corner's projector as two co-located halves, `a` and `b`.
fn corner_with_split_projector() -> String {
    let text = crate::corner_text();
    let start = text.find("        Projector(").unwrap();
    let end = text[start..].find("        ),\n").unwrap() + start + "        ),\n".len();
    let one = &text[start..end];
    let half = |name: &str| {
        one.replace("name: \"front\"", &format!("name: \"{name}\""))
            .replace("power: 1.0", "power: 0.5")
    };
    let split = format!("{}{}", half("a"), half("b"));
    text.replace(one, &split)
}

#[test]
fn two_co_located_projectors_at_half_power_show_the_same_as_one() {
    let dir = tempfile::tempdir().unwrap();
    let one = scene_file(&dir, "one.ron", &crate::corner_text());
    let two = scene_file(&dir, "two.ron", &corner_with_split_projector());
    let run = |scene: &Path, name: &str| {
        let d = dir.path().join(name);
        std::fs::create_dir_all(&d).unwrap();
        simulate_and_export(scene, &d, "proposed", "camera.png").0
    };
    let (one, two) = (run(&one, "one"), run(&two, "two"));
    for file in ["radiosity.npy", "delivered_radiosity.npy"] {
        let (_, a) = read_npy(&one.join(file));
        let (_, b) = read_npy(&two.join(file));
        let mse = a
            .iter()
            .zip(&b)
            .map(|(x, y)| f64::from(x - y).powi(2))
            .sum::<f64>()
            / a.len() as f64;
        println!("{file}: one projector vs two halves, MSE {mse:.4}");
        assert!(mse <= 0.5, "{file}: MSE {mse}");
    }
    let (r1, r2) = (report(&one), report(&two));
    let (m1, m2) = (r1["mse"].as_f64().unwrap(), r2["mse"].as_f64().unwrap());
    assert!((m1 - m2).abs() <= 0.5, "mse {m1} vs {m2}");
    // Each half carries half the light.
    for entry in r2["projectors"].as_array().unwrap() {
        let share = entry["share_of_light"].as_f64().unwrap();
        assert!((share - 0.5).abs() < 1e-6, "{entry}");
    }
}

/// The two-projector corner with a visitor (a small box) in the left projector's beam.
fn corner_with_visitor(projectors: &str) -> String {
    let text = scene_text("corner-two-projectors");
    let text = match projectors {
        "both" => text,
        "left" => {
            let start = text
                .find("        Projector(\n            name: \"right\"")
                .unwrap();
            let end = text[start..].find("        ),\n").unwrap() + start + "        ),\n".len();
            text.replace(&text[start..end], "")
        }
        other => panic!("{other}"),
    };
    let text = text.trim_end().trim_end_matches(')').to_string();
    format!(
        "{text}    occluders: [\n        Box(min: (-0.07, 0.035, 0.2), max: (-0.05, 0.065, 0.22)),\n    ],\n)\n"
    )
}

#[test]
fn a_second_projector_fills_the_visitor_s_shadow() {
    let dir = tempfile::tempdir().unwrap();
    let mut runs = Vec::new();
    for which in ["both", "left"] {
        let scene = scene_file(&dir, &format!("{which}.ron"), &corner_with_visitor(which));
        let d = dir.path().join(which);
        std::fs::create_dir_all(&d).unwrap();
        runs.push(simulate_and_export(&scene, &d, "proposed", "camera.png"));
    }
    // The shadow: patches the left projector does not reach but the right one does.
    let (_, gains) = read_npy(&runs[0].1.join("projector_gains.npy"));
    let n = gains.len() / 2;
    let (_, left_alone) = read_npy(&runs[1].1.join("projector_gains.npy"));
    let shadow: Vec<usize> = (0..n)
        .filter(|&x| gains[x] == 0.0 && gains[n + x] > 0.0)
        .collect();
    assert!(shadow.len() > 20, "{} patches in the shadow", shadow.len());
    assert!(shadow.iter().all(|&x| left_alone[x] == 0.0));
    let shadow_mse = |sim: &Path| {
        let (_, b) = read_npy(&sim.join("radiosity.npy"));
        let (_, t) = read_npy(&sim.join("target_radiosity.npy"));
        shadow
            .iter()
            .flat_map(|&x| (0..3).map(move |c| x * 3 + c))
            .map(|i| f64::from(b[i] - t[i]).powi(2))
            .sum::<f64>()
            / (3 * shadow.len()) as f64
    };
    let (both, left) = (shadow_mse(&runs[0].0), shadow_mse(&runs[1].0));
    println!(
        "MSE in the visitor's shadow ({} patches): two projectors {both:.1}, the left one alone {left:.1}",
        shadow.len()
    );
    assert!(both < left, "two projectors {both} vs one {left}");
    // The blend weights sum to 1 wherever more than one projector reaches.
    let (_, weights) = read_npy(&runs[0].1.join("blend_weights.npy"));
    for x in 0..n {
        let reaching = (0..2).filter(|&p| gains[p * n + x] > 0.0).count();
        let sum = weights[x] + weights[n + x];
        if reaching > 1 {
            assert!((sum - 1.0).abs() < 1e-6, "patch {x}: weights sum to {sum}");
        }
    }
}

/// The largest change of any projector's input between neighbouring patches (same surface,
/// adjacent in the grid) that both show the grey target, lie where more than one projector
/// reaches, and have no projector at full white.
fn largest_jump_in_overlaps(scene_path: &Path, sim: &Path, export: &Path) -> (f64, usize) {
    let installation = scene::load(scene_path).unwrap().build("scene").unwrap();
    let patches = &installation.patches;
    let n = patches.len();
    let (shape, input) = read_npy(&sim.join("projector_input.npy"));
    let (_, gains) = read_npy(&export.join("projector_gains.npy"));
    let (_, target) = read_npy(&sim.join("target_radiosity.npy"));
    let projectors = shape[0];
    // The grey the viewer sees (patches it does not see have no target of their own).
    let mut levels: Vec<f32> = target.iter().step_by(3).copied().collect();
    levels.sort_by(f32::total_cmp);
    let grey = levels[levels.len() / 2];
    // Where a projector is at full white the headroom rule, not the blend, splits the rest.
    let saturated =
        |x: usize| (0..projectors).any(|p| (0..3).any(|c| input[(p * n + x) * 3 + c] >= 0.999));
    let overlap = |x: usize| {
        (target[x * 3] - grey).abs() <= 0.01 * grey
            && (0..projectors).filter(|&p| gains[p * n + x] > 0.0).count() > 1
            && !saturated(x)
    };
    let mut index = std::collections::HashMap::new();
    for x in 0..n {
        index.insert((patches.surface_of[x], patches.grid[x]), x);
    }
    let (mut worst, mut pairs) = (0.0f64, 0usize);
    for x in (0..n).filter(|&x| overlap(x)) {
        let (i, j) = patches.grid[x];
        for (di, dj) in [(1, 0), (0, 1)] {
            let Some(&y) = index.get(&(patches.surface_of[x], (i + di, j + dj))) else {
                continue;
            };
            if !overlap(y) {
                continue;
            }
            pairs += 1;
            for p in 0..projectors {
                // Where this projector lights both patches.
                if gains[p * n + x] > 0.0 && gains[p * n + y] > 0.0 {
                    for c in 0..3 {
                        let a = input[(p * n + x) * 3 + c];
                        let b = input[(p * n + y) * 3 + c];
                        worst = worst.max(f64::from(a - b).abs());
                    }
                }
            }
        }
    }
    (worst, pairs)
}

/// With a flat grey target (no detail of its own), the default blend changes every
/// projector's input smoothly across the overlaps. The bound is per scene because the
/// step between two patches is the feather's slope times the patches' size in the
/// projector's image: the corner's 1.2 mm patches are 1/70 of each image's width, the
/// dome's 15 cm patches up to 1/10 of a rim projector's ramp where its frustum's edge cuts
/// the dome at a slant. In input values (of 1): 0.05 is 13 of 255 levels.
const SEAM_BOUNDS: [(&str, f64); 2] = [("corner-two-projectors", 0.05), ("dome-blended", 0.2)];

#[test]
fn the_default_blend_has_no_seams_in_the_overlaps() {
    let dir = tempfile::tempdir().unwrap();
    let grey = dir.path().join("grey.png");
    image::RgbImage::from_pixel(64, 64, image::Rgb([128, 128, 128]))
        .save(&grey)
        .unwrap();
    for (name, bound) in SEAM_BOUNDS {
        let path = repo(&format!("scenes/{name}.ron"));
        let d = dir.path().join(name);
        let sim = d.join("sim");
        let exported = d.join("export");
        simulate(&path, &grey, "projection", &[], &sim);
        export(&path, &exported);
        let (worst, pairs) = largest_jump_in_overlaps(&path, &sim, &exported);
        println!(
            "{name}: largest input step between neighbours in overlaps {worst:.4} over {pairs} pairs"
        );
        assert!(
            pairs > 100,
            "{name}: {pairs} neighbouring pairs in overlaps"
        );
        assert!(
            worst <= bound,
            "{name}: a step of {worst}, more than {bound}"
        );
    }
}

/// One MPCDI region as read back: its frustum's tangents, pose, warp grid and alpha map.
struct ReadRegion {
    id: String,
    resolution: (u32, u32),
    /// tan of the left, right, up and down angles.
    tangents: [f64; 4],
    angles_deg: [f64; 4],
    rotation: glam::DQuat,
    position: glam::DVec3,
    /// Rows from the top; NaN where the pixel lights nothing.
    warp: (usize, usize, Vec<[f32; 3]>),
    alpha: image::GrayImage,
}

impl ReadRegion {
    /// Pixel coordinates of a world point through this region's frustum.
    fn project(&self, point: glam::DVec3) -> Option<(f64, f64)> {
        let local = self.rotation.inverse() * (point - self.position);
        if local.z >= 0.0 {
            return None;
        }
        let (tx, ty) = (local.x / -local.z, local.y / -local.z);
        let [left, right, up, down] = self.tangents;
        let (w, h) = (f64::from(self.resolution.0), f64::from(self.resolution.1));
        let (u, v) = (
            (tx - left) / (right - left) * w,
            (up - ty) / (up - down) * h,
        );
        ((0.0..w).contains(&u) && (0.0..h).contains(&v)).then_some((u, v))
    }

    /// The warp's surface point at pixel coordinates, bilinear between grid points (`None`
    /// next to a point that lights nothing).
    fn surface_at(&self, u: f64, v: f64, step: f64) -> Option<glam::DVec3> {
        let (gw, gh, grid) = &self.warp;
        let (gx, gy) = (u / step, v / step);
        let (i, j) = (gx as usize, gy as usize);
        if i + 1 >= *gw || j + 1 >= *gh {
            return None;
        }
        let (fx, fy) = (gx - i as f64, gy - j as f64);
        let at = |i: usize, j: usize| {
            let p = grid[j * gw + i];
            glam::DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
        };
        let corners = [at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)];
        if corners.iter().any(|c| c.is_nan()) {
            return None;
        }
        Some(
            corners[0] * (1.0 - fx) * (1.0 - fy)
                + corners[1] * fx * (1.0 - fy)
                + corners[2] * (1.0 - fx) * fy
                + corners[3] * fx * fy,
        )
    }

    /// The alpha map's weight (linear) at pixel coordinates.
    fn alpha_at(&self, u: f64, v: f64, gamma: f64) -> f64 {
        let (w, h) = self.alpha.dimensions();
        let value = self
            .alpha
            .get_pixel((u as u32).min(w - 1), (v as u32).min(h - 1))[0];
        (f64::from(value) / 255.0).powf(gamma)
    }
}

/// Reads an MPCDI file with roxmltree and a hand-written PFM reader: its regions.
fn read_mpcdi(path: &Path) -> (Vec<ReadRegion>, f64) {
    let mut archive = zip::ZipArchive::new(std::fs::File::open(path).unwrap()).unwrap();
    let mut read = |name: &str| -> Vec<u8> {
        let mut entry = archive
            .by_name(name)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut entry, &mut bytes).unwrap();
        bytes
    };
    let xml = String::from_utf8(read("mpcdi.xml")).unwrap();
    let document = roxmltree::Document::parse(&xml).unwrap();
    let root = document.root_element();
    assert_eq!(root.tag_name().name(), "MPCDI");
    assert_eq!(root.attribute("profile"), Some("3d"));
    fn child<'a, 'input>(
        node: roxmltree::Node<'a, 'input>,
        name: &str,
    ) -> roxmltree::Node<'a, 'input> {
        node.children()
            .find(|c| c.tag_name().name() == name)
            .unwrap_or_else(|| panic!("no <{name}>"))
    }
    let number = |node: roxmltree::Node, name: &str| -> f64 {
        child(node, name).text().unwrap().trim().parse().unwrap()
    };
    let mut regions = Vec::new();
    let mut gamma = 1.0;
    for region in root.descendants().filter(|n| n.has_tag_name("region")) {
        let id = region.attribute("id").unwrap().to_string();
        let resolution: (u32, u32) = (
            region.attribute("Xresolution").unwrap().parse().unwrap(),
            region.attribute("Yresolution").unwrap().parse().unwrap(),
        );
        let frustum = child(region, "frustum");
        let angles_deg =
            ["leftAngle", "rightAngle", "upAngle", "downAngle"].map(|n| number(frustum, n));
        let rotation = glam::DQuat::from_euler(
            glam::EulerRot::YXZ,
            number(frustum, "yaw").to_radians(),
            number(frustum, "pitch").to_radians(),
            number(frustum, "roll").to_radians(),
        );
        let frame = child(region, "coordinateFrame");
        let position = glam::DVec3::new(
            number(frame, "posx"),
            number(frame, "posy"),
            number(frame, "posz"),
        );
        let fileset = root
            .descendants()
            .find(|n| n.has_tag_name("fileset") && n.attribute("region") == Some(id.as_str()))
            .unwrap_or_else(|| panic!("no fileset for {id}"));
        let warp_path = child(child(fileset, "geometryWarpFile"), "path")
            .text()
            .unwrap()
            .to_string();
        let alpha_node = child(fileset, "alphaMap");
        let alpha_path = child(alpha_node, "path").text().unwrap().to_string();
        gamma = number(alpha_node, "gammaEmbedded");
        let pfm = read(&warp_path);
        let mut header = pfm.splitn(4, |&b| b == b'\n');
        assert_eq!(header.next(), Some(&b"PF"[..]));
        let size = std::str::from_utf8(header.next().unwrap()).unwrap();
        let (gw, gh) = size.split_once(' ').unwrap();
        let (gw, gh): (usize, usize) = (gw.parse().unwrap(), gh.trim().parse().unwrap());
        assert!(
            std::str::from_utf8(header.next().unwrap())
                .unwrap()
                .starts_with('-')
        );
        let floats: Vec<f32> = header
            .next()
            .unwrap()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(floats.len(), gw * gh * 3);
        // PFM rows run from the bottom.
        let grid: Vec<[f32; 3]> = (0..gh)
            .rev()
            .flat_map(|j| (0..gw).map(move |i| (j * gw + i) * 3))
            .map(|k| [floats[k], floats[k + 1], floats[k + 2]])
            .collect();
        let alpha = image::load_from_memory(&read(&alpha_path))
            .unwrap()
            .to_luma8();
        assert_eq!(alpha.dimensions(), resolution);
        regions.push(ReadRegion {
            id,
            resolution,
            tangents: angles_deg.map(|a| a.to_radians().tan()),
            angles_deg,
            rotation,
            position,
            warp: (gw, gh, grid),
            alpha,
        });
    }
    (regions, gamma)
}

#[test]
fn mpcdi_reads_back_with_each_projector_s_frustum_and_blend_maps_that_sum_to_one() {
    for name in ["dome-blended", "immersive-room"] {
        let dir = tempfile::tempdir().unwrap();
        let path = repo(&format!("scenes/{name}.ron"));
        let file = dir.path().join(format!("{name}.mpcdi"));
        let (ok, _, stderr) = interreflect(&[
            "export",
            path.to_str().unwrap(),
            "--out",
            dir.path().join("export").to_str().unwrap(),
            "--mpcdi",
            file.to_str().unwrap(),
        ]);
        assert!(ok, "{stderr}");
        let (regions, gamma) = read_mpcdi(&file);
        let scene = scene::load(&path).unwrap();
        assert_eq!(regions.len(), scene.projectors.len());
        for (region, def) in regions.iter().zip(&scene.projectors) {
            assert_eq!(region.id, def.name);
            assert_eq!(region.resolution, def.resolution);
            // The frustum's angles against the scene's lens: vertical field of view (from
            // fov_y_deg or the throw ratio), the aspect ratio and the lens shift.
            let [left, right, up, down] = region.tangents;
            let aspect = f64::from(def.resolution.0) / f64::from(def.resolution.1);
            let height = up - down;
            let expected_height = match (def.fov_y_deg, def.throw_ratio) {
                (Some(fov), _) => 2.0 * (0.5 * fov.to_radians()).tan(),
                (None, Some(throw_ratio)) => 1.0 / (throw_ratio * aspect),
                _ => unreachable!(),
            };
            assert!(
                (height - expected_height).abs() < 1e-9,
                "{}: {height}",
                def.name
            );
            assert!(((right - left) / height - aspect).abs() < 1e-9);
            let centre = (
                0.5 * (left + right) / (right - left),
                0.5 * (up + down) / height,
            );
            assert!((centre.0 - def.lens_shift[0]).abs() < 1e-9, "{}", def.name);
            assert!((centre.1 - def.lens_shift[1]).abs() < 1e-9, "{}", def.name);
            assert!(region.angles_deg[0] < 0.0 && region.angles_deg[1] > 0.0);
            // The optical axis points at the scene's look_at.
            let axis = region.rotation * glam::DVec3::NEG_Z;
            let wanted =
                (glam::DVec3::from(def.look_at) - glam::DVec3::from(def.position)).normalize();
            assert!(
                axis.angle_between(wanted).to_degrees() < 1e-6,
                "{}",
                def.name
            );
            assert!((region.position - glam::DVec3::from(def.position)).length() < 1e-12);
        }
        // Wherever several projectors light a point, their alpha maps sum to 1: every
        // other warp grid point of each projector, projected into the others through their
        // frusta, kept where their warp puts the same surface point there.
        let step = f64::from(interreflect::export::mpcdi::WARP_STEP);
        let mut errors = Vec::new();
        for (p, region) in regions.iter().enumerate() {
            let (gw, gh, grid) = &region.warp;
            for j in (0..*gh).step_by(2) {
                for i in (0..*gw).step_by(2) {
                    let x = grid[j * gw + i];
                    if x[0].is_nan() {
                        continue;
                    }
                    let point = glam::DVec3::new(f64::from(x[0]), f64::from(x[1]), f64::from(x[2]));
                    let (w, h) = region.resolution;
                    let (u, v) = (
                        (i as f64 * step).min(f64::from(w) - 0.5),
                        (j as f64 * step).min(f64::from(h) - 0.5),
                    );
                    let mut sum = region.alpha_at(u, v, gamma);
                    let mut lighting = 1;
                    for (q, other) in regions.iter().enumerate() {
                        if q == p {
                            continue;
                        }
                        let Some((u, v)) = other.project(point) else {
                            continue;
                        };
                        let Some(surface) = other.surface_at(u, v, step) else {
                            continue;
                        };
                        if surface.distance(point) < 0.02 {
                            sum += other.alpha_at(u, v, gamma);
                            lighting += 1;
                        }
                    }
                    if lighting > 1 {
                        errors.push((sum - 1.0).abs());
                    }
                }
            }
        }
        errors.sort_by(f64::total_cmp);
        let at = |f: f64| errors[((errors.len() - 1) as f64 * f) as usize];
        println!(
            "{name}: {} points lit by several projectors; |sum of alphas - 1|: median {:.4}, 99th percentile {:.4}, largest {:.3}",
            errors.len(),
            at(0.5),
            at(0.99),
            at(1.0)
        );
        assert!(
            errors.len() > 200,
            "{name}: {} points in overlaps",
            errors.len()
        );
        assert!(at(0.5) <= 0.01 && at(0.99) <= 0.05, "{name}");
    }
}

/// Each projector's light error, summed over patches and channels, when its image moves by
/// one patch in each of the four directions of its surfaces' grids, computed from the
/// files: `projector_input.npy` through each projector's gamma, times its gains.
fn light_error_under_shifts(scene_path: &Path, sim: &Path, export: &Path) -> f64 {
    let file = scene::load(scene_path).unwrap();
    let installation = file.build("scene").unwrap();
    let patches = &installation.patches;
    let n = patches.len();
    let (shape, input) = read_npy(&sim.join("projector_input.npy"));
    let (_, gains) = read_npy(&export.join("projector_gains.npy"));
    let mut index = std::collections::HashMap::new();
    for x in 0..n {
        index.insert((patches.surface_of[x], patches.grid[x]), x);
    }
    let mut error = 0.0;
    for (p, def) in file.projectors.iter().enumerate().take(shape[0]) {
        let fraction = |x: usize, c: usize| f64::from(input[(p * n + x) * 3 + c]).powf(def.gamma);
        let capacity = |x: usize| f64::from(gains[p * n + x]) * (1.0 - def.black_level);
        for x in (0..n).filter(|&x| capacity(x) > 0.0) {
            let (i, j) = patches.grid[x];
            for (di, dj) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let from = (i as i64 - di, j as i64 - dj);
                let moved = |c: usize| {
                    if from.0 < 0 || from.1 < 0 {
                        return 0.0;
                    }
                    index
                        .get(&(patches.surface_of[x], (from.0 as u32, from.1 as u32)))
                        .map_or(0.0, |&y| fraction(y, c))
                };
                for c in 0..3 {
                    error += (capacity(x) * (moved(c) - fraction(x, c))).powi(2);
                }
            }
        }
    }
    error
}

/// `--blend optimal` splits the same light differently: the patch solution, the emission
/// and the MSE are those of the feathered blend, the emission still adds up from the files,
/// and the light moves less when the projector images are shifted (an actual shift of
/// the written inputs, not the optimiser's own model of it).
#[test]
fn the_optimal_blend_delivers_the_same_light_and_suffers_less_from_misregistration() {
    let dir = tempfile::tempdir().unwrap();
    let path = repo("scenes/corner-two-projectors.ron");
    let target = repo("assets/targets/camera.png");
    let run = |blend: &str| {
        let sim = dir.path().join(blend);
        simulate(&path, &target, "proposed", &["--blend", blend], &sim);
        sim
    };
    let (feathered, optimal) = (run("feathered"), run("optimal"));
    let exported = dir.path().join("export");
    export(&path, &exported);
    check_emission_adds_up(&path, &optimal, &exported);
    let (a, b) = (report(&feathered), report(&optimal));
    assert_eq!(a["blend"]["mode"], "feathered");
    assert_eq!(b["blend"]["mode"], "optimal");
    assert_eq!(b["blend"]["converged"], true, "{}", b["blend"]);
    let (ma, mb) = (a["mse"].as_f64().unwrap(), b["mse"].as_f64().unwrap());
    assert!((ma - mb).abs() <= 1e-9 * ma, "patch MSE {ma} vs {mb}");
    let (_, ea) = read_npy(&feathered.join("emission.npy"));
    let (_, eb) = read_npy(&optimal.join("emission.npy"));
    assert_eq!(ea, eb, "the emission is the same light");
    let expected = (
        b["blend"]["misregistration_mse_feathered"]
            .as_f64()
            .unwrap(),
        b["blend"]["misregistration_mse"].as_f64().unwrap(),
    );
    assert!(expected.1 < expected.0, "{}", b["blend"]);
    let shifted = (
        light_error_under_shifts(&path, &feathered, &exported),
        light_error_under_shifts(&path, &optimal, &exported),
    );
    println!(
        "corner, two projectors, camera.png: expected misregistration MSE feathered {:.4}, optimal {:.4}; light error under one-patch shifts feathered {:.4e}, optimal {:.4e}",
        expected.0, expected.1, shifted.0, shifted.1
    );
    assert!(shifted.1 < shifted.0, "{shifted:?}");
}
