//! The command line, as a user runs it.

use crate::{corner_text, interreflect, scene_file, small_corner_text};

#[test]
fn check_accepts_the_shipped_scenes_and_refuses_a_broken_one() {
    for name in ["corner", "cylinder", "dome", "cave"] {
        let path = format!("{}/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"));
        let (ok, out, err) = interreflect(&["check", &path]);
        assert!(ok, "{name}: {err}");
        assert!(out.contains("ok"), "{out}");
        // What it will need in memory, and for what.
        assert!(
            out.contains("memory: about") && out.contains("form factors of"),
            "{out}"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let broken = scene_file(
        &dir,
        "bad.ron",
        &corner_text().replace("gamma: 2.2", "gamma: -1.0"),
    );
    let (ok, _, err) = interreflect(&["check", broken.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        err.contains("bad.ron") && err.contains("projectors[0].gamma"),
        "{err}"
    );
    // Odd but legal: accepted, with a warning that names the file and the surface.
    let unlit = scene_file(
        &dir,
        "unlit.ron",
        &corner_text().replace("fov_y_deg: 16.0", "fov_y_deg: 16.0, lens_shift: (0.6, 0.0)"),
    );
    let (ok, _, err) = interreflect(&["check", unlit.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(
        err.contains("warning: ")
            && err.contains("unlit.ron")
            && err.contains("is lit by no projector"),
        "{err}"
    );
}

#[test]
fn default_run_summarises_the_embedded_corner() {
    let (ok, out, err) = interreflect(&["run"]);
    assert!(ok, "{err}");
    assert!(out.contains("5040"), "{out}");
    assert!(out.contains("inter-reflection adds"), "{out}");
}

#[test]
fn export_writes_the_three_files() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let out = dir.path().join("out");
    let (ok, _, err) = interreflect(&[
        "export",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    for file in ["patches.csv", "form_factors.npy", "led_weights.npy"] {
        assert!(out.join(file).metadata().unwrap().len() > 0, "{file}");
    }
}

#[test]
fn bench_json_has_the_comparable_keys() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let (ok, out, err) =
        interreflect(&["bench", scene.to_str().unwrap(), "--json", "--repeats", "3"]);
    assert!(ok, "{err}");
    let json: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(json["patches"], 96);
    for key in [
        "form_factors_ms",
        "forward_rgb_ms",
        "reverse_rgb_ms",
        "proposed_iteration_ms",
        "proposed_run_ms",
        "delivery_ms",
        "image_ssim_ms",
        "movie_frame_ms",
        "movie_frame_evaluated_ms",
        "movie_plan_ms",
    ] {
        assert!(json[key].as_f64().unwrap() >= 0.0, "{key}");
    }
    // One projector: no split to optimise.
    assert!(json["optimal_split_ms"].is_null(), "{json}");
}

#[test]
fn a_walk_start_must_be_three_numbers() {
    let (ok, _, err) = interreflect(&["view", "--walk-from", "1,2", "--walk-to", "0,0,0"]);
    assert!(!ok);
    assert!(err.contains("expected X,Y,Z"), "{err}");
    let (ok, _, err) = interreflect(&["view", "--walk-from", "-1,2,3"]);
    assert!(!ok);
    assert!(
        err.contains("--walk-to"),
        "the look-at point is required too: {err}"
    );
}

/// `simulate` of the small corner on camera with `method` and `settings`, into `out` under
/// `dir`: its report and standard error.
fn simulate_small(
    dir: &tempfile::TempDir,
    method: &str,
    settings: &[&str],
    out: &str,
) -> (serde_json::Value, String) {
    let scene = scene_file(dir, "small.ron", &small_corner_text());
    let target = format!("{}/assets/targets/camera.png", env!("CARGO_MANIFEST_DIR"));
    let out = dir.path().join(out);
    let mut args = vec![
        "simulate",
        scene.to_str().unwrap(),
        "--target",
        &target,
        "--method",
        method,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(settings);
    let (ok, _, err) = interreflect(&args);
    assert!(ok, "{err}");
    let report = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    (report, err)
}

#[test]
fn the_image_objective_trades_per_patch_error_for_the_images() {
    let dir = tempfile::tempdir().unwrap();
    let (patches, _) = simulate_small(&dir, "joint", &["--objective", "patches"], "patches");
    // `joint`'s default.
    let (image, _) = simulate_small(&dir, "joint", &[], "image");
    assert_eq!(patches["objective"], "patches");
    assert_eq!(image["objective"], "image");
    let of = |report: &serde_json::Value, key: &str| report[key].as_f64().unwrap();
    assert!(
        of(&image, "image_mse") < of(&patches, "image_mse"),
        "image MSE {} vs {}",
        of(&image, "image_mse"),
        of(&patches, "image_mse")
    );
    assert!(of(&image, "mse") >= of(&patches, "mse"), "{image}");
    let (proposed, err) = simulate_small(&dir, "proposed", &["--objective", "image"], "p");
    assert!(
        err.contains("warning: --objective is not a setting of `proposed`: ignored"),
        "{err}"
    );
    assert_eq!(proposed["objective"], "patches");
}

#[test]
fn settings_of_proposed_given_with_another_method_are_named_as_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let settings = ["--iterations", "5", "--phi", "0.5"];
    let (_, err) = simulate_small(&dir, "projection", &settings, "projection");
    assert!(
        err.contains("warning: --phi, --iterations are not settings of `projection`: ignored"),
        "{err}"
    );
    // With `proposed` they are its settings: no warning.
    let (_, err) = simulate_small(&dir, "proposed", &settings, "proposed");
    assert!(!err.contains("ignored"), "{err}");
}

#[test]
fn joint_iterations_cap_the_gradient_steps_of_joint_only() {
    let dir = tempfile::tempdir().unwrap();
    let steps = |n| ["--joint-iterations", n];
    // `joint` takes `proposed`'s iterations and then at most the steps it is given.
    let (proposed, err) = simulate_small(&dir, "proposed", &steps("2"), "proposed");
    assert!(
        err.contains("warning: --joint-iterations is not a setting of `proposed`: ignored"),
        "{err}"
    );
    let before = proposed["iterations"].as_u64().unwrap();
    let (joint, _) = simulate_small(&dir, "joint", &steps("2"), "joint");
    let iterations = joint["iterations"].as_u64().unwrap();
    assert!(
        iterations <= before + 2,
        "joint ran {iterations} iterations after proposed's {before}"
    );
    let (longer, _) = simulate_small(&dir, "joint", &steps("200"), "longer");
    assert!(
        longer["iterations"].as_u64().unwrap() > before + 2,
        "{longer}"
    );
    assert!(longer["mse"].as_f64().unwrap() <= joint["mse"].as_f64().unwrap());
}

/// A standard output that cannot be written (a full disk) ends a command with an error
/// naming it, not a panic; a closed pipe ends it quietly.
#[cfg(target_os = "linux")]
#[test]
fn a_full_standard_output_is_an_error_not_a_panic() {
    let path = format!("{}/scenes/corner.ron", env!("CARGO_MANIFEST_DIR"));
    let full = std::fs::File::options()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_interreflect"))
        .args(["check", &path])
        .stdout(full)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{err}");
    assert!(
        err.contains("error: cannot write to the standard output") && !err.contains("panicked"),
        "{err}"
    );
}
