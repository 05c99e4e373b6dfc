//! `interreflect export`: the model's arrays as files anyone can check with standard tools:
//! `patches.csv`, `form_factors.npy` (N x N float32, row x holds F_xx'; only when it fits
//! in memory), `led_weights.npy` (K x N float32, w_kx), `row_sums.npy` (N x S float32:
//! column s holds the fraction of each patch's light that lands on surface s, whatever the
//! size), `operator.json` (which operator, its tolerance, bytes and blocks) and, with
//! `--apply VEC.npy`, `applied.npy` (`F @ VEC`, N x C float32), so that a compressed
//! operator can be checked against an independent computation at any size;
//! `projector_gains.npy` (P x N float32: `G_px`, in the units of `simulate`'s
//! `emission.npy`, i.e. times `255 / s`) and `blend_weights.npy` (P x N float32: the
//! default blend's weight of each projector on each patch), projectors in scene order.
//!
//! The writers take the path to write and leave naming it in errors to their caller
//! ([`OutputDir::write`] names the final file).

pub mod mpcdi;

use anyhow::{Context, Result};
use npyz::WriterBuilder;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::model::devices::LedWeights;
use crate::model::geometry::PatchTable;
use crate::model::transport::{FormFactors, LightTransport, Operator};
use crate::output::OutputDir;
use crate::pipeline::SceneTransport;

/// What `export` is asked to write.
#[derive(Clone, Debug)]
pub struct ExportPlan {
    /// Whether the dense `form_factors.npy` is written (it fits in memory).
    pub dense: bool,
    /// The vectors to apply F to, read and checked before any work.
    pub apply: Option<Applied>,
}

/// Vectors read from `--apply`: `columns` values per patch, row-major.
#[derive(Clone, Debug)]
pub struct Applied {
    /// Values per patch.
    pub columns: usize,
    /// N x columns, row-major.
    pub data: Vec<f64>,
}

impl ExportPlan {
    /// Plans an export of `patches` patches with `memory` bytes free: the dense matrix
    /// only when twice its size fits (the operator's copy and the file's buffer); without
    /// `--apply` a matrix that does not fit is refused, with the way out.
    pub fn new(patches: usize, memory: u64, apply: Option<&Path>) -> Result<Self> {
        let dense_bytes = FormFactors::dense_bytes(patches as u64);
        let dense = 2 * dense_bytes <= u128::from(memory);
        let apply = apply.map(|path| read_vectors(path, patches)).transpose()?;
        anyhow::ensure!(
            dense || apply.is_some(),
            "form_factors.npy of {patches} x {patches} would take {:.1} GiB, more than this machine has free ({:.1} GiB); use `export --apply VEC.npy` to write F @ VEC instead",
            dense_bytes as f64 / f64::from(1u32 << 30),
            memory as f64 / f64::from(1u32 << 30)
        );
        Ok(Self { dense, apply })
    }

    /// The files this plan writes.
    pub fn files(&self) -> Vec<&'static str> {
        let mut files = vec![
            "patches.csv",
            "led_weights.npy",
            "row_sums.npy",
            "operator.json",
            "projector_gains.npy",
            "blend_weights.npy",
        ];
        if self.dense {
            files.push("form_factors.npy");
        }
        if self.apply.is_some() {
            files.push("applied.npy");
        }
        files
    }
}

