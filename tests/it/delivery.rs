//! The projector image delivers what the report claims, checked from the files alone with
//! geometry, optics and a radiosity solve written here, not taken from the code that made
//! the image: each pixel of `projector.png` is traced onto the corner's walls as
//! `patches.csv` describes them (8 x 8 rays where it straddles a patch edge), its flux
//! (intensity times solid angle times the response to its 8-bit value) is summed per
//! patch, multiplied by `reflectance.npy`, and radiosity is solved with `form_factors.npy`
//! by plain iteration.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use interreflect::export::read_npy_f32;
use interreflect::model::imaging::metrics::ssim_rgb;

const BINARY: &str = env!("CARGO_BIN_EXE_interreflect");

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

type V = [f64; 3];
fn sub(a: V, b: V) -> V {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: V, b: V) -> V {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn mul(a: V, s: f64) -> V {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: V, b: V) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V, b: V) -> V {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn normalize(a: V) -> V {
    mul(a, 1.0 / dot(a, a).sqrt())
}

/// A flat wall as `patches.csv` gives it: the grid's origin corner, the steps of one patch
/// along i and j, the normal, and the index of patch (0, 0).
struct Wall {
    origin: V,
    step_i: V,
    step_j: V,
    normal: V,
    columns: usize,
    rows: usize,
    first: usize,
}

impl Wall {
    /// Where the ray `origin + t direction` meets the wall: `(t, i, j)` in patch units.
    fn hit(&self, origin: V, direction: V) -> Option<(f64, f64, f64)> {
        let denominator = dot(direction, self.normal);
        if denominator.abs() < 1e-12 {
            return None;
        }
        let t = dot(sub(self.origin, origin), self.normal) / denominator;
        if t <= 0.0 {
            return None;
        }
        let q = sub(add(origin, mul(direction, t)), self.origin);
        // Solve q = a step_i + b step_j in the wall's plane.
        let (ii, ij, jj) = (
            dot(self.step_i, self.step_i),
            dot(self.step_i, self.step_j),
            dot(self.step_j, self.step_j),
        );
        let (qi, qj) = (dot(q, self.step_i), dot(q, self.step_j));
        let det = ii * jj - ij * ij;
        let a = (jj * qi - ij * qj) / det;
        let b = (ii * qj - ij * qi) / det;
        (a >= 0.0 && b >= 0.0 && a < self.columns as f64 && b < self.rows as f64)
            .then_some((t, a, b))
    }

    fn patch(&self, a: f64, b: f64) -> usize {
        self.first + (b as usize) * self.columns + a as usize
    }
}

/// The walls of `patches.csv` (every surface of the corner is flat) and the patch areas.
fn walls(path: &Path) -> (Vec<Wall>, Vec<f64>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut rows: Vec<(String, usize, usize, V, V, f64)> = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |k: usize| f[k].parse::<f64>().unwrap();
        rows.push((
            f[1].to_string(),
            f[2].parse().unwrap(),
            f[3].parse().unwrap(),
            [num(4), num(5), num(6)],
            [num(7), num(8), num(9)],
            num(10),
        ));
    }
    let areas = rows.iter().map(|r| r.5).collect();
    let mut walls = Vec::new();
    let mut start = 0;
    while start < rows.len() {
        let name = rows[start].0.clone();
        let end = start + rows[start..].iter().take_while(|r| r.0 == name).count();
        let columns = rows[start..end].iter().map(|r| r.1).max().unwrap() + 1;
        let rows_count = rows[start..end].iter().map(|r| r.2).max().unwrap() + 1;
        let centre = |i: usize, j: usize| rows[start + j * columns + i].3;
        let step_i = mul(
            sub(centre(columns - 1, 0), centre(0, 0)),
            1.0 / (columns - 1) as f64,
        );
        let step_j = mul(
            sub(centre(0, rows_count - 1), centre(0, 0)),
            1.0 / (rows_count - 1) as f64,
        );
        walls.push(Wall {
            origin: sub(centre(0, 0), add(mul(step_i, 0.5), mul(step_j, 0.5))),
            step_i,
            step_j,
            normal: rows[start].4,
            columns,
            rows: rows_count,
            first: start,
        });
        start = end;
    }
    (walls, areas)
}

