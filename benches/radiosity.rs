//! Criterion benchmarks of the hot steps at the paper's 84 x 60 patches and at 168 x 120:
//! form factors, one forward RGB solve, one reverse RGB step.
//!
//! `cargo bench --bench radiosity`; `interreflect bench SCENE --json` gives the same figures
//! for any scene.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Duration;

use interreflect::model::RgbField;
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

criterion_group!(benches, radiosity_benches);
criterion_main!(benches);
