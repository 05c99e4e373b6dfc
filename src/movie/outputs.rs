//! A movie's files: `perceived/NNNNN.png` and `projector[_NAME]/NNNNN.png` per frame (the
//! images to play), `leds.csv` (the LED schedule), `reflectance.npy` and `radiosity.npy`
//! (F x N x 3),
//! `mse_over_time.png`, `preview.gif` and `report.json`. Frames and the reflectance are
//! written as they are made.

use anyhow::{Context, Result, anyhow};
use image::imageops::FilterType;
use npyz::WriterBuilder;
use plotters::prelude::*;
use serde::Serialize;
use std::io::Write;
use std::ops::Range;
use std::path::Path;

use super::{FrameRecord, LedChange, Movie, MovieOptions, RenderedFrame};
use crate::output::OutputDir;
use crate::scene::Installation;
use crate::simulate::Simulator;
use crate::simulate::images::to_rgb_image;
use crate::simulate::outputs::save_projector_image;

/// The LED schedule's file.
const LEDS_CSV: &str = "leds.csv";

/// The preview's largest width in pixels and frame count.
const PREVIEW_WIDTH: u32 = 160;
const PREVIEW_FRAMES: usize = 40;

/// The folder of a projector's frames: `projector` with one projector, else
/// `projector_NAME`.
fn projector_folder(installation: &Installation, p: usize) -> String {
    projector_folder_named(
        &installation.projectors[p].name,
        installation.projectors.len(),
    )
}

/// The folder of the frames of the projector called `name`, of `projectors` in the scene.
pub fn projector_folder_named(name: &str, projectors: usize) -> String {
    if projectors == 1 {
        "projector".into()
    } else {
        format!("projector_{name}")
    }
}

/// The file of `frame`'s image in `folder`, relative to the movie's output directory.
pub fn frame_file(folder: &str, frame: usize) -> String {
    format!("{folder}/{frame:05}.png")
}

/// Every file a movie over `range` writes (the report last: it marks a complete run).
pub fn planned_files(
    installation: &Installation,
    range: &Range<usize>,
    images: bool,
) -> Vec<String> {
    let mut files = Vec::new();
    if images {
        for k in range.clone() {
            files.push(frame_file("perceived", k));
            for p in 0..installation.projectors.len() {
                files.push(frame_file(&projector_folder(installation, p), k));
            }
        }
        files.push("preview.gif".into());
    }
    for name in [
        LEDS_CSV,
        "reflectance.npy",
        "radiosity.npy",
        "mse_over_time.png",
        "report.json",
    ] {
        files.push(name.into());
    }
    files
}

/// What a movie writes besides its arrays and images, at least: the report, the plot, the
/// preview and the first rows of `leds.csv` (which grows with the LED changes the planner
/// makes, a row each, not counted).
const SMALL_FILES: u64 = 1 << 20;

/// About how many bytes a movie of `frames` frames writes: `reflectance.npy` and
/// `radiosity.npy` exactly (a row of `f32` per patch and channel each), and with `images`
/// every frame's perceived and projector PNGs at a quarter of their raw size (what PNG
/// gives on natural images; flat content compresses far better).
pub fn estimated_bytes(installation: &Installation, frames: usize, images: bool) -> u64 {
    let frames = frames as u64;
    let arrays = 2 * frames * installation.patches.len() as u64 * 3 * 4 + SMALL_FILES;
    if !images {
        return arrays;
    }
    let pixels = |(w, h): (u32, u32)| u64::from(w) * u64::from(h);
    let per_frame = pixels(installation.viewer.resolution)
        + installation
            .projectors
            .iter()
            .map(|p| pixels(p.resolution))
            .sum::<u64>();
    arrays + frames * per_frame * 3 / 4
}

/// What a failed write of the output `name` says: its path in the output directory.
fn cannot_write(out: &OutputDir, name: &str) -> String {
    format!("cannot write {}", out.dir().join(name).display())
}