/// The nearest wall a ray meets: `(wall, t, i, j)`.
fn trace(walls: &[Wall], origin: V, direction: V) -> Option<(usize, f64, f64, f64)> {
    walls
        .iter()
        .enumerate()
        .filter_map(|(k, w)| w.hit(origin, direction).map(|(t, a, b)| (k, t, a, b)))
        .min_by(|x, y| x.1.total_cmp(&y.1))
}

/// The corner's projector, as `scenes/corner.ron` gives it.
struct Lens {
    position: V,
    forward: V,
    right: V,
    up: V,
    tan_y: f64,
    aspect: f64,
    width: u32,
    height: u32,
    power: f64,
    gamma: f64,
    black: f64,
}

impl Lens {
    fn corner() -> Self {
        let position = [0.0, 0.05, 0.45];
        let forward = normalize(sub([0.0, 0.05, 0.0], position));
        let right = normalize(cross(forward, [0.0, 1.0, 0.0]));
        Self {
            position,
            forward,
            right,
            up: cross(right, forward),
            tan_y: 8f64.to_radians().tan(),
            aspect: 1024.0 / 768.0,
            width: 1024,
            height: 768,
            power: 1.0,
            gamma: 2.2,
            black: 0.002,
        }
    }

    /// The direction through image point `(px, py)` (pixels from the top-left), and the
    /// image-plane coordinates `(x, y)` at unit distance.
    fn ray(&self, px: f64, py: f64) -> (V, f64, f64) {
        let x = self.tan_y * self.aspect * (2.0 * px / f64::from(self.width) - 1.0);
        let y = self.tan_y * (1.0 - 2.0 * py / f64::from(self.height));
        let d = add(self.forward, add(mul(self.right, x), mul(self.up, y)));
        (normalize(d), x, y)
    }

    /// The image point `(px, py)` of a world point.
    fn project(&self, p: V) -> (f64, f64) {
        let q = sub(p, self.position);
        let z = dot(q, self.forward);
        let (x, y) = (dot(q, self.right) / z, dot(q, self.up) / z);
        (
            (x / (self.tan_y * self.aspect) + 1.0) * 0.5 * f64::from(self.width),
            (1.0 - y / self.tan_y) * 0.5 * f64::from(self.height),
        )
    }

    fn response(&self, value: u8) -> f64 {
        self.black + (1.0 - self.black) * (f64::from(value) / 255.0).powf(self.gamma)
    }
}

/// The corner exported once for all the tests here: the folder (with `patches.csv`), N,
/// and `form_factors.npy`.
fn exported() -> &'static (tempfile::TempDir, usize, Vec<f32>) {
    static EXPORT: OnceLock<(tempfile::TempDir, usize, Vec<f32>)> = OnceLock::new();
    EXPORT.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("export");
        let status = Command::new(BINARY)
            .args(["export"])
            .arg(root().join("scenes/corner.ron"))
            .arg("--out")
            .arg(&out)
            .status()
            .unwrap();
        assert!(status.success());
        let (n, m, f) = read_npy_f32(&out.join("form_factors.npy")).unwrap();
        assert_eq!(n, m);
        (dir, n, f)
    })
}

/// `simulate` of the corner for `target` with `method`; returns the output directory.
fn simulate(target: &Path, method: &str, dir: &Path) -> PathBuf {
    let out = dir.join(format!(
        "{}-{}",
        method.replace(' ', ""),
        target.file_stem().unwrap().to_string_lossy()
    ));
    simulate_scene(&root().join("scenes/corner.ron"), target, method, &out);
    out
}

/// `simulate` of `scene` for `target` with `method` (its name, then any settings) into
/// `out`; returns its stderr.
fn simulate_scene(scene: &Path, target: &Path, method: &str, out: &Path) -> String {
    let mut words = method.split_whitespace();
    let output = Command::new(BINARY)
        .arg("simulate")
        .arg(scene)
        .arg("--target")
        .arg(target)
        .args(["--method", words.next().expect("a method")])
        .args(words)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(output.status.success(), "{stderr}");
    stderr
}

