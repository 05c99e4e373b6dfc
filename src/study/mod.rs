//! `interreflect study`: many simulations of one installation with fields varied, side by
//! side. The pipeline:
//!
//! 1. [`spec::load`] reads the spec, expands its points (a grid, or seeded random draws)
//!    and builds every point's scene, so a bad path or value is refused with the point and
//!    the field before any work starts;
//! 2. [`run`] simulates this shard's points (`--shard I/N`: every N-th point) for every
//!    target and method, in point order. Points whose geometry is the same (only the
//!    material, the LEDs or the projector change) share the form factors, and the camera
//!    hits and LED influence too when those are unchanged. Each finished point is written
//!    to `points/NNNNN.json` at once, so a stopped study resumes where it stopped;
//! 3. [`outputs`] writes `study.csv`, `study.json`, the plots and `best.ron`, all at once;
//! 4. [`merge`] joins shards into what one unsharded run writes.
//!
//! Each point is computed from its scene alone, whatever ran before it in the same
//! process, so sharded and unsharded studies agree number for number.

pub mod outputs;
pub mod spec;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use crate::model::optimisation::{Method, MethodKind};
use crate::model::progress::Progress;
use crate::model::transport::Operator;
use crate::output::{OutputDir, write_atomically};
use crate::pipeline::SceneTransport;
use crate::scene::{GeometryKey, SceneFile};
use crate::simulate::{Simulator, TargetImage, load_target, stem};

pub use spec::{Point, Sampling, Spec};

/// The folder of finished points inside a study's output directory.
pub const POINTS: &str = "points";
/// The file that marks a folder of points as a study's own, whatever its points hold.
const POINTS_MARKER: &str = ".interreflect-study";

/// Which points a run computes: every `count`-th from `index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, from 0.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
}

impl Shard {
    /// The whole study.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Whether `point` is this shard's.
    pub fn holds(&self, point: usize) -> bool {
        point % self.count == self.index
    }
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| format!("`{text}` is not I/N (e.g. 0/4)"))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| format!("`{i}` is not a shard index"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("`{n}` is not a shard count"))?;
        if count == 0 {
            return Err(format!(
                "shard {index}/0: N, the number of shards, must be at least 1"
            ));
        }
        if index >= count {
            return Err(format!(
                "shard {index}/{count}: I must be below N (0/{count} .. {}/{count})",
                count - 1
            ));
        }
        Ok(Self { index, count })
    }
}

/// One simulation of a study: a point, a target, a method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// The point's index.
    pub point: usize,
    /// The target image's name (file stem).
    pub target: String,
    /// The method.
    pub method: String,
    /// The paper's per-patch MSE (0–255 scale).
    pub mse: f64,
    /// The paper's SSIM (through the patches).
    pub ssim: f64,
    /// The perceived image against the original target at the viewer's resolution.
    pub image_mse: f64,
    /// Its SSIM.
    pub image_ssim: f64,
    /// Per patch, what the projector images deliver.
    pub delivered_mse: f64,
    /// Wall time of the simulation, seconds (the one column that differs between runs).
    pub time_s: f64,
}

/// A parameter as a record keeps it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParameterRecord {
    /// Its column name.
    pub name: String,
    /// The fields it sets.
    pub paths: Vec<String>,
}

/// The best point for the objective method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Best {
    /// Its index.
    pub point: usize,
    /// Its mean MSE over the targets.
    pub mean_mse: f64,
}