/// A `.npy` file written frame by frame.
type NpyStream = npyz::NpyWriter<f32, std::io::BufWriter<std::fs::File>>;

/// Writes frames as the run makes them: their images, their LED changes in `leds.csv`,
/// their row of `reflectance.npy`, and a small copy of every few for the preview.
pub struct FrameWriter<'a> {
    out: &'a OutputDir,
    installation: &'a Installation,
    /// Every LED with the surface of its array, in the scene's order.
    scene_leds: Vec<(&'a crate::model::devices::Led, &'a str)>,
    leds: std::io::BufWriter<std::fs::File>,
    reflectance: NpyStream,
    radiosity: NpyStream,
    every: usize,
    written: usize,
    preview: Vec<image::RgbImage>,
}

impl<'a> FrameWriter<'a> {
    /// A writer into `out` for a movie of `frames` frames.
    pub fn new(out: &'a OutputDir, installation: &'a Installation, frames: usize) -> Result<Self> {
        let stream = |name: &str| -> Result<NpyStream> {
            let shape = [frames as u64, installation.patches.len() as u64, 3];
            npyz::WriteOptions::new()
                .default_dtype()
                .shape(&shape)
                .writer(std::io::BufWriter::new(std::fs::File::create(
                    out.staged(name),
                )?))
                .begin_nd()
                .with_context(|| format!("cannot write {}", out.dir().join(name).display()))
        };
        let leds_failed = || format!("cannot write {}", out.dir().join(LEDS_CSV).display());
        let mut leds = std::io::BufWriter::new(
            std::fs::File::create(out.staged(LEDS_CSV)).with_context(leds_failed)?,
        );
        writeln!(leds, "time_s,index,screen,x,y,z,value").with_context(leds_failed)?;
        Ok(Self {
            out,
            installation,
            scene_leds: installation.leds().collect(),
            leds,
            reflectance: stream("reflectance.npy")?,
            radiosity: stream("radiosity.npy")?,
            every: frames.div_ceil(PREVIEW_FRAMES).max(1),
            written: 0,
            preview: Vec::new(),
        })
    }

    /// Writes one frame's LED changes, its reflectance and, when it has them, its perceived
    /// and projector images.
    pub fn write(&mut self, frame: RenderedFrame) -> Result<()> {
        let out = self.out;
        self.write_led_changes(frame.led_changes)
            .with_context(|| self.leds_failed())?;
        self.reflectance
            .extend(frame.reflectance.interleaved_f32(1.0))
            .with_context(|| cannot_write(out, "reflectance.npy"))?;
        self.radiosity
            .extend(frame.radiosity.interleaved_f32(1.0))
            .with_context(|| cannot_write(out, "radiosity.npy"))?;
        let Some((perceived, projectors)) = frame.images else {
            return Ok(());
        };
        let (w, h) = self.installation.viewer.resolution;
        let perceived = to_rgb_image(perceived, w, h);
        self.out
            .write(&frame_file("perceived", frame.frame), |path| {
                Ok(perceived.save(path)?)
            })?;
        for (p, image) in projectors.iter().enumerate() {
            let name = frame_file(&projector_folder(self.installation, p), frame.frame);
            self.out
                .write(&name, |path| save_projector_image(path, image))?;
        }
        let keep = self.written.is_multiple_of(self.every);
        self.written += 1;
        if keep {
            let width = PREVIEW_WIDTH.min(w);
            let height = (u64::from(h) * u64::from(width) / u64::from(w).max(1)).max(1) as u32;
            self.preview.push(image::imageops::resize(
                &perceived,
                width,
                height,
                FilterType::Triangle,
            ));
        }
        Ok(())
    }

    /// What a failed write of `leds.csv` says: the file as the user will know it.
    fn leds_failed(&self) -> String {
        cannot_write(self.out, LEDS_CSV)
    }