/// Writes the files of `plan` for `transport` into `out`.
pub fn export(
    transport: &SceneTransport,
    plan: &ExportPlan,
    out: OutputDir,
) -> Result<Vec<PathBuf>> {
    let patches = &transport.installation.patches;
    let operator = transport.form_factors.as_ref();
    out.write("patches.csv", |path| write_patches_csv(path, patches))?;
    if plan.dense {
        out.write("form_factors.npy", |path| {
            write_form_factors(path, operator)
        })?;
    }
    let weights = &transport.led_weights;
    out.write("led_weights.npy", |path| write_led_weights(path, weights))?;
    let surfaces = patches.surfaces.len();
    let sums = surface_row_sums(operator, patches);
    out.write("row_sums.npy", |path| {
        write_npy_f32(path, patches.len(), surfaces, &sums)
    })?;
    let white = crate::simulate::white_scale(transport, &transport.total_gain());
    let blend = &transport.blend;
    let per_projector = |rows: &[Vec<f64>], scale: f64| -> Vec<f32> {
        rows.iter()
            .flat_map(|row| row.iter().map(move |&v| (v * scale) as f32))
            .collect()
    };
    let gains = per_projector(blend.gains(), 255.0 / white);
    out.write("projector_gains.npy", |path| {
        write_npy_f32(path, blend.projectors(), patches.len(), &gains)
    })?;
    let weights = per_projector(blend.weights(), 1.0);
    out.write("blend_weights.npy", |path| {
        write_npy_f32(path, blend.projectors(), patches.len(), &weights)
    })?;
    let projectors: Vec<_> = transport
        .installation
        .projectors
        .iter()
        .map(|p| {
            serde_json::json!({
                "name": p.name,
                "gamma": p.gamma,
                "black_level": p.black_level,
                "power": p.power,
                "fov_y_deg": p.fov_y.to_degrees(),
                "throw_ratio": p.throw_ratio(),
                "lens_shift": [p.lens_shift.0, p.lens_shift.1],
                "resolution": [p.resolution.0, p.resolution.1],
            })
        })
        .collect();
    let info = serde_json::json!({
        "operator": operator.info(),
        "patches": patches.len(),
        "surfaces": patches.surfaces.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(),
        "build_ms": transport.form_factor_time.as_secs_f64() * 1e3,
        "white_scale": white,
        "projectors": projectors,
    });
    out.write("operator.json", |path| {
        Ok(std::fs::write(
            path,
            serde_json::to_string_pretty(&info)? + "\n",
        )?)
    })?;
    if let Some(applied) = &plan.apply {
        let product = apply(operator, applied);
        out.write("applied.npy", |path| {
            write_npy_f32(path, patches.len(), applied.columns, &product)
        })?;
    }
    out.commit()
}

/// `F @ 1_s` for every surface s: N x S, row-major.
fn surface_row_sums(operator: &dyn LightTransport, patches: &PatchTable) -> Vec<f32> {
    let columns = patches.surfaces.len();
    let mut data = vec![0.0; patches.len() * columns];
    for (x, &surface) in patches.surface_of.iter().enumerate() {
        data[x * columns + surface as usize] = 1.0;
    }
    apply(operator, &Applied { columns, data })
}

/// `F @ V` for a row-major N x C `V`, three columns per product.
fn apply(operator: &dyn LightTransport, vectors: &Applied) -> Vec<f32> {
    let n = operator.n();
    let columns = vectors.columns;
    let mut out = vec![0.0f32; n * columns];
    for first in (0..columns).step_by(3) {
        let x: [Vec<f64>; 3] = std::array::from_fn(|k| {
            let c = first + k;
            if c < columns {
                (0..n).map(|p| vectors.data[p * columns + c]).collect()
            } else {
                vec![0.0; n]
            }
        });
        let mut y = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        let [y0, y1, y2] = &mut y;
        operator.apply_rgb([&x[0], &x[1], &x[2]], [y0, y1, y2]);
        for (k, channel) in y.iter().enumerate() {
            let c = first + k;
            if c < columns {
                for p in 0..n {
                    out[p * columns + c] = channel[p] as f32;
                }
            }
        }
    }
    out
}