/// Everything a study (or one shard of it) found: what `study.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// The study's name.
    pub name: String,
    /// Its description.
    pub description: String,
    /// Identifies the study's scenes, targets and methods: shards merge only when equal.
    pub fingerprint: String,
    /// The base scene.
    pub scene: SceneFile,
    /// What varies.
    pub parameters: Vec<ParameterRecord>,
    /// How the points were drawn.
    pub sampling: Sampling,
    /// Every point of the study (a shard computes some of them).
    pub points: Vec<Point>,
    /// The shards this record holds, `None` for the whole study.
    pub shards: Option<Vec<Shard>>,
    /// Target names, in order.
    pub targets: Vec<String>,
    /// Methods, in order.
    pub methods: Vec<String>,
    /// The method whose mean MSE picks the best point.
    pub objective: String,
    /// One row per computed point x target x method, in that order.
    pub rows: Vec<Row>,
    /// Form factors computed (points with the same geometry share one).
    pub operators_built: usize,
    /// Points taken from an earlier, stopped run.
    pub points_resumed: usize,
    /// The best computed point.
    pub best: Option<Best>,
    /// [`Record::content_digest`] as the study wrote it: a base scene, parameter or point
    /// edited since is found by it (`None` only while a record is being made: one read
    /// without it is refused, since without it an edit would go unseen).
    #[serde(default)]
    pub content_digest: Option<String>,
}

impl Record {
    /// A digest of the base scene, the parameters and the points, from their JSON.
    pub fn content_digest(&self) -> String {
        let text = serde_json::to_string(&(&self.scene, &self.parameters, &self.points))
            .expect("a record is JSON");
        let crc = crc::Crc::<u64>::new(&crc::CRC_64_ECMA_182);
        format!("{:016x}", crc.checksum(text.as_bytes()))
    }

    /// Refuses a record that does not hold together (a `study.json` edited by hand or cut
    /// short): a point without a value per parameter, or out of its place; rows of a point
    /// the study does not have, out of order, or of a target or method it does not run.
    pub fn check(&self) -> Result<()> {
        if self.points.is_empty() {
            bail!("it has no points, and a study has at least one");
        }
        for (k, point) in self.points.iter().enumerate() {
            if point.index != k {
                bail!("points[{k}] has index {}, not {k}", point.index);
            }
            if point.values.len() != self.parameters.len() {
                bail!(
                    "points[{k}] has {} values for the {} parameters",
                    point.values.len(),
                    self.parameters.len()
                );
            }
        }
        if !self.methods.contains(&self.objective) {
            bail!(
                "objective `{}` is not among the methods ({})",
                self.objective,
                self.methods.join(", ")
            );
        }
        let per_point = self.targets.len() * self.methods.len();
        let mut previous = None;
        for (k, row) in self.rows.iter().enumerate() {
            if row.point >= self.points.len() {
                bail!(
                    "rows[{k}] is of point {}, but the study has {} points",
                    row.point,
                    self.points.len()
                );
            }
            if previous.is_some_and(|p| row.point < p) {
                bail!(
                    "rows[{k}] (point {}) comes after a later point's rows",
                    row.point
                );
            }
            previous = Some(row.point);
            if [row.mse, row.image_mse, row.delivered_mse, row.time_s]
                .iter()
                .any(|v| *v < 0.0)
            {
                bail!("rows[{k}] holds a negative MSE or time");
            }
            if ![row.ssim, row.image_ssim]
                .iter()
                .all(|v| (-1.0..=1.0).contains(v))
            {
                bail!("rows[{k}] holds an SSIM outside [-1, 1]");
            }
            if !self.targets.contains(&row.target) || !self.methods.contains(&row.method) {
                bail!(
                    "rows[{k}] is of target `{}` and method `{}`, which the study does not run",
                    row.target,
                    row.method
                );
            }
        }
        // The rows are in point order (checked above).
        for rows in self.rows.chunk_by(|a, b| a.point == b.point) {
            if rows.len() != per_point {
                bail!(
                    "point {} has {} rows, not one per target and method ({per_point})",
                    rows[0].point,
                    rows.len()
                );
            }
            if !self.in_run_order(rows) {
                bail!(
                    "point {}'s rows are not one per target and method in the order a run writes them (targets {}, each with methods {})",
                    rows[0].point,
                    self.targets.join(", "),
                    self.methods.join(", ")
                );
            }
        }
        // Last: a record that holds together may still have been edited.
        match &self.content_digest {
            None => bail!(
                "it has no `content_digest`, without which an edit of its base scene, parameters or points would go unseen (rerun the study, which writes it)"
            ),
            Some(digest) if *digest != self.content_digest() => bail!(
                "its base scene, parameters or points were edited since the study wrote it (field `content_digest` does not match them)"
            ),
            Some(_) => Ok(()),
        }
    }

