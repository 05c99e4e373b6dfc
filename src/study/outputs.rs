//! The files of a study: `study.csv` (one row per point x target x method), `study.json`
//! (the [`Record`], exact numbers), `mse_<parameter>.png` (MSE against each parameter per
//! method), `heatmap.png` (the objective's MSE over the first two parameters) and
//! `best.ron` (the best point's scene).

use anyhow::{Result, anyhow};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use super::Record;
use super::spec::format_value;
use crate::output::OutputDir;

/// The record's file.
pub const STUDY_JSON: &str = "study.json";
/// The rows' file.
pub const STUDY_CSV: &str = "study.csv";
/// The best scene.
pub const BEST_RON: &str = "best.ron";
/// The two-parameter map.
pub const HEATMAP: &str = "heatmap.png";

/// The plot of parameter `name`: `mse_<name as letters, digits and _>.png`, numbered when
/// two names read the same.
pub fn plot_names(names: &[String]) -> Vec<String> {
    let mut taken = std::collections::HashSet::new();
    names
        .iter()
        .map(|name| {
            let slug: String = name
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() {
                        c.to_ascii_lowercase()
                    } else {
                        '_'
                    }
                })
                .collect::<String>()
                .split('_')
                .filter(|s| !s.is_empty())
                .collect::<Vec<_>>()
                .join("_");
            // A file name has room for a few hundred bytes; a parameter's name may not.
            let slug: String = slug.chars().take(64).collect();
            let slug = if slug.is_empty() {
                "parameter".to_string()
            } else {
                slug
            };
            let mut candidate = format!("mse_{slug}.png");
            let mut n = 2;
            while !taken.insert(candidate.clone()) {
                candidate = format!("mse_{slug}_{n}.png");
                n += 1;
            }
            candidate
        })
        .collect()
}

/// The parameters that take more than one value over the study's points (the others are
/// settings, not plotted).
fn varying(record: &Record) -> Vec<usize> {
    (0..record.parameters.len())
        .filter(|&p| {
            record
                .points
                .iter()
                .any(|q| q.values[p] != record.points[0].values[p])
        })
        .collect()
}

/// Every file `record`'s study writes, `study.json` last (it marks a complete run).
pub fn planned_files(record: &Record) -> Vec<String> {
    let mut files = vec![STUDY_CSV.to_string(), BEST_RON.to_string()];
    let varying = varying(record);
    let names: Vec<String> = varying
        .iter()
        .map(|&p| record.parameters[p].name.clone())
        .collect();
    files.extend(plot_names(&names));
    if varying.len() >= 2 {
        files.push(HEATMAP.to_string());
    }
    files.push(STUDY_JSON.to_string());
    files
}

/// Writes every file of `record` into `dir` (staged; the caller commits).
pub fn write(dir: &OutputDir, record: &Record) -> Result<()> {
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, crate::reproduce::FONT);
    dir.write(STUDY_CSV, |path| write_csv(path, record))?;
    dir.write(BEST_RON, |path| match &record.best {
        Some(best) => Ok(crate::scene::save(&record.scene_of(best.point)?, path)?),
        None => Ok(crate::scene::save(&record.scene, path)?),
    })?;
    let varying = varying(record);
    let names: Vec<String> = varying
        .iter()
        .map(|&p| record.parameters[p].name.clone())
        .collect();
    for (&p, file) in varying.iter().zip(plot_names(&names)) {
        dir.write(&file, |path| plot_parameter(path, record, p))?;
    }
    if let [x, y, ..] = varying[..] {
        dir.write(HEATMAP, |path| heatmap(path, record, x, y))?;
    }
    dir.write(STUDY_JSON, |path| {
        Ok(std::fs::write(path, serde_json::to_string_pretty(record)?)?)
    })
}

/// The columns of `study.csv` that are not parameters: the point's index first, the rest
/// after the parameters. A parameter may not take one of these names.
pub const FIXED_COLUMNS: [&str; 9] = [
    "point",
    "target",
    "method",
    "mse",
    "ssim",
    "image_mse",
    "image_ssim",
    "delivered_mse",
    "time_s",
];