/// Reads `--apply`'s `.npy`: a vector of N or an N x C array, float32 or float64, finite.
fn read_vectors(path: &Path, patches: usize) -> Result<Applied> {
    if let Some(shape) = crate::input::npy_file_shape(path) {
        columns_of(&shape, patches, path)?;
    }
    // The largest it can be: 1024 float64 columns, and a header.
    let limit = (patches as u64 * 1024 * 8).saturating_add(1 << 20);
    let bytes = crate::input::read_bytes(path, limit).with_context(|| {
        format!(
            "cannot read {} (at most 1024 vectors are applied at once: N x C, C <= 1024)",
            path.display()
        )
    })?;
    let npy = crate::input::npy_file(&bytes)
        .with_context(|| format!("{}: not a readable .npy file", path.display()))?;
    let columns = columns_of(npy.shape(), patches, path)?;
    let fortran = npy.order() == npyz::Order::Fortran;
    let data: Vec<f64> = match npy.dtype() {
        npyz::DType::Plain(t) if t.type_char() == npyz::TypeChar::Float && t.size_field() == 4 => {
            npy.into_vec::<f32>()
                .with_context(|| format!("{}: unreadable float32 data", path.display()))?
                .into_iter()
                .map(f64::from)
                .collect()
        }
        npyz::DType::Plain(t) if t.type_char() == npyz::TypeChar::Float && t.size_field() == 8 => {
            npy.into_vec::<f64>()
                .with_context(|| format!("{}: unreadable float64 data", path.display()))?
        }
        other => anyhow::bail!(
            "{}: expected float32 or float64 values, found {}",
            path.display(),
            other.descr()
        ),
    };
    // NumPy's column-major arrays (`fortran_order`) list column after column.
    let data = if fortran && columns > 1 {
        (0..data.len())
            .map(|i| data[(i % columns) * patches + i / columns])
            .collect()
    } else {
        data
    };
    if let Some(bad) = data.iter().position(|v| !v.is_finite()) {
        anyhow::bail!(
            "{}: row {}, column {} is not a finite number",
            path.display(),
            bad / columns,
            bad % columns
        );
    }
    // F's rows sum to at most 1, so `|F v| <= max |v|`: within float32's range, every
    // value of `applied.npy` (float32) is too.
    if let Some(bad) = data.iter().position(|v| v.abs() > f64::from(f32::MAX)) {
        anyhow::bail!(
            "{}: row {}, column {}: {:e} is beyond float32's range (applied.npy is float32); scale the vectors down",
            path.display(),
            bad / columns,
            bad % columns,
            data[bad]
        );
    }
    Ok(Applied { columns, data })
}

/// The number of vectors in an `--apply` array of `shape`: N values, or N x C with
/// 0 < C <= 1024.
fn columns_of(shape: &[u64], patches: usize, path: &Path) -> Result<usize> {
    let columns = match shape[..] {
        [rows] if rows as usize == patches => 1,
        [rows, columns] if rows as usize == patches && columns > 0 => columns,
        _ => anyhow::bail!(
            "{}: expected {patches} values or a {patches} x C array (one row per patch), found shape {shape:?}",
            path.display()
        ),
    };
    anyhow::ensure!(
        columns <= 1024,
        "{}: {columns} columns; at most 1024 vectors are applied at once",
        path.display()
    );
    Ok(columns as usize)
}

/// Writes `patches.csv`: `index,screen,i,j,cx,cy,cz,nx,ny,nz,area`.
pub fn write_patches_csv(path: &Path, patches: &PatchTable) -> Result<()> {
    let mut out = BufWriter::new(std::fs::File::create(path)?);
    writeln!(out, "index,screen,i,j,cx,cy,cz,nx,ny,nz,area")?;
    for x in 0..patches.len() {
        let (c, n) = (patches.centres[x], patches.normals[x]);
        let (i, j) = patches.grid[x];
        writeln!(
            out,
            "{x},{},{i},{j},{},{},{},{},{},{},{}",
            patches.surface(x).name,
            c.x,
            c.y,
            c.z,
            n.x,
            n.y,
            n.z,
            patches.areas[x]
        )?;
    }
    out.flush()?;
    Ok(())
}

/// Writes a row-major `rows x columns` float32 array as `.npy`.
pub fn write_npy_f32(path: &Path, rows: usize, columns: usize, data: &[f32]) -> Result<()> {
    write_npy_f32_shaped(path, &[rows, columns], data)
}

/// Writes a row-major float32 array of any `shape` as `.npy`.
pub fn write_npy_f32_shaped(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    anyhow::ensure!(
        data.len() == shape.iter().product::<usize>(),
        "array is not of shape {shape:?}"
    );
    write_npy_f32_rows(path, shape, std::iter::once(data))
}

