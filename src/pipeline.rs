//! The computations a scene needs before any target is shown, in pipeline order: patches
//! (built with the scene) -> form factors -> projector gains -> LED influence. The
//! simulation plugin runs them as tasks; `reproduce` and `bench` call them directly.

use anyhow::Result;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::model::RgbField;
use crate::model::devices::{Blend, LedWeights};
use crate::model::progress::Progress;
use crate::model::transport::radiosity::{self, SolveReport};
use crate::model::transport::{LightTransport, Operator};
use crate::scene::Installation;

/// How light moves in a scene: the form factors between patches, each projector's gains,
/// and the LED influence. Everything a method needs that does not depend on the target.
#[derive(Debug)]
pub struct SceneTransport {
    /// The validated scene.
    pub installation: Installation,
    /// Form factors, dense or compressed (shared: the ECS keeps them across changes that
    /// leave geometry alone).
    pub form_factors: Arc<Operator>,
    /// The projectors: `G_px` per projector, and how a patch's light is split among them.
    pub blend: Blend,
    /// `w_kx`.
    pub led_weights: LedWeights,
    /// How long the form factors took.
    pub form_factor_time: Duration,
}

impl SceneTransport {
    /// Runs the pipeline up to the LED influence.
    pub fn new(installation: Installation, progress: &Progress) -> Result<Self> {
        let start = Instant::now();
        let form_factors = Arc::new(installation.form_factors(progress)?);
        let mut transport = Self::reusing(installation, form_factors, None);
        transport.form_factor_time = start.elapsed();
        Ok(transport)
    }

    /// Completes the pipeline with form factors computed before (for the same geometry),
    /// reusing `previous`'s LED influence when the screens and LED arrays are unchanged.
    pub fn reusing(
        installation: Installation,
        form_factors: Arc<Operator>,
        previous: Option<&SceneTransport>,
    ) -> Self {
        let led_weights = match previous {
            Some(p)
                if p.installation.screens == installation.screens
                    && p.installation.led_arrays == installation.led_arrays =>
            {
                p.led_weights.clone()
            }
            _ => installation.led_influence(),
        };
        let blend = Blend::new(
            &installation.projectors,
            installation.gains.clone(),
            &installation.patches,
        )
        .with_mode(
            installation.blend,
            &installation.projectors,
            &installation.patches,
        );
        Self {
            installation,
            form_factors,
            blend,
            led_weights,
            form_factor_time: previous.map_or(Duration::ZERO, |p| p.form_factor_time),
        }
    }

    /// Sum of all projectors' gains per patch.
    pub fn total_gain(&self) -> Vec<f64> {
        self.blend.total_gain()
    }

    /// `G_px` per projector, in scene order.
    pub fn gains(&self) -> &[Vec<f64>] {
        self.blend.gains()
    }

    /// Reflectance `r_max` on every patch.
    pub fn uncoated_reflectance(&self) -> RgbField {
        RgbField::filled(
            self.installation.patches.len(),
            self.installation.material.r_max,
        )
    }

    /// The screen lit white by every projector with no UV: emission and radiosity.
    pub fn white_field(&self) -> Result<(RgbField, RgbField, SolveReport)> {
        let reflectance = self.uncoated_reflectance();
        let emission = RgbField::from_fn(self.blend.n(), |c, x| {
            reflectance[c][x] * self.blend.irradiance(x, 1.0)
        });
        let (radiosity, report) = radiosity::forward(
            self.form_factors.as_ref(),
            &reflectance,
            &emission,
            None,
            &self.installation.solver,
        )?;
        Ok((emission, radiosity, report))
    }
}

/// A human-readable summary of a scene's light transport and its white field: how much light the
/// screen throws back onto itself.
pub fn summary(transport: &SceneTransport) -> Result<String> {
    let inst = &transport.installation;
    let n = inst.patches.len();
    let row_sums = transport.form_factors.row_sums();
    let (lo, hi) = row_sums
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &s| (a.min(s), b.max(s)));
    let lit = transport.total_gain().iter().filter(|&&g| g > 0.0).count();
    let start = Instant::now();
    let (emission, radiosity, report) = transport.white_field()?;
    let solve_time = start.elapsed();
    let lift: Vec<f64> = (0..n)
        .filter(|&x| emission[1][x] > 0.0)
        .map(|x| radiosity[1][x] / emission[1][x] - 1.0)
        .collect();
    let mean_lift = lift.iter().sum::<f64>() / lift.len().max(1) as f64;
    let max_lift = lift.iter().cloned().fold(0.0, f64::max);
    let mut text = String::new();
    use std::fmt::Write;
    writeln!(text, "scene        {} ({})", inst.name, inst.origin)?;
    for s in &inst.patches.surfaces {
        writeln!(
            text,
            "surface      {:<16} {} x {} patches",
            s.name, s.columns, s.rows
        )?;
    }
    writeln!(
        text,
        "patches      {n}, {:.4} m^2",
        inst.patches.total_area()
    )?;
    writeln!(
        text,
        "form factors {:.0} ms, {:.1} MiB stored, row sums {lo:.4} .. {hi:.4}",
        transport.form_factor_time.as_secs_f64() * 1e3,
        transport.form_factors.stored_bytes() as f64 / f64::from(1u32 << 20)
    )?;
    writeln!(
        text,
        "projectors   {} lighting {lit} of {n} patches",
        inst.projectors.len()
    )?;
    if inst.projectors.len() > 1 {
        let reaching: Vec<usize> = (0..n).map(|x| transport.blend.reaching(x)).collect();
        for (p, projector) in inst.projectors.iter().enumerate() {
            let gains = &transport.gains()[p];
            let reached = (0..n).filter(|&x| gains[x] > 0.0).count();
            let shared = (0..n)
                .filter(|&x| gains[x] > 0.0 && reaching[x] > 1)
                .count();
            writeln!(
                text,
                "  {:<16} {reached} patches, {shared} of them blended with another projector",
                projector.name
            )?;
        }
    }
    writeln!(
        text,
        "UV LEDs      {} in {} arrays",
        inst.led_count(),
        inst.led_arrays.len()
    )?;
    writeln!(
        text,
        "white field  inter-reflection adds {:.1} % to the directly reflected light on average, up to {:.1} % ({} solve: {} iterations, residual {:.1e}, {:.1} ms)",
        100.0 * mean_lift,
        100.0 * max_lift,
        report.method,
        report.iterations[1],
        report.relative_residual[1],
        solve_time.as_secs_f64() * 1e3
    )?;
    Ok(text)
}
