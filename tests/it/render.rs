//! The viewer renders what `simulate` computes: a screenshot from the viewer pose, on the
//! software renderer under Xvfb, against `perceived.png` of the same scene and target.
//! Needs `xvfb-run` and a Vulkan driver (Mesa's lavapipe); `.ci/run` installs both.

use std::path::PathBuf;
use std::process::{Command, Output};

use interreflect::model::imaging::metrics::ssim_rgb;

/// Xvfb servers started at the same moment by `xvfb-run -a` can pick the same display:
/// the render tests take turns.
static DISPLAY: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn pixels(image: &image::RgbImage) -> Vec<[f64; 3]> {
    image.pixels().map(|p| p.0.map(f64::from)).collect()
}

/// The corner scene simulated for one target, ready to be viewed.
struct Simulated {
    dir: tempfile::TempDir,
    scene: String,
    target: String,
    /// `simulate`'s output directory.
    out: PathBuf,
}

const BINARY: &str = env!("CARGO_BIN_EXE_interreflect");

/// Runs `simulate` (method `proposed`) on the corner for `target` (a file in
/// assets/targets).
fn simulate_corner(target: &str) -> Simulated {
    simulate_scene("corner", target)
}

/// Runs `simulate` (method `proposed`) on `scenes/SCENE.ron` for `target`.
fn simulate_scene(scene: &str, target: &str) -> Simulated {
    let have_xvfb = Command::new("sh")
        .args(["-c", "command -v xvfb-run"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        have_xvfb,
        "this test renders under Xvfb: apt-get install xvfb xauth mesa-vulkan-drivers libvulkan1 (see README)"
    );
    let dir = tempfile::tempdir().unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    let scene = format!("{root}/scenes/{scene}.ron");
    let target = format!("{root}/assets/targets/{target}");
    let out = dir.path().join("sim");
    let status = Command::new(BINARY)
        .args([
            "simulate", &scene, "--target", &target, "--method", "proposed", "--out",
        ])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    Simulated {
        dir,
        scene,
        target,
        out,
    }
}

impl Simulated {
    /// Runs `view` of the same scene and target under Xvfb with a screen of `screen`
    /// (`WxHxD`) and the extra `arguments`.
    fn view(&self, screen: &str, arguments: &[&std::ffi::OsStr]) -> Output {
        let output = Command::new("xvfb-run")
            .args([
                "-a",
                "-s",
                &format!("-screen 0 {screen}"),
                BINARY,
                "view",
                &self.scene,
                "--target",
                &self.target,
            ])
            .args(["--camera", "viewer", "--hide-ui", "--frames", "5"])
            .args(arguments)
            .output()
            .unwrap();
        assert!(
            output.status.success(),
            "view failed: {}\n{}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        );
        output
    }
}

#[test]
fn the_viewer_pose_screenshot_matches_perceived_png() {
    let _display = DISPLAY.lock().unwrap_or_else(|e| e.into_inner());
    let simulated = simulate_corner("camera.png");
    let shot = simulated.dir.path().join("view.png");
    simulated.view(
        "1280x720x24",
        &[
            "--method".as_ref(),
            "proposed".as_ref(),
            "--screenshot".as_ref(),
            shot.as_os_str(),
        ],
    );
    let perceived = image::open(simulated.out.join("perceived.png"))
        .unwrap()
        .to_rgb8();
    let screenshot = image::open(&shot).unwrap().to_rgb8();
    let screenshot = image::imageops::resize(
        &screenshot,
        perceived.width(),
        perceived.height(),
        image::imageops::FilterType::Triangle,
    );
    let (a, b) = (pixels(&perceived), pixels(&screenshot));
    let mean = b.iter().map(|p| p[1]).sum::<f64>() / b.len() as f64;
    let spread = (b.iter().map(|p| (p[1] - mean).powi(2)).sum::<f64>() / b.len() as f64).sqrt();
    assert!(
        spread > 20.0,
        "the screenshot is blank or flat (standard deviation {spread:.1})"
    );
    let ssim = ssim_rgb(
        &a,
        &b,
        perceived.width() as usize,
        perceived.height() as usize,
    );
    assert!(
        ssim >= 0.8,
        "SSIM of the screenshot against perceived.png is {ssim:.3}"
    );
    eprintln!("viewer screenshot vs perceived.png: SSIM {ssim:.4}");
}

/// How far a window's screenshot is from the image `simulate` wrote: (SSIM, mean
/// absolute difference in levels).
fn compare_window(expected: &std::path::Path, shot: &std::path::Path) -> (f64, f64) {
    let expected = image::open(expected).unwrap().to_rgb8();
    let shot = image::open(shot).unwrap().to_rgb8();
    assert_eq!(
        shot.dimensions(),
        expected.dimensions(),
        "the window has the projector's resolution"
    );
    let (a, b) = (pixels(&expected), pixels(&shot));
    let mean_difference = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).abs()).sum::<f64>() / 3.0)
        .sum::<f64>()
        / a.len() as f64;
    let ssim = ssim_rgb(
        &a,
        &b,
        expected.width() as usize,
        expected.height() as usize,
    );
    (ssim, mean_difference)
}