/// Writes the LED weights `w_kx` dense, K x N float32 (`led_weights.npy`), one LED's row
/// at a time: the dense matrix is never held in memory.
pub fn write_led_weights(path: &Path, weights: &LedWeights) -> Result<()> {
    write_npy_f32_rows(
        path,
        &[weights.leds(), weights.patches()],
        (0..weights.leds()).map(|k| weights.dense_row(k)),
    )
}

/// Writes `.npy` data of `shape` given in pieces, in order (the caller sees that they add
/// up to the shape).
fn write_npy_f32_rows<R: AsRef<[f32]>>(
    path: &Path,
    shape: &[usize],
    pieces: impl IntoIterator<Item = R>,
) -> Result<()> {
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&shape)
        .writer(BufWriter::new(std::fs::File::create(path)?))
        .begin_nd()?;
    for piece in pieces {
        writer.extend(piece.as_ref().iter().copied())?;
    }
    writer.finish()?;
    Ok(())
}

/// Reads a 2-D float32 `.npy` array: `(rows, columns, data)`.
pub fn read_npy_f32(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let bytes = crate::input::read_bytes(path, u64::MAX)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let npy = crate::input::npy_file(&bytes)
        .with_context(|| format!("{}: not a readable .npy file", path.display()))?;
    let shape = npy.shape().to_vec();
    anyhow::ensure!(
        shape.len() == 2,
        "{}: expected a 2-D array, found shape {shape:?}",
        path.display()
    );
    anyhow::ensure!(
        npy.order() == npyz::Order::C,
        "{}: the array is in Fortran (column-major) order; save it in C order (numpy.ascontiguousarray)",
        path.display()
    );
    let data: Vec<f32> = npy
        .into_vec()
        .with_context(|| format!("{}: expected float32 data", path.display()))?;
    Ok((shape[0] as usize, shape[1] as usize, data))
}

/// Writes `form_factors.npy`.
pub fn write_form_factors(path: &Path, form_factors: &Operator) -> Result<()> {
    let n = form_factors.n();
    write_npy_f32(path, n, n, &form_factors.to_dense())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(path: &Path, values: &[f64]) {
        let mut writer = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[values.len() as u64])
            .writer(std::io::BufWriter::new(
                std::fs::File::create(path).unwrap(),
            ))
            .begin_nd()
            .unwrap();
        writer.extend(values.iter().copied()).unwrap();
        writer.finish().unwrap();
    }

    #[test]
    fn vectors_that_float32_cannot_carry_are_refused_with_their_row() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.npy");
        npy(&path, &[1.0, -3.0e38, 2.0]);
        assert_eq!(read_vectors(&path, 3).unwrap().data, [1.0, -3.0e38, 2.0]);
        npy(&path, &[1.0, 2.0, 1e308]);
        let message = format!("{:#}", read_vectors(&path, 3).unwrap_err());
        assert!(
            message.contains("row 2, column 0") && message.contains("float32's range"),
            "{message}"
        );
        npy(&path, &[1.0, f64::NAN, 2.0]);
        let message = format!("{:#}", read_vectors(&path, 3).unwrap_err());
        assert!(
            message.contains("row 1, column 0 is not a finite"),
            "{message}"
        );
    }

    #[test]
    fn too_many_vectors_are_refused_by_their_count_not_their_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.npy");
        // 2000 float64 columns of 200 patches: 3.2 MB, more than 1024 columns and a
        // header can be, so the size alone would refuse it; the header says why.
        let patches = 200;
        let mut writer = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[patches as u64, 2000])
            .writer(std::io::BufWriter::new(
                std::fs::File::create(&path).unwrap(),
            ))
            .begin_nd()
            .unwrap();
        writer
            .extend(std::iter::repeat_n(0.5f64, patches * 2000))
            .unwrap();
        writer.finish().unwrap();
        let message = format!("{:#}", read_vectors(&path, patches).unwrap_err());
        assert!(message.contains("2000 columns; at most 1024"), "{message}");
    }
}
