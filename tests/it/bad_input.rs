//! Bad input as a hostile user gives it: every case gets a clear, specific refusal before
//! any work starts, nothing half-written, no panic, no hang, no user file lost.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use interreflect::output::OutputDir;

use crate::{corner_text, interreflect, scene_file, small_corner_text};

const BINARY: &str = env!("CARGO_BIN_EXE_interreflect");

fn target() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/targets/camera.png")
}

/// Runs the program with `args` (and `DISPLAY` removed unless `display` is given); returns
/// the output and the time it took.
fn run(args: &[&str]) -> (Output, Duration) {
    let start = Instant::now();
    let output = Command::new(BINARY)
        .args(args)
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .expect("run interreflect");
    (output, start.elapsed())
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// Asserts a refusal: a failing exit, no panic, each of `needles` in the message.
fn refused(output: &Output, needles: &[&str]) -> String {
    let message = stderr(output);
    assert!(!output.status.success(), "expected a refusal, got success");
    assert!(!message.contains("panicked"), "a panic: {message}");
    for needle in needles {
        assert!(message.contains(needle), "`{needle}` not in: {message}");
    }
    message
}

/// `simulate` of the small corner into `out` with extra `args`.
fn simulate(scene: &Path, out: &Path, args: &[&str]) -> (Output, Duration) {
    let mut all = vec![
        "simulate",
        scene.to_str().unwrap(),
        "--target",
        target().to_str().unwrap(),
    ]
    .into_iter()
    .map(String::from)
    .collect::<Vec<_>>();
    all.extend(["--out".into(), out.to_str().unwrap().into()]);
    all.extend(args.iter().map(|s| s.to_string()));
    let refs: Vec<&str> = all.iter().map(String::as_str).collect();
    run(&refs)
}

/// A corner scene's `text` with a second, small projector called `name` beside the first.
fn with_second_projector(text: &str, name: &str) -> String {
    let projector = format!(
        "        Projector(\n            name: \"{name}\",\n            position: (0.0, 0.06, 0.45),\n            look_at: (0.0, 0.05, 0.0),\n            fov_y_deg: 16.0,\n            resolution: (64, 48),\n            power: 1.0,\n        ),\n    ],\n    viewer:"
    );
    let changed = text.replace("    ],\n    viewer:", &projector);
    assert_ne!(changed, text, "the scene has a projector list to extend");
    changed
}

/// The visible (not hidden) files of a directory.
fn visible_files(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| !n.starts_with('.'))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

#[test]
fn non_finite_or_negative_method_settings_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let out = dir.path().join("out");
    for (args, field) in [
        (["--phi", "NaN"], "--phi"),
        (["--phi", "inf"], "--phi"),
        (["--phi=-1", ""], "--phi"),
        (["--epsilon", "NaN"], "--epsilon"),
        (["--relative-tolerance", "NaN"], "--relative-tolerance"),
        (["--relative-tolerance", "2"], "fraction in [0, 1)"),
    ] {
        let args: Vec<&str> = args.into_iter().filter(|a| !a.is_empty()).collect();
        let (output, took) = simulate(&scene, &out, &args);
        refused(&output, &[field]);
        assert!(took < Duration::from_secs(10), "{args:?} took {took:?}");
        assert!(!out.exists(), "nothing written for {args:?}");
    }
    // The viewer refuses them the same way, before it looks for a display.
    let (output, _) = run(&["view", scene.to_str().unwrap(), "--phi", "NaN"]);
    refused(&output, &["--phi"]);
}

