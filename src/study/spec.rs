//! A study's spec file (RON) and the points it expands to.
//!
//! ```ron
//! Study(
//!     name: "led-count",
//!     scene: "../scenes/corner.ron",            // relative to this file
//!     parameters: [
//!         Parameter(
//!             name: "LEDs per wall",
//!             paths: ["leds[0].layout.count", "leds[1].layout.count"],
//!             range: Range(from: 10, to: 120, steps: 12),
//!         ),
//!         Parameter(path: "material.r_min", values: [0.2, 0.4]),
//!     ],
//!     points: Grid,                             // or Random(count: 20, seed: 1)
//!     targets: ["../assets/targets"],           // images or folders of them
//!     methods: ["projection", "proposed"],
//! )
//! ```
//!
//! [`Spec::expand`] turns it into [`Point`]s and validates every one (its scene is built)
//! before any work starts; a bad path or value is refused with the point and the field.

use anyhow::{Context, Result, bail};
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::model::optimisation::MethodKind;
use crate::scene::{self, FieldPath, SceneFile};

/// The spec as written.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename = "Study")]
pub struct SpecFile {
    /// Short name for reports.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// The base scene, relative to the spec file.
    pub scene: PathBuf,
    /// What varies.
    pub parameters: Vec<ParameterDef>,
    /// How the points are chosen.
    #[serde(default)]
    pub points: Sampling,
    /// Target images, or folders of them, relative to the spec file.
    pub targets: Vec<PathBuf>,
    /// The methods, by their command-line names.
    pub methods: Vec<String>,
    /// The method whose mean MSE picks `best.ron` (default: the last one listed).
    #[serde(default)]
    pub objective: Option<String>,
}

/// One parameter: one or more field paths set to the same value.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename = "Parameter")]
pub struct ParameterDef {
    /// Name for columns and plots (default: the first path).
    #[serde(default)]
    pub name: Option<String>,
    /// One field path (or give `paths`).
    #[serde(default)]
    pub path: Option<String>,
    /// Several field paths set together (the LED count of both walls).
    #[serde(default)]
    pub paths: Vec<String>,
    /// The values (or give `range`).
    #[serde(default)]
    pub values: Option<Vec<ron::Value>>,
    /// Evenly spaced values (or give `values`).
    #[serde(default)]
    pub range: Option<RangeDef>,
}

/// `steps` values from `from` to `to`, both included.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename = "Range")]
pub struct RangeDef {
    /// First value.
    pub from: f64,
    /// Last value.
    pub to: f64,
    /// How many values (at least 1; 1 gives `from`).
    pub steps: u32,
}

/// How points are drawn from the parameters' values.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub enum Sampling {
    /// Every combination, the first parameter varying slowest.
    #[default]
    Grid,
    /// `count` points, each parameter's value drawn independently and uniformly from its
    /// values (a range's `steps` values, so a count stays whole and the range's
    /// resolution is the user's), from a generator seeded with `seed` (the same spec
    /// gives the same points on every machine).
    Random {
        /// Number of points.
        count: u32,
        /// Generator seed.
        seed: u64,
    },
}

/// A parameter, checked.
#[derive(Clone, Debug, Serialize)]
pub struct Parameter {
    /// Column name.
    pub name: String,
    /// The fields it sets.
    pub paths: Vec<FieldPath>,
    /// Its values.
    #[serde(skip)]
    values: Values,
}

#[derive(Clone, Debug)]
enum Values {
    List(Vec<Value>),
    Range(RangeDef),
}

/// One point of a study: a value for every parameter.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Point {
    /// Index in the whole study (shards keep it).
    pub index: usize,
    /// One value per parameter, in the spec's order.
    pub values: Vec<Value>,
}

/// A spec, checked, with its points expanded and validated.
#[derive(Debug)]
pub struct Spec {
    /// The spec file.
    pub origin: PathBuf,
    /// Its name.
    pub name: String,
    /// Its description.
    pub description: String,
    /// The base scene's file.
    pub scene_path: PathBuf,
    /// The base scene.
    pub scene: SceneFile,
    /// What varies.
    pub parameters: Vec<Parameter>,
    /// How the points were drawn.
    pub sampling: Sampling,
    /// Every point.
    pub points: Vec<Point>,
    /// Each point's scene, validated.
    pub scenes: Vec<SceneFile>,
    /// Target image files, in order.
    pub targets: Vec<PathBuf>,
    /// The methods, in order.
    pub methods: Vec<MethodKind>,
    /// The method whose MSE picks the best point.
    pub objective: MethodKind,
}