    /// Whether `rows` are a point's rows as a run writes them: per target in order, each
    /// method in order.
    fn in_run_order(&self, rows: &[Row]) -> bool {
        let expected = self
            .targets
            .iter()
            .flat_map(|t| self.methods.iter().map(move |m| (t, m)));
        rows.len() == self.targets.len() * self.methods.len()
            && rows
                .iter()
                .zip(expected)
                .all(|(row, (target, method))| row.target == *target && row.method == *method)
    }

    /// The points this record has rows for.
    pub fn computed_points(&self) -> Vec<usize> {
        let mut points: Vec<usize> = self.rows.iter().map(|r| r.point).collect();
        points.dedup();
        points
    }

    /// The scene of point `index`.
    pub fn scene_of(&self, index: usize) -> Result<SceneFile> {
        let point = &self.points[index];
        let paths = self
            .parameters
            .iter()
            .map(|p| {
                p.paths
                    .iter()
                    .map(|t| t.parse())
                    .collect::<Result<Vec<crate::scene::FieldPath>, _>>()
            })
            .collect::<Result<Vec<_>, _>>()?;
        let assignments = paths
            .iter()
            .zip(&point.values)
            .flat_map(|(ps, v)| ps.iter().map(move |p| (p, v)));
        Ok(self.scene.with_fields(assignments)?)
    }

    /// The best computed point: the lowest mean MSE of the objective method over the
    /// targets.
    fn find_best(&mut self) {
        // Rows come point by point.
        self.best = self
            .rows
            .chunk_by(|a, b| a.point == b.point)
            .filter_map(|rows| {
                let mse: Vec<f64> = rows
                    .iter()
                    .filter(|r| r.method == self.objective)
                    .map(|r| r.mse)
                    .collect();
                (!mse.is_empty()).then(|| Best {
                    point: rows[0].point,
                    mean_mse: mse.iter().sum::<f64>() / mse.len() as f64,
                })
            })
            .min_by(|a, b| a.mean_mse.total_cmp(&b.mean_mse));
    }
}

/// A finished point as `points/NNNNN.json` keeps it.
#[derive(Serialize, Deserialize)]
struct PointFile {
    fingerprint: String,
    rows: Vec<Row>,
}

/// The record a study starts from: everything but its rows.
fn empty_record(spec: &Spec, fingerprint: String, shard: Shard) -> Record {
    let mut record = Record {
        name: spec.name.clone(),
        description: spec.description.clone(),
        fingerprint,
        scene: spec.scene.clone(),
        parameters: spec
            .parameters
            .iter()
            .map(|p| ParameterRecord {
                name: p.name.clone(),
                paths: p.paths.iter().map(ToString::to_string).collect(),
            })
            .collect(),
        sampling: spec.sampling,
        points: spec.points.clone(),
        shards: (shard != Shard::ALL).then(|| vec![shard]),
        targets: spec.targets.iter().map(|t| stem(t)).collect(),
        methods: spec.methods.iter().map(|m| m.name().to_string()).collect(),
        objective: spec.objective.name().to_string(),
        rows: Vec::new(),
        operators_built: 0,
        points_resumed: 0,
        best: None,
        content_digest: None,
    };
    record.content_digest = Some(record.content_digest());
    record
}

/// What identifies a study's results: every point's scene, the targets' names and bytes,
/// and the methods.
fn fingerprint(spec: &Spec) -> Result<String> {
    let crc = crc::Crc::<u64>::new(&crc::CRC_64_ECMA_182);
    let mut digest = crc.digest();
    for scene in &spec.scenes {
        digest.update(serde_json::to_string(scene)?.as_bytes());
    }
    for target in &spec.targets {
        digest.update(stem(target).as_bytes());
        let bytes = crate::input::read_bytes(target, crate::input::MAX_IMAGE_BYTES)
            .with_context(|| format!("{}: cannot read the target", target.display()))?;
        digest.update(&crc.checksum(&bytes).to_le_bytes());
        // Points computed before targets were turned by their EXIF orientation are of
        // another image; the fingerprint of every other target is as it was.
        if crate::simulate::target::is_turned(target) {
            digest.update(b"turned by its EXIF orientation");
        }
    }
    for method in &spec.methods {
        digest.update(method.name().as_bytes());
    }
    Ok(format!("{:016x}", digest.finalize()))
}