#[test]
fn an_absurd_frame_rate_is_refused_and_frames_of_other_shapes_are_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let out = dir.path().join("out");
    let target = target();
    let common = |fps: &'static str| {
        vec![
            "movie",
            scene.to_str().unwrap(),
            "--frames",
            target.to_str().unwrap(),
            "--duration",
            "1",
            "--fps",
            fps,
            "--out",
            out.to_str().unwrap(),
        ]
    };
    let (output, took) = run(&common("1000000"));
    refused(&output, &["--fps", "at most 1000 frames per second"]);
    assert!(took < Duration::from_secs(10), "took {took:?}");
    assert!(!out.exists());
    let (output, _) = run(&common("1000.5"));
    refused(&output, &["--fps"]);

    let frames = dir.path().join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for (name, (w, h)) in [
        ("0.png", (40, 40)),
        ("1.png", (64, 48)),
        ("2.png", (40, 40)),
    ] {
        image::RgbImage::from_pixel(w, h, image::Rgb([90, 60, 30]))
            .save(frames.join(name))
            .unwrap();
    }
    let (output, _) = movie(&scene, &frames, &out, &["--no-images"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let message = stderr(&output);
    assert!(
        message.contains("are of 2 shapes (40 x 40, 64 x 48)"),
        "{message}"
    );
}

#[test]
fn a_nan_setting_given_to_the_app_is_an_error_not_a_hang() {
    use interreflect::model::optimisation::{Method, MethodKind};
    use interreflect::scene;
    use interreflect::sim::headless;
    let file = scene::parse(&small_corner_text(), "small").unwrap();
    let Method::Proposed(mut options) = Method::defaults(MethodKind::Proposed) else {
        unreachable!()
    };
    options.phi = f64::NAN;
    let start = Instant::now();
    let error = match headless::simulate(
        file,
        "small",
        interreflect::simulate::load_target(&target()).unwrap(),
        Method::Proposed(options),
    ) {
        Ok(_) => panic!("a NaN step was accepted"),
        Err(error) => error.to_string(),
    };
    assert!(error.contains("phi") && error.contains("NaN"), "{error}");
    assert!(start.elapsed() < Duration::from_secs(60));
}

#[test]
fn scenes_too_large_for_memory_are_refused_by_check_with_what_they_need() {
    let dir = tempfile::tempdir().unwrap();
    for (text, needles) in [
        // 16 million LEDs: their weights and the LED fit's model alone would need
        // hundreds of GB.
        (
            corner_text().replacen(
                "Honeycomb(pitch: 0.0115, columns: 6, rows: 10)",
                "Honeycomb(pitch: 0.00002, columns: 3400, rows: 4800)",
                1,
            ),
            vec![
                "leds[0].layout",
                "LED fit's sparse model",
                "16320060 LEDs",
                "GiB",
            ],
        ),
        // A 3.6 x 10^9-pixel viewer.
        (
            corner_text().replace("resolution: (396, 400)", "resolution: (60000, 60000)"),
            vec!["viewer.resolution", "60000 x 60000", "GiB"],
        ),
        // The most LEDs a layout can declare, in both arrays: counted and estimated
        // without overflow.
        (
            corner_text().replace(
                "Honeycomb(pitch: 0.0115, columns: 6, rows: 10)",
                "Honeycomb(pitch: 0.0115, columns: 4294967295, rows: 4294967295)",
            ),
            vec!["leds[", "GiB"],
        ),
        // A CAVE at 10^9 patches per metre: more patches than a count holds, said so (at
        // 10^12 a side alone holds more than a count of columns, refused by its field).
        (
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cave.ron"))
                .unwrap()
                .replace("patches_per_metre: 34.0", "patches_per_metre: 1e9"),
            vec!["screens:", "more than 1.8e19 patches need", "GiB"],
        ),
        // 65536 x 65536 LEDs: counted without overflow (not "120 UV LEDs").
        (
            corner_text().replacen("columns: 6, rows: 10", "columns: 65536, rows: 65536", 1),
            vec!["leds[0].layout", "4294967356 LEDs", "GiB"],
        ),
    ] {
        let path = scene_file(&dir, "huge.ron", &text);
        let (output, took) = run(&["check", path.to_str().unwrap()]);
        refused(&output, &needles);
        assert!(took < Duration::from_secs(20), "{took:?}");
    }
}

#[test]
fn a_bench_scale_that_overflows_the_patch_count_is_refused() {
    let (output, _) = run(&["bench", "--scale", "1073741825"]);
    refused(&output, &["--scale 1073741825", "columns"]);
}

#[test]
fn a_leds_csv_with_more_leds_than_a_frame_carries_is_refused_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("leds.csv");
    let mut text = String::from("index,screen,x,y,z,value\n");
    for i in 0..70_000 {
        text += &format!("{i},corner/left,0,0,0,0.5\n");
    }
    std::fs::write(&path, text).unwrap();
    let (output, _) = run(&[
        "hardware",
        "send",
        "--dry-run",
        "--leds",
        path.to_str().unwrap(),
    ]);
    refused(&output, &["leds.csv:65537", "at most 65535"]);
}

#[test]
fn a_viewer_that_sees_no_patch_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = corner_text().replace(
        "position: (0.0, 0.05, 0.5),\n        look_at: (0.0, 0.05, 0.0)",
        "position: (0.0, 0.05, 0.5),\n        look_at: (0.0, 0.05, 1.0)",
    );
    assert_ne!(text, corner_text());
    let path = scene_file(&dir, "away.ron", &text);
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    refused(&output, &["away.ron", "viewer", "sees no patch"]);
    // A sheet between the viewer and every patch hides them all (it reported a perfect
    // image of no pixels); one beside the view hides none.
    let sheet = |z: f64, x: f64| {
        let text = corner_text();
        let end = text.trim_end().strip_suffix(')').unwrap();
        format!(
            "{end}    occluders: [Mesh(vertices: [({}, -1.0, {z}), ({}, -1.0, {z}), ({x}, 2.0, {z})], triangles: [(0, 1, 2)])],\n)\n",
            x - 1.0,
            x + 1.0
        )
    };
    let path = scene_file(&dir, "walled-in.ron", &sheet(0.48, 0.0));
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    refused(
        &output,
        &["walled-in.ron", "viewer", "sees no patch", "occluders"],
    );
    let path = scene_file(&dir, "beside.ron", &sheet(0.48, 5.0));
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

