//! `interreflect movie`: the kinetics re-integrated from the files alone, the still and
//! instant limits against `simulate`, planning ahead against greedy, and pieces of a movie
//! against one whole run.

use std::path::{Path, PathBuf};

use crate::{corner_text, interreflect, scene_file};

/// The corner with a coating that switches in `seconds`, at `columns x rows` patches.
fn corner_switching(seconds: f64, (columns, rows): (u32, u32)) -> String {
    corner_text()
        .replace(
            "switching_time_s: Some(60.0)",
            &format!("switching_time_s: Some({seconds})"),
        )
        .replace(
            "columns: 84, rows: 60",
            &format!("columns: {columns}, rows: {rows}"),
        )
}

fn target(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/targets")
        .join(name)
}

/// A GIF of shipped targets (256 x 256), each shown for its milliseconds.
pub fn gif(dir: &Path, name: &str, frames: &[(&str, u32)]) -> PathBuf {
    let path = dir.join(name);
    let file = std::fs::File::create(&path).unwrap();
    let mut encoder = image::codecs::gif::GifEncoder::new_with_speed(file, 30);
    for (image, ms) in frames {
        let rgba = image::open(target(image))
            .unwrap()
            .resize_exact(256, 256, image::imageops::FilterType::Triangle)
            .to_rgba8();
        encoder
            .encode_frame(image::Frame::from_parts(
                rgba,
                0,
                0,
                image::Delay::from_numer_denom_ms(*ms, 1),
            ))
            .unwrap();
    }
    drop(encoder);
    path
}