/// How many form factor operators a study keeps for reuse (the most recent geometries).
const KEPT_OPERATORS: usize = 2;

/// Runs `shard` of the study `spec` into `out` (checked and locked first). Points already
/// in `out/points/` from a stopped run of the same study are taken as they are.
pub fn run(spec: &Spec, out: &Path, shard: Shard) -> Result<Record> {
    let mine: Vec<usize> = (0..spec.points.len()).filter(|&p| shard.holds(p)).collect();
    // Every shard of too many is refused, not only the empty ones: a cluster's job array
    // then fails at once, not after the others ran.
    if shard.count > spec.points.len() {
        bail!(
            "--shard {}/{}: the study has {} points, so some of {} shards would hold none; run at most {} shards",
            shard.index,
            shard.count,
            spec.points.len(),
            shard.count,
            spec.points.len()
        );
    }
    let mut inputs: Vec<&Path> = vec![spec.origin.as_path(), spec.scene_path.as_path()];
    inputs.extend(spec.targets.iter().map(PathBuf::as_path));
    // The plots are images: written beside the targets, they would be targets next time.
    let here = Path::new(".");
    inputs.extend(spec.targets.iter().map(|t| match t.parent() {
        Some(folder) if !folder.as_os_str().is_empty() => folder,
        _ => here,
    }));
    let mut record = empty_record(spec, fingerprint(spec)?, shard);
    let dir = OutputDir::create("study", out, &outputs::planned_files(&record), &inputs)?;
    let targets = spec
        .targets
        .iter()
        .map(|t| load_target(t))
        .collect::<Result<Vec<_>>>()?;
    let points_dir = points_folder(out)?;
    let point_file = |index: usize| points_dir.join(format!("{index:05}.json"));
    // A folder where a finished point is to be written (which the rename into place
    // cannot replace) would be found only once that point had run.
    if let Some(blocked) = mine
        .iter()
        .map(|&index| point_file(index))
        .find(|path| path.symlink_metadata().is_ok_and(|m| m.is_dir()))
    {
        bail!(
            "{}: a folder, where the study keeps a finished point; move it away or choose another output directory",
            blocked.display()
        );
    }
    let per_point = targets.len() * spec.methods.len();
    let bar = ProgressBar::new((mine.len() * per_point) as u64).with_style(
        ProgressStyle::with_template("{msg:40} {bar:30} {pos}/{len} {elapsed} (eta {eta})")
            .expect("template"),
    );
    // A point of a large scene takes minutes without a step between.
    bar.enable_steady_tick(std::time::Duration::from_millis(250));
    let lines = crate::progress_lines::BarLines::new(&bar);
    let mut runner = PointRunner::default();
    for (done, &index) in mine.iter().enumerate() {
        let point_file = point_file(index);
        if let Some(rows) = finished(&point_file, &record, index) {
            record.rows.extend(rows);
            record.points_resumed += 1;
            bar.inc(per_point as u64);
            continue;
        }
        let described = spec.describe(&spec.points[index]);
        let origin = format!("{}, {described}", spec.origin.display());
        let rows = runner
            .run(
                &spec.scenes[index],
                &origin,
                index,
                (&targets, &spec.methods),
                &mut |step| {
                    bar.set_message(format!("point {index}: {step}"));
                    if step != "form factors" {
                        bar.inc(1);
                    }
                },
            )
            .with_context(|| described.clone())?;
        let file = PointFile {
            fingerprint: record.fingerprint.clone(),
            rows,
        };
        write_atomically(&point_file, serde_json::to_string(&file)?.as_bytes())?;
        record.rows.extend(file.rows);
        // Without a terminal (a cluster job's log) the bar is not drawn: a line per point
        // says how far the study is.
        if bar.is_hidden() {
            eprintln!(
                "point {index} done ({} of {} in this run, {:.0} s so far): {described}",
                done + 1,
                mine.len(),
                bar.elapsed().as_secs_f64()
            );
        }
    }
    record.operators_built = runner.operators_built;
    bar.finish_and_clear();
    drop(lines);
    record.find_best();
    outputs::write(&dir, &record)?;
    remove_other_studies_points(out, &record.fingerprint)?;
    dir.commit()?;
    Ok(record)
}

