//! `interreflect reproduce --rooms`: the installations users design rather than the
//! paper's tabletop screens — the immersive room (four faces, four projectors, a visitor)
//! and the blended planetarium dome (six projectors) — with `direct`, `projection`,
//! `proposed` and `joint` on the six images, targets mapped by area (as `simulate` does).
//! Prints a table of MSE, SSIM and time per room and method, and writes a montage per room
//! and `rooms.json`.

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

use super::{FONT, IMAGES, RunRecord, decode, write_montage};
use crate::model::optimisation::{Method, MethodKind};
use crate::model::progress::Progress;
use crate::output::OutputDir;
use crate::pipeline::SceneTransport;
use crate::scene;
use crate::simulate::{Simulation, Simulator};

/// The rooms: name and scene text.
pub const ROOMS: [(&str, &str); 2] = [
    (
        "immersive-room",
        include_str!("../../scenes/immersive-room.ron"),
    ),
    (
        "dome-blended",
        include_str!("../../scenes/dome-blended.ron"),
    ),
];

const METHODS: [MethodKind; 4] = [
    MethodKind::Direct,
    MethodKind::Projection,
    MethodKind::Proposed,
    MethodKind::Joint,
];

/// One room and method, averaged over the images.
#[derive(Clone, Debug, Serialize)]
pub struct RoomRow {
    /// Room.
    pub room: String,
    /// Method.
    pub method: String,
    /// Per-patch MSE (0–255).
    pub mse: f64,
    /// SSIM of the patch solution's image.
    pub ssim: f64,
    /// Image-level MSE of the delivered light against the original target.
    pub image_mse: f64,
    /// Image-level SSIM.
    pub image_ssim: f64,
    /// Per-patch MSE of the light the projector images deliver.
    pub delivered_mse: f64,
    /// Milliseconds of the method, median over the images.
    pub method_ms: f64,
    /// Milliseconds of composing the images and measuring what they deliver, median.
    pub delivery_ms: f64,
}

/// What the rooms study produced.
#[derive(Clone, Debug, Serialize)]
pub struct RoomStudy {
    /// Every run.
    pub runs: Vec<RunRecord>,
    /// Per room and method.
    pub rows: Vec<RoomRow>,
    /// Seconds to prepare each room (form factors, gains, footprints), in room order.
    pub setup_s: Vec<f64>,
}

/// The files the study writes.
pub fn planned_files() -> Vec<String> {
    let mut files: Vec<String> = ROOMS
        .iter()
        .map(|(room, _)| format!("rooms_{room}.png"))
        .collect();
    files.push("rooms.json".into());
    files
}

/// Runs the rooms study into `out` (checked and locked before anything runs).
pub fn run(out: &Path) -> Result<RoomStudy> {
    let out = OutputDir::create("reproduce", out, &planned_files(), &[])?;
    let _ = plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, FONT);
    let images = IMAGES
        .iter()
        .map(|(name, bytes)| decode(name, bytes))
        .collect::<Result<Vec<_>>>()?;
    let bar = ProgressBar::new((ROOMS.len() * IMAGES.len() * METHODS.len()) as u64).with_style(
        ProgressStyle::with_template("{msg:32} {bar:40} {pos}/{len} {elapsed}").expect("template"),
    );
    // A room's operator takes minutes to build without a step between.
    bar.enable_steady_tick(std::time::Duration::from_millis(250));
    let lines = crate::progress_lines::BarLines::new(&bar);
    let (mut runs, mut rows, mut setup_s) = (Vec::new(), Vec::new(), Vec::new());
    for (room, text) in ROOMS {
        bar.set_message(format!("{room}: light transport"));
        let started = Instant::now();
        let installation = scene::parse(text, room)?.build(room)?;
        let simulator = Simulator::new(SceneTransport::new(installation, &Progress::new())?);
        setup_s.push(started.elapsed().as_secs_f64());
        let mut simulations: Vec<Vec<Simulation>> = Vec::new();
        for image in &images {
            let mut per_method = Vec::new();
            for kind in METHODS {
                bar.set_message(format!("{room}: {} {kind}", image.name));
                let simulation =
                    simulator.simulate(image, &Method::defaults(kind), &Progress::new())?;
                runs.push(RunRecord::of(room, &image.name, &simulation));
                per_method.push(simulation);
                bar.inc(1);
            }
            simulations.push(per_method);
        }
        for (m, kind) in METHODS.iter().enumerate() {
            rows.push(row(room, *kind, simulations.iter().map(|s| &s[m])));
        }
        out.write(&format!("rooms_{room}.png"), |path| {
            write_montage(path, &simulator, &images, &simulations, &METHODS)
        })?;
    }
    bar.finish_and_clear();
    drop(lines);
    let study = RoomStudy {
        runs,
        rows,
        setup_s,
    };
    out.write("rooms.json", |path| {
        Ok(std::fs::write(path, serde_json::to_string_pretty(&study)?)?)
    })?;
    out.commit()?;
    Ok(study)
}

/// The averages of one room and method over the images (times: medians).
fn row<'a>(
    room: &str,
    method: MethodKind,
    simulations: impl Iterator<Item = &'a Simulation>,
) -> RoomRow {
    let simulations: Vec<&Simulation> = simulations.collect();
    let mean = |f: &dyn Fn(&Simulation) -> f64| {
        simulations.iter().map(|s| f(s)).sum::<f64>() / simulations.len().max(1) as f64
    };
    let median = |f: &dyn Fn(&Simulation) -> f64| {
        let mut v: Vec<f64> = simulations.iter().map(|s| f(s)).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    RoomRow {
        room: room.to_string(),
        method: method.name().to_string(),
        mse: mean(&|s| s.solution.mse),
        ssim: mean(&|s| s.ssim),
        image_mse: mean(&|s| s.image_mse),
        image_ssim: mean(&|s| s.image_ssim),
        delivered_mse: mean(&|s| s.delivered_mse),
        method_ms: median(&|s| s.solution.timings_ms.total),
        delivery_ms: median(&|s| s.delivery_ms),
    }
}

/// The study as a table.
pub fn table(study: &RoomStudy) -> String {
    use std::fmt::Write;
    let mut text = String::new();
    let _ = writeln!(
        text,
        "{:<16} {:<12} {:>9} {:>7} {:>10} {:>8} {:>11} {:>10} {:>11}",
        "room",
        "method",
        "MSE",
        "SSIM",
        "image MSE",
        "img SSIM",
        "delivered",
        "method ms",
        "delivery ms"
    );
    for r in &study.rows {
        let _ = writeln!(
            text,
            "{:<16} {:<12} {:>9.1} {:>7.3} {:>10.1} {:>8.3} {:>11.1} {:>10.0} {:>11.0}",
            r.room,
            r.method,
            r.mse,
            r.ssim,
            r.image_mse,
            r.image_ssim,
            r.delivered_mse,
            r.method_ms,
            r.delivery_ms
        );
    }
    let _ = writeln!(
        text,
        "(averages over six images, targets mapped by area; times are medians; setup per room: {})",
        study
            .setup_s
            .iter()
            .zip(ROOMS)
            .map(|(s, (room, _))| format!("{room} {s:.1} s"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    text
}