#[test]
fn a_killed_run_never_leaves_a_file_that_looks_complete() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    for delay in [100, 300, 600, 900, 1400] {
        let out = dir.path().join(format!("out-{delay}"));
        let mut child = Command::new(BINARY)
            .args(["simulate", scene.to_str().unwrap(), "--target"])
            .arg(target())
            .arg("--out")
            .arg(&out)
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay));
        let _ = child.kill();
        let finished = child.wait().unwrap().success();
        let files = visible_files(&out);
        // Every file is whole (moved into place complete), and the report, moved last,
        // appears only beside all the others.
        for file in &files {
            let size = out.join(file).metadata().unwrap().len();
            assert!(size > 0, "{file} is empty after a kill at {delay} ms");
        }
        if finished || files.contains(&"report.json".to_string()) {
            assert!(files.len() >= 14, "{files:?}");
            let report = std::fs::read_to_string(out.join("report.json")).unwrap();
            serde_json::from_str::<serde_json::Value>(&report).unwrap();
        }
    }
}

#[test]
fn a_failing_write_names_the_file_and_leaves_the_directory_as_it_was() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let first = OutputDir::create("test", &out, &["a.csv", "report.json"], &[]).unwrap();
    for name in ["a.csv", "report.json"] {
        first
            .write(name, |p| Ok(std::fs::write(p, "first")?))
            .unwrap();
    }
    first.commit().unwrap();
    let second = OutputDir::create("test", &out, &["a.csv", "report.json"], &[]).unwrap();
    second
        .write("a.csv", |p| Ok(std::fs::write(p, "second")?))
        .unwrap();
    let error = second
        .write("report.json", |_| {
            Err(std::io::Error::from_raw_os_error(28).into()) // ENOSPC
        })
        .unwrap_err();
    let message = format!("{error:#}");
    assert!(
        message.contains(&out.join("report.json").display().to_string()),
        "{message}"
    );
    assert!(message.contains("No space left on device"), "{message}");
    drop(second);
    for name in ["a.csv", "report.json"] {
        assert_eq!(std::fs::read_to_string(out.join(name)).unwrap(), "first");
    }
    assert_eq!(visible_files(&out), ["a.csv", "report.json"]);
}

#[test]
fn a_run_that_fails_after_starting_leaves_the_earlier_results_alone() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let out = dir.path().join("out");
    let (output, _) = simulate(&scene, &out, &["--method", "projection"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let report = std::fs::read_to_string(out.join("report.json")).unwrap();
    // A solver that cannot reach its tolerance fails after the work started.
    let failing = scene_file(
        &dir,
        "failing.ron",
        &small_corner_text().replace(
            "    leds: [",
            "    solver: Solver(tolerance: 1e-12, max_iterations: 1),\n    leds: [",
        ),
    );
    let (output, _) = simulate(&failing, &out, &["--method", "proposed"]);
    refused(&output, &["did not converge"]);
    assert_eq!(
        std::fs::read_to_string(out.join("report.json")).unwrap(),
        report
    );
    let hidden: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("staging"))
        .collect();
    assert!(hidden.is_empty(), "{hidden:?}");
}

