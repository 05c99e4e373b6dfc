//! The compressed operator end to end: `--operator`, `export --apply`, and the figures
//! `report.json` and `bench --json` give, against the dense reference.

use std::path::Path;

use interreflect::export::read_npy_f32;
use npyz::WriterBuilder;

use crate::{corner_text, interreflect, scene_file};

/// The corner at 48 x 32 patches: big enough for low-rank blocks, quick to run.
fn medium_corner_text() -> String {
    corner_text().replace("columns: 84, rows: 60", "columns: 48, rows: 32")
}

/// Runs the binary and returns its output, which must be a success.
fn run(args: &[&str]) -> String {
    let (ok, out, err) = interreflect(args);
    assert!(ok, "{args:?}: {err}");
    out
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Writes `columns` vectors of `n` values (row-major N x C float64) as `.npy`.
fn write_vectors(path: &Path, n: usize, columns: usize) -> Vec<f64> {
    let data: Vec<f64> = (0..n * columns)
        .map(|k| {
            let (x, c) = (k / columns, k % columns);
            if c == 0 {
                1.0
            } else {
                ((x * 7919 + c * 104_729) % 1000) as f64 / 1000.0
            }
        })
        .collect();
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[n as u64, columns as u64])
        .writer(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .begin_nd()
        .unwrap();
    writer.extend(data.iter().copied()).unwrap();
    writer.finish().unwrap();
    data
}

#[test]
fn export_apply_matches_the_dense_product_and_says_which_operator_ran() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &medium_corner_text());
    let n = 48 * 32;
    let vectors = dir.path().join("v.npy");
    let v = write_vectors(&vectors, n, 4);
    let (dense_out, compressed_out) = (dir.path().join("dense"), dir.path().join("compressed"));
    for (out, operator) in [(&dense_out, "dense"), (&compressed_out, "compressed")] {
        run(&[
            "export",
            scene.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--apply",
            vectors.to_str().unwrap(),
            "--operator",
            operator,
        ]);
        let info = json(&out.join("operator.json"));
        assert_eq!(info["operator"]["kind"], operator);
        assert_eq!(info["patches"], n);
    }
    let info = json(&compressed_out.join("operator.json"));
    assert!(
        info["operator"]["far_blocks"].as_u64().unwrap() > 0,
        "{info}"
    );
    assert!(info["operator"]["tolerance"].as_f64().unwrap() > 0.0);

    // F @ v from the dense file, computed here.
    let (rows, columns, f) = read_npy_f32(&dense_out.join("form_factors.npy")).unwrap();
    assert_eq!((rows, columns), (n, n));
    let (rows, columns, applied) = read_npy_f32(&compressed_out.join("applied.npy")).unwrap();
    assert_eq!((rows, columns), (n, 4));
    for c in 0..4 {
        let reference: Vec<f64> = (0..n)
            .map(|x| (0..n).map(|y| f64::from(f[x * n + y]) * v[y * 4 + c]).sum())
            .collect();
        let scale = reference.iter().fold(0.0f64, |m, r| m.max(r.abs()));
        let norm = reference.iter().map(|r| r * r).sum::<f64>().sqrt();
        let error = (0..n)
            .map(|x| (f64::from(applied[x * 4 + c]) - reference[x]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(error <= 1e-4 * norm, "column {c}: error {error} of {norm}");
        let worst = (0..n)
            .map(|x| (f64::from(applied[x * 4 + c]) - reference[x]).abs())
            .fold(0.0, f64::max);
        assert!(
            worst <= 1e-4 * scale,
            "column {c}: worst {worst} of {scale}"
        );
    }
    // The same vectors saved column-major (NumPy's `fortran_order`) give the same product.
    let fortran = dir.path().join("v_fortran.npy");
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[n as u64, 4])
        .order(npyz::Order::Fortran)
        .writer(std::io::BufWriter::new(
            std::fs::File::create(&fortran).unwrap(),
        ))
        .begin_nd()
        .unwrap();
    writer
        .extend((0..4 * n).map(|k| v[(k % n) * 4 + k / n]))
        .unwrap();
    writer.finish().unwrap();
    let fortran_out = dir.path().join("fortran");
    run(&[
        "export",
        scene.to_str().unwrap(),
        "--out",
        fortran_out.to_str().unwrap(),
        "--apply",
        fortran.to_str().unwrap(),
        "--operator",
        "compressed",
    ]);
    assert_eq!(
        read_npy_f32(&fortran_out.join("applied.npy")).unwrap(),
        (n, 4, applied.clone())
    );
    // The per-surface row sums add up to the row sums, and the corner's walls only see
    // each other.
    let (rows, columns, sums) = read_npy_f32(&compressed_out.join("row_sums.npy")).unwrap();
    assert_eq!((rows, columns), (n, 2));
    for x in 0..n {
        let own = if x < n / 2 { 0 } else { 1 };
        assert_eq!(sums[x * 2 + own], 0.0, "patch {x} sees its own wall");
        let total: f64 = (0..n).map(|y| f64::from(f[x * n + y])).sum();
        let got = f64::from(sums[x * 2]) + f64::from(sums[x * 2 + 1]);
        assert!(
            (got - total).abs() <= 1e-4 * total,
            "row {x}: {got} vs {total}"
        );
    }
}