/// The CSV: `point`, one column per parameter, `target`, `method`, then the figures.
fn write_csv(path: &Path, record: &Record) -> Result<()> {
    let mut writer = csv::Writer::from_path(path)?;
    let mut header = vec![FIXED_COLUMNS[0].to_string()];
    header.extend(record.parameters.iter().map(|p| p.name.clone()));
    header.extend(FIXED_COLUMNS[1..].iter().map(|c| c.to_string()));
    writer.write_record(&header)?;
    for row in &record.rows {
        let mut cells = vec![row.point.to_string()];
        cells.extend(record.points[row.point].values.iter().map(format_value));
        cells.push(row.target.clone());
        cells.push(row.method.clone());
        // `{:?}` prints the shortest text that reads back as the same f64.
        cells.extend(
            [
                row.mse,
                row.ssim,
                row.image_mse,
                row.image_ssim,
                row.delivered_mse,
                row.time_s,
            ]
            .map(|v| format!("{v:?}")),
        );
        writer.write_record(&cells)?;
    }
    writer.flush()?;
    Ok(())
}

/// The mean over targets of `method`'s MSE at every computed point.
fn mean_mse(record: &Record, method: &str) -> BTreeMap<usize, f64> {
    let mut sums: BTreeMap<usize, (f64, usize)> = BTreeMap::new();
    for row in record.rows.iter().filter(|r| r.method == method) {
        let entry = sums.entry(row.point).or_default();
        entry.0 += row.mse;
        entry.1 += 1;
    }
    sums.into_iter()
        .map(|(p, (s, n))| (p, s / n as f64))
        .collect()
}

/// Where a parameter's values go on an axis: the number itself when every value is a
/// number, otherwise the value's rank among the distinct values (labelled).
struct Axis {
    numeric: bool,
    labels: Vec<String>,
    /// Each label's rank.
    ranks: HashMap<String, usize>,
}

impl Axis {
    fn of(record: &Record, parameter: usize) -> Self {
        let mut labels: Vec<String> = Vec::new();
        let mut ranks = HashMap::new();
        let mut numeric = true;
        for point in &record.points {
            let value = &point.values[parameter];
            numeric &= value.is_number();
            let label = format_value(value);
            if !ranks.contains_key(&label) {
                ranks.insert(label.clone(), labels.len());
                labels.push(label);
            }
        }
        Self {
            numeric,
            labels,
            ranks,
        }
    }

    /// The rank of `value` among the distinct values.
    fn rank(&self, value: &Value) -> usize {
        self.ranks.get(&format_value(value)).copied().unwrap_or(0)
    }

    fn position(&self, value: &Value) -> f64 {
        if self.numeric {
            value.as_f64().unwrap_or(0.0)
        } else {
            self.rank(value) as f64
        }
    }

    fn range(&self, record: &Record, parameter: usize) -> (f64, f64) {
        // Values near the largest floats would make the axis' width overflow.
        let positions = record
            .points
            .iter()
            .map(|p| self.position(&p.values[parameter]).clamp(-1e300, 1e300));
        let (lo, hi) = positions.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        });
        let pad = ((hi - lo) * 0.05).max(if self.numeric {
            lo.abs() * 0.05 + 1e-9
        } else {
            0.5
        });
        (lo - pad, hi + pad)
    }

    fn label(&self, x: f64) -> String {
        if self.numeric {
            format!("{x:.3}")
                .trim_end_matches('0')
                .trim_end_matches('.')
                .to_string()
        } else {
            category(&self.labels, x)
        }
    }
}

const COLOURS: [RGBColor; 5] = [
    RGBColor(60, 60, 60),
    RGBColor(40, 90, 200),
    RGBColor(230, 130, 20),
    RGBColor(200, 40, 40),
    RGBColor(40, 150, 60),
];