#[test]
fn files_of_an_earlier_run_do_not_stay_beside_new_results() {
    let dir = tempfile::tempdir().unwrap();
    let two = with_second_projector(&small_corner_text(), "front2");
    let two = scene_file(&dir, "two.ron", &two);
    let one = scene_file(&dir, "one.ron", &small_corner_text());
    let out = dir.path().join("out");
    let (output, _) = simulate(&two, &out, &["--method", "direct"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(out.join("projector_front2.png").exists());
    let (output, _) = simulate(&one, &out, &["--method", "direct"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(!out.join("projector_front2.png").exists());
    assert!(out.join("projector.png").exists());
}

#[test]
fn a_second_run_into_the_same_directory_is_refused_while_the_first_writes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let _first = OutputDir::create("test", &out, &["report.json"], &[]).unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let (output, took) = simulate(&scene, &out, &["--method", "direct"]);
    refused(&output, &["being written by another interreflect run"]);
    assert!(took < Duration::from_secs(10));
}

#[test]
fn inputs_are_never_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    std::fs::create_dir(&out).unwrap();
    let image = out.join("target.png");
    std::fs::copy(target(), &image).unwrap();
    let before = std::fs::read(&image).unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let (output, _) = run(&[
        "simulate",
        scene.to_str().unwrap(),
        "--target",
        image.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    refused(&output, &["target.png", "input"]);
    assert_eq!(std::fs::read(&image).unwrap(), before);

    let saved_as_report = out.join("report.json");
    std::fs::write(&saved_as_report, small_corner_text()).unwrap();
    let (output, _) = run(&[
        "simulate",
        saved_as_report.to_str().unwrap(),
        "--target",
        target().to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    refused(&output, &["report.json", "input"]);
    assert_eq!(
        std::fs::read_to_string(&saved_as_report).unwrap(),
        small_corner_text()
    );
}

/// `movie SCENE --frames FRAMES --fps 5 --out OUT` with `extra` options.
fn movie(scene: &Path, frames: &Path, out: &Path, extra: &[&str]) -> (Output, Duration) {
    let mut args = vec![
        "movie",
        scene.to_str().unwrap(),
        "--frames",
        frames.to_str().unwrap(),
        "--fps",
        "5",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    run(&args)
}

#[test]
fn a_folder_a_run_reads_is_never_written_into() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    // A movie of an earlier movie's perceived frames, into that movie's folder: its
    // frames would be replaced by the ones made from them.
    let frames = dir.path().join("movie/perceived");
    std::fs::create_dir_all(&frames).unwrap();
    let first = frames.join("00000.png");
    std::fs::copy(target(), &first).unwrap();
    let before = std::fs::read(&first).unwrap();
    let earlier = dir.path().join("movie");
    let (output, took) = movie(&scene, &frames, &earlier, &[]);
    refused(&output, &["perceived", "a folder this run reads"]);
    assert_eq!(std::fs::read(&first).unwrap(), before);
    assert!(took < Duration::from_secs(10));
    // `place-leds` into its folder of training images.
    let images = dir.path().join("training");
    std::fs::create_dir(&images).unwrap();
    std::fs::copy(target(), images.join("camera.png")).unwrap();
    let (output, _) = run(&[
        "place-leds",
        scene.to_str().unwrap(),
        "--targets",
        images.to_str().unwrap(),
        "--count",
        "10",
        "--out",
        images.to_str().unwrap(),
    ]);
    refused(
        &output,
        &["--targets", "training", "is the output directory"],
    );
    assert_eq!(visible_files(&images), ["camera.png"]);
}

#[test]
fn frames_that_cannot_be_read_are_named_not_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    std::fs::copy(target(), frames.join("000.png")).unwrap();
    std::os::unix::fs::symlink(dir.path().join("moved-away.png"), frames.join("001.png")).unwrap();
    let out = dir.path().join("out");
    let (output, _) = movie(&scene, &frames, &out, &[]);
    refused(&output, &["001.png", "cannot read"]);
    assert!(!out.exists());
}

#[test]
fn an_animation_too_large_to_hold_is_refused_from_its_header() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let path = dir.path().join("wide.gif");
    let mut encoder = image::codecs::gif::GifEncoder::new(std::fs::File::create(&path).unwrap());
    let frame = image::RgbaImage::from_pixel(8, 6, image::Rgba([9, 9, 9, 255]));
    encoder.encode_frame(image::Frame::new(frame)).unwrap();
    drop(encoder);
    // The logical screen, which every frame is composed onto: 65535 x 65535 (16 GiB).
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[6..10].copy_from_slice(&[0xFF; 4]);
    std::fs::write(&path, bytes).unwrap();
    let out = dir.path().join("out");
    let (output, took) = movie(&scene, &path, &out, &[]);
    refused(&output, &["wide.gif", "too large", "65535 x 65535"]);
    assert!(took < Duration::from_secs(10));
}

#[test]
fn a_movie_state_that_cannot_be_saved_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let out = dir.path().join("out");
    let state = dir.path().join("no-such-folder/state.json");
    let extra = ["--duration", "1", "--state", state.to_str().unwrap()];
    let (output, _) = movie(&scene, &target(), &out, &extra);
    refused(&output, &["--state", "no-such-folder", "does not exist"]);
    assert!(!out.exists(), "nothing written");
}

#[test]
fn a_piece_of_another_scene_or_plan_is_refused_and_a_long_horizon_ends_with_the_movie() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    for k in 0..3 {
        std::fs::copy(target(), frames.join(format!("{k}.png"))).unwrap();
    }
    let state = dir.path().join("state.json");
    let first = [
        "--no-images",
        "--frames-range",
        "0..2",
        "--state",
        state.to_str().unwrap(),
    ];
    let (output, _) = movie(&scene, &frames, &dir.path().join("a"), &first);
    assert!(output.status.success(), "{}", stderr(&output));
    let saved = std::fs::read(&state).unwrap();
    // The same name, another coating.
    let text = small_corner_text();
    let changed = text.replacen("sensitivity: 4.0", "sensitivity: 400.0", 1);
    assert_ne!(changed, text);
    let other = scene_file(&dir, "other.ron", &changed);
    let next = [
        "--no-images",
        "--frames-range",
        "2..3",
        "--state",
        state.to_str().unwrap(),
    ];
    let (output, _) = movie(&other, &frames, &dir.path().join("b"), &next);
    refused(&output, &["state.json", "another version of the scene"]);
    let mut planned = next.to_vec();
    planned.extend(["--planner", "lookahead"]);
    let (output, _) = movie(&scene, &frames, &dir.path().join("c"), &planned);
    refused(&output, &["state.json", "was made with the greedy planner"]);
    assert_eq!(std::fs::read(&state).unwrap(), saved, "the state is kept");
    // A horizon far past the movie's end plans to its end.
    let (output, _) = movie(
        &scene,
        &frames,
        &dir.path().join("d"),
        &["--no-images", "--planner", "lookahead", "--horizon", "1e20"],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    // Within a long movie (a still held for 5.6 hours), one of thousands of control
    // intervals (7.5 s on this coating) is refused before the hours its plans would take.
    let (output, _) = movie(
        &scene,
        &target(),
        &dir.path().join("long"),
        &[
            "--no-images",
            "--planner",
            "lookahead",
            "--horizon",
            "1e6",
            "--duration",
            "2e4",
        ],
    );
    refused(
        &output,
        &[
            "--horizon 1000000 s has each plan cover 2667 control intervals",
            "at most 1000",
        ],
    );
    // One shorter than a control interval would be planned as one, reported as given.
    let (output, _) = movie(
        &scene,
        &frames,
        &dir.path().join("e"),
        &[
            "--no-images",
            "--planner",
            "lookahead",
            "--horizon",
            "1e-12",
        ],
    );
    refused(
        &output,
        &["--horizon 1e-12 s is shorter than one control interval"],
    );
}

#[test]
fn names_that_become_file_names_must_be_unique_and_safe() {
    let dir = tempfile::tempdir().unwrap();
    let second = |name: &str| with_second_projector(&corner_text(), name);
    for (name, needle) in [
        ("front", "used twice"),
        ("../escape", "start with '.'"),
        ("a/b", "not '/'"),
        ("..", "start with '.'"),
        ("", "empty"),
    ] {
        let path = scene_file(&dir, "names.ron", &second(name));
        let (output, _) = run(&["check", path.to_str().unwrap()]);
        refused(&output, &["projectors[1].name", needle]);
    }
    // The scene's own name is no file name, but a terminal would act on an escape in it.
    let escaped = corner_text().replacen("name: \"corner\"", "name: \"a\u{1b}[31mred\"", 1);
    assert_ne!(escaped, corner_text());
    let path = scene_file(&dir, "escape.ron", &escaped);
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    refused(
        &output,
        &["escape.ron", "name", "invisible character '\\u{1b}'"],
    );
    // A right-to-left override makes the name read backwards: refused too, and quoted
    // escaped.
    let reversed = corner_text().replacen("name: \"corner\"", "name: \"ab\u{202e}cd\"", 1);
    let path = scene_file(&dir, "reversed.ron", &reversed);
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    let message = refused(&output, &["reversed.ron", "name", "'\\u{202e}'"]);
    assert!(!message.contains('\u{202e}'), "{message}");
    // The description is shown in the viewer: an escape there is refused too.
    let described = corner_text().replacen("description: \"", "description: \"\u{1b}[2J", 1);
    assert_ne!(described, corner_text());
    let path = scene_file(&dir, "described.ron", &described);
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    refused(&output, &["described.ron", "description", "'\\u{1b}'"]);
}

#[test]
fn the_viewer_without_a_display_says_so_in_one_line() {
    let (output, took) = run(&["view"]);
    let message = refused(&output, &["no display found", "xvfb-run"]);
    assert_eq!(message.trim().lines().count(), 1, "{message}");
    assert!(took < Duration::from_secs(30));
}

#[test]
fn screenshot_paths_that_cannot_be_written_are_refused_before_the_window_opens() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("shot.txt");
    let missing = dir.path().join("no/such/folder/shot.png");
    for (path, needle) in [
        (dir.path().to_path_buf(), "is a directory"),
        (text, ".png"),
        (missing, "does not exist"),
    ] {
        let (output, took) = run(&["view", "--screenshot", path.to_str().unwrap()]);
        refused(&output, &["--screenshot", needle]);
        assert!(took < Duration::from_secs(30));
    }
}

#[test]
fn a_design_study_the_scene_refuses_is_named_before_the_window_opens() {
    for (study, needles) in [
        (
            "material.r_mni=0.2..0.6:5",
            &["--design-study", "r_mni"][..],
        ),
        (
            "material.r_min=0.2..0.6",
            &["--design-study", "PATH=FROM..TO:STEPS"],
        ),
        (
            "material.r_min=0.2..0.6:1",
            &["--design-study", "at least 2 values"],
        ),
        // The coating's r_min must stay below r_max (0.8 on the corner).
        (
            "material.r_min=0.2..0.9:5",
            &["--design-study", "point 4", "r_min"],
        ),
    ] {
        let (output, took) = run(&["view", "--design-study", study]);
        refused(&output, needles);
        assert!(took < Duration::from_secs(30));
    }
}

#[test]
fn hardware_run_without_a_usable_port_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let out = dir.path().join("hw");
    let port = dir.path().join("ttyNONE");
    let image = target();
    for (extra, needle) in [
        (vec![], "--port is required"),
        (vec!["--port", port.to_str().unwrap()], "ttyNONE"),
    ] {
        let mut args = vec![
            "hardware",
            "run",
            scene.to_str().unwrap(),
            "--target",
            image.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        let (output, took) = run(&args);
        refused(&output, &[needle]);
        assert!(!out.exists(), "nothing written");
        assert!(took < Duration::from_secs(10));
    }
}

#[test]
fn an_out_that_is_a_file_is_refused_before_the_computation() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let file = dir.path().join("taken");
    std::fs::write(&file, "mine").unwrap();
    let (output, took) = simulate(&scene, &file, &[]);
    refused(&output, &["taken", "not a directory"]);
    assert!(took < Duration::from_secs(10));
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
}

/// A PNG that claims `width` x `height` pixels: signature, IHDR, a token IDAT, IEND.
fn png_header(width: u32, height: u32) -> Vec<u8> {
    fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
        let mut out = (data.len() as u32).to_be_bytes().to_vec();
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
        let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
        let mut digest = crc.digest();
        digest.update(kind);
        digest.update(data);
        out.extend_from_slice(&digest.finalize().to_be_bytes());
        out
    }
    let mut png = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]); // 8-bit grey
    png.extend(chunk(b"IHDR", &ihdr));
    png.extend(chunk(
        b"IDAT",
        &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    ));
    png.extend(chunk(b"IEND", &[]));
    png
}