/// Runs `movie` and returns its report.
fn movie(scene: &Path, frames: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "movie",
        scene.to_str().unwrap(),
        "--frames",
        frames.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (ok, stdout, stderr) = interreflect(&args);
    assert!(ok, "movie {extra:?}: {stderr}");
    println!("{stdout}");
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

fn frame_mse(report: &serde_json::Value) -> Vec<f64> {
    report["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["mse"].as_f64().unwrap())
        .collect()
}

fn simulate_mse(scene: &Path, image: &Path, out: &Path) -> f64 {
    let (ok, _, err) = interreflect(&[
        "simulate",
        scene.to_str().unwrap(),
        "--target",
        image.to_str().unwrap(),
        "--method",
        "proposed",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    report["mse"].as_f64().unwrap()
}

fn read_npy(path: &Path) -> (Vec<u64>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f32>().unwrap())
}

/// Criterion 1: the LED schedule, `led_weights.npy` and the report's kinetics constants,
/// with the closed form of `dr/dt = -a l (r - r_min) + b (r_max - r)` written out here,
/// reproduce `reflectance.npy`. The frames and the preview are written too.
#[test]
fn the_schedule_reintegrated_reproduces_the_reflectance() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &corner_switching(2.0, (28, 20)));
    let frames = gif(
        dir.path(),
        "ab.gif",
        &[("camera.png", 2000), ("chelsea.png", 2000)],
    );
    let out = dir.path().join("movie");
    let report = movie(
        &scene,
        &frames,
        &out,
        &["--fps", "10", "--planner", "lookahead"],
    );
    assert_eq!(report["frames"].as_array().unwrap().len(), 40);
    for file in [
        "perceived/00000.png",
        "perceived/00039.png",
        "projector/00039.png",
        "preview.gif",
        "mse_over_time.png",
    ] {
        assert!(out.join(file).metadata().unwrap().len() > 0, "{file}");
    }
    let exported = dir.path().join("export");
    let (ok, _, err) = interreflect(&[
        "export",
        scene.to_str().unwrap(),
        "--out",
        exported.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let (w_shape, w) = read_npy(&exported.join("led_weights.npy"));
    let (leds, n) = (w_shape[0] as usize, w_shape[1] as usize);
    let (r_shape, stored) = read_npy(&out.join("reflectance.npy"));
    assert_eq!(r_shape, vec![40, n as u64, 3]);

    let m = &report["material"];
    let channel = |key: &str, c: usize| m[key][c].as_f64().unwrap();
    let fps = report["fps"].as_f64().unwrap();
    let csv = std::fs::read_to_string(out.join("leds.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("time_s,index,screen,x,y,z,value"));
    let mut changes: Vec<(usize, usize, f64)> = lines
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            let time: f64 = cells[0].parse().unwrap();
            (
                (time * fps).round() as usize,
                cells[1].parse().unwrap(),
                cells[6].parse().unwrap(),
            )
        })
        .collect();
    changes.sort_by_key(|c| c.0);
    assert!(
        changes.iter().filter(|c| c.0 == 0).count() == leds,
        "every LED at the first frame"
    );
    assert!(changes.iter().any(|c| c.0 > 0), "the drive changes");

    let mut drive = vec![0.0f64; leds];
    let mut r: Vec<[f64; 3]> = (0..n)
        .map(|_| std::array::from_fn(|c| channel("r_max", c)))
        .collect();
    let mut worst = 0.0f64;
    let mut next = 0;
    for frame in 0..40 {
        while next < changes.len() && changes[next].0 == frame {
            drive[changes[next].1] = changes[next].2;
            next += 1;
        }
        for x in 0..n {
            let l: f64 = (0..leds).map(|k| drive[k] * f64::from(w[k * n + x])).sum();
            for c in 0..3 {
                let b = channel("recovery_rate", c);
                let a = channel("sensitivity", c) * b;
                let (hi, lo) = (channel("r_max", c), channel("r_min", c));
                let steady = (b * hi + a * l * lo) / (b + a * l);
                r[x][c] = steady + (r[x][c] - steady) * (-(a * l + b) / fps).exp();
                let file = f64::from(stored[(frame * n + x) * 3 + c]);
                worst = worst.max((file - r[x][c]).abs());
            }
        }
    }
    println!("largest difference from the re-integrated reflectance: {worst:.2e}");
    assert!(worst < 1e-4, "{worst}");
}

/// Criteria 2 and 3: a still held for ten switching times ends at `proposed`'s MSE; with
/// a 1 ms coating at 30 fps every frame is `proposed`'s.
#[test]
fn a_held_still_and_a_fast_coating_reach_the_steady_state_results() {
    let dir = tempfile::tempdir().unwrap();
    let slow = scene_file(&dir, "slow.ron", &corner_switching(4.0, (84, 60)));
    let camera = target("camera.png");
    let proposed = simulate_mse(&slow, &camera, &dir.path().join("sim"));
    for planner in ["greedy", "lookahead"] {
        let report = movie(
            &slow,
            &camera,
            &dir.path().join(format!("still_{planner}")),
            &[
                "--duration",
                "40",
                "--fps",
                "2",
                "--planner",
                planner,
                "--horizon",
                "4",
                "--no-images",
            ],
        );
        let mse = frame_mse(&report);
        let last = *mse.last().unwrap();
        println!("{planner}: still after ten switching times {last:.3}, proposed {proposed:.3}");
        assert!(mse[0] > last, "a fresh screen starts worse: {}", mse[0]);
        if planner == "greedy" {
            assert!(
                (last - proposed).abs() <= 0.05 * proposed,
                "{last} vs {proposed}"
            );
        } else {
            assert!(last <= 1.05 * proposed, "{last} vs {proposed}");
        }
    }

    let fast = scene_file(&dir, "fast.ron", &corner_switching(0.001, (84, 60)));
    let folder = dir.path().join("frames");
    std::fs::create_dir(&folder).unwrap();
    let images = ["camera.png", "chelsea.png", "coffee.png"];
    let mut expected = Vec::new();
    for (i, image) in images.iter().enumerate() {
        let mse = simulate_mse(&fast, &target(image), &dir.path().join(format!("sim{i}")));
        for k in 0..4 {
            std::fs::copy(target(image), folder.join(format!("{i}{k}.png"))).unwrap();
            expected.push(mse);
        }
    }
    let report = movie(
        &fast,
        &folder,
        &dir.path().join("fast"),
        &["--fps", "30", "--no-images"],
    );
    for (k, (mse, proposed)) in frame_mse(&report).iter().zip(&expected).enumerate() {
        println!("fast coating, frame {k}: {mse:.3} vs proposed {proposed:.3}");
        assert!((mse - proposed).abs() <= 0.05 * proposed, "frame {k}");
    }
}

/// Criterion 4: image A for two switching times, then B for two: `lookahead` beats
/// `greedy`, and both beat projection only.
#[test]
fn planning_ahead_beats_greedy_and_both_beat_projection_only() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &corner_switching(4.0, (84, 60)));
    let frames = gif(
        dir.path(),
        "ab.gif",
        &[("camera.png", 8000), ("chelsea.png", 8000)],
    );
    let mean = |planner: &str| {
        let report = planned_movie(&scene, &frames, &dir, planner);
        (
            report["mean_mse"].as_f64().unwrap(),
            report["mean_projection_mse"].as_f64().unwrap(),
        )
    };
    let (greedy, projection) = mean("greedy");
    let (lookahead, _) = mean("lookahead");
    println!(
        "mean MSE: lookahead {lookahead:.3}, greedy {greedy:.3}, projection only {projection:.3}"
    );
    assert!(lookahead < greedy, "{lookahead} vs {greedy}");
    assert!(greedy < projection, "{greedy} vs {projection}");
}

/// The report of a movie of `frames` at 5 fps under `planner`, written to `dir/planner`.
fn planned_movie(
    scene: &Path,
    frames: &Path,
    dir: &tempfile::TempDir,
    planner: &str,
) -> serde_json::Value {
    movie(
        scene,
        frames,
        &dir.path().join(planner),
        &["--fps", "5", "--planner", planner, "--no-images"],
    )
}

/// A short movie whose second content the projector compensates at any reflectance
/// (`ihc`): planning ahead must not give up the first content's coating for it. Its model
/// of the second content's error once grew as if the projector kept its light: 3.38
/// against greedy's 1.77; now 1.81, the few percent that the least curvature kept inside
/// a compensated range costs (see `temporal::planner`).
#[test]
fn planning_ahead_gives_little_up_for_content_the_projector_compensates() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &corner_switching(4.0, (14, 10)));
    let frames = gif(
        dir.path(),
        "cut.gif",
        &[("camera.png", 1000), ("ihc.png", 1000)],
    );
    let mean = |planner: &str| {
        planned_movie(&scene, &frames, &dir, planner)["mean_mse"]
            .as_f64()
            .unwrap()
    };
    let (greedy, lookahead) = (mean("greedy"), mean("lookahead"));
    assert!(
        lookahead <= 1.05 * greedy,
        "lookahead {lookahead} vs greedy {greedy}"
    );
}