#[test]
fn simulate_with_either_operator_gives_the_same_result() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &medium_corner_text());
    let target = format!("{}/assets/targets/camera.png", env!("CARGO_MANIFEST_DIR"));
    let mut mse = Vec::new();
    for operator in ["dense", "compressed"] {
        let out = dir.path().join(operator);
        run(&[
            "simulate",
            scene.to_str().unwrap(),
            "--target",
            &target,
            "--method",
            "proposed",
            "--operator",
            operator,
            "--out",
            out.to_str().unwrap(),
        ]);
        let report = json(&out.join("report.json"));
        assert_eq!(
            report["operator"]["kind"], operator,
            "{}",
            report["operator"]
        );
        assert!(report["operator"]["bytes"].as_u64().unwrap() > 0);
        assert!(
            report["operator"]["build_ms"].as_f64().unwrap() > 0.0,
            "the build was timed"
        );
        mse.push(report["mse"].as_f64().unwrap());
    }
    assert!(
        (mse[0] - mse[1]).abs() <= 0.01 * mse[0],
        "proposed: dense {} vs compressed {}",
        mse[0],
        mse[1]
    );
}

#[test]
fn bench_reports_the_operator_and_a_bad_tolerance_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_file(&dir, "corner.ron", &medium_corner_text());
    let out = run(&[
        "bench",
        scene.to_str().unwrap(),
        "--json",
        "--repeats",
        "1",
        "--operator",
        "compressed",
    ]);
    let result: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(result["operator"]["kind"], "compressed");
    assert!(result["operator"]["near_blocks"].as_u64().unwrap() > 0);

    let bad = scene_file(
        &dir,
        "bad.ron",
        &medium_corner_text().replace(
            "    viewer: Viewer(",
            "    solver: Solver(operator: Compressed(tolerance: 0.5)),\n    viewer: Viewer(",
        ),
    );
    let (ok, _, message) = interreflect(&["check", bad.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        message.contains("bad.ron") && message.contains("solver.operator.tolerance"),
        "{message}"
    );
    // Below f32's precision nothing compresses: every block is kept exactly, far beyond
    // the memory estimate (a probe's 20,000 patches at 5e-324 aborted at 600 MB).
    for tolerance in ["5e-324", "1e-9"] {
        let tight = scene_file(
            &dir,
            "tight.ron",
            &medium_corner_text().replace(
                "    viewer: Viewer(",
                &format!(
                    "    solver: Solver(operator: Compressed(tolerance: {tolerance})),\n    viewer: Viewer("
                ),
            ),
        );
        let (ok, _, message) = interreflect(&["check", tight.to_str().unwrap()]);
        assert!(!ok, "{tolerance}");
        assert!(
            message.contains("tight.ron")
                && message.contains("solver.operator.tolerance")
                && message.contains("f32"),
            "{message}"
        );
    }
}

#[test]
fn a_dense_matrix_too_large_to_export_is_refused_with_the_way_out() {
    let dir = tempfile::tempdir().unwrap();
    // 2 x 160 x 200 = 64,000 patches: a 16 GB dense matrix, against a budget the export
    // is given through the scene's size, not this machine's memory.
    let plan = interreflect::export::ExportPlan::new(64_000, 8 << 30, None);
    let message = format!("{:#}", plan.unwrap_err());
    assert!(
        message.contains("form_factors.npy") && message.contains("--apply"),
        "{message}"
    );
    let vectors = dir.path().join("v.npy");
    write_vectors(&vectors, 64_000, 1);
    let plan = interreflect::export::ExportPlan::new(64_000, 8 << 30, Some(&vectors)).unwrap();
    assert!(!plan.dense);
    assert!(plan.files().contains(&"applied.npy"));
    assert!(!plan.files().contains(&"form_factors.npy"));
    // A vector of the wrong length is refused with its file and shape.
    let message = format!(
        "{:#}",
        interreflect::export::ExportPlan::new(1000, 8 << 30, Some(&vectors)).unwrap_err()
    );
    assert!(
        message.contains("v.npy") && message.contains("1000"),
        "{message}"
    );
}
