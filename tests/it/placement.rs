//! `place-leds`: the placed layout is written as a scene that reproduces the reported
//! figures, a count range gives a curve, and bad arguments are refused before any work.

use std::path::Path;

use super::{interreflect, scene_file, small_corner_text};

fn assets(folder: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets")
        .join(folder)
        .display()
        .to_string()
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

#[test]
fn placed_leds_are_written_as_a_scene_that_reproduces_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(
        &dir,
        "corner.ron",
        &small_corner_text().replace("columns: 12, rows: 8", "columns: 28, rows: 20"),
    );
    let out = dir.path().join("placed");
    let (ok, stdout, stderr) = interreflect(&[
        "place-leds",
        scene.to_str().unwrap(),
        "--targets",
        &assets("targets"),
        "--validate",
        &assets("validation"),
        "--count",
        "12",
        "--rounds",
        "6",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("unseen images"), "{stdout}");
    let report = report(&out);
    let count = &report["counts"][0];
    assert_eq!(count["count"], 12);
    assert_eq!(count["training"].as_array().unwrap().len(), 6);
    assert_eq!(count["validation"].as_array().unwrap().len(), 6);
    let placed = count["placed_training_mse"].as_f64().unwrap();
    let honeycomb = count["honeycomb_training_mse"].as_f64().unwrap();
    // A round is kept only when the true MSE falls: never worse than where it started.
    assert!(placed <= honeycomb, "{placed} vs {honeycomb}");
    // scene.ron holds the placed LEDs explicitly, 12 behind each wall, and `simulate` on it
    // gives the MSE the report claims for each training image.
    let text = std::fs::read_to_string(out.join("scene.ron")).unwrap();
    assert_eq!(text.matches("Explicit").count(), 2, "{text}");
    for entry in count["training"].as_array().unwrap().iter().take(2) {
        let name = entry[0].as_str().unwrap();
        let claimed = entry[2].as_f64().unwrap();
        let image = std::fs::read_dir(assets("targets"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.file_stem().is_some_and(|s| s == name))
            .unwrap();
        let sim = dir.path().join(format!("sim_{name}"));
        let (ok, _, stderr) = interreflect(&[
            "simulate",
            out.join("scene.ron").to_str().unwrap(),
            "--target",
            image.to_str().unwrap(),
            "--out",
            sim.to_str().unwrap(),
        ]);
        assert!(ok, "{stderr}");
        let simulated: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(sim.join("report.json")).unwrap())
                .unwrap();
        let mse = simulated["mse"].as_f64().unwrap();
        assert!(
            (mse - claimed).abs() <= 1e-3 * claimed.max(1.0),
            "{name}: simulate {mse}, report {claimed}"
        );
        assert_eq!(simulated["leds"], 24);
    }
}

#[test]
fn a_count_range_gives_a_curve_and_one_surface_can_be_placed_alone() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &small_corner_text());
    let out = dir.path().join("curve");
    let (ok, _, stderr) = interreflect(&[
        "place-leds",
        scene.to_str().unwrap(),
        "--targets",
        &format!("{}/camera.png", assets("targets")),
        "--count",
        "4..9",
        "--count-step",
        "4",
        "--surface",
        "corner/left",
        "--rounds",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let counts: Vec<u64> = report(&out)["counts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["count"].as_u64().unwrap())
        .collect();
    assert_eq!(counts, [4, 8, 9]);
    for file in [
        "scene_4.ron",
        "scene_8.ron",
        "scene_9.ron",
        "mse_against_count.png",
    ] {
        assert!(out.join(file).is_file(), "{file}");
    }
    // Only the left wall's array was placed; the right keeps the scene's honeycomb.
    let text = std::fs::read_to_string(out.join("scene_8.ron")).unwrap();
    assert_eq!(text.matches("Explicit").count(), 1, "{text}");
    assert_eq!(text.matches("Honeycomb").count(), 1, "{text}");
}

#[test]
fn bad_placement_arguments_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &small_corner_text());
    let out = dir.path().join("never");
    let base = |extra: &[&str]| {
        let targets = assets("targets");
        let mut args = vec![
            "place-leds",
            scene.to_str().unwrap(),
            "--targets",
            &targets,
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let (ok, _, stderr) = interreflect(&args);
        assert!(!ok, "{extra:?} ran");
        assert!(!out.exists(), "{extra:?}: output made");
        stderr
    };
    assert!(base(&["--count", "0"]).contains("at least 1"));
    assert!(base(&["--count", "9..3"]).contains("empty range"));
    // Ten million placements, or one whose largest count cannot fit: refused at once.
    assert!(base(&["--count", "1..100000000"]).contains("at most 200"));
    let largest = base(&["--count", "10..4000000000", "--count-step", "1000000000"]);
    assert!(largest.contains("--count 4000000000"), "{largest}");
    assert!(base(&["--count", "10", "--surface", "corner/middle"]).contains("corner/left"));
    assert!(base(&["--count", "10", "--method", "direct"]).contains("proposed"));
    // A spread to choose where there is none, or a coating the LEDs cannot darken.
    let refused_on = |name: &str, text: String, extra: &[&str]| {
        let other = scene_file(&dir, name, &text);
        let targets = assets("targets");
        let mut args = vec!["place-leds", other.to_str().unwrap(), "--targets", &targets];
        args.extend_from_slice(&["--count", "10", "--out", out.to_str().unwrap()]);
        args.extend_from_slice(extra);
        let (ok, _, stderr) = interreflect(&args);
        assert!(!ok && !out.exists(), "{name} ran");
        stderr
    };
    let points = small_corner_text().replace(
        "spread: Gaussian(sigma: 0.006)",
        "spread: PointSource(exponent: 1.0)",
    );
    let stderr = refused_on("points.ron", points, &["--spread"]);
    assert!(
        stderr.contains("--spread chooses a Gaussian spread's sigma"),
        "{stderr}"
    );
    let flat = small_corner_text().replace("r_min: (0.4, 0.4, 0.4)", "r_min: (0.8, 0.8, 0.8)");
    let stderr = refused_on("flat.ron", flat, &[]);
    assert!(
        stderr.contains("the coating's reflectance cannot change"),
        "{stderr}"
    );
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let (ok, _, stderr) = interreflect(&[
        "place-leds",
        scene.to_str().unwrap(),
        "--targets",
        empty.to_str().unwrap(),
        "--count",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok && stderr.contains("no PNG or JPEG"), "{stderr}");
    assert!(!out.exists());
    // Validation images it was trained on: one of the training folder's files, or a copy.
    let camera = assets("targets/camera.png");
    let copies = dir.path().join("copies");
    std::fs::create_dir(&copies).unwrap();
    std::fs::copy(&camera, copies.join("photo.png")).unwrap();
    for validate in [camera.as_str(), copies.to_str().unwrap()] {
        let stderr = base(&["--count", "10", "--validate", validate]);
        assert!(
            stderr.contains("is --targets'") && stderr.contains("camera.png"),
            "{stderr}"
        );
    }
    // Outputs into the folder of a target given as a file, where a run on the folder
    // would read its plot as a target; the same image through a link elsewhere too: its
    // folder is where it lies.
    let link = dir.path().join("link.png");
    std::os::unix::fs::symlink(copies.join("photo.png"), &link).unwrap();
    for photo in [copies.join("photo.png"), link] {
        let (ok, _, stderr) = interreflect(&[
            "place-leds",
            scene.to_str().unwrap(),
            "--targets",
            photo.to_str().unwrap(),
            "--count",
            "10",
            "--out",
            copies.to_str().unwrap(),
        ]);
        assert!(
            !ok && stderr.contains("is the output directory"),
            "{}: {stderr}",
            photo.display()
        );
        assert_eq!(std::fs::read_dir(&copies).unwrap().count(), 1);
    }
}