/// Criterion 6: a piece rendered on its own after a warm-up of five switching times is
/// within 1 % of the same frames of one whole run; a piece resumed from `--state` is
/// identical.
#[test]
fn pieces_of_a_movie_match_one_whole_run() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &corner_switching(0.5, (28, 20)));
    let frames = gif(
        dir.path(),
        "abc.gif",
        &[
            ("camera.png", 700),
            ("chelsea.png", 700),
            ("coffee.png", 700),
        ],
    );
    let common = [
        "--fps",
        "10",
        "--duration",
        "6",
        "--planner",
        "lookahead",
        "--no-images",
    ];
    let with = |extra: &[&str]| -> Vec<String> {
        common.iter().chain(extra).map(|s| s.to_string()).collect()
    };
    let run = |name: &str, extra: &[&str]| {
        let args = with(extra);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = dir.path().join(name);
        let report = movie(&scene, &frames, &out, &args);
        (frame_mse(&report), read_npy(&out.join("reflectance.npy")).1)
    };
    let (whole, whole_r) = run("whole", &[]);
    assert_eq!(whole.len(), 60);
    // A piece solves the contents of its own frames (and of those its planner looks
    // ahead to), not the whole movie's three.
    let solved = |name: &str, extra: &[&str]| {
        let mut args = vec!["--fps", "10", "--duration", "6", "--no-images"];
        args.extend_from_slice(extra);
        movie(&scene, &frames, &dir.path().join(name), &args)["contents_solved"].clone()
    };
    assert_eq!(solved("solved_most", &["--frames-range", "0..40"]), 3);
    assert_eq!(solved("solved_piece", &["--frames-range", "0..5"]), 1);
    let (piece, _) = run("piece", &["--frames-range", "30..60", "--warmup", "2.5"]);
    for (k, (a, b)) in piece.iter().zip(&whole[30..]).enumerate() {
        assert!((a - b).abs() <= 0.01 * b, "frame {}: {a} vs {b}", 30 + k);
    }
    // The Slurm array script, run as task 1 of pieces of 20 frames (its last piece would
    // reach past the end: it is cut there).
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("contrib/slurm/movie.sbatch");
    let pieces = dir.path().join("pieces");
    for task in ["1", "2"] {
        let status = std::process::Command::new("bash")
            .arg(&script)
            .args([scene.to_str().unwrap(), frames.to_str().unwrap()])
            .arg(&pieces)
            .args(["25", "2.5", "10"])
            .env("SLURM_ARRAY_TASK_ID", task)
            .env("INTERREFLECT", env!("CARGO_BIN_EXE_interreflect"))
            .env("MOVIE_ARGS", "--duration 6 --planner lookahead --no-images")
            .status()
            .unwrap();
        assert!(status.success(), "task {task}");
    }
    let report = |piece: &str| -> serde_json::Value {
        serde_json::from_str(
            &std::fs::read_to_string(pieces.join(piece).join("report.json")).unwrap(),
        )
        .unwrap()
    };
    let task1 = frame_mse(&report("piece_1"));
    let task2 = frame_mse(&report("piece_2"));
    assert_eq!((task1.len(), task2.len()), (25, 10));
    for (k, (a, b)) in task1.iter().chain(&task2).zip(&whole[25..]).enumerate() {
        assert!(
            (a - b).abs() <= 0.01 * b,
            "slurm piece, frame {}: {a} vs {b}",
            25 + k
        );
    }
    let state = dir.path().join("screen.json");
    let state_arg = state.to_str().unwrap();
    let (first, _) = run("first", &["--frames-range", "0..30", "--state", state_arg]);
    let halfway = dir.path().join("halfway.json");
    std::fs::copy(&state, &halfway).unwrap();
    let (second, second_r) = run("second", &["--frames-range", "30..", "--state", state_arg]);
    assert_eq!(first, whole[..30].to_vec());
    assert_eq!(
        second,
        whole[30..].to_vec(),
        "a resumed piece repeats the frames"
    );
    let n3 = whole_r.len() / 60;
    assert_eq!(second_r, whole_r[30 * n3..].to_vec());
    // Resumed from `state` on `frames`, a piece of `range` is refused: its message.
    let refused = |frames: &Path, out: &str, range: &str, state: &Path| {
        let (ok, _, err) = interreflect(&[
            "movie",
            scene.to_str().unwrap(),
            "--frames",
            frames.to_str().unwrap(),
            "--out",
            dir.path().join(out).to_str().unwrap(),
            "--fps",
            "10",
            "--duration",
            "6",
            "--planner",
            "lookahead",
            "--frames-range",
            range,
            "--state",
            state.to_str().unwrap(),
        ]);
        assert!(!ok, "{out} runs");
        err
    };
    // A state that does not follow on is refused, naming the frames.
    let err = refused(&frames, "wrong", "10..20", &state);
    assert!(
        err.contains("frame 60") && err.contains("starts at 10") && err.contains("screen.json"),
        "the refusal names the state file and the frames: {err}"
    );
    // A state of another movie is refused, though scene, rate and frames follow on: its
    // plan looked ahead at other frames.
    let other = gif(
        dir.path(),
        "cab.gif",
        &[
            ("coffee.png", 700),
            ("camera.png", 700),
            ("chelsea.png", 700),
        ],
    );
    let err = refused(&other, "other", "30..", &halfway);
    assert!(
        err.contains("halfway.json") && err.contains("of another movie") && err.contains("cab.gif"),
        "{err}"
    );
    // A saved state is where the screen starts: a --start beside it would go unheard.
    let (ok, _, err) = interreflect(&[
        "movie",
        scene.to_str().unwrap(),
        "--frames",
        frames.to_str().unwrap(),
        "--out",
        dir.path().join("started").to_str().unwrap(),
        "--duration",
        "6",
        "--start",
        "steady",
        "--state",
        state_arg,
    ]);
    assert!(!ok);
    assert!(err.contains("--start steady and a saved --state"), "{err}");
}

