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
    let text = crate::input::read_text(path, crate::input::MAX_LEDS_CSV_BYTES)
        .with_context(|| format!("cannot read {}", path.display()))?;
    // Spreadsheets save CSV with a byte-order mark.
    let mut lines = text
        .strip_prefix('\u{feff}')
        .unwrap_or(&text)
        .lines()
        .enumerate();
    match lines.next() {
        Some((_, "index,screen,x,y,z,value")) => {}
        Some((_, "time_s,index,screen,x,y,z,value")) => bail!(
            "{}: a movie's LED schedule (its times in the first column), not one drive; play it with `hardware run --movie {}`",
            path.display(),
            path.parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."))
                .display()
        ),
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
        let index: usize = fields[0].trim().parse().with_context(|| {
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
        if fields[1].trim().is_empty() {
            bail!(
                "{}:{}: screen: names no surface",
                path.display(),
                number + 1
            );
        }
        for (name, text) in ["x", "y", "z"].iter().zip(&fields[2..5]) {
            if !text.trim().parse::<f64>().is_ok_and(f64::is_finite) {
                bail!(
                    "{}:{}: {name} `{text}` is not a position (metres, a finite number)",
                    path.display(),
                    number + 1
                );
            }
        }
        let value: f64 = fields[5].trim().parse().with_context(|| {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Result<Vec<f64>> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("leds.csv");
        std::fs::write(&path, text).unwrap();
        read_leds_csv(&path)
    }

    #[test]
    fn a_spreadsheets_csv_with_a_byte_order_mark_and_crlf_is_read() {
        let values = read(
            "\u{feff}index,screen,x,y,z,value\r\n0,corner/left,0.1,0.2,-0.01,0.25\r\n1,corner/left,0.3,0.2,-0.01,1\r\n",
        )
        .unwrap();
        assert_eq!(values, [0.25, 1.0]);
    }

    #[test]
    fn a_movies_schedule_is_pointed_to_hardware_run() {
        let error = read("time_s,index,screen,x,y,z,value\n0,0,corner/left,0,0,0,1\n")
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("a movie's LED schedule") && error.contains("hardware run --movie"),
            "{error}"
        );
    }

    #[test]
    fn a_row_without_a_screen_or_position_is_refused_naming_line_and_column() {
        let error = read("index,screen,x,y,z,value\n0,corner/left,0,0,0,1\n1,,0,0,0,1\n")
            .unwrap_err()
            .to_string();
        assert!(error.contains("leds.csv:3: screen"), "{error}");
        let error = read("index,screen,x,y,z,value\n0,corner/left,0,nan,0,1\n")
            .unwrap_err()
            .to_string();
        assert!(error.contains("leds.csv:2: y `nan`"), "{error}");
    }
}
