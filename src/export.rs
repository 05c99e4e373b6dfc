//! `interreflect export`: the model's arrays as files anyone can check with standard tools:
//! `patches.csv`, `form_factors.npy` (N x N float32, row x holds F_xx'),
//! `led_weights.npy` (K x N float32, w_kx).
//!
//! The writers take the path to write and leave naming it in errors to their caller
//! ([`OutputDir::write`] names the final file).

use anyhow::{Context, Result};
use npyz::WriterBuilder;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::model::geometry::PatchTable;
use crate::model::transport::{FormFactors, LightTransport};
use crate::output::OutputDir;
use crate::pipeline::SceneTransport;

/// The files `export` writes.
pub const FILES: [&str; 3] = ["patches.csv", "form_factors.npy", "led_weights.npy"];

/// Writes [`FILES`] of `transport` into `out`.
pub fn export(transport: &SceneTransport, out: OutputDir) -> Result<Vec<PathBuf>> {
    let patches = &transport.installation.patches;
    out.write("patches.csv", |path| write_patches_csv(path, patches))?;
    out.write("form_factors.npy", |path| {
        write_form_factors(path, &transport.form_factors)
    })?;
    let weights = &transport.led_weights;
    out.write("led_weights.npy", |path| {
        write_npy_f32(path, weights.leds(), weights.patches(), weights.as_slice())
    })?;
    out.commit()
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
    anyhow::ensure!(
        data.len() == rows * columns,
        "array is not {rows} x {columns}"
    );
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[rows as u64, columns as u64])
        .writer(BufWriter::new(std::fs::File::create(path)?))
        .begin_nd()?;
    writer.extend(data.iter().copied())?;
    writer.finish()?;
    Ok(())
}

/// Reads a 2-D float32 `.npy` array: `(rows, columns, data)`.
pub fn read_npy_f32(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let npy = npyz::NpyFile::new(&bytes[..])
        .with_context(|| format!("{}: not a .npy file", path.display()))?;
    let shape = npy.shape().to_vec();
    anyhow::ensure!(
        shape.len() == 2,
        "{}: expected a 2-D array, found shape {shape:?}",
        path.display()
    );
    let data: Vec<f32> = npy
        .into_vec()
        .with_context(|| format!("{}: expected float32 data", path.display()))?;
    Ok((shape[0] as usize, shape[1] as usize, data))
}

/// Writes `form_factors.npy`.
pub fn write_form_factors(path: &Path, form_factors: &FormFactors) -> Result<()> {
    let n = form_factors.n();
    write_npy_f32(path, n, n, &form_factors.to_dense())
}