/// MSE against parameter `parameter`, one line per method: at each of its values, the
/// mean over the targets and over the other parameters' points; every point faint behind.
fn plot_parameter(path: &Path, record: &Record, parameter: usize) -> Result<()> {
    let axis = Axis::of(record, parameter);
    let (x0, x1) = axis.range(record, parameter);
    let per_method: Vec<(String, BTreeMap<usize, f64>)> = record
        .methods
        .iter()
        .map(|m| (m.clone(), mean_mse(record, m)))
        .collect();
    let peak = finite_peak(
        per_method.iter().flat_map(|(_, m)| m.values().copied()),
        1e-9,
    );
    let root = BitMapBackend::new(path, (900, 520)).into_drawing_area();
    let caption = format!(
        "{}: MSE against {}",
        record.name, record.parameters[parameter].name
    );
    let mut chart = mse_chart(&root, &caption, x0..x1, peak)?;
    let labels = |x: &f64| axis.label(*x);
    chart
        .configure_mesh()
        .x_desc(record.parameters[parameter].name.as_str())
        .y_desc("mean MSE over the targets (0-255 scale)")
        .x_label_formatter(&labels)
        .x_labels(if axis.numeric {
            10
        } else {
            axis.labels.len() * 2 + 1
        })
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (m, (method, means)) in per_method.iter().enumerate() {
        let colour = COLOURS[m % COLOURS.len()];
        let mut by_value: BTreeMap<u64, (f64, f64, usize)> = BTreeMap::new();
        let scatter: Vec<(f64, f64)> = drawable(
            &means
                .iter()
                .map(|(&p, &mse)| (axis.position(&record.points[p].values[parameter]), mse))
                .collect::<Vec<_>>(),
        );
        for &(x, mse) in &scatter {
            let entry = by_value.entry(x.to_bits()).or_insert((x, 0.0, 0));
            entry.1 += mse;
            entry.2 += 1;
        }
        let mut line: Vec<(f64, f64)> = by_value
            .values()
            .map(|&(x, s, n)| (x, s / n as f64))
            .collect();
        line.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart
            .draw_series(
                scatter
                    .iter()
                    .map(|&p| Circle::new(p, 3, colour.mix(0.25).filled())),
            )
            .map_err(|e| anyhow!("{e}"))?;
        marked_line(&mut chart, method, colour, &line)?;
    }
    legend(&mut chart)?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// The objective method's mean MSE over the first two varying parameters `x` and `y`: a cell per pair of
/// values (averaged over any other parameters), coloured on viridis, its value written in.
fn heatmap(path: &Path, record: &Record, x: usize, y: usize) -> Result<()> {
    let (ax, ay) = (Axis::of(record, x), Axis::of(record, y));
    let means = mean_mse(record, &record.objective);
    let mut cells: BTreeMap<(usize, usize), (f64, usize)> = BTreeMap::new();
    for (&p, &mse) in &means {
        let values = &record.points[p].values;
        let entry = cells
            .entry((ax.rank(&values[x]), ay.rank(&values[y])))
            .or_default();
        entry.0 += mse;
        entry.1 += 1;
    }
    let cells: Vec<((usize, usize), f64)> = cells
        .into_iter()
        .map(|(k, (s, n))| (k, s / n as f64))
        .collect();
    let (lo, hi) = cells
        .iter()
        .filter(|(_, v)| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, v)| {
            (lo.min(*v), hi.max(*v))
        });
    let (nx, ny) = (ax.labels.len(), ay.labels.len());
    let root = BitMapBackend::new(path, (900, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "{}: mean {} MSE ({:.2} to {:.2})",
                record.name, record.objective, lo, hi
            ),
            ("sans-serif", 22),
        )
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(110)
        .build_cartesian_2d(-0.5..nx as f64 - 0.5, -0.5..ny as f64 - 0.5)
        .map_err(|e| anyhow!("{e}"))?;
    let xl = |x: &f64| category(&ax.labels, *x);
    let yl = |y: &f64| category(&ay.labels, *y);
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(record.parameters[x].name.as_str())
        .y_desc(record.parameters[y].name.as_str())
        .x_labels(nx * 2 + 1)
        .y_labels(ny * 2 + 1)
        .x_label_formatter(&xl)
        .y_label_formatter(&yl)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    let shade = |v: f64| {
        let t = if hi > lo {
            ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
        } else {
            0.5
        };
        let c = crate::simulate::pseudo_colour(&[[255.0 * t; 3]])[0];
        RGBColor(c[0] as u8, c[1] as u8, c[2] as u8)
    };
    chart
        .draw_series(cells.iter().map(|&((x, y), v)| {
            let (x, y) = (x as f64, y as f64);
            Rectangle::new([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)], shade(v).filled())
        }))
        .map_err(|e| anyhow!("{e}"))?;
    if nx * ny <= 400 {
        chart
            .draw_series(cells.iter().map(|&((x, y), v)| {
                Text::new(
                    format!("{v:.2}"),
                    (x as f64 - 0.25, y as f64 + 0.1),
                    ("sans-serif", 13).into_font().color(&WHITE),
                )
            }))
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

fn category(labels: &[String], x: f64) -> String {
    let i = x.round();
    if (x - i).abs() < 1e-6 && i >= 0.0 {
        labels.get(i as usize).cloned().unwrap_or_default()
    } else {
        String::new()
    }
}

/// The charts of a study and of `place-leds`: numbers on both axes.
pub(crate) type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The largest finite value of `values`, at least `floor` and at most 1e300: an MSE that
/// overflowed is left out of a chart's scale (plotters' axis labels never finish on an
/// infinite range), and the headroom drawn above the peak stays finite.
pub(crate) fn finite_peak(values: impl IntoIterator<Item = f64>, floor: f64) -> f64 {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(floor, f64::max)
        .min(1e300)
}

/// The points of `points` a chart can draw (both coordinates finite).
pub(crate) fn drawable(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect()
}

/// `root` cleared to white with an MSE chart on it: `caption`, x over `x`, y from 0 to a
/// little above `peak`.
pub(crate) fn mse_chart<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    caption: &str,
    x: std::ops::Range<f64>,
    peak: f64,
) -> Result<Chart<'a, 'b>> {
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 22))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x, 0.0..peak * 1.08)
        .map_err(|e| anyhow!("{e}"))
}