/// Every projector of the blended dome gets a window, and each shows what `simulate`
/// writes as that projector's `projector_NAME.png`.
#[test]
fn every_projector_window_shows_its_own_image() {
    let _display = DISPLAY.lock().unwrap_or_else(|e| e.into_inner());
    let simulated = simulate_scene("dome-blended", "chelsea.png");
    let file = interreflect::scene::load(std::path::Path::new(&simulated.scene)).unwrap();
    let main = simulated.dir.path().join("main.png");
    let shots = simulated.dir.path().join("window.png");
    let mut arguments: Vec<std::ffi::OsString> = Vec::new();
    for projector in &file.projectors {
        arguments.push("--projector-window".into());
        arguments.push(format!("{}=windowed", projector.name).into());
    }
    for extra in [
        "--screenshot".as_ref(),
        main.as_os_str(),
        "--projector-screenshot".as_ref(),
        shots.as_os_str(),
    ] {
        arguments.push(extra.to_os_string());
    }
    let refs: Vec<&std::ffi::OsStr> = arguments.iter().map(|a| a.as_os_str()).collect();
    simulated.view("1920x1200x24", &refs);
    for projector in &file.projectors {
        let expected = simulated
            .out
            .join(format!("projector_{}.png", projector.name));
        let shot = simulated
            .dir
            .path()
            .join(format!("window_{}.png", projector.name));
        let (ssim, mean_difference) = compare_window(&expected, &shot);
        eprintln!(
            "window {} vs projector_{}.png: SSIM {ssim:.4}, mean difference {mean_difference:.2} levels",
            projector.name, projector.name
        );
        assert!(ssim >= 0.95, "{}: SSIM {ssim:.3}", projector.name);
        assert!(
            mean_difference < 3.0,
            "{}: mean difference {mean_difference:.2} levels",
            projector.name
        );
    }
}

/// The projector output window shows what `simulate` writes as `projector.png`.
#[test]
fn the_projector_window_shows_projector_png() {
    let _display = DISPLAY.lock().unwrap_or_else(|e| e.into_inner());
    let simulated = simulate_corner("coffee.png");
    let main = simulated.dir.path().join("main.png");
    let projector = simulated.dir.path().join("projector-window.png");
    simulated.view(
        "1920x1200x24",
        &[
            "--projector-window".as_ref(),
            "windowed".as_ref(),
            "--screenshot".as_ref(),
            main.as_os_str(),
            "--projector-screenshot".as_ref(),
            projector.as_os_str(),
        ],
    );
    let (ssim, mean_difference) = compare_window(&simulated.out.join("projector.png"), &projector);
    eprintln!(
        "projector window vs projector.png: SSIM {ssim:.4}, mean difference {mean_difference:.2} levels"
    );
    assert!(ssim >= 0.95, "SSIM {ssim:.3}");
    assert!(
        mean_difference < 3.0,
        "mean difference {mean_difference:.2} levels"
    );
}

