//! `simulate`'s files agree with each other and with `export`, and bad targets are refused
//! clearly.

use interreflect::export::read_npy_f32;
use interreflect::model::RgbField;
use interreflect::model::devices::LedWeights;
use interreflect::model::optimisation::led_fit;
use interreflect::model::optimisation::{Method, MethodKind};
use interreflect::model::progress::Progress;
use interreflect::model::transport::FormFactors;
use interreflect::model::transport::radiosity::{self, SolverOptions};
use interreflect::pipeline::SceneTransport;
use interreflect::scene;
use interreflect::simulate::{self, Simulator};

use crate::small_corner_text;

fn columns(path: &std::path::Path) -> (usize, RgbField) {
    let (n, three, data) = read_npy_f32(path).unwrap();
    assert_eq!(three, 3, "{}", path.display());
    (n, RgbField::from_fn(n, |c, x| f64::from(data[3 * x + c])))
}

#[test]
fn written_arrays_are_one_consistent_forward_solve() {
    let dir = tempfile::tempdir().unwrap();
    let installation = scene::parse(&small_corner_text(), "small")
        .unwrap()
        .build("small")
        .unwrap();
    let stage = Simulator::new(SceneTransport::new(installation, &Progress::new()).unwrap());
    let target = simulate::load_target(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/targets/camera.png"),
    )
    .unwrap();
    let simulation = stage
        .simulate(
            &target,
            &Method::defaults(MethodKind::Proposed),
            &Progress::new(),
        )
        .unwrap();
    simulate::save(&stage, &simulation, dir.path()).unwrap();
    interreflect::export::write_form_factors(
        &dir.path().join("form_factors.npy"),
        &stage.transport.form_factors,
    )
    .unwrap();
    let k = stage.transport.installation.led_count();
    let n = stage.transport.installation.patches.len();
    interreflect::export::write_led_weights(
        &dir.path().join("led_weights.npy"),
        &stage.transport.led_weights,
    )
    .unwrap();

    for file in [
        "perceived.png",
        "target.png",
        "projector.png",
        "reflectance.png",
        "difference.png",
        "intensity.png",
        "leds.csv",
        "report.json",
    ] {
        assert!(
            dir.path().join(file).metadata().unwrap().len() > 0,
            "{file}"
        );
    }
    let perceived = image::open(dir.path().join("perceived.png")).unwrap();
    let seen = image::open(dir.path().join("target.png")).unwrap();
    assert_eq!(
        (perceived.width(), perceived.height()),
        (seen.width(), seen.height())
    );

    // radiosity.npy = forward solve of form_factors.npy with reflectance.npy and emission.npy.
    let (_, _, f) = read_npy_f32(&dir.path().join("form_factors.npy")).unwrap();
    let plain = FormFactors::from_dense(n, f, None);
    let (_, reflectance) = columns(&dir.path().join("reflectance.npy"));
    let (_, emission) = columns(&dir.path().join("emission.npy"));
    let (_, written) = columns(&dir.path().join("radiosity.npy"));
    let options = SolverOptions {
        tolerance: 1e-8,
        ..SolverOptions::default()
    };
    let (solved, _) = radiosity::forward(&plain, &reflectance, &emission, None, &options).unwrap();
    let peak = written.values().fold(0.0, f64::max);
    for c in 0..3 {
        for x in 0..n {
            assert!(
                (solved[c][x] - written[c][x]).abs() <= 1e-4 * written[c][x].max(1e-3 * peak),
                "patch {x}: {} vs {}",
                solved[c][x],
                written[c][x]
            );
        }
    }

    // leds.csv holds values within their bounds, and reflectance.npy is what they display.
    let csv = std::fs::read_to_string(dir.path().join("leds.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("index,screen,x,y,z,value"));
    let values: Vec<f64> = lines
        .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(values.len(), k);
    assert!(values.iter().all(|v| (0.0..=1.0).contains(v)));
    assert!(
        values.iter().any(|&v| v > 0.0),
        "the proposed method switched some LED on"
    );
    let (_, _, w) = read_npy_f32(&dir.path().join("led_weights.npy")).unwrap();
    let w = LedWeights::new(k, n, w);
    let (_, displayed) = led_fit::display(&stage.transport.installation.material, &w, &values);
    for c in 0..3 {
        for x in 0..n {
            assert!(
                (displayed[c][x] - reflectance[c][x]).abs() < 1e-6,
                "patch {x}"
            );
        }
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
            .unwrap();
    for key in [
        "method",
        "mse",
        "ssim",
        "iterations",
        "mse_history",
        "timings_ms",
        "solver",
    ] {
        assert!(!report[key].is_null(), "report.json lacks {key}");
    }
    assert_eq!(report["method"], "proposed");
}

#[test]
fn sixteen_bit_grey_targets_work() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("grey16.png");
    let image = image::ImageBuffer::from_fn(64, 48, |x, y| {
        image::Luma([((x * 1000 + y * 300) % 65536) as u16])
    });
    image.save(&path).unwrap();
    let target = simulate::load_target(&path).unwrap();
    let resampled = simulate::resample(&target, 32, 24);
    assert!(resampled.iter().all(|p| p[0] == p[1] && p[1] == p[2]));
    assert!(resampled.iter().any(|p| p[0] > 100.0));
}

#[test]
fn unreadable_and_empty_images_are_refused_with_their_name() {
    let dir = tempfile::tempdir().unwrap();
    let corrupt = dir.path().join("corrupt.png");
    let mut bytes = std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/targets/camera.png"),
    )
    .unwrap();
    bytes.truncate(200);
    std::fs::write(&corrupt, &bytes).unwrap();
    let message = format!("{:#}", simulate::load_target(&corrupt).unwrap_err());
    assert!(
        message.contains("corrupt.png") && message.contains("not a readable image"),
        "{message}"
    );

    // A JPEG cut short decodes without an error (its missing rows grey): refused too,
    // and the whole file is still read.
    let rocket = std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/targets/rocket.jpg"),
    )
    .unwrap();
    let cut = dir.path().join("cut.jpg");
    std::fs::write(&cut, &rocket[..rocket.len() / 2]).unwrap();
    let message = format!("{:#}", simulate::load_target(&cut).unwrap_err());
    assert!(
        message.contains("cut.jpg") && message.contains("cut short"),
        "{message}"
    );
    let whole = dir.path().join("whole.jpg");
    std::fs::write(&whole, &rocket).unwrap();
    simulate::load_target(&whole).unwrap();

    let empty = dir.path().join("empty.png");
    std::fs::write(&empty, b"").unwrap();
    let message = format!("{:#}", simulate::load_target(&empty).unwrap_err());
    assert!(message.contains("empty.png"), "{message}");

    let missing = dir.path().join("missing.jpg");
    let message = format!("{:#}", simulate::load_target(&missing).unwrap_err());
    assert!(
        message.contains("missing.jpg") && message.contains("cannot open"),
        "{message}"
    );
}

#[test]
fn unknown_method_names_list_the_known_ones() {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_interreflect"))
        .args(["simulate", "scene.ron", "--target", "t.png", "--out", "o"])
        .args(["--method", "best"])
        .output()
        .unwrap();
    assert!(!output.status.success());
    let message = String::from_utf8_lossy(&output.stderr);
    assert!(
        message.contains("'best'")
            && message.contains("direct, projection, projection-qp, proposed, joint"),
        "{message}"
    );
}
