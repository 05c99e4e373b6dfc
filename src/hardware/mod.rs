//! Driving the real installation: the UV LED array over a serial link (the protocol in
//! [`protocol`], the resending, reconnecting host end in [`link`]), reading `leds.csv`, and
//! the [`HardwarePlugin`] that sends every new solution from the app, and [`movie`], which
//! plays a movie's LED schedule in step with its frames.

pub mod link;
pub mod movie;
pub mod plugin;
pub mod projector_output;
pub mod protocol;

pub use plugin::HardwarePlugin;

use anyhow::{Context, Result, bail};
use std::path::Path;

/// Reads the drive values of `leds.csv` (`index,screen,x,y,z,value`), in index order.
pub fn read_leds_csv(path: &Path) -> Result<Vec<f64>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, "index,screen,x,y,z,value")) => {}
        Some((_, header)) => bail!(
            "{}:1: expected the header `index,screen,x,y,z,value`, found `{header}`",
            path.display()
        ),
        None => bail!("{}: the file is empty", path.display()),
    }
    let mut values = Vec::new();
    for (number, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != 6 {
            bail!(
                "{}:{}: expected 6 fields, found {}",
                path.display(),
                number + 1,
                fields.len()
            );
        }
        let index: usize = fields[0].parse().with_context(|| {
            format!(
                "{}:{}: index `{}` is not a number",
                path.display(),
                number + 1,
                fields[0]
            )
        })?;
        if index != values.len() {
            bail!(
                "{}:{}: expected LED index {}, found {index}",
                path.display(),
                number + 1,
                values.len()
            );
        }
        let value: f64 = fields[5].parse().with_context(|| {
            format!(
                "{}:{}: value `{}` is not a number",
                path.display(),
                number + 1,
                fields[5]
            )
        })?;
        if values.len() == protocol::MAX_LEDS {
            bail!(
                "{}:{}: too many LEDs: a frame carries at most {} (the protocol's count is 16 bits)",
                path.display(),
                number + 1,
                protocol::MAX_LEDS
            );
        }
        if !(0.0..=1.0).contains(&value) {
            bail!(
                "{}:{}: value {value} is outside [0, 1]",
                path.display(),
                number + 1
            );
        }
        values.push(value);
    }
    if values.is_empty() {
        bail!("{}: lists no LED", path.display());
    }
    Ok(values)
}

/// Duty values of drive values.
pub fn duties(values: &[f64]) -> Vec<u16> {
    values.iter().map(|&v| protocol::duty(v)).collect()
}