/// Simulates points one after another, sharing between them what their scenes share: the
/// form factors of the last few geometries, and the camera hits and LED influence of the
/// point before when those are unchanged. Each point's numbers are what it would get alone.
#[derive(Default)]
pub struct PointRunner {
    operators: VecDeque<(GeometryKey, Arc<Operator>)>,
    previous: Option<Simulator>,
    /// Form factor operators computed so far.
    pub operators_built: usize,
}

impl PointRunner {
    /// Every target x method of the point `index` with scene `scene`, in that order;
    /// `step` hears `form factors` when they are computed and `TARGET METHOD` after each
    /// simulation.
    pub fn run(
        &mut self,
        scene: &SceneFile,
        origin: &str,
        index: usize,
        (targets, methods): (&[TargetImage], &[MethodKind]),
        step: &mut dyn FnMut(&str),
    ) -> Result<Vec<Row>> {
        let installation = scene.build(origin)?;
        let geometry = scene.geometry();
        let form_factors = match self.operators.iter().find(|(key, _)| *key == geometry) {
            Some((_, operator)) => operator.clone(),
            None => {
                step("form factors");
                let operator = Arc::new(installation.form_factors(&Progress::new())?);
                self.operators_built += 1;
                self.operators.push_back((geometry, operator.clone()));
                if self.operators.len() > KEPT_OPERATORS {
                    self.operators.pop_front();
                }
                operator
            }
        };
        let previous = self.previous.take();
        let transport = SceneTransport::reusing(
            installation,
            form_factors,
            previous.as_ref().map(|p| &p.transport),
        );
        let simulator = Simulator::reusing(transport, previous.as_ref());
        // What the new simulator reuses is copied: the old one's hits and footprints would
        // otherwise stay through every run of this point, outside the memory check.
        drop(previous);
        let mut rows = Vec::with_capacity(targets.len() * methods.len());
        for target in targets {
            let name = stem(Path::new(&target.name));
            for method in methods {
                let started = Instant::now();
                let simulation = simulator
                    .simulate(target, &Method::defaults(*method), &Progress::new())
                    .with_context(|| format!("{name}: {method}"))?;
                rows.push(Row {
                    point: index,
                    target: name.clone(),
                    method: method.name().to_string(),
                    mse: simulation.solution.mse,
                    ssim: simulation.ssim,
                    image_mse: simulation.image_mse,
                    image_ssim: simulation.image_ssim,
                    delivered_mse: simulation.delivered_mse,
                    time_s: started.elapsed().as_secs_f64(),
                });
                step(&format!("{name} {method}"));
            }
        }
        self.previous = Some(simulator);
        Ok(rows)
    }
}

/// The rows of a point a stopped run finished, when they are this study's and complete.
/// The folder of finished points in `out`, made with its marker when it is new. Refuses
/// a folder of that name that no study made: the points would replace its files.
fn points_folder(out: &Path) -> Result<PathBuf> {
    let folder = out.join(POINTS);
    let marker = folder.join(POINTS_MARKER);
    if folder.exists() {
        if !marker.is_file() {
            bail!(
                "{} exists and was not made by a study (it has no {POINTS_MARKER}); move it away or choose another output directory",
                folder.display()
            );
        }
        return Ok(folder);
    }
    std::fs::create_dir_all(&folder)
        .and_then(|()| std::fs::write(&marker, b""))
        .with_context(|| format!("cannot create {}", marker.display()))?;
    Ok(folder)
}