/// A movie's memory is that of the frames its planner looks at: twenty distinct frames,
/// then the first four again. Each content is solved once and let go after its last frame,
/// so the greedy run holds the four that come back and the current one, and the lookahead
/// no more than its horizon besides.
#[test]
fn a_movie_holds_a_content_only_until_its_last_frame() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &corner_switching(0.5, (28, 20)));
    let folder = dir.path().join("bar");
    std::fs::create_dir(&folder).unwrap();
    for k in 0..24u32 {
        let bar = k % 20 + 6;
        image::RgbImage::from_fn(32, 24, |x, _| {
            image::Rgb(if x == bar { [250; 3] } else { [30; 3] })
        })
        .save(folder.join(format!("f{k:02}.png")))
        .unwrap();
    }
    let held = |planner: &str| {
        let out = dir.path().join(planner);
        let report = movie(
            &scene,
            &folder,
            &out,
            &["--fps", "10", "--planner", planner, "--no-images"],
        );
        assert_eq!(frame_mse(&report).len(), 24);
        (
            report["contents_solved"].as_u64().unwrap(),
            report["most_contents_held"].as_u64().unwrap(),
        )
    };
    assert_eq!(held("greedy"), (20, 5));
    // A 1 s horizon at 10 fps: ten frames ahead, the frame shown among them.
    let (solved, most) = held("lookahead");
    assert_eq!(solved, 20);
    assert!((5..=4 + 10).contains(&most), "{most}");
}