/// N x 3 arrays as three channels.
fn channels(path: &Path) -> Vec<[f64; 3]> {
    let (n, three, data) = read_npy_f32(path).unwrap();
    assert_eq!(three, 3);
    (0..n)
        .map(|x| std::array::from_fn(|c| f64::from(data[3 * x + c])))
        .collect()
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

/// `B = E + r (F B)` by Jacobi iteration (reflectances below 1, row sums below 1).
fn solve(f: &[f32], n: usize, reflectance: &[[f64; 3]], emission: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let mut b = emission.to_vec();
    for _ in 0..200 {
        let mut next = emission.to_vec();
        let mut change = 0.0f64;
        for x in 0..n {
            let row = &f[x * n..(x + 1) * n];
            let mut gathered = [0.0; 3];
            for (y, &fxy) in row.iter().enumerate() {
                if fxy != 0.0 {
                    for c in 0..3 {
                        gathered[c] += f64::from(fxy) * b[y][c];
                    }
                }
            }
            for c in 0..3 {
                next[x][c] += reflectance[x][c] * gathered[c];
                change = change.max((next[x][c] - b[x][c]).abs());
            }
        }
        b = next;
        if change < 1e-9 {
            break;
        }
    }
    b
}

/// The per-patch MSE (0–255) of what `projector.png` in `out` delivers.
fn delivered_mse(out: &Path) -> f64 {
    let (dir, n, f) = exported();
    let (walls, areas) = walls(&dir.path().join("export/patches.csv"));
    let lens = Lens::corner();
    let image = image::open(out.join("projector.png")).unwrap().to_rgb8();
    let mut flux = vec![[0.0f64; 3]; *n];
    let pixel_plane = (2.0 * lens.tan_y * lens.aspect / f64::from(lens.width))
        * (2.0 * lens.tan_y / f64::from(lens.height));
    // The solid angle of a piece of the image plane around (x, y): its area times cos^3.
    let solid_angle = |area: f64, x: f64, y: f64| {
        let cos2 = 1.0 / (1.0 + x * x + y * y);
        area * cos2 * cos2.sqrt()
    };
    // A pixel whose centre lands well inside a patch (a footprint is a seventh of a patch
    // here) gives it all its flux; the others are split by 8 x 8 sub-pixel rays.
    let samples = 8;
    for row in 0..lens.height {
        for column in 0..lens.width {
            let light = image.get_pixel(column, row).0.map(|v| lens.response(v));
            let (px, py) = (f64::from(column) + 0.5, f64::from(row) + 0.5);
            let (direction, x, y) = lens.ray(px, py);
            if let Some((k, _, a, b)) = trace(&walls, lens.position, direction) {
                let inside = |t: f64| (0.25..0.75).contains(&t.fract());
                if inside(a) && inside(b) {
                    let patch = walls[k].patch(a, b);
                    for c in 0..3 {
                        flux[patch][c] += lens.power * solid_angle(pixel_plane, x, y) * light[c];
                    }
                    continue;
                }
            }
            let size = 1.0 / samples as f64;
            for sy in 0..samples {
                for sx in 0..samples {
                    let px = f64::from(column) + (sx as f64 + 0.5) * size;
                    let py = f64::from(row) + (sy as f64 + 0.5) * size;
                    let (direction, x, y) = lens.ray(px, py);
                    let Some((k, _, a, b)) = trace(&walls, lens.position, direction) else {
                        continue;
                    };
                    let patch = walls[k].patch(a, b);
                    let omega = solid_angle(pixel_plane * size * size, x, y);
                    for c in 0..3 {
                        flux[patch][c] += lens.power * omega * light[c];
                    }
                }
            }
        }
    }
    let reflectance = channels(&out.join("reflectance.npy"));
    let emission: Vec<[f64; 3]> = (0..*n)
        .map(|x| std::array::from_fn(|c| reflectance[x][c] * flux[x][c] / areas[x]))
        .collect();
    let radiosity = solve(f, *n, &reflectance, &emission);
    let white = report(out)["white_scale"].as_f64().unwrap();
    let target = channels(&out.join("target_radiosity.npy"));
    let mut sum = 0.0;
    for x in 0..*n {
        for c in 0..3 {
            sum += (radiosity[x][c] * 255.0 / white - target[x][c]).powi(2);
        }
    }
    sum / (3 * n) as f64
}

/// An image no test saw: a soft gradient, a dark disc, fine stripes and a bright square.
fn unseen_image(dir: &Path) -> PathBuf {
    let path = dir.join("unseen.png");
    let image = image::RgbImage::from_fn(300, 240, |x, y| {
        let (fx, fy) = (f64::from(x) / 300.0, f64::from(y) / 240.0);
        let mut v = [40.0 + 150.0 * fx, 60.0 + 120.0 * fy, 200.0 - 120.0 * fx];
        if (fx - 0.3).powi(2) + (fy - 0.6).powi(2) < 0.03 {
            v = [10.0, 12.0, 8.0];
        }
        if fx > 0.6 && fy < 0.4 && (x / 3) % 2 == 0 {
            v = [230.0, 225.0, 240.0];
        }
        image::Rgb(v.map(|c: f64| c.round() as u8))
    });
    image.save(&path).unwrap();
    path
}

#[test]
fn the_projector_image_delivers_the_reported_patch_mse() {
    let dir = tempfile::tempdir().unwrap();
    let unseen = unseen_image(dir.path());
    let camera = root().join("assets/targets/camera.png");
    // A dark silhouette on full white: patches at full white beside black ones, where a
    // patch out of reach once flooded its neighbours through the pixels they share.
    let horse = root().join("assets/validation/horse.png");
    let cases: Vec<(&Path, &str)> = vec![
        (&camera, "direct"),
        (&camera, "projection"),
        (&camera, "proposed"),
        // The image objective (the default) keeps light below full white for the detail:
        // the patches still get theirs.
        (&camera, "joint"),
        (&camera, "joint --objective patches"),
        (&unseen, "projection"),
        (&unseen, "proposed"),
        (&horse, "proposed"),
        (&horse, "joint"),
    ];
    for (target, method) in cases {
        let out = simulate(target, method, dir.path());
        let report = report(&out);
        let reported = report["mse"].as_f64().unwrap();
        let delivered = delivered_mse(&out);
        assert_eq!(
            report["delivery"]["delivers_method"],
            true,
            "{method} on {}: {}",
            target.display(),
            report["delivery"]
        );
        eprintln!(
            "{method} on {}: delivered {delivered:.2}, reported {reported:.2}",
            target.display()
        );
        assert!(
            (delivered - reported).abs() <= 0.1 * reported + 1.0,
            "{method} on {}: delivered {delivered:.2} vs reported {reported:.2}",
            target.display()
        );
    }
}

#[test]
fn the_perceived_image_is_the_light_the_image_delivers_and_is_sharp() {
    let dir = tempfile::tempdir().unwrap();
    let (export, n, f) = exported();
    let (walls, _) = walls(&export.path().join("export/patches.csv"));
    let lens = Lens::corner();
    for method in ["direct", "projection", "proposed"] {
        let out = simulate(
            &root().join("assets/targets/camera.png"),
            method,
            dir.path(),
        );
        let projector = image::open(out.join("projector.png")).unwrap().to_rgb8();
        let perceived = image::open(out.join("perceived.png")).unwrap().to_rgb8();
        let target = image::open(out.join("target.png")).unwrap().to_rgb8();
        let reflectance = channels(&out.join("reflectance.npy"));
        let radiosity = channels(&out.join("radiosity.npy"));
        let white = report(&out)["white_scale"].as_f64().unwrap();
        // Inter-reflected light per patch, H = F B (B on the 0–255 scale).
        let indirect: Vec<[f64; 3]> = (0..*n)
            .map(|x| {
                let row = &f[x * n..(x + 1) * n];
                std::array::from_fn(|c| {
                    row.iter()
                        .enumerate()
                        .map(|(y, &fxy)| f64::from(fxy) * radiosity[y][c])
                        .sum()
                })
            })
            .collect();
        // The viewer: orthographic, 0.1 m high, from (0, 0.05, 0.5) toward the corner.
        let (w, h) = perceived.dimensions();
        let eye = [0.0, 0.05, 0.5];
        let forward = normalize(sub([0.0, 0.05, 0.0], eye));
        let right = normalize(cross(forward, [0.0, 1.0, 0.0]));
        let up = cross(right, forward);
        let (view_h, view_w) = (0.1, 0.1 * f64::from(w) / f64::from(h));
        let mut expected = Vec::with_capacity((w * h) as usize);
        for py in 0..h {
            for px in 0..w {
                let x = (2.0 * (f64::from(px) + 0.5) / f64::from(w) - 1.0) * 0.5 * view_w;
                let y = (1.0 - 2.0 * (f64::from(py) + 0.5) / f64::from(h)) * 0.5 * view_h;
                let origin = add(eye, add(mul(right, x), mul(up, y)));
                let Some((k, t, a, b)) = trace(&walls, origin, forward) else {
                    expected.push([0.0; 3]);
                    continue;
                };
                let wall = &walls[k];
                let point = add(origin, mul(forward, t));
                // Direct light from the projector pixel that covers the point.
                let (qx, qy) = lens.project(point);
                let pixel = projector.get_pixel(qx as u32, qy as u32).0;
                let d = sub(point, lens.position);
                let distance2 = dot(d, d);
                let cosine = -dot(wall.normal, d) / distance2.sqrt();
                let gain = lens.power * cosine / distance2 * 255.0 / white;
                // Reflectance and inter-reflected light between patch centres.
                let interpolate = |field: &[[f64; 3]]| -> [f64; 3] {
                    let (gu, gv) = (a - 0.5, b - 0.5);
                    let (i0, j0) = (gu.floor(), gv.floor());
                    let (fu, fv) = (gu - i0, gv - j0);
                    let at = |i: f64, j: f64| {
                        let i = i.clamp(0.0, (wall.columns - 1) as f64) as usize;
                        let j = j.clamp(0.0, (wall.rows - 1) as f64) as usize;
                        field[wall.first + j * wall.columns + i]
                    };
                    std::array::from_fn(|c| {
                        (1.0 - fu) * (1.0 - fv) * at(i0, j0)[c]
                            + fu * (1.0 - fv) * at(i0 + 1.0, j0)[c]
                            + (1.0 - fu) * fv * at(i0, j0 + 1.0)[c]
                            + fu * fv * at(i0 + 1.0, j0 + 1.0)[c]
                    })
                };
                let r = interpolate(&reflectance);
                let hx = interpolate(&indirect);
                // An 8-bit image holds at most white.
                expected.push(std::array::from_fn(|c| {
                    (r[c] * (gain * lens.response(pixel[c]) + hx[c])).clamp(0.0, 255.0)
                }));
            }
        }
        let pixels = |image: &image::RgbImage| -> Vec<[f64; 3]> {
            image.pixels().map(|p| p.0.map(f64::from)).collect()
        };
        let seen = pixels(&perceived);
        let mse = expected
            .iter()
            .zip(&seen)
            .map(|(e, s)| (0..3).map(|c| (e[c] - s[c]).powi(2)).sum::<f64>())
            .sum::<f64>()
            / (3 * expected.len()) as f64;
        // Sharp where the target is sharp.
        let ssim = ssim_rgb(&seen, &pixels(&target), w as usize, h as usize);
        eprintln!("{method}: perceived.png against the light: MSE {mse:.2}; SSIM {ssim:.3}");
        assert!(
            mse <= 8.0,
            "{method}: the perceived image differs by MSE {mse:.2}"
        );
        // Direct lifts every black with inter-reflected light: it is not held to be sharp.
        if method != "direct" {
            assert!(ssim >= 0.90, "{method}: SSIM {ssim:.3} against the target");
        }
    }
}

#[test]
fn simulate_warns_when_the_images_cannot_deliver_the_solution() {
    // A projector of 8 x 6 pixels over 12 x 8 patches: no image it shows can give each
    // patch its own light, whatever the method reached.
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("coarse.ron");
    let text = crate::small_corner_text().replace("resolution: (1024, 768)", "resolution: (8, 6)");
    assert!(text.contains("resolution: (8, 6)"));
    std::fs::write(&scene, text).unwrap();
    let out = dir.path().join("out");
    let stderr = simulate_scene(
        &scene,
        &root().join("assets/targets/camera.png"),
        "projection",
        &out,
    );
    let report = report(&out);
    let (reported, delivered) = (
        report["mse"].as_f64().unwrap(),
        report["delivered_mse"].as_f64().unwrap(),
    );
    assert!(
        delivered > 1.1 * reported + 1.0,
        "the coarse projector delivers {delivered:.2} against {reported:.2}"
    );
    // The report says so itself, however well the last pass agreed with its own images.
    let delivery = &report["delivery"];
    assert_eq!(delivery["delivers_method"], false, "{delivery}");
    let departure = delivery["departure"].as_f64().unwrap();
    assert!(departure > 0.05, "departure {departure} of {delivery}");
    assert!(
        stderr.contains(&format!(
            "warning: the projector images deliver a per-patch MSE of {delivered:.2}, not the {reported:.2}"
        )),
        "{stderr}"
    );
}

/// A visitor between the viewer and the screen, out of the projector's beam (the viewer
/// stands behind the projector), hides the screen from the eye and nothing else: the
/// solution and the light are the same, and the perceived and target images are black
/// exactly over the visitor's silhouette (the orthographic viewer looks along -z), as
/// where no screen is seen, and those pixels leave the image metrics.
#[test]
fn a_visitor_in_front_of_the_viewer_hides_the_screen_behind_them() {
    let dir = tempfile::tempdir().unwrap();
    let text = crate::small_corner_text();
    let visitor =
        "    occluders: [Box(min: (-0.02, 0.03, 0.47), max: (0.01, 0.06, 0.48))],\n    leds: [";
    let hidden = text.replacen("    leds: [", visitor, 1);
    assert_ne!(hidden, text);
    let target = root().join("assets/targets/camera.png");
    let run = |name: &str, text: &str| {
        let scene = dir.path().join(format!("{name}.ron"));
        std::fs::write(&scene, text).unwrap();
        let out = dir.path().join(name);
        simulate_scene(&scene, &target, "proposed", &out);
        out
    };
    let (open, occluded) = (run("open", &text), run("occluded", &hidden));
    assert_eq!(
        std::fs::read(open.join("radiosity.npy")).unwrap(),
        std::fs::read(occluded.join("radiosity.npy")).unwrap(),
        "the visitor stands out of the projector's beam"
    );
    // The viewer: orthographic, 0.1 m high, centred on (0, 0.05), 396 x 400 pixels.
    let (width, height) = (396u32, 400u32);
    let metres = |px: u32, py: u32| {
        let half = 0.05;
        let x = (2.0 * (f64::from(px) + 0.5) / f64::from(width) - 1.0) * half * f64::from(width)
            / f64::from(height);
        let y = 0.05 + (1.0 - 2.0 * (f64::from(py) + 0.5) / f64::from(height)) * half;
        (x, y)
    };
    for file in ["perceived.png", "target.png"] {
        let a = image::open(open.join(file)).unwrap().to_rgb8();
        let b = image::open(occluded.join(file)).unwrap().to_rgb8();
        assert_eq!(a.dimensions(), (width, height));
        let (mut behind, mut blacked) = (0, 0);
        for (px, py, pixel) in b.enumerate_pixels() {
            let (x, y) = metres(px, py);
            // A margin of a pixel around the silhouette's edges.
            let margin = 0.1 / f64::from(height);
            let inside = (-0.02 + margin..0.01 - margin).contains(&x)
                && (0.03 + margin..0.06 - margin).contains(&y);
            let outside = !(-0.02 - margin..0.01 + margin).contains(&x)
                || !(0.03 - margin..0.06 + margin).contains(&y);
            if inside {
                behind += 1;
                if pixel.0 == [0, 0, 0] {
                    blacked += 1;
                }
            } else if outside {
                assert_eq!(pixel, a.get_pixel(px, py), "{file}: pixel ({px}, {py})");
            }
        }
        assert!(behind > 5000, "{behind} pixels behind the visitor");
        assert_eq!(
            blacked, behind,
            "{file}: pixels behind the visitor that show the screen"
        );
    }
    let (open, occluded) = (report(&open), report(&occluded));
    assert_eq!(open["mse"], occluded["mse"]);
    assert_ne!(open["image_mse"], occluded["image_mse"]);
}