/// Removes from `out/points/` the point files of another study than `fingerprint` (or
/// that no study could read): what a study replaced in `out` leaves there, which would
/// otherwise sit beside results it has nothing to do with. Run when the new results are
/// complete, before they are committed; returns how many went.
fn remove_other_studies_points(out: &Path, fingerprint: &str) -> Result<usize> {
    #[derive(Deserialize)]
    struct Owner {
        fingerprint: String,
    }
    let folder = out.join(POINTS);
    if !folder.join(POINTS_MARKER).is_file() {
        return Ok(0);
    }
    let mut removed = 0;
    for entry in
        std::fs::read_dir(&folder).with_context(|| format!("cannot read {}", folder.display()))?
    {
        let path = entry?.path();
        if path.extension().is_none_or(|e| e != "json") || !path.is_file() {
            continue;
        }
        let owner = crate::input::read_text(&path, crate::input::MAX_REPORT_BYTES)
            .ok()
            .and_then(|text| serde_json::from_str::<Owner>(&text).ok());
        if owner.is_none_or(|o| o.fingerprint != fingerprint) {
            std::fs::remove_file(&path)
                .with_context(|| format!("cannot remove {}", path.display()))?;
            removed += 1;
        }
    }
    if removed > 0 {
        eprintln!(
            "removed {removed} point file(s) of another study from {}",
            folder.display()
        );
    }
    Ok(removed)
}

fn finished(path: &Path, record: &Record, point: usize) -> Option<Vec<Row>> {
    let text = crate::input::read_text(path, crate::input::MAX_REPORT_BYTES).ok()?;
    let file: PointFile = serde_json::from_str(&text).ok()?;
    // Exactly the rows a run of this point writes, in its order, with values a run can
    // give: a file edited, or copied from another point, is computed again.
    let plausible = |row: &Row| {
        row.point == point
            && [row.mse, row.image_mse, row.delivered_mse, row.time_s]
                .iter()
                .all(|v| v.is_finite() && *v >= 0.0)
            && [row.ssim, row.image_ssim]
                .iter()
                .all(|v| (-1.0..=1.0).contains(v))
    };
    let matches = record.in_run_order(&file.rows) && file.rows.iter().all(plausible);
    (file.fingerprint == record.fingerprint && matches).then_some(file.rows)
}

/// Refuses `record` (of shard `dir`) where it is not of the same study as `first` (of
/// `first_dir`): another spec's name, description or objective, another fingerprint, or the
/// same fingerprint with other points, scene, parameters, targets or methods (an edit).
fn same_study(record: &Record, dir: &Path, first: &Record, first_dir: &Path) -> Result<()> {
    if record.fingerprint == first.fingerprint
        && (record.points != first.points
            || record.scene != first.scene
            || record.parameters != first.parameters
            || record.targets != first.targets
            || record.methods != first.methods)
    {
        bail!(
            "{} has the fingerprint of {} but another base scene, parameters, points, targets or methods: was its study.json edited?",
            dir.display(),
            first_dir.display()
        );
    }
    let differs = [
        ("name", &record.name, &first.name),
        ("description", &record.description, &first.description),
        ("objective", &record.objective, &first.objective),
    ]
    .into_iter()
    .find(|(_, a, b)| a != b);
    if let Some((field, theirs, first_one)) = differs {
        bail!(
            "{} and {} come from different specs: their {field} is `{}` against `{}`{}; run every shard from the same spec",
            dir.display(),
            first_dir.display(),
            crate::input::excerpt(theirs),
            crate::input::excerpt(first_one),
            if field == "objective" {
                " (the best point depends on it)"
            } else {
                ""
            }
        );
    }
    if record.fingerprint != first.fingerprint {
        bail!(
            "{} is a different study from {} (fingerprint {} against {}): its scenes, targets or methods differ",
            dir.display(),
            first_dir.display(),
            record.fingerprint,
            first.fingerprint
        );
    }
    Ok(())
}