/// The live mode's playback: at 10 fps on a small corner it keeps up (frames computed at
/// the rate, none or few dropped); asked for 5000 fps it cannot, and says so by dropping
/// the frames it overran while the screen's time goes on.
#[test]
fn live_playback_keeps_up_or_counts_what_it_drops() {
    use interreflect::model::progress::Progress;
    use interreflect::movie::live::LivePlayer;
    use std::sync::Arc;
    use std::time::Duration;

    let dir = tempfile::tempdir().unwrap();
    let installation = interreflect::scene::parse(&crate::small_corner_text(), "small")
        .unwrap()
        .build("small")
        .unwrap();
    let resolution = installation.viewer.resolution;
    let transport =
        interreflect::pipeline::SceneTransport::new(installation, &Progress::new()).unwrap();
    let simulator = Arc::new(interreflect::simulate::Simulator::new(transport));
    let source = gif(
        dir.path(),
        "ab.gif",
        &[("camera.png", 300), ("chelsea.png", 300)],
    );
    let frames =
        Arc::new(interreflect::movie::index_frames(&source, 10.0, None, resolution).unwrap());

    let player = LivePlayer::start(simulator.clone(), frames.clone(), 10.0);
    std::thread::sleep(Duration::from_millis(2500));
    let status = player.status();
    drop(player);
    println!(
        "10 fps: {} computed, {} dropped, median {:?} ms",
        status.computed,
        status.dropped,
        status.median_ms()
    );
    assert!(status.error.is_none(), "{:?}", status.error);
    assert!(status.computed >= 15, "{}", status.computed);
    assert!(status.dropped <= 5, "{}", status.dropped);
    assert!(status.median_ms().unwrap() < 100.0);
    let shown = status.shown.unwrap();
    assert!(shown.mse.is_finite() && shown.frame < frames.index.content.len());

    // The whole corner (5040 patches) at 1000 fps: a frame takes longer than 1 ms.
    let installation = interreflect::scene::parse(&crate::corner_text(), "corner")
        .unwrap()
        .build("corner")
        .unwrap();
    let transport =
        interreflect::pipeline::SceneTransport::new(installation, &Progress::new()).unwrap();
    let simulator = Arc::new(interreflect::simulate::Simulator::new(transport));
    let player = LivePlayer::start(simulator, frames, 1000.0);
    std::thread::sleep(Duration::from_millis(3000));
    let status = player.status();
    drop(player);
    let median = status.median_ms().unwrap();
    println!(
        "1000 fps: {} computed, {} dropped, median {median:.2} ms",
        status.computed, status.dropped
    );
    assert!(status.error.is_none(), "{:?}", status.error);
    assert!(
        status.dropped > status.computed && median > 1.0,
        "{} computed, {} dropped, {median} ms",
        status.computed,
        status.dropped
    );
}

