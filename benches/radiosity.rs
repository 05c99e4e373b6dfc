//! Criterion benchmarks of the hot steps at the paper's 84 x 60 patches and at 168 x 120:
//! form factors, one forward RGB solve, one reverse RGB step; and the LEDs' UV field (the
//! coating between patch centres) on the dense-LED scenes, by buckets and by the scan over
//! every LED that it replaced; and the LED fit, by sparse Cholesky on the CAVE's dense
//! honeycombs and matrix-free on the corner behind 2 x 10,030 LEDs with 6 mm spots.
//!
//! `cargo bench --bench radiosity`; `interreflect bench SCENE --json` gives the same figures
//! for any scene.

use criterion::{Criterion, criterion_group, criterion_main};
use rayon::prelude::*;
use std::hint::black_box;
use std::time::Duration;

use interreflect::model::RgbField;
use interreflect::model::devices::UvField;
use interreflect::model::optimisation::LedFitOptions;
use interreflect::model::optimisation::led_fit::LedFitter;
use interreflect::model::progress::Progress;
use interreflect::model::transport::radiosity::{self, SolverOptions};
use interreflect::pipeline::SceneTransport;
use interreflect::{bench, scene};

fn prepared(scale: u32) -> SceneTransport {
    let mut file = scene::default_scene();
    bench::scale_patches(&mut file, scale).unwrap();
    SceneTransport::new(file.build("bench").unwrap(), &Progress::new()).unwrap()
}

fn radiosity_benches(c: &mut Criterion) {
    for (scale, label) in [(1, "84x60"), (2, "168x120")] {
        let prepared = prepared(scale);
        let installation = &prepared.installation;
        let n = installation.patches.len();
        let mut group = c.benchmark_group(format!("corner_{label}"));
        group
            .sample_size(10)
            .measurement_time(Duration::from_secs(if scale == 1 { 5 } else { 20 }));
        group.bench_function("form_factors", |b| {
            b.iter(|| black_box(installation.form_factors(&Progress::new()).unwrap()))
        });
        let reflectance = RgbField::filled(n, installation.material.r_max);
        let gain = prepared.total_gain();
        let target = RgbField::from_fn(n, |ch, x| {
            gain[x] * (0.2 + 0.6 * ((x * (ch + 1)) % 97) as f64 / 97.0)
        });
        group.bench_function("reverse_rgb", |b| {
            b.iter(|| {
                black_box(
                    radiosity::reverse(prepared.form_factors.as_ref(), &reflectance, &target)
                        .unwrap(),
                )
            })
        });
        let emission =
            radiosity::reverse(prepared.form_factors.as_ref(), &reflectance, &target).unwrap();
        group.bench_function("forward_rgb", |b| {
            b.iter(|| {
                black_box(
                    radiosity::forward(
                        prepared.form_factors.as_ref(),
                        &reflectance,
                        &emission,
                        None,
                        &SolverOptions::default(),
                    )
                    .unwrap(),
                )
            })
        });
        group.finish();
    }
}

/// The UV field node by node (in parallel), every LED of every array asked (what
/// `UvField::new` did before its buckets).
fn uv_field_by_scanning(
    installation: &scene::Installation,
    values: &[f64],
    oversampling: u32,
) -> Vec<f64> {
    let mut field = Vec::new();
    for (surface, grid) in installation.patches.surfaces.iter().enumerate() {
        let nu = (grid.columns * oversampling) as usize + 1;
        let nv = (grid.rows * oversampling) as usize + 1;
        let nodes: Vec<f64> = (0..nu * nv)
            .into_par_iter()
            .map(|node| {
                let point = grid.surface.point(
                    (node % nu) as f64 / (nu - 1) as f64,
                    (node / nu) as f64 / (nv - 1) as f64,
                );
                let mut first = 0;
                let mut sum = 0.0;
                for array in &installation.led_arrays {
                    let drive = &values[first..first + array.leds.len()];
                    first += array.leds.len();
                    sum += array.illuminance_at(drive, surface, point.position, point.normal);
                }
                sum
            })
            .collect();
        field.extend(nodes);
    }
    field
}

fn uv_field_benches(c: &mut Criterion) {
    for name in ["corner-dense-leds", "cave-dense-leds"] {
        let path = std::path::PathBuf::from(format!("scenes/{name}.ron"));
        let installation = scene::load(&path).unwrap().build(name).unwrap();
        let leds: usize = installation.led_arrays.iter().map(|a| a.leds.len()).sum();
        let values: Vec<f64> = (0..leds).map(|k| (k % 10) as f64 / 9.0).collect();
        // As `Simulator::uv_field` chooses it.
        let n = installation.patches.len() as f64;
        let oversampling = (200_000.0 / n).sqrt().clamp(1.0, 4.0) as u32;
        let mut group = c.benchmark_group(format!("uv_field_{name}"));
        group.sample_size(10);
        group.bench_function("buckets", |b| {
            b.iter(|| {
                black_box(UvField::new(
                    &installation.patches,
                    &installation.led_arrays,
                    &values,
                    oversampling,
                ))
            })
        });
        group.bench_function("scan", |b| {
            b.iter(|| black_box(uv_field_by_scanning(&installation, &values, oversampling)))
        });
        group.finish();
    }
}

/// One LED fit from every LED off to a banded reflectance, on the scene's own weights.
fn led_fit_benches(c: &mut Criterion) {
    let mut wide = scene::default_scene();
    for array in &mut wide.leds {
        array.layout = scene::LedLayoutDef::Honeycomb {
            pitch: 0.0008,
            columns: 85,
            rows: 118,
            offset: (0.0, 0.0),
        };
    }
    let cave = scene::load(std::path::Path::new("scenes/cave-dense-leds.ron")).unwrap();
    for (name, file) in [("cave-dense-leds", cave), ("corner-20060-wide-leds", wide)] {
        let installation = file.build(name).unwrap();
        let weights = installation.led_influence();
        let material = &installation.material;
        let wanted = RgbField::from_fn(weights.patches(), |c, x| {
            let band = ((x % 97) as f64 / 97.0 * 9.0).sin().abs();
            material.r_max[c] - (material.r_max[c] - material.r_min[c]) * 0.6 * band
        });
        let fitter = LedFitter::new(&weights);
        let mut group = c.benchmark_group(format!("led_fit_{name}"));
        group.sample_size(10);
        group.bench_function(fitter.solver(), |b| {
            b.iter(|| {
                black_box(fitter.fit(material, &wanted, None, None, &LedFitOptions::default()))
            })
        });
        group.finish();
    }
}

criterion_group!(
    benches,
    radiosity_benches,
    uv_field_benches,
    led_fit_benches
);
criterion_main!(benches);
