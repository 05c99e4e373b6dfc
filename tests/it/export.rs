//! `export` writes the files the README promises, and they agree with the model.

use interreflect::export;
use interreflect::model::RgbField;
use interreflect::model::progress::Progress;
use interreflect::model::transport::FormFactors;
use interreflect::model::transport::radiosity::{self, SolverOptions};
use interreflect::pipeline::SceneTransport;
use interreflect::scene;

use crate::small_corner_text;

#[test]
fn exported_arrays_match_the_model_and_solve_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let installation = scene::parse(&small_corner_text(), "small")
        .unwrap()
        .build("small")
        .unwrap();
    let prepared = SceneTransport::new(installation, &Progress::new()).unwrap();
    let patches = &prepared.installation.patches;
    let n = patches.len();
    export::write_patches_csv(&dir.path().join("patches.csv"), patches).unwrap();
    export::write_form_factors(&dir.path().join("form_factors.npy"), &prepared.form_factors)
        .unwrap();
    let k = prepared.installation.led_count();
    export::write_led_weights(&dir.path().join("led_weights.npy"), &prepared.led_weights).unwrap();

    let csv = std::fs::read_to_string(dir.path().join("patches.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("index,screen,i,j,cx,cy,cz,nx,ny,nz,area")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), n);
    assert_eq!(rows[0][1], "corner/left");
    let area: f64 = rows.iter().map(|r| r[10].parse::<f64>().unwrap()).sum();
    assert!((area - 0.014).abs() < 1e-9);

    let (r, c, f) = export::read_npy_f32(&dir.path().join("form_factors.npy")).unwrap();
    assert_eq!((r, c), (n, n));
    assert_eq!(f, prepared.form_factors.to_dense());
    let (r, c, w) = export::read_npy_f32(&dir.path().join("led_weights.npy")).unwrap();
    assert_eq!((r, c), (k, n));
    let dense: Vec<f32> = (0..k)
        .flat_map(|led| prepared.led_weights.dense_row(led))
        .collect();
    assert_eq!(w, dense);
    for (led, x) in [(0, 0), (k - 1, n - 1), (k / 2, n / 3)] {
        assert_eq!(prepared.led_weights.get(led, x), w[led * n + x]);
    }

    // The exported matrix, taken as a plain (non-symmetric) matrix, solves to the same
    // radiosity with the other solver.
    let plain = FormFactors::from_dense(n, f, None);
    let reflectance = RgbField::filled(n, [0.8, 0.7, 0.6]);
    let emission = RgbField::from_fn(n, |c, x| 1.0 + ((x + c) % 4) as f64);
    let options = SolverOptions::default();
    let (ours, _) = radiosity::forward(
        prepared.form_factors.as_ref(),
        &reflectance,
        &emission,
        None,
        &options,
    )
    .unwrap();
    let (theirs, report) =
        radiosity::forward(&plain, &reflectance, &emission, None, &options).unwrap();
    assert_eq!(report.method, "bicgstab");
    for ch in 0..3 {
        for x in 0..n {
            assert!((ours[ch][x] - theirs[ch][x]).abs() <= 1e-5 * ours[ch][x]);
        }
    }
}