#[test]
fn a_huge_target_is_called_too_large_with_its_size() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.png");
    std::fs::write(&path, png_header(20_000, 20_000)).unwrap();
    let message = format!(
        "{:#}",
        interreflect::simulate::load_target(&path).unwrap_err()
    );
    assert!(
        message.contains("huge.png")
            && message.contains("too large")
            && message.contains("20000 x 20000"),
        "{message}"
    );
    // A row too long for the decoder to set up for is as large: said so, not "memory
    // limit exceeded".
    std::fs::write(&path, png_header(2_147_483_647, 1)).unwrap();
    let message = format!(
        "{:#}",
        interreflect::simulate::load_target(&path).unwrap_err()
    );
    assert!(
        message.contains("too large") && message.contains("2147483647 x 1"),
        "{message}"
    );
}

#[test]
fn a_method_stopped_at_its_iteration_cap_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let out = dir.path().join("out");
    let (output, _) = simulate(&scene, &out, &["--iterations", "1", "--epsilon", "0"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("proposed did not converge"),
        "{}",
        stderr(&output)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["converged"], false);
}

#[test]
fn a_zero_timeout_is_refused() {
    let (output, _) = run(&[
        "hardware",
        "send",
        "--port",
        "/dev/null",
        "--leds",
        "leds.csv",
        "--timeout-ms",
        "0",
    ]);
    refused(&output, &["--timeout-ms"]);
}