    /// `leds.csv`'s rows: each LED's position and array with its change.
    fn write_led_changes(&mut self, changes: &[LedChange]) -> std::io::Result<()> {
        for change in changes {
            let (led, screen) = self.scene_leds[change.index];
            let p = led.position;
            writeln!(
                self.leds,
                "{},{},{screen},{},{},{},{}",
                change.time_s, change.index, p.x, p.y, p.z, change.value
            )?;
        }
        Ok(())
    }

    /// Completes `leds.csv`, `reflectance.npy` and `radiosity.npy` and, with images, writes
    /// `preview.gif` from the frames kept (looping, at the movie's pace).
    pub fn finish(mut self, fps: f64, images: bool) -> Result<()> {
        let out = self.out;
        self.leds.flush().with_context(|| self.leds_failed())?;
        self.reflectance
            .finish()
            .with_context(|| cannot_write(out, "reflectance.npy"))?;
        self.radiosity
            .finish()
            .with_context(|| cannot_write(out, "radiosity.npy"))?;
        if !images {
            return Ok(());
        }
        let delay_ms = (1e3 * self.every as f64 / fps)
            .round()
            .clamp(20.0, 65_535.0) as u32;
        let preview = self.preview;
        self.out.write("preview.gif", |path| {
            let file = std::io::BufWriter::new(std::fs::File::create(path)?);
            let mut encoder = image::codecs::gif::GifEncoder::new_with_speed(file, 10);
            encoder.set_repeat(image::codecs::gif::Repeat::Infinite)?;
            for frame in preview {
                let rgba = image::DynamicImage::ImageRgb8(frame).to_rgba8();
                encoder.encode_frame(image::Frame::from_parts(
                    rgba,
                    0,
                    0,
                    image::Delay::from_numer_denom_ms(delay_ms, 1),
                ))?;
            }
            Ok(())
        })
    }
}

/// The report.
#[derive(Serialize)]
struct Report<'a> {
    scene: &'a str,
    /// What the scene builds (see `state::scene_digest`): the viewer plays the movie only
    /// on the scene it was made for.
    scene_digest: String,
    /// The scene's LED count: every LED the first frame of `leds.csv` sets.
    leds: usize,
    frames_source: &'a str,
    fps: f64,
    planner: &'static str,
    horizon_s: Option<f64>,
    control_interval_s: Option<f64>,
    method: &'static str,
    ideal_method: &'static str,
    start: &'static str,
    frames_range: [usize; 2],
    warmup_frames: usize,
    contents_solved: usize,
    most_contents_held: usize,
    resumed: bool,
    /// The coating's kinetics per channel: `dr/dt = -a l (r - r_min) + b (r_max - r)`,
    /// `a = sensitivity b`, `b = recovery_rate`.
    material: Material,
    mean_mse: f64,
    mean_ssim: f64,
    mean_projection_mse: f64,
    mean_instant_mse: f64,
    mean_delivered_mse: Option<f64>,
    frames: &'a [FrameRecord],
    timings_ms: Timings,
}

#[derive(Serialize)]
struct Material {
    r_max: [f64; 3],
    r_min: [f64; 3],
    sensitivity: [f64; 3],
    recovery_rate: [f64; 3],
    switching_time_s: f64,
}

#[derive(Serialize)]
struct Timings {
    total: f64,
    ideals: f64,
    planning: f64,
    plans: usize,
    compensation_median_per_frame: f64,
    delivery_median_per_frame: Option<f64>,
}