/// A state file or a folder of frames on the run's own outputs, or a state file among the
/// frames, is refused before any work: the state would replace the report, the frames
/// would take in the last run's plot, or the state would become a frame.
#[test]
fn a_state_or_frames_path_on_the_movies_outputs_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &corner_switching(60.0, (22, 15)));
    let out = dir.path().join("out");
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    std::fs::copy(target("camera.png"), frames.join("000.png")).unwrap();
    let state = out.join("report.json");
    let among_frames = frames.join("999.png");
    let cases = [
        (
            vec![
                "--frames",
                frames.to_str().unwrap(),
                "--state",
                state.to_str().unwrap(),
            ],
            "--state",
            "one of the files this run writes",
        ),
        (
            vec!["--frames", out.to_str().unwrap()],
            "--frames",
            "is the output directory",
        ),
        // The next movie of that folder would read the state as a frame.
        (
            vec![
                "--frames",
                frames.to_str().unwrap(),
                "--state",
                among_frames.to_str().unwrap(),
            ],
            "--state",
            "a folder this run reads whole",
        ),
    ];
    for (extra, what, problem) in cases {
        std::fs::create_dir_all(&out).unwrap();
        std::fs::copy(target("camera.png"), out.join("000.png")).unwrap();
        let mut args = vec![
            "movie",
            scene.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        args.extend(["--fps", "2", "--no-images"]);
        let (ok, _, stderr) = interreflect(&args);
        assert!(!ok, "{args:?} ran");
        assert!(
            stderr.contains(what) && stderr.contains(problem),
            "{args:?}: {stderr}"
        );
        assert!(!state.exists(), "{args:?} wrote {}", state.display());
        assert!(
            !among_frames.exists(),
            "{args:?} wrote a state among the frames"
        );
    }
    // A state not yet written, at the output directory's own path (also not yet made).
    std::fs::remove_dir_all(&out).unwrap();
    let (ok, _, stderr) = interreflect(&[
        "movie",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--frames",
        frames.to_str().unwrap(),
        "--state",
        out.to_str().unwrap(),
        "--fps",
        "2",
        "--no-images",
    ]);
    assert!(
        !ok && stderr.contains("--state") && stderr.contains("is the output directory"),
        "{stderr}"
    );
    assert!(!out.exists());
}