/// Each shard's `study.json`, read and checked to hold together.
fn read_records(dirs: &[PathBuf]) -> Result<Vec<Record>> {
    dirs.iter()
        .map(|dir| {
            let path = dir.join(outputs::STUDY_JSON);
            let text = crate::input::read_text(&path, crate::input::MAX_REPORT_BYTES)
                .with_context(|| {
                    format!("{}: cannot read (is it a study's output?)", path.display())
                })?;
            let record = serde_json::from_str::<Record>(&text)
                .with_context(|| format!("{}: not a study record", path.display()))?;
            record
                .check()
                .with_context(|| format!("{}: not a study record", path.display()))?;
            Ok(record)
        })
        .collect()
}

/// Joins the shards in `dirs` (each a `study --shard` output) into `out`: the rows of every
/// point in study order, as one unsharded run writes them. Refuses shards of different
/// studies, a point computed twice, and a point no shard computed.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<Record> {
    if dirs.is_empty() {
        bail!("study merge: name the shards' output directories");
    }
    let records = read_records(dirs)?;
    let first = &records[0];
    let mut merged = Record {
        shards: None,
        rows: Vec::new(),
        operators_built: 0,
        points_resumed: 0,
        best: None,
        ..first.clone()
    };
    let mut owner: Vec<Option<usize>> = vec![None; first.points.len()];
    for (d, record) in records.iter().enumerate() {
        same_study(record, &dirs[d], first, &dirs[0])?;
        for point in record.computed_points() {
            if let Some(other) = owner[point].replace(d) {
                bail!(
                    "point {point} is in both {} and {}",
                    dirs[other].display(),
                    dirs[d].display()
                );
            }
        }
        merged.operators_built += record.operators_built;
        merged.points_resumed += record.points_resumed;
    }
    let missing: Vec<usize> = (0..owner.len()).filter(|&p| owner[p].is_none()).collect();
    if !missing.is_empty() {
        bail!(
            "{} point(s) are in no shard (first: {}); run the missing shards first",
            missing.len(),
            missing[0]
        );
    }
    // Each shard's rows by point (they come point by point), so the merge is linear.
    let by_point: Vec<std::collections::HashMap<usize, &[Row]>> = records
        .iter()
        .map(|record| {
            record
                .rows
                .chunk_by(|a, b| a.point == b.point)
                .map(|rows| (rows[0].point, rows))
                .collect()
        })
        .collect();
    for (point, d) in owner.iter().enumerate() {
        let d = d.expect("checked");
        merged.rows.extend_from_slice(by_point[d][&point]);
    }
    merged.find_best();
    if let Some(best) = &merged.best {
        // Its scene becomes best.ron: one a hand-edited record made invalid is refused.
        merged
            .scene_of(best.point)
            .and_then(|scene| Ok(scene.build(&format!("point {}", best.point))?))
            .context("study merge: the best point's scene is refused (was a study.json edited?)")?;
    }
    let planned = outputs::planned_files(&merged);
    let inputs: Vec<PathBuf> = dirs.iter().map(|d| d.join(outputs::STUDY_JSON)).collect();
    let input_refs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    // A shard's folder is a study's own (its points resume it): the merge goes elsewhere.
    let inside = |dir: &Path| match (dir.canonicalize(), crate::output::resolve(out)) {
        (Ok(dir), Some(out)) => out.starts_with(dir),
        _ => false,
    };
    if let Some(shard) = dirs.iter().find(|d| inside(d)) {
        bail!(
            "study merge: --out {} is inside the shard {}; choose a folder outside every shard",
            out.display(),
            shard.display()
        );
    }
    let dir = OutputDir::create("study", out, &planned, &input_refs)?;
    // The points as an unsharded run leaves them, so that a run of the study into the
    // merged folder resumes every point instead of computing it again.
    let points_dir = points_folder(out)?;
    for rows in merged.rows.chunk_by(|a, b| a.point == b.point) {
        let file = PointFile {
            fingerprint: merged.fingerprint.clone(),
            rows: rows.to_vec(),
        };
        let path = points_dir.join(format!("{:05}.json", rows[0].point));
        write_atomically(&path, serde_json::to_string(&file)?.as_bytes())?;
    }
    outputs::write(&dir, &merged)?;
    remove_other_studies_points(out, &merged.fingerprint)?;
    dir.commit()?;
    Ok(merged)
}