/// `view --movie DIR --movie-frame K`: the screens show frame K of the movie (here a cut
/// from `camera` to `chelsea`), not the still the viewer solved: the screenshot is close to
/// the movie's `perceived/0000K.png` and far from frame 0's; the projector window shows
/// the movie's `projector/0000K.png`.
#[test]
fn the_movie_timeline_shows_the_chosen_frame() {
    let _display = DISPLAY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    let scene = format!("{root}/scenes/corner.ron");
    let frames = crate::movie::gif(
        dir.path(),
        "cut.gif",
        &[("camera.png", 1000), ("chelsea.png", 1000)],
    );
    let movie = dir.path().join("movie");
    let status = Command::new(BINARY)
        .args(["movie", &scene, "--frames"])
        .arg(&frames)
        .args(["--fps", "2", "--out"])
        .arg(&movie)
        .status()
        .unwrap();
    assert!(status.success());
    let shot = dir.path().join("frame3.png");
    let window = dir.path().join("frame3-projector.png");
    let output = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1920x1200x24", BINARY, "view", &scene])
        .args([
            "--camera",
            "viewer",
            "--hide-ui",
            "--frames",
            "5",
            "--movie",
        ])
        .arg(&movie)
        .args(["--movie-frame", "3", "--screenshot"])
        .arg(&shot)
        .args(["--projector-window", "windowed", "--projector-screenshot"])
        .arg(&window)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "view failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let screenshot = image::open(&shot).unwrap().to_rgb8();
    // Compared at a quarter of the viewer's resolution: the timeline shows the patch-level
    // light, the frames the delivered light with the detail finer than a patch.
    let small = |image: &image::RgbImage| {
        let (w, h) = (image.width() / 4, image.height() / 4);
        (
            pixels(&image::imageops::resize(
                image,
                w,
                h,
                image::imageops::FilterType::Triangle,
            )),
            w as usize,
            h as usize,
        )
    };
    let frame = |k: usize| {
        image::open(movie.join(format!("perceived/{k:05}.png")))
            .unwrap()
            .to_rgb8()
    };
    let (third, w, h) = small(&frame(3));
    let (first, _, _) = small(&frame(0));
    let shot = image::imageops::resize(
        &screenshot,
        frame(3).width(),
        frame(3).height(),
        image::imageops::FilterType::Triangle,
    );
    let (shown, _, _) = small(&shot);
    let near = ssim_rgb(&shown, &third, w, h);
    let far = ssim_rgb(&shown, &first, w, h);
    eprintln!(
        "timeline screenshot of frame 3: SSIM {near:.4} against frame 3, {far:.4} against frame 0"
    );
    assert!(near >= 0.8, "{near}");
    assert!(near > far + 0.1, "{near} vs {far}");
    // The projector window plays the movie's projector image of the same frame.
    let (ssim, mean_difference) = compare_window(&movie.join("projector/00003.png"), &window);
    let (other, _) = compare_window(&movie.join("projector/00000.png"), &window);
    eprintln!(
        "projector window of frame 3: SSIM {ssim:.4} (mean difference {mean_difference:.2} levels), {other:.4} against frame 0"
    );
    assert!(
        ssim >= 0.95 && mean_difference < 3.0,
        "{ssim} {mean_difference}"
    );
    assert!(other < ssim - 0.1, "{other} vs {ssim}");
}

/// With a movie on the timeline and an LED driver connected, the LEDs follow the movie's
/// schedule at the frame shown (not the still the viewer solved).
#[test]
fn the_leds_follow_the_movie_timeline() {
    let _display = DISPLAY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let scene = crate::scene_file(&dir, "small.ron", &crate::small_corner_text());
    let frames = crate::movie::gif(
        dir.path(),
        "cut.gif",
        &[("camera.png", 1000), ("chelsea.png", 1000)],
    );
    let movie = dir.path().join("movie");
    let status = Command::new(BINARY)
        .arg("movie")
        .arg(&scene)
        .arg("--frames")
        .arg(&frames)
        .args(["--fps", "2", "--no-images", "--out"])
        .arg(&movie)
        .status()
        .unwrap();
    assert!(status.success());
    let track = interreflect::hardware::movie::MovieTrack::read(&movie).unwrap();
    let leds = track.changes[0].1.len();
    let device = crate::hardware::start(&dir.path().join("ttyLED"), leds, Vec::new());
    let shot = dir.path().join("shot.png");
    let output = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x720x24", BINARY, "view"])
        .arg(&scene)
        .args([
            "--camera",
            "viewer",
            "--hide-ui",
            "--frames",
            "20",
            "--movie",
        ])
        .arg(&movie)
        .args(["--movie-frame", "3", "--port"])
        .arg(&device.path)
        .arg("--screenshot")
        .arg(&shot)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "view failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let received = device.unplug();
    let expected = interreflect::hardware::duties(&track.changes.last().unwrap().1);
    assert_ne!(
        expected,
        interreflect::hardware::duties(&track.changes[0].1),
        "the two contents drive the LEDs differently"
    );
    assert!(!received.is_empty(), "nothing was sent");
    assert!(
        received.iter().all(|r| r.duties == expected),
        "only frame 3's drive is sent: {} frames",
        received.len()
    );
}