/// Reads, checks and expands the spec at `path`: every point's scene is built, so a bad
/// value is refused here, with the point and the field, before any simulation runs.
pub fn load(path: &Path) -> Result<Spec> {
    let origin = path.display().to_string();
    let text = crate::input::read_text(path, crate::input::MAX_SPEC_BYTES)
        .with_context(|| format!("{origin}: cannot read the study"))?;
    // `path: "x"` rather than `path: Some("x")`: optional fields read as written.
    let options =
        ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME);
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let file: SpecFile = options.from_str(text).map_err(|e| {
        anyhow::anyhow!(
            "{origin}:{}:{}: {}",
            e.span.start.line,
            e.span.start.col,
            e.code
        )
    })?;
    let folder = path.parent().unwrap_or(Path::new("."));
    Spec::from_file(file, path, folder)
}

impl Spec {
    fn from_file(file: SpecFile, origin: &Path, folder: &Path) -> Result<Self> {
        let name = origin.display().to_string();
        let scene_path = folder.join(&file.scene);
        let scene = scene::load(&scene_path).with_context(|| format!("{name}: scene"))?;
        if file.parameters.is_empty() {
            bail!("{name}: parameters: lists none; a study varies at least one field");
        }
        // Names are printed: an escape sequence in one would act on the terminal.
        let names = std::iter::once(("name".to_string(), &file.name)).chain(
            file.parameters
                .iter()
                .enumerate()
                .filter_map(|(i, p)| Some((format!("parameters[{i}].name"), p.name.as_ref()?))),
        );
        for (field, text) in names {
            if let Some(c) = text.chars().find(|&c| crate::input::is_hidden(c)) {
                bail!(
                    "{name}: {field}: `{}` holds the control or invisible character '{}'",
                    crate::input::excerpt(text),
                    crate::input::shown_char(c)
                );
            }
        }
        // Each parameter's paths are checked on the scene as the parameters before it
        // leave it (a layout switched to `Even` has a `count`).
        let mut parameters: Vec<Parameter> = Vec::new();
        let mut so_far = scene.clone();
        for (i, def) in file.parameters.iter().enumerate() {
            let parameter = parameter(&name, i, def, &so_far)?;
            for earlier in &parameters {
                if earlier.name == parameter.name {
                    bail!(
                        "{name}: parameters[{i}]: `{}` names an earlier parameter too; give it another `name`",
                        parameter.name
                    );
                }
                // A later parameter may set a field inside an earlier one's (a layout's
                // `count` after the layout), not one that holds it: that would undo it.
                let undone = parameter
                    .paths
                    .iter()
                    .find_map(|p| earlier.paths.iter().find(|e| p.holds(e)).map(|e| (p, e)));
                if let Some((path, theirs)) = undone {
                    bail!(
                        "{name}: parameters[{i}].path: `{path}` is varied by an earlier parameter (`{}`, through `{theirs}`) too",
                        earlier.name
                    );
                }
            }
            let first = parameter.first_value();
            so_far = so_far
                .with_fields(parameter.paths.iter().map(|p| (p, &first)))
                .map_err(|e| {
                    anyhow::anyhow!(
                        "{name}: parameters[{i}] = {} (its first value): {e}",
                        crate::input::excerpt(&format_value(&first))
                    )
                })?;
            parameters.push(parameter);
        }
        let methods = file
            .methods
            .iter()
            .enumerate()
            .map(|(i, m)| method_named(&name, &format!("methods[{i}]"), m))
            .collect::<Result<Vec<_>>>()?;
        if methods.is_empty() {
            bail!("{name}: methods: lists none");
        }
        if let Some(i) = (1..methods.len()).find(|&i| methods[..i].contains(&methods[i])) {
            bail!(
                "{name}: methods[{i}]: `{}` is listed twice",
                methods[i].name()
            );
        }
        let objective = match &file.objective {
            Some(m) => {
                let kind = method_named(&name, "objective", m)?;
                if !methods.contains(&kind) {
                    bail!("{name}: objective: `{m}` is not one of the study's methods");
                }
                kind
            }
            None => *methods.last().expect("at least one"),
        };
        let targets = target_files(&name, folder, &file.targets)?;
        let values = points(&name, &parameters, file.points)?;
        let points: Vec<Point> = values
            .into_iter()
            .enumerate()
            .map(|(index, values)| Point { index, values })
            .collect();
        let scenes = validated_scenes(&name, &scene, &parameters, &points)?;
        Ok(Self {
            origin: origin.to_path_buf(),
            name: file.name,
            description: file.description,
            scene_path,
            scene,
            parameters,
            sampling: file.points,
            points,
            scenes,
            targets,
            methods,
            objective,
        })
    }

