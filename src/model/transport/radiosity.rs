//! Radiosity (paper Eq. 5–8): `B = E + diag(r) F B`, i.e. `K B = E` with
//! `K = I - diag(r) F`.
//!
//! * Forward: given emission `E` and reflectance `r`, solve for `B`. With reciprocal form
//!   factors (`A_x F_xy` symmetric) `diag(r) F` is similar to the symmetric matrix
//!   `T S T` with `S = diag(A) F` and `T = sqrt(diag(r / A))`, and `I - T S T` is positive
//!   definite whenever every reflectance is below 1. Conjugate gradients on that system
//!   need one pass over F per iteration for all three channels (Bi-CGSTAB, the paper's
//!   choice, needs two); its true residual is `T` times the symmetrised one, so the stopping
//!   test is on the residual the caller asked about. A matrix without areas is solved with
//!   Bi-CGSTAB.
//! * Reverse: given the wanted radiosity `B~`, `E = K B~` (one product).

use serde::Serialize;

use super::operator::LightTransport;
use crate::field::RgbField;

/// Stopping rule of the forward solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverOptions {
    /// Relative residual `|E - K B| / |E|` to reach, per channel.
    pub tolerance: f64,
    /// Iterations allowed before giving up.
    pub max_iterations: usize,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-6,
            max_iterations: 1000,
        }
    }
}

/// What a forward solve did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SolveReport {
    /// `"conjugate-gradient"` (symmetrised) or `"bicgstab"`.
    pub method: &'static str,
    /// Iterations (passes over F) per channel.
    pub iterations: [usize; 3],
    /// Final relative residual `|E - K B| / |E|` per channel, recomputed from scratch.
    pub relative_residual: [f64; 3],
    /// The tolerance asked for.
    pub tolerance: f64,
    /// Whether every channel reached the tolerance.
    pub converged: bool,
}

impl SolveReport {
    /// A solver's report before the residual is recomputed from scratch by the caller.
    fn pending(method: &'static str, iterations: [usize; 3], tolerance: f64) -> Self {
        Self {
            method,
            iterations,
            relative_residual: [f64::NAN; 3],
            tolerance,
            converged: false,
        }
    }
}

/// Why a forward solve failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// A vector does not have one entry per patch.
    #[error("{what} has {len} entries but there are {patches} patches")]
    Dimension {
        /// Which input.
        what: &'static str,
        /// Its length.
        len: usize,
        /// Number of patches.
        patches: usize,
    },
    /// A reflectance outside (0, 1) makes the system singular or meaningless.
    #[error("reflectance {value} of patch {patch} (channel {channel}) is outside (0, 1)")]
    Reflectance {
        /// Patch index.
        patch: usize,
        /// 0 = R, 1 = G, 2 = B.
        channel: usize,
        /// The offending value.
        value: f64,
    },
    /// The tolerance was not reached; the best iterate is kept in `radiosity`.
    #[error(
        "forward solve did not converge: relative residual {:.3e} (channel {channel}) after {} iterations, tolerance {:.1e}; the scene's `solver.max_iterations` or `solver.tolerance` sets these",
        report.relative_residual[*channel], report.iterations[*channel], report.tolerance
    )]
    NotConverged {
        /// First channel that missed the tolerance.
        channel: usize,
        /// The state reached.
        report: SolveReport,
        /// The last iterate, for callers that want to look at it anyway.
        radiosity: Box<RgbField>,
    },
    /// The iteration broke down (a zero or negative curvature, or a non-finite value):
    /// the matrix is not what the method needs.
    #[error("{method} broke down at iteration {iteration} (channel {channel}): {reason}")]
    Breakdown {
        /// The method that broke down.
        method: &'static str,
        /// Iteration at which it happened.
        iteration: usize,
        /// 0 = R, 1 = G, 2 = B.
        channel: usize,
        /// What went wrong.
        reason: &'static str,
    },
}