/// A labelled line through `points` with a marker on each.
pub(crate) fn marked_line<'b>(
    chart: &mut Chart<'_, 'b>,
    label: &str,
    colour: RGBColor,
    points: &[(f64, f64)],
) -> Result<()> {
    chart
        .draw_series(LineSeries::new(drawable(points), colour.stroke_width(2)))
        .map_err(|e| anyhow!("{e}"))?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    chart
        .draw_series(
            drawable(points)
                .into_iter()
                .map(|p| Circle::new(p, 4, colour.filled())),
        )
        .map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// The legend, in the lower left (where MSE curves that fall leave room).
pub(crate) fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> Result<()> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An MSE that overflowed stays out of a chart's scale and its lines (plotters' axis
    /// labels never finished on an infinite range: a study of such points hung).
    #[test]
    fn a_chart_leaves_out_what_is_not_finite() {
        assert_eq!(finite_peak([3.0, f64::INFINITY, f64::NAN, 5.0], 1e-9), 5.0);
        assert_eq!(finite_peak([f64::INFINITY], 1.0), 1.0);
        assert_eq!(finite_peak([f64::MAX], 1.0), 1e300);
        assert_eq!(
            drawable(&[
                (0.0, 1.0),
                (1.0, f64::INFINITY),
                (f64::NAN, 2.0),
                (2.0, 3.0)
            ]),
            [(0.0, 1.0), (2.0, 3.0)]
        );
        let _ =
            plotters::style::register_font("sans-serif", FontStyle::Normal, crate::reproduce::FONT);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("chart.png");
        let points = [(0.0, 1.0), (1.0, f64::INFINITY), (2.0, 3.0)];
        let peak = finite_peak(points.iter().map(|p| p.1), 1e-9);
        {
            let root = BitMapBackend::new(&path, (300, 200)).into_drawing_area();
            let mut chart = mse_chart(&root, "test", 0.0..2.0, peak).unwrap();
            chart.configure_mesh().draw().unwrap();
            marked_line(&mut chart, "line", COLOURS[0], &points).unwrap();
            root.present().unwrap();
        }
        assert!(path.is_file());
    }
}