    /// How a point reads in messages: `point 3 (material.r_min = 0.4, ...)`.
    pub fn describe(&self, point: &Point) -> String {
        describe(&self.parameters, point)
    }
}

fn describe(parameters: &[Parameter], point: &Point) -> String {
    let values = named_values(parameters.iter().map(|p| p.name.as_str()), &point.values);
    format!("point {} ({values})", point.index)
}

/// Point `index` of `record` as `name = value, ...`.
pub fn describe_values(record: &super::Record, index: usize) -> String {
    named_values(
        record.parameters.iter().map(|p| p.name.as_str()),
        &record.points[index].values,
    )
}

/// Parameter names and values as `name = value, ...`.
fn named_values<'a>(names: impl Iterator<Item = &'a str>, values: &[Value]) -> String {
    names
        .zip(values)
        .map(|(name, v)| {
            format!(
                "{} = {}",
                crate::input::excerpt(name),
                crate::input::excerpt(&format_value(v))
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// A value as a CSV cell and a label reads it: numbers as Rust prints them (shortest
/// exact form), lists in parentheses.
pub fn format_value(value: &Value) -> String {
    match value {
        Value::Number(n) => match n.as_f64() {
            Some(f) if n.is_f64() => format!("{f:?}"),
            _ => n.to_string(),
        },
        Value::String(s) => s.clone(),
        Value::Array(items) => {
            let items: Vec<String> = items.iter().map(format_value).collect();
            format!("({})", items.join(", "))
        }
        other => other.to_string(),
    }
}

fn method_named(spec: &str, field: &str, name: &str) -> Result<MethodKind> {
    MethodKind::ALL
        .into_iter()
        .find(|m| m.name() == name)
        .with_context(|| {
            let known: Vec<&str> = MethodKind::ALL.iter().map(|m| m.name()).collect();
            format!(
                "{spec}: {field}: no method called `{name}`; there are: {}",
                known.join(", ")
            )
        })
}

fn parameter(spec: &str, i: usize, def: &ParameterDef, scene: &SceneFile) -> Result<Parameter> {
    let field = format!("parameters[{i}]");
    if def.path.is_some() && !def.paths.is_empty() {
        bail!("{spec}: {field}: give `path` or `paths`, not both");
    }
    let texts: Vec<&String> = def.path.iter().chain(&def.paths).collect();
    if texts.is_empty() {
        bail!("{spec}: {field}: names no field (give `path` or `paths`)");
    }
    let paths = texts
        .iter()
        .map(|t| {
            let path: FieldPath = t
                .parse()
                .map_err(|e| anyhow::anyhow!("{spec}: {field}.path: {e}"))?;
            scene
                .settable(&path)
                .map_err(|e| anyhow::anyhow!("{spec}: {field}.path: {e}"))?;
            Ok(path)
        })
        .collect::<Result<Vec<FieldPath>>>()?;
    for (k, path) in paths.iter().enumerate() {
        if let Some(earlier) = paths[..k].iter().find(|p| p.overlaps(path)) {
            bail!("{spec}: {field}.paths[{k}]: `{path}` sets `{earlier}` again");
        }
    }
    let values = match (&def.values, &def.range) {
        (Some(_), Some(_)) => bail!("{spec}: {field}: give `values` or `range`, not both"),
        (None, None) => bail!("{spec}: {field}: gives neither `values` nor `range`"),
        (Some(list), None) => {
            if list.is_empty() {
                bail!("{spec}: {field}.values: is empty");
            }
            if let Some(k) = list.iter().position(holds_a_non_finite_number) {
                bail!(
                    "{spec}: {field}.values[{k}]: `{}` is not a finite number",
                    ron::to_string(&list[k]).unwrap_or_else(|_| "?".into())
                );
            }
            if let Some((k, earlier)) = (1..list.len())
                .find_map(|k| list[..k].iter().position(|v| *v == list[k]).map(|e| (k, e)))
            {
                bail!(
                    "{spec}: {field}.values[{k}]: repeats values[{earlier}]; every point would be simulated twice"
                );
            }
            Values::List(
                list.iter()
                    .enumerate()
                    .map(|(k, v)| {
                        serde_json::to_value(v).map_err(|e| {
                            anyhow::anyhow!("{spec}: {field}.values[{k}]: not a usable value: {e}")
                        })
                    })
                    .collect::<Result<_>>()?,
            )
        }
        (None, Some(range)) => {
            if range.steps == 0 {
                bail!("{spec}: {field}.range.steps: is 0, an empty range");
            }
            if !(range.from.is_finite() && range.to.is_finite()) {
                bail!("{spec}: {field}.range: from and to must be finite numbers");
            }
            if range.from == range.to && range.steps > 1 {
                bail!(
                    "{spec}: {field}.range: from and to are both {}, so its {} steps are one value; give `steps: 1` or two different ends",
                    range.from,
                    range.steps
                );
            }
            Values::Range(*range)
        }
    };
    let name = def.name.clone().unwrap_or_else(|| texts[0].clone());
    if name.trim().is_empty() {
        bail!("{spec}: {field}.name: is empty; it heads the parameter's column in study.csv");
    }
    if super::outputs::FIXED_COLUMNS.contains(&name.as_str()) {
        bail!(
            "{spec}: {field}.name: `{name}` is one of study.csv's own columns ({}); give the parameter another name",
            super::outputs::FIXED_COLUMNS.join(", ")
        );
    }
    Ok(Parameter {
        name,
        paths,
        values,
    })
}

/// Whether `value` is or holds NaN or an infinity (which JSON, the points' form, cannot
/// carry: it would become `null`).
fn holds_a_non_finite_number(value: &ron::Value) -> bool {
    match value {
        ron::Value::Number(n) => !n.into_f64().is_finite(),
        ron::Value::Seq(items) => items.iter().any(holds_a_non_finite_number),
        ron::Value::Option(Some(inner)) => holds_a_non_finite_number(inner),
        ron::Value::Map(map) => map
            .iter()
            .any(|(k, v)| holds_a_non_finite_number(k) || holds_a_non_finite_number(v)),
        _ => false,
    }
}

impl Parameter {
    /// Its first value (what later parameters' paths are checked against).
    fn first_value(&self) -> Value {
        match &self.values {
            Values::List(list) => list[0].clone(),
            Values::Range(r) => number(r.value(0)),
        }
    }
}

impl Values {
    /// How many values there are.
    fn len(&self) -> usize {
        match self {
            Values::List(list) => list.len(),
            Values::Range(r) => r.steps as usize,
        }
    }
}

impl RangeDef {
    /// The `k`-th of its values.
    fn value(&self, k: u32) -> f64 {
        if self.steps <= 1 {
            self.from
        } else {
            let last = f64::from(self.steps - 1);
            // Each end weighted first: the sum of the products of a range near the largest
            // floats would overflow.
            let v = self.from * ((last - f64::from(k)) / last) + self.to * (f64::from(k) / last);
            // Twelve significant digits: 0.005, not 0.004999999999999999, in every column.
            format!("{v:.11e}").parse().unwrap_or(v)
        }
    }
}

/// A range's value: a whole number as an integer (a count reads `60`, not `60.0`).
fn number(v: f64) -> Value {
    if v.fract() == 0.0 && v.abs() < 9.0e15 {
        Value::from(v as i64)
    } else {
        serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
    }
}

/// The most points one study runs: each is a scene built and checked before any work
/// starts, and simulated for every target and method (seconds each), so a larger grid is a
/// mistake in the spec, or work for several studies.
const MAX_POINTS: usize = 100_000;

/// Every point's values, in study order.
fn points(spec: &str, parameters: &[Parameter], sampling: Sampling) -> Result<Vec<Vec<Value>>> {
    match sampling {
        Sampling::Grid => {
            let sizes: Vec<usize> = parameters.iter().map(|p| p.values.len()).collect();
            let total = match sizes
                .iter()
                .try_fold(1usize, |t, &size| t.checked_mul(size))
            {
                Some(total) if total <= MAX_POINTS => total,
                total => {
                    let product: Vec<String> = sizes.iter().map(usize::to_string).collect();
                    bail!(
                        "{spec}: points: the grid has {} points ({}), more than the {MAX_POINTS} one study runs; use fewer values, or Random(count: ..) points",
                        total.map_or("too many".to_string(), |t| t.to_string()),
                        product.join(" x ")
                    );
                }
            };
            let lists: Vec<Vec<Value>> = parameters
                .iter()
                .map(|p| match &p.values {
                    Values::List(list) => list.clone(),
                    Values::Range(r) => (0..r.steps).map(|k| number(r.value(k))).collect(),
                })
                .collect();
            Ok((0..total)
                .map(|mut index| {
                    let mut values = vec![Value::Null; lists.len()];
                    for (slot, list) in values.iter_mut().zip(&lists).rev() {
                        *slot = list[index % list.len()].clone();
                        index /= list.len();
                    }
                    values
                })
                .collect())
        }
        Sampling::Random { count, seed } => {
            if count == 0 {
                bail!("{spec}: points: Random(count: 0) draws no point");
            }
            if count as usize > MAX_POINTS {
                bail!(
                    "{spec}: points: Random(count: {count}) is more than the {MAX_POINTS} points one study runs"
                );
            }
            let distinct = parameters
                .iter()
                .try_fold(1usize, |t, p| t.checked_mul(p.values.len()));
            if let Some(distinct) = distinct
                && count as usize > distinct
            {
                bail!(
                    "{spec}: points: Random(count: {count}) is more than the {distinct} different points the parameters' values make; use fewer, or Grid"
                );
            }
            // Each point is drawn once: a draw that repeats an earlier one is drawn again.
            let mut generator = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed);
            let mut drawn = std::collections::HashSet::new();
            let mut points = Vec::with_capacity(count as usize);
            while points.len() < count as usize {
                let choice: Vec<usize> = parameters
                    .iter()
                    .map(|p| generator.random_range(0..p.values.len()))
                    .collect();
                if !drawn.insert(choice.clone()) {
                    continue;
                }
                points.push(
                    parameters
                        .iter()
                        .zip(choice)
                        .map(|(p, k)| match &p.values {
                            Values::List(list) => list[k].clone(),
                            Values::Range(r) => number(r.value(k as u32)),
                        })
                        .collect(),
                );
            }
            Ok(points)
        }
    }
}

/// Each point's scene, built and validated; the first failure names the point and field.
fn validated_scenes(
    spec: &str,
    base: &SceneFile,
    parameters: &[Parameter],
    points: &[Point],
) -> Result<Vec<SceneFile>> {
    use rayon::prelude::*;
    // Checking the points takes a while before anything else shows: many points, or a few
    // of a large scene (a dense CAVE's takes seconds each).
    let bar = indicatif::ProgressBar::new(points.len() as u64)
        .with_style(
            indicatif::ProgressStyle::with_template(
                "{msg} {bar:40} {pos}/{len} {elapsed} (eta {eta})",
            )
            .expect("valid template"),
        )
        .with_message("checking every point's scene");
    // Where standard error is no terminal (a log, a cluster job) the bar shows nothing.
    let lines = crate::progress_lines::BarLines::new(&bar);
    let results: Vec<Result<(SceneFile, Vec<String>, u64)>> = points
        .par_iter()
        .map(|point| {
            let assignments = parameters
                .iter()
                .zip(&point.values)
                .flat_map(|(p, v)| p.paths.iter().map(move |path| (path, v)));
            let scene = base
                .with_fields(assignments)
                .map_err(|e| anyhow::anyhow!("{spec}: {}: {e}", describe(parameters, point)))?;
            let origin = format!("{spec}, {}", describe(parameters, point));
            let built = scene.build(&origin)?;
            let digest = built.simulation_digest();
            Ok((scene, built.warnings, digest))
        })
        .inspect(|_| bar.inc(1))
        .collect();
    drop(lines);
    bar.finish_and_clear();
    let refused = results.iter().filter(|r| r.is_err()).count();
    let mut scenes = Vec::with_capacity(results.len());
    // Each odd thing once, with the points it is found at, not once per point: warnings
    // that differ only in their figures (a count, a size) are one, as its first point says
    // it, and whether the others said it alike.
    let mut warned: Vec<Warned> = Vec::new();
    // Values told apart as written may build one scene (rounded to a range's twelve
    // digits, or converted to the field's type).
    let mut built: HashMap<u64, usize> = HashMap::with_capacity(points.len());
    for (k, result) in results.into_iter().enumerate() {
        match result {
            Ok((scene, warnings, digest)) => {
                if let Some(&earlier) = built.get(&digest) {
                    bail!(
                        "{spec}: {} builds the same scene as {}: the values differ only as written (a range's values are rounded to twelve significant digits, and a value is converted to its field's type); every point would be simulated twice",
                        describe(parameters, &points[k]),
                        describe(parameters, &points[earlier])
                    );
                }
                built.insert(digest, k);
                scenes.push(scene);
                for warning in warnings {
                    let shape = without_figures(&warning);
                    match warned.iter_mut().find(|w| w.shape == shape) {
                        Some(w) => {
                            w.alike &= w.text == warning;
                            w.at.push(points[k].index);
                        }
                        None => warned.push(Warned {
                            text: warning,
                            shape,
                            alike: true,
                            at: vec![points[k].index],
                        }),
                    }
                }
            }
            Err(error) if refused > 1 => {
                return Err(error.context(format!(
                    "{spec}: {refused} of the {} points are refused; the first",
                    points.len()
                )));
            }
            Err(error) => return Err(error),
        }
    }
    for Warned {
        text: warning,
        alike,
        at,
        ..
    } in warned
    {
        let first = at[0];
        let at = if at.len() == points.len() {
            format!("every point ({})", at.len())
        } else {
            let shown: Vec<String> = at.iter().take(5).map(ToString::to_string).collect();
            let more = if at.len() > 5 { ", ..." } else { "" };
            format!(
                "{} of {} points ({}{more})",
                at.len(),
                points.len(),
                shown.join(", ")
            )
        };
        let figures = if alike {
            String::new()
        } else {
            format!(" (the figures are point {first}'s; they differ between the points)")
        };
        eprintln!("warning: {spec}: at {at}: {warning}{figures}");
    }
    Ok(scenes)
}

/// A scene warning as the points of a study share it.
struct Warned {
    /// Its text at the first point that gave it.
    text: String,
    /// The text with its figures taken out.
    shape: String,
    /// Whether every point gave the same text.
    alike: bool,
    /// The points that gave it.
    at: Vec<usize>,
}

/// `text` with every run of digits (and the decimal points and exponents between them)
/// as `#`: what tells one warning from another, whatever the counts and sizes in it. An
/// index in brackets (`leds[1]`) names what the warning is of, and is kept.
fn without_figures(text: &str) -> String {
    let mut shape = String::with_capacity(text.len());
    let mut in_figure = false;
    let mut in_index = false;
    for c in text.chars() {
        match c {
            '[' => in_index = true,
            ']' => in_index = false,
            _ => {}
        }
        let figure =
            !in_index && (c.is_ascii_digit() || (in_figure && matches!(c, '.' | 'e' | '-')));
        if figure {
            if !in_figure {
                shape.push('#');
            }
        } else {
            shape.push(c);
        }
        in_figure = figure;
    }
    shape
}

/// The target images: files as given, folders as their PNG and JPEG files by name.
fn target_files(spec: &str, folder: &Path, targets: &[PathBuf]) -> Result<Vec<PathBuf>> {
    if targets.is_empty() {
        bail!("{spec}: targets: lists none");
    }
    let mut files: Vec<PathBuf> = Vec::new();
    for (i, target) in targets.iter().enumerate() {
        for file in crate::simulate::images_at(&folder.join(target))
            .with_context(|| format!("{spec}: targets[{i}]"))?
        {
            // The results name a target by its file's stem.
            let name = crate::simulate::stem(&file);
            if let Some(other) = files.iter().find(|f| crate::simulate::stem(f) == name) {
                bail!(
                    "{spec}: targets[{i}]: {} and {} would both be called `{name}` in the results; rename one",
                    other.display(),
                    file.display()
                );
            }
            files.push(file);
        }
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    #[test]
    fn warnings_that_differ_in_their_figures_alone_are_one() {
        use super::without_figures;
        let at = |n: &str, fewest: &str| {
            format!(
                "projectors[0]: `front` puts fewer than 4 of its pixels on {n} of the 5040 patches ({fewest} at the fewest)"
            )
        };
        assert_eq!(
            without_figures(&at("5040", "2.77")),
            without_figures(&at("12", "1e-3"))
        );
        // Names and fields are kept: another projector's warning is another warning.
        assert_ne!(
            without_figures("projectors[0]: `front` is dim"),
            without_figures("projectors[0]: `side` is dim")
        );
        assert_ne!(
            without_figures("leds[0]: LEDs 0 and 2 stand at the same place"),
            without_figures("leds[1]: LEDs 0 and 2 stand at the same place")
        );
    }

    use super::*;

    fn range(from: f64, to: f64, steps: u32) -> Parameter {
        Parameter {
            name: "x".into(),
            paths: vec!["material.sensitivity".parse().unwrap()],
            values: Values::Range(RangeDef { from, to, steps }),
        }
    }

    #[test]
    fn a_grid_is_every_combination_first_parameter_slowest() {
        let mut b = range(0.0, 1.0, 2);
        b.values = Values::List(vec![Value::from("a"), Value::from("b"), Value::from("c")]);
        let points = points("s", &[range(10.0, 20.0, 3), b], Sampling::Grid).unwrap();
        assert_eq!(points.len(), 9);
        assert_eq!(points[0], vec![Value::from(10), Value::from("a")]);
        assert_eq!(points[1], vec![Value::from(10), Value::from("b")]);
        assert_eq!(points[3], vec![Value::from(15), Value::from("a")]);
        assert_eq!(points[8], vec![Value::from(20), Value::from("c")]);
    }

    #[test]
    fn random_points_are_drawn_from_the_values_once_each_and_repeat_with_the_seed() {
        let parameters = [range(2.0, 30.0, 5), range(0.0, 1.0, 11)];
        let sampling = Sampling::Random { count: 50, seed: 7 };
        let a = points("s", &parameters, sampling).unwrap();
        assert_eq!(a, points("s", &parameters, sampling).unwrap());
        // Drawn from the first range's five values (2, 9, 16, 23, 30), every one of them.
        let drawn: std::collections::BTreeSet<i64> =
            a.iter().map(|p| p[0].as_i64().unwrap()).collect();
        assert_eq!(drawn, [2, 9, 16, 23, 30].into_iter().collect());
        // 50 of the 55 combinations, none twice.
        let distinct: std::collections::BTreeSet<String> =
            a.iter().map(|p| format!("{p:?}")).collect();
        assert_eq!(distinct.len(), 50);
        let other = points("s", &parameters, Sampling::Random { count: 50, seed: 8 }).unwrap();
        assert_ne!(a, other);
        let error = points("s", &parameters, Sampling::Random { count: 56, seed: 7 }).unwrap_err();
        assert!(
            error
                .to_string()
                .contains("more than the 55 different points"),
            "{error}"
        );
    }

    /// A misspelt field of the sampling is named, not dropped for its default.
    #[test]
    fn a_sampling_with_an_unknown_field_is_refused() {
        let error = ron::from_str::<Sampling>("Random(count: 1, seed: 1, sead: 2)").unwrap_err();
        assert!(error.to_string().contains("sead"), "{error}");
    }

    #[test]
    fn a_range_near_the_largest_floats_has_finite_values() {
        let values = points("s", &[range(-1.7e308, 1.7e308, 3)], Sampling::Grid).unwrap();
        let values: Vec<f64> = values.iter().map(|p| p[0].as_f64().unwrap()).collect();
        assert_eq!(values, [-1.7e308, 0.0, 1.7e308]);
    }

    /// A grid too large to run is refused before a point is built, its size named, even
    /// where the product overflows.
    #[test]
    fn an_oversized_grid_is_refused_before_any_point_is_built() {
        let error = points(
            "s",
            &[range(0.0, 1.0, 1000), range(0.0, 1.0, 1000)],
            Sampling::Grid,
        )
        .unwrap_err();
        assert!(
            error.to_string().contains("1000000 points (1000 x 1000)"),
            "{error}"
        );
        let error = points(
            "s",
            &std::array::from_fn::<_, 3, _>(|_| range(0.0, 1.0, u32::MAX)),
            Sampling::Grid,
        )
        .unwrap_err();
        assert!(error.to_string().contains("too many points"), "{error}");
        let sampling = Sampling::Random {
            count: 1_000_000,
            seed: 1,
        };
        assert!(points("s", &[range(0.0, 1.0, 2)], sampling).is_err());
        assert_eq!(
            points(
                "s",
                &[range(0.0, 1.0, 100), range(0.0, 1.0, 100)],
                Sampling::Grid
            )
            .unwrap()
            .len(),
            10_000
        );
    }
}