fn check_inputs(
    ff: &dyn LightTransport,
    reflectance: &RgbField,
    emission: &RgbField,
) -> Result<(), SolveError> {
    let n = ff.n();
    for (what, field) in [("reflectance", reflectance), ("emission", emission)] {
        if field.len() != n {
            return Err(SolveError::Dimension {
                what,
                len: field.len(),
                patches: n,
            });
        }
    }
    for (channel, values) in reflectance.channels().into_iter().enumerate() {
        if let Some((patch, &value)) = values
            .iter()
            .enumerate()
            .find(|(_, r)| !(**r > 0.0 && **r < 1.0))
        {
            return Err(SolveError::Reflectance {
                patch,
                channel,
                value,
            });
        }
    }
    Ok(())
}

/// `K b = b - r (F b)` for three channels: the reverse step, and the residual check.
pub fn apply_k(ff: &dyn LightTransport, reflectance: &RgbField, b: &RgbField) -> RgbField {
    let n = ff.n();
    let mut fb = ff.product(b);
    for c in 0..3 {
        for x in 0..n {
            fb[c][x] = b[c][x] - reflectance[c][x] * fb[c][x];
        }
    }
    fb
}

/// Reverse radiosity (paper Eq. 6): the emission that makes the screen show `target`.
pub fn reverse(
    ff: &dyn LightTransport,
    reflectance: &RgbField,
    target: &RgbField,
) -> Result<RgbField, SolveError> {
    check_inputs(ff, reflectance, target)?;
    Ok(apply_k(ff, reflectance, target))
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// True relative residuals `|E - K B| / |E|` (0 where E = 0 and B = 0).
pub fn relative_residuals(
    ff: &dyn LightTransport,
    reflectance: &RgbField,
    emission: &RgbField,
    b: &RgbField,
) -> [f64; 3] {
    let kb = apply_k(ff, reflectance, b);
    std::array::from_fn(|c| {
        let e = norm(&emission[c]);
        let r = kb[c]
            .iter()
            .zip(&emission[c])
            .map(|(k, e)| (e - k) * (e - k))
            .sum::<f64>()
            .sqrt();
        if e > 0.0 { r / e } else { r }
    })
}

/// Forward radiosity (paper Eq. 12): solves `(I - diag(r) F) B = E` per channel to
/// `options.tolerance`, starting from `initial` when given (a previous solution makes a
/// warm start).
pub fn forward(
    ff: &dyn LightTransport,
    reflectance: &RgbField,
    emission: &RgbField,
    initial: Option<&RgbField>,
    options: &SolverOptions,
) -> Result<(RgbField, SolveReport), SolveError> {
    check_inputs(ff, reflectance, emission)?;
    if let Some(b0) = initial {
        check_inputs(ff, reflectance, b0)?;
    }
    // The recurrences' residuals can drift from the true one; the true residual is
    // recomputed after each run, and a run that missed restarts from where it stopped.
    const RUNS: usize = 3;
    let mut start = initial.cloned();
    let mut iterations = [0usize; 3];
    let (mut b, mut report);
    let mut run = 0;
    loop {
        let remaining = SolverOptions {
            max_iterations: options.max_iterations
                - iterations
                    .iter()
                    .max()
                    .copied()
                    .unwrap_or(0)
                    .min(options.max_iterations),
            ..*options
        };
        (b, report) = match ff.areas() {
            Some(areas) => {
                conjugate_gradient(ff, areas, reflectance, emission, start.as_ref(), &remaining)?
            }
            None => bicgstab(ff, reflectance, emission, start.as_ref(), &remaining)?,
        };
        for c in 0..3 {
            iterations[c] += report.iterations[c];
        }
        report.relative_residual = relative_residuals(ff, reflectance, emission, &b);
        report.converged = report
            .relative_residual
            .iter()
            .all(|&r| r <= options.tolerance);
        run += 1;
        if report.converged
            || run == RUNS
            || remaining.max_iterations == 0
            || report.iterations == [0; 3]
        {
            break;
        }
        start = Some(b.clone());
    }
    report.iterations = iterations;
    if let Some(channel) = report
        .relative_residual
        .iter()
        .position(|&r| r > options.tolerance)
    {
        return Err(SolveError::NotConverged {
            channel,
            report,
            radiosity: Box::new(b),
        });
    }
    Ok((b, report))
}

/// Conjugate gradients on `(I - T S T) y = T^-1 E`, `B = T y`, three channels sharing
/// each pass over F. Restarts from the true residual when the recurrence has drifted.
fn conjugate_gradient(
    ff: &dyn LightTransport,
    areas: &[f64],
    reflectance: &RgbField,
    emission: &RgbField,
    initial: Option<&RgbField>,
    options: &SolverOptions,
) -> Result<(RgbField, SolveReport), SolveError> {
    const METHOD: &str = "conjugate-gradient";
    let n = ff.n();
    let t = RgbField::from_fn(n, |c, x| (reflectance[c][x] / areas[x]).sqrt());
    let e_norm: [f64; 3] = std::array::from_fn(|c| norm(&emission[c]));

    // y = T^-1 B; the right-hand side is T^-1 E; T S T y is t * (S (t * y)).
    let mut y = match initial {
        Some(b0) => b0.zip_map(&t, |_, _, b, t| b / t),
        None => RgbField::zeros(n),
    };
    let mut iterations = [0usize; 3];
    let mut w = RgbField::zeros(n);
    let mut u = RgbField::zeros(n);
    // Applies I - T S T to `v` (three channels) into `out`.
    let operator = |v: &RgbField, w: &mut RgbField, u: &mut RgbField, out: &mut RgbField| {
        for c in 0..3 {
            for x in 0..n {
                w[c][x] = t[c][x] * v[c][x];
            }
        }
        ff.apply_exchange_rgb(w.channels(), u.channels_mut())
            .expect("reciprocal matrix");
        for c in 0..3 {
            for x in 0..n {
                out[c][x] = v[c][x] - t[c][x] * u[c][x];
            }
        }
    };

    let mut residual = RgbField::zeros(n);
    let mut direction = RgbField::zeros(n);
    let mut a_direction = RgbField::zeros(n);
    let true_residual_ok = |c: usize, r: &[f64]| {
        let scaled: f64 = r
            .iter()
            .zip(&t[c])
            .map(|(r, t)| (r * t) * (r * t))
            .sum::<f64>()
            .sqrt();
        scaled <= options.tolerance * e_norm[c]
    };

    let mut total = 0usize;
    // One run; `forward` checks the true residual and restarts from the result if the
    // recurrence drifted.
    {
        // From a zero start the residual is the right-hand side: no pass over F needed.
        let zero_start = initial.is_none();
        if !zero_start {
            operator(&y, &mut w, &mut u, &mut a_direction);
        }
        let mut active = [false; 3];
        let mut rr = [0.0f64; 3];
        for c in 0..3 {
            for x in 0..n {
                let ay = if zero_start { 0.0 } else { a_direction[c][x] };
                residual[c][x] = emission[c][x] / t[c][x] - ay;
            }
            direction[c].copy_from_slice(&residual[c]);
            rr[c] = dot(&residual[c], &residual[c]);
            active[c] = !true_residual_ok(c, &residual[c]);
        }
        while active.iter().any(|&a| a) && total < options.max_iterations {
            operator(&direction, &mut w, &mut u, &mut a_direction);
            total += 1;
            for c in 0..3 {
                if !active[c] {
                    continue;
                }
                iterations[c] += 1;
                let curvature = dot(&direction[c], &a_direction[c]);
                if curvature == 0.0 {
                    // The direction vanished (the residual fell to rounding, or below what
                    // f64 can hold): CG can go no further, so this run ends here and
                    // `forward` judges the residual it reached.
                    active[c] = false;
                    continue;
                }
                if curvature.is_nan() || curvature < 0.0 || curvature.is_infinite() {
                    return Err(SolveError::Breakdown {
                        method: METHOD,
                        iteration: iterations[c],
                        channel: c,
                        reason: "non-positive curvature: the form factors are not reciprocal or a reflectance is not below 1",
                    });
                }
                let alpha = rr[c] / curvature;
                for x in 0..n {
                    y[c][x] += alpha * direction[c][x];
                    residual[c][x] -= alpha * a_direction[c][x];
                }
                let rr_new = dot(&residual[c], &residual[c]);
                if true_residual_ok(c, &residual[c]) {
                    active[c] = false;
                    continue;
                }
                let beta = rr_new / rr[c];
                rr[c] = rr_new;
                for x in 0..n {
                    direction[c][x] = residual[c][x] + beta * direction[c][x];
                }
            }
        }
    }
    let b = t.zip_map(&y, |_, _, t, y| t * y);
    Ok((
        b,
        SolveReport::pending(METHOD, iterations, options.tolerance),
    ))
}

/// Bi-CGSTAB (van der Vorst 1992) on `K B = E`, for matrices not known to be reciprocal.
fn bicgstab(
    ff: &dyn LightTransport,
    reflectance: &RgbField,
    emission: &RgbField,
    initial: Option<&RgbField>,
    options: &SolverOptions,
) -> Result<(RgbField, SolveReport), SolveError> {
    const METHOD: &str = "bicgstab";
    let n = ff.n();
    let mut b = match initial {
        Some(b0) => b0.clone(),
        None => RgbField::zeros(n),
    };
    let kb = apply_k(ff, reflectance, &b);
    let mut r = emission.zip_map(&kb, |_, _, e, k| e - k);
    let r_hat = r.clone();
    let e_norm: [f64; 3] = std::array::from_fn(|c| norm(&emission[c]));
    let mut rho = [1.0f64; 3];
    let mut alpha = [1.0f64; 3];
    let mut omega = [1.0f64; 3];
    let mut v = RgbField::zeros(n);
    let mut p = RgbField::zeros(n);
    let mut s = RgbField::zeros(n);
    let mut active: [bool; 3] =
        std::array::from_fn(|c| norm(&r[c]) > options.tolerance * e_norm[c]);
    let mut iterations = [0usize; 3];
    let breakdown = |iteration, channel, reason| SolveError::Breakdown {
        method: METHOD,
        iteration,
        channel,
        reason,
    };
    let mut total = 0;
    while active.iter().any(|&a| a) && total < options.max_iterations {
        total += 1;
        for c in 0..3 {
            if !active[c] {
                continue;
            }
            iterations[c] += 1;
            let rho_new = dot(&r_hat[c], &r[c]);
            if rho_new == 0.0 || !rho_new.is_finite() {
                return Err(breakdown(iterations[c], c, "rho vanished"));
            }
            let beta = (rho_new / rho[c]) * (alpha[c] / omega[c]);
            rho[c] = rho_new;
            for x in 0..n {
                p[c][x] = r[c][x] + beta * (p[c][x] - omega[c] * v[c][x]);
            }
        }
        let kp = apply_k(ff, reflectance, &p);
        for c in 0..3 {
            if active[c] {
                v[c].copy_from_slice(&kp[c]);
                let denominator = dot(&r_hat[c], &v[c]);
                if denominator == 0.0 || !denominator.is_finite() {
                    return Err(breakdown(iterations[c], c, "r_hat . v vanished"));
                }
                alpha[c] = rho[c] / denominator;
                for x in 0..n {
                    s[c][x] = r[c][x] - alpha[c] * v[c][x];
                }
            }
        }
        let ks = apply_k(ff, reflectance, &s);
        for c in 0..3 {
            if !active[c] {
                continue;
            }
            let tt = dot(&ks[c], &ks[c]);
            omega[c] = if tt > 0.0 {
                dot(&ks[c], &s[c]) / tt
            } else {
                0.0
            };
            for x in 0..n {
                b[c][x] += alpha[c] * p[c][x] + omega[c] * s[c][x];
                r[c][x] = s[c][x] - omega[c] * ks[c][x];
            }
            if norm(&r[c]) <= options.tolerance * e_norm[c] {
                active[c] = false;
            } else if omega[c] == 0.0 {
                return Err(breakdown(iterations[c], c, "omega vanished (stagnation)"));
            }
        }
    }
    Ok((
        b,
        SolveReport::pending(METHOD, iterations, options.tolerance),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{PatchTable, PlacedScreen, Pose, ScreenShape};
    use crate::progress::Progress;
    use crate::transport::FormFactors;
    use crate::transport::form_factor;

    fn sphere(radius: f64) -> (PatchTable, FormFactors) {
        let table = PatchTable::build(&[PlacedScreen {
            name: "furnace".into(),
            shape: ScreenShape::Sphere {
                radius,
                columns: 24,
                rows: 12,
            },
            pose: Pose::IDENTITY,
        }]);
        let ff = form_factor::compute(&table, None, &Progress::new()).unwrap();
        (table, ff)
    }

    fn corner() -> (PatchTable, FormFactors) {
        let table = PatchTable::build(&[PlacedScreen::paper_corner(24, 16)]);
        let ff = form_factor::compute(&table, None, &Progress::new()).unwrap();
        (table, ff)
    }

    #[test]
    fn furnace_closed_sphere_gives_e_over_one_minus_r() {
        let (table, ff) = sphere(2.0);
        let n = table.len();
        for (r, e) in [(0.5, 1.0), (0.9, 3.0), (0.99, 0.2)] {
            let reflectance = RgbField::filled(n, [r, 0.5 * r, 0.1]);
            let emission = RgbField::filled(n, [e, e, 2.0 * e]);
            let (b, report) = forward(
                &ff,
                &reflectance,
                &emission,
                None,
                &SolverOptions::default(),
            )
            .unwrap();
            assert!(report.converged);
            for c in 0..3 {
                let expected = emission[c][0] / (1.0 - reflectance[c][0]);
                for x in 0..n {
                    assert!(
                        (b[c][x] - expected).abs() <= 1e-3 * expected,
                        "r = {}: B = {} vs {expected}",
                        reflectance[c][0],
                        b[c][x]
                    );
                }
            }
        }
    }

    #[test]
    fn reverse_then_forward_returns_the_target() {
        let (table, ff) = corner();
        let n = table.len();
        let reflectance = RgbField::from_fn(n, |c, x| 0.4 + 0.5 * ((x * (c + 3)) % 7) as f64 / 7.0);
        let target = RgbField::from_fn(n, |c, x| 50.0 + ((x * 13 + c * 5) % 200) as f64);
        let emission = reverse(&ff, &reflectance, &target).unwrap();
        // At the default tolerance the error is small against the image's range ...
        let (b, _) = forward(
            &ff,
            &reflectance,
            &emission,
            None,
            &SolverOptions::default(),
        )
        .unwrap();
        let peak = target.values().fold(0.0, f64::max);
        for c in 0..3 {
            for x in 0..n {
                assert!((b[c][x] - target[c][x]).abs() <= 1e-5 * peak);
            }
        }
        // ... and a tighter solve brings every patch to 1e-5 of its own value.
        let tight = SolverOptions {
            tolerance: 1e-9,
            ..SolverOptions::default()
        };
        let (b, _) = forward(&ff, &reflectance, &emission, None, &tight).unwrap();
        for c in 0..3 {
            for x in 0..n {
                assert!(
                    (b[c][x] - target[c][x]).abs() <= 1e-5 * target[c][x],
                    "patch {x}: {} vs {}",
                    b[c][x],
                    target[c][x]
                );
            }
        }
    }

    #[test]
    fn bicgstab_agrees_with_conjugate_gradients() {
        let (table, ff) = corner();
        let n = table.len();
        let plain = FormFactors::from_dense(n, ff.to_dense(), None);
        let reflectance = RgbField::filled(n, [0.9, 0.6, 0.3]);
        let emission = RgbField::from_fn(n, |c, x| ((x + c) % 5) as f64);
        let options = SolverOptions::default();
        let (cg, cg_report) = forward(&ff, &reflectance, &emission, None, &options).unwrap();
        let (bi, bi_report) = forward(&plain, &reflectance, &emission, None, &options).unwrap();
        assert_eq!(cg_report.method, "conjugate-gradient");
        assert_eq!(bi_report.method, "bicgstab");
        for c in 0..3 {
            for x in 0..n {
                assert!((cg[c][x] - bi[c][x]).abs() <= 1e-5 * cg[c][x].abs().max(1.0));
            }
        }
    }

    #[test]
    fn warm_start_from_the_solution_needs_no_iteration() {
        let (table, ff) = corner();
        let n = table.len();
        let reflectance = RgbField::filled(n, [0.8, 0.8, 0.8]);
        let emission = RgbField::filled(n, [1.0, 2.0, 3.0]);
        let options = SolverOptions::default();
        let (b, cold) = forward(&ff, &reflectance, &emission, None, &options).unwrap();
        let (_, warm) = forward(&ff, &reflectance, &emission, Some(&b), &options).unwrap();
        assert!(cold.iterations[0] > 2);
        assert_eq!(warm.iterations, [0, 0, 0]);
    }

    #[test]
    fn too_few_iterations_is_reported_not_hidden() {
        // (Not the sphere: its form factors have rank one, so CG is exact in two steps.)
        let (table, ff) = corner();
        let n = table.len();
        let reflectance = RgbField::filled(n, [0.99, 0.99, 0.99]);
        let emission = RgbField::from_fn(n, |_, x| (x % 3) as f64);
        let options = SolverOptions {
            tolerance: 1e-12,
            max_iterations: 2,
        };
        match forward(&ff, &reflectance, &emission, None, &options) {
            Err(error @ SolveError::NotConverged { .. }) => {
                let message = error.to_string();
                assert!(message.contains("did not converge"), "{message}");
                assert!(message.contains("tolerance 1.0e-12"), "{message}");
            }
            other => panic!("expected NotConverged, got {other:?}"),
        }
    }

    /// A tolerance below what f64 can reach ends in a residual of rounding size and a
    /// direction that vanishes: that is a solve that did not converge, not a broken
    /// operator.
    #[test]
    fn an_unreachable_tolerance_is_not_a_breakdown() {
        let (table, ff) = corner();
        let n = table.len();
        let reflectance = RgbField::filled(n, [0.8, 0.8, 0.8]);
        let emission = RgbField::from_fn(n, |c, x| ((x + c) % 3) as f64);
        let options = SolverOptions {
            tolerance: 1e-300,
            ..SolverOptions::default()
        };
        match forward(&ff, &reflectance, &emission, None, &options) {
            Err(SolveError::NotConverged { report, .. }) => {
                assert!(
                    report.relative_residual.iter().all(|&r| r < 1e-12),
                    "{report:?}"
                );
            }
            other => panic!("expected NotConverged, got {other:?}"),
        }
    }

    #[test]
    fn reflectance_outside_the_open_unit_interval_is_refused() {
        let (table, ff) = corner();
        let n = table.len();
        let mut reflectance = RgbField::filled(n, [0.5, 0.5, 0.5]);
        reflectance[1][7] = 1.0;
        let emission = RgbField::filled(n, [1.0, 1.0, 1.0]);
        let error = forward(
            &ff,
            &reflectance,
            &emission,
            None,
            &SolverOptions::default(),
        )
        .unwrap_err();
        assert_eq!(
            error,
            SolveError::Reflectance {
                patch: 7,
                channel: 1,
                value: 1.0
            }
        );
    }
}