/// Writes the plot and the report of `movie` (its frames' files are the
/// [`FrameWriter`]'s).
pub fn write_movie(
    simulator: &Simulator,
    movie: &Movie,
    options: &MovieOptions,
    (source, resumed, total_ms): (&str, bool, f64),
    out: &OutputDir,
) -> Result<()> {
    let installation = &simulator.transport.installation;
    out.write("mse_over_time.png", |path| {
        plot(path, &movie.records, options)
    })?;
    let mean = |f: &dyn Fn(&FrameRecord) -> f64| {
        movie.records.iter().map(f).sum::<f64>() / movie.records.len().max(1) as f64
    };
    let median = |f: &dyn Fn(&FrameRecord) -> Option<f64>| {
        let mut v: Vec<f64> = movie.records.iter().filter_map(f).collect();
        v.sort_by(f64::total_cmp);
        (!v.is_empty()).then(|| v[v.len() / 2])
    };
    let material = &installation.material;
    let (horizon_s, control_interval_s) = match options.planner {
        crate::model::temporal::Planner::Lookahead(o) => {
            (Some(o.horizon_s), Some(o.control_interval_s))
        }
        crate::model::temporal::Planner::Greedy => (None, None),
    };
    let report = Report {
        scene: &installation.name,
        scene_digest: installation.digest(),
        leds: installation.led_count(),
        frames_source: source,
        fps: options.fps,
        planner: options.planner.name(),
        horizon_s,
        control_interval_s,
        method: options.method.name(),
        ideal_method: options.method.ideal_method().name(),
        start: match options.start {
            // A resumed piece starts from the state's screen, whatever --start says.
            _ if resumed => "state",
            super::Start::Fresh => "fresh",
            super::Start::Steady => "steady",
        },
        frames_range: [movie.range.start, movie.range.end],
        warmup_frames: movie.warmup_frames,
        contents_solved: movie.contents_solved,
        most_contents_held: movie.most_contents_held,
        resumed,
        material: Material {
            r_max: material.r_max,
            r_min: material.r_min,
            sensitivity: [material.sensitivity; 3],
            recovery_rate: [material.recovery_rate; 3],
            switching_time_s: crate::model::temporal::switching_time(material),
        },
        mean_mse: mean(&|r| r.mse),
        mean_ssim: mean(&|r| r.ssim),
        mean_projection_mse: mean(&|r| r.projection_mse),
        mean_instant_mse: mean(&|r| r.instant_mse),
        mean_delivered_mse: options
            .images
            .then(|| mean(&|r| r.delivered_mse.unwrap_or(0.0))),
        frames: &movie.records,
        timings_ms: Timings {
            total: total_ms,
            ideals: movie.ideals_ms,
            planning: movie.planning_ms,
            plans: movie.plans,
            compensation_median_per_frame: median(&|r| Some(r.compensation_ms)).unwrap_or(0.0),
            delivery_median_per_frame: median(&|r| r.delivery_ms),
        },
    };
    out.write("report.json", |path| {
        Ok(std::fs::write(
            path,
            serde_json::to_string_pretty(&report)?,
        )?)
    })
}

/// `mse_over_time.png`: the movie's MSE per frame against projection only and an
/// instant-switching screen.
fn plot(path: &Path, records: &[FrameRecord], options: &MovieOptions) -> Result<()> {
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, crate::reproduce::FONT);
    let first = records.first().map_or(0.0, |r| r.time_s);
    let last = records.last().map_or(1.0, |r| r.time_s).max(first + 1e-6);
    let peak = crate::study::outputs::finite_peak(
        records
            .iter()
            .flat_map(|r| [r.mse, r.projection_mse, r.instant_mse]),
        1.0,
    );
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "MSE per frame: {} ({} planner) at {} fps",
                options.method.name(),
                options.planner.name(),
                options.fps
            ),
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(first..last, 0.0..peak * 1.05)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("MSE (0-255 scale)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    type Value = fn(&FrameRecord) -> f64;
    let series: [(&str, RGBColor, Value); 3] = [
        ("this movie", RGBColor(200, 40, 40), |r| r.mse),
        ("projection only", RGBColor(60, 60, 60), |r| {
            r.projection_mse
        }),
        ("instant-switching screen", RGBColor(40, 90, 200), |r| {
            r.instant_mse
        }),
    ];
    for (label, colour, value) in series {
        chart
            .draw_series(LineSeries::new(
                crate::study::outputs::drawable(
                    &records
                        .iter()
                        .map(|r| (r.time_s, value(r)))
                        .collect::<Vec<_>>(),
                ),
                colour.stroke_width(2),
            ))
            .map_err(|e| anyhow!("{e}"))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}