#[test]
fn an_os_error_is_printed_once() {
    let dir = tempfile::tempdir().unwrap();
    let leds = dir.path().join("leds.csv");
    std::fs::write(&leds, "index,screen,x,y,z,value\n0,corner/left,0,0,0,0.5\n").unwrap();
    let (output, _) = run(&[
        "hardware",
        "send",
        "--port",
        "/dev/null",
        "--leds",
        leds.to_str().unwrap(),
    ]);
    let message = refused(&output, &["/dev/null"]);
    // Every sentence of the cause appears once, not once per level of the error chain.
    let cause = message.rsplit(": ").next().unwrap().trim().to_string();
    assert!(!cause.is_empty());
    assert_eq!(message.matches(&cause).count(), 1, "{message}");
}

/// Light scales and coordinates so extreme that the numbers overflow (an MSE of `inf`, a
/// NaN gradient, a vertex beyond single precision) are refused by field, not run.
#[test]
fn scales_and_coordinates_beyond_any_installation_are_refused_by_field() {
    let dir = tempfile::tempdir().unwrap();
    let occluder = |vertex: &str| {
        format!(
            "    occluders: [Mesh(vertices: [{vertex}, (0.01, 0.0, 0.2), (0.0, 0.01, 0.2)], triangles: [(0, 1, 2)])],\n)"
        )
    };
    let with_occluder = |text: String, vertex: &str| {
        let end = text.rfind(')').unwrap();
        format!("{}{}", &text[..end], occluder(vertex))
    };
    let cases = [
        (
            "white.ron",
            corner_text().replace("    leds: [", "    white_scale: Some(1e-300),\n    leds: ["),
            vec![
                "white.ron",
                "white_scale",
                "between 1e-9 and 1e12",
                "1e-300",
            ],
        ),
        (
            "power.ron",
            corner_text().replace("power: 1.0,", "power: 1e300,"),
            vec!["projectors[0].power", "1e300"],
        ),
        (
            "peak.ron",
            corner_text().replacen("depth: 0.01,", "depth: 0.01,\n            peak: 1e300,", 1),
            vec!["leds[0].peak", "1e300"],
        ),
        (
            "sensitivity.ron",
            corner_text().replace("sensitivity: 4.0,", "sensitivity: 1e300,"),
            vec!["material.sensitivity", "1e300"],
        ),
        (
            "far.ron",
            corner_text().replace(
                "position: (0.0, 0.05, 0.45),",
                "position: (0.0, 0.05, 1e200),",
            ),
            vec!["projectors[0].position", "within 1e6 m", "1e200"],
        ),
        (
            "vertex.ron",
            with_occluder(corner_text(), "(1e39, 0.0, 0.2)"),
            vec!["occluders[0].vertices[0]", "within 1e6 m", "1e39"],
        ),
        (
            "turned.ron",
            corner_text().replace(
                "shape: Corner(",
                "rotation_deg: (0.0, 1e17, 0.0),\n            shape: Corner(",
            ),
            vec!["rotation_deg", "within 1e6 degrees", "1e17"],
        ),
        (
            "wide.ron",
            corner_text().replace("resolution: (1024, 768)", "resolution: (4294967295, 1)"),
            vec!["projectors[0].resolution", "at most 65536 pixels on a side"],
        ),
        (
            "boxed.ron",
            corner_text().replace(
                "    leds: [",
                "    occluders: [Box(min: (-0.1, -0.1, 0.4), max: (0.1, 0.2, 0.6))],\n    leds: [",
            ),
            vec!["viewer.position", "inside occluders[0]"],
        ),
    ];
    for (name, text, needles) in cases {
        assert_ne!(text, corner_text(), "{name}");
        let path = scene_file(&dir, name, &text);
        let (output, _) = run(&["check", path.to_str().unwrap()]);
        refused(&output, &needles);
    }
    // A name a million characters long is quoted by its start and length.
    let long = "n".repeat(1_000_000);
    let path = scene_file(
        &dir,
        "long.ron",
        &corner_text().replacen("name: \"front\"", &format!("name: \"{long}\""), 1),
    );
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    let message = refused(&output, &["projectors[0].name", "(1000000 characters)"]);
    assert!(message.len() < 1000, "{} bytes", message.len());
    // A white scale a billion times below what the projectors show is no compensation.
    let path = scene_file(
        &dir,
        "dark.ron",
        &small_corner_text().replace("    leds: [", "    white_scale: Some(1e-9),\n    leds: ["),
    );
    let (output, _) = simulate(&path, &dir.path().join("dark"), &[]);
    refused(
        &output,
        &[
            "dark.ron: white_scale: 1e-9",
            "times the white its projectors show",
        ],
    );
    assert!(!dir.path().join("dark").exists());
    // `check` refuses it too, and a viewer that sees no screen, as every simulation would.
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    refused(&output, &["dark.ron: white_scale: 1e-9"]);
    let path = scene_file(
        &dir,
        "far.ron",
        &small_corner_text().replace("Orthographic(height: 0.1)", "Orthographic(height: 1e6)"),
    );
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    refused(&output, &["far.ron: viewer: no pixel of its"]);
    // A projector of one pixel whose ray passes beside the screen, its frustum over it.
    let path = scene_file(
        &dir,
        "beside.ron",
        &small_corner_text()
            .replace("look_at: (0.0, 0.05, 0.0),\n            fov_y_deg: 16.0,\n            resolution: (1024, 768)", "look_at: (0.3, 0.05, 0.0),\n            fov_y_deg: 120.0,\n            resolution: (1, 1)"),
    );
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    refused(
        &output,
        &["beside.ron: projectors[0]", "1 x 1 pixels' rays meets"],
    );
    let (output, _) = simulate(&path, &dir.path().join("beside"), &[]);
    refused(&output, &["beside.ron: projectors[0]"]);
    assert!(!dir.path().join("beside").exists());
    // At the ends of the ranges the scene is taken.
    let path = scene_file(
        &dir,
        "edge.ron",
        &with_occluder(
            corner_text().replace("power: 1.0,", "power: 1e12,"),
            "(1e6, 0.0, 0.2)",
        ),
    );
    let (output, _) = run(&["check", path.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
}

/// The viewer's screenshot never replaces what the run reads, nor the other screenshot,
/// and a movie of another scene with as many patches is not played on this one.
#[test]
fn the_viewer_refuses_to_replace_its_inputs_or_play_another_scenes_movie() {
    let dir = tempfile::tempdir().unwrap();
    let own = dir.path().join("target.png");
    std::fs::copy(target(), &own).unwrap();
    let before = std::fs::read(&own).unwrap();
    let own_text = own.to_str().unwrap();
    let (output, _) = run(&["view", "--target", own_text, "--screenshot", own_text]);
    refused(&output, &["--screenshot", "an input of this run"]);
    assert_eq!(std::fs::read(&own).unwrap(), before);
    let shot = dir.path().join("shot.png");
    let (output, _) = run(&[
        "view",
        "--screenshot",
        shot.to_str().unwrap(),
        "--projector-window",
        "windowed",
        "--projector-screenshot",
        dir.path().join("./shot.png").to_str().unwrap(),
    ]);
    refused(
        &output,
        &["--projector-screenshot", "is the --screenshot file too"],
    );
    // A picture of the user's under the screenshot's name is kept unless --overwrite asks.
    let picture = dir.path().join("picture.png");
    std::fs::copy(target(), &picture).unwrap();
    let (output, _) = run(&["view", "--screenshot", picture.to_str().unwrap()]);
    refused(
        &output,
        &["--screenshot", "picture.png exists", "--overwrite"],
    );
    let (output, _) = run(&[
        "view",
        "--projector-window",
        "windowed",
        "--projector-screenshot",
        picture.to_str().unwrap(),
        "--screenshot",
        shot.to_str().unwrap(),
    ]);
    refused(&output, &["--projector-screenshot", "picture.png exists"]);
    assert_eq!(std::fs::read(&picture).unwrap(), before);

    let scene = scene_file(&dir, "small.ron", &small_corner_text());
    let movie_dir = dir.path().join("movie");
    let (output, _) = movie(
        &scene,
        &target(),
        &movie_dir,
        &["--duration", "0.4", "--no-images"],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let renamed = scene_file(
        &dir,
        "renamed.ron",
        &small_corner_text().replacen("name: \"corner\"", "name: \"other\"", 1),
    );
    let (output, _) = run(&[
        "view",
        renamed.to_str().unwrap(),
        "--movie",
        movie_dir.to_str().unwrap(),
    ]);
    refused(&output, &["made for the scene `corner`", "`other`"]);
    let changed = scene_file(
        &dir,
        "changed.ron",
        &small_corner_text().replace("sensitivity: 4.0", "sensitivity: 5.0"),
    );
    let (output, _) = run(&[
        "view",
        changed.to_str().unwrap(),
        "--movie",
        movie_dir.to_str().unwrap(),
    ]);
    refused(&output, &["another version of the scene `corner`"]);
}

/// A closed pipe ends a command quietly, as it ends other Unix tools.
#[test]
fn output_into_a_closed_pipe_is_not_a_panic() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/corner.ron");
    let output = Command::new("sh")
        .arg("-c")
        .arg(format!("'{BINARY}' check '{}' | true", scene.display()))
        .output()
        .unwrap();
    let message = stderr(&output);
    assert!(!message.contains("panicked"), "{message}");
}

#[test]
fn a_design_study_of_more_values_than_the_panel_runs_is_refused() {
    let (output, took) = run(&[
        "view",
        "--design-study",
        "material.r_min=0.2..0.6:1000000000",
    ]);
    refused(
        &output,
        &["--design-study", "1000000000 values", "interreflect study"],
    );
    assert!(took < Duration::from_secs(30));
}

#[test]
fn a_stretched_target_or_a_screen_seen_in_a_few_pixels_is_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let wide = dir.path().join("wide.png");
    image::RgbImage::from_fn(64, 16, |x, _| image::Rgb([(x * 4) as u8, 128, 64]))
        .save(&wide)
        .unwrap();
    let simulate = |scene: &str, target: &Path, out: &str| {
        let scene = scene_file(&dir, &format!("{out}.ron"), scene);
        interreflect(&[
            "simulate",
            scene.to_str().unwrap(),
            "--target",
            target.to_str().unwrap(),
            "--method",
            "projection",
            "--out",
            dir.path().join(out).to_str().unwrap(),
        ])
    };
    let (ok, _, stderr) = simulate(&small_corner_text(), &wide, "stretched");
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("(64 x 16) is stretched to the viewer's 396 x 400"),
        "{stderr}"
    );
    assert!(!stderr.contains("pixels: the image MSE"), "{stderr}");
    let tiny_view = small_corner_text().replace("resolution: (396, 400)", "resolution: (16, 16)");
    assert_ne!(tiny_view, small_corner_text());
    let (ok, _, stderr) = simulate(&tiny_view, &target(), "tiny");
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("of its 256 pixels: the image MSE"),
        "{stderr}"
    );
    assert!(!stderr.contains("stretched"), "{stderr}");
    // As tall as the other was wide: as stretched.
    let tall = dir.path().join("tall.png");
    image::RgbImage::from_fn(16, 64, |_, y| image::Rgb([(y * 4) as u8, 128, 64]))
        .save(&tall)
        .unwrap();
    let (ok, _, stderr) = simulate(&small_corner_text(), &tall, "tall");
    assert!(ok && stderr.contains("(16 x 64) is stretched"), "{stderr}");
    // A movie of it is as stretched.
    let scene = scene_file(&dir, "movie.ron", &small_corner_text());
    let (ok, _, stderr) = interreflect(&[
        "movie",
        scene.to_str().unwrap(),
        "--frames",
        wide.to_str().unwrap(),
        "--duration",
        "0.1",
        "--fps",
        "10",
        "--no-images",
        "--out",
        dir.path().join("movie").to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("wide.png (64 x 16) is stretched to the viewer's 396 x 400"),
        "{stderr}"
    );
    // Pixels whose centres all miss the screen (12 x 12 pixels over 100 m, the screen
    // between the middle four): no image to judge, not a perfect one.
    let coarse = small_corner_text()
        .replace("Orthographic(height: 0.1)", "Orthographic(height: 100.0)")
        .replace("resolution: (396, 400)", "resolution: (12, 12)");
    let (ok, _, stderr) = simulate(&coarse, &target(), "coarse");
    assert!(!ok, "{stderr}");
    assert!(
        stderr.contains("no pixel of its 12 x 12 sees the screen"),
        "{stderr}"
    );
    // A row of pixels has no SSIM: refused, not judged perfect.
    let line = small_corner_text().replace("resolution: (396, 400)", "resolution: (2000, 10)");
    let (ok, _, stderr) = simulate(&line, &target(), "line");
    assert!(!ok, "{stderr}");
    assert!(
        stderr.contains("viewer.resolution: must be at least 11 x 11 pixels"),
        "{stderr}"
    );
}
