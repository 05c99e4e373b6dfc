use super::*;

fn material() -> PhcMaterial {
    PhcMaterial {
        r_max: [0.8, 0.8, 0.7],
        r_min: [0.4, 0.4, 0.3],
        sensitivity: 4.0,
        recovery_rate: 0.05,
    }
}

/// Two overlapping Gaussian LEDs on a line of 60 patches.
fn two_leds() -> LedWeights {
    let n = 60;
    let mut w = vec![0.0f32; 2 * n];
    for x in 0..n {
        let p = x as f64 / n as f64;
        w[x] = (-(p - 0.35).powi(2) / (2.0 * 0.15f64.powi(2))).exp() as f32;
        w[n + x] = (1.2 * (-(p - 0.7).powi(2) / (2.0 * 0.1f64.powi(2))).exp()) as f32;
    }
    LedWeights::new(2, n, w)
}

#[test]
fn reaches_the_exhaustive_optimum() {
    let m = material();
    let w = two_leds();
    let n = 60;
    // A pattern no LED setting reproduces exactly, with optima inside and on the bounds.
    for (shift, depth) in [(0.0, 0.3), (0.2, 0.1), (-0.3, 0.35)] {
        let wanted = RgbField::from_fn(n, |c, x| {
            let p = x as f64 / n as f64;
            m.r_max[c] - depth * (-(p - 0.5 - shift).powi(2) / 0.02).exp()
        });
        let fit = fit(&m, &w, &wanted, None, &LedFitOptions::default());
        assert!(fit.values.iter().all(|v| (0.0..=1.0).contains(v)));
        let mut best = f64::INFINITY;
        let steps = 400;
        for a in 0..=steps {
            for b in 0..=steps {
                let v = [a as f64 / steps as f64, b as f64 / steps as f64];
                let (_, r) = display(&m, &w, &v);
                best = best.min(cost_of(&r, &wanted, None));
            }
        }
        assert!(
            fit.cost <= 1.01 * best + 1e-15,
            "fit {} vs exhaustive {best}",
            fit.cost
        );
    }
}

/// Checks by central differences of `cost` alone that `values` is a stationary point
/// of the box problem in each of `leds`, to `tolerance` in the slope: (interior, at a
/// bound) counts.
fn check_stationary(
    cost: &dyn Fn(&[f64]) -> f64,
    values: &[f64],
    leds: impl Iterator<Item = usize>,
    tolerance: f64,
    what: &str,
) -> (usize, usize) {
    let (mut interior, mut at_bounds) = (0, 0);
    for led in leds {
        let (h, v) = (1e-6, values[led]);
        let (lo, hi) = ((v - h).max(0.0), (v + h).min(1.0));
        let at = |value: f64| {
            let mut values = values.to_vec();
            values[led] = value;
            cost(&values)
        };
        let slope = (at(hi) - at(lo)) / (hi - lo);
        let what = format!("{what}: LED {led} at {v}: slope {slope}");
        if v <= 0.0 {
            at_bounds += 1;
            assert!(
                slope >= -tolerance,
                "{what}: off but its cost falls when lit"
            );
        } else if v >= 1.0 {
            at_bounds += 1;
            assert!(slope <= tolerance, "{what}: at full but wants more");
        } else {
            interior += 1;
            assert!(slope.abs() <= tolerance, "{what}");
        }
    }
    (interior, at_bounds)
}

/// Forty overlapping LEDs on a line of 400 patches, listed out of their order along
/// the line: enough couplings for the normal matrix to matter, and an order the sparse
/// factorisation must rearrange. Dark bands the LEDs cannot all reach, beside parts that
/// want no UV at all.
fn coupled_line() -> (LedWeights, RgbField) {
    let (m, n, k) = (material(), 400, 40);
    let mut w = vec![0.0f32; k * n];
    for led in 0..k {
        let centre = ((led * 17) % k) as f64 / k as f64 + 0.5 / k as f64;
        for x in 0..n {
            let p = x as f64 / n as f64;
            w[led * n + x] = (-(p - centre).powi(2) / (2.0 * 0.03f64.powi(2))).exp() as f32;
        }
    }
    let wanted = RgbField::from_fn(n, |c, x| {
        let p = x as f64 / n as f64;
        let band = (p * 7.0).sin().max(0.0) * (p * 2.0).cos().abs();
        m.r_max[c] - (m.r_max[c] - m.r_min[c]) * 0.9 * band
    });
    (LedWeights::new(k, n, w), wanted)
}

/// The fit must be a stationary point of the box-constrained problem, judged by central
/// differences of the cost alone, with either factorisation.
#[test]
fn many_coupled_leds_reach_a_stationary_point_of_the_box_problem() {
    let m = material();
    let (w, wanted) = coupled_line();
    for factorisation in SOLVERS {
        let options = LedFitOptions::default();
        let fit =
            LedFitter::with_factorisation(&w, factorisation).fit(&m, &wanted, None, None, &options);
        let cost = |v: &[f64]| cost_of(&display(&m, &w, v).1, &wanted, None);
        assert!((cost(&fit.values) - fit.cost).abs() <= 1e-12 * fit.cost.max(1e-300));
        let what = format!("{factorisation:?}");
        let (interior, at_bounds) = check_stationary(&cost, &fit.values, 0..w.leds(), 1e-6, &what);
        assert!(
            interior > 0 && at_bounds > 0,
            "{factorisation:?}: {interior} interior, {at_bounds} at bounds"
        );
    }
}

const SOLVERS: [Factorisation; 3] = [
    Factorisation::Dense,
    Factorisation::Sparse,
    Factorisation::MatrixFree,
];

/// Every solver solves the same damped systems, so the fits agree to rounding (the
/// matrix-free one to its tolerance, which its Krylov basis of the 30 free LEDs reaches).
#[test]
fn every_solver_takes_the_same_steps() {
    let m = material();
    let (w, wanted) = coupled_line();
    let importance = RgbField::from_fn(w.patches(), |c, x| 1.0 + ((x + c) % 5) as f64);
    let start: Vec<f64> = (0..w.leds()).map(|k| (k % 3) as f64 * 0.5).collect();
    let options = LedFitOptions::default();
    let fits = SOLVERS.map(|factorisation| {
        LedFitter::with_factorisation(&w, factorisation).fit(
            &m,
            &wanted,
            Some(&importance),
            Some(&start),
            &options,
        )
    });
    let dense = &fits[0];
    assert!(dense.iterations > 2, "{} iterations", dense.iterations);
    for (factorisation, other) in SOLVERS.iter().zip(&fits).skip(1) {
        assert!(
            (dense.cost - other.cost).abs() <= 1e-9 * dense.cost,
            "{factorisation:?}: cost {} vs dense {}",
            other.cost,
            dense.cost
        );
        for (a, b) in dense.values.iter().zip(&other.values) {
            assert!((a - b).abs() <= 1e-6, "{factorisation:?}: {b} vs dense {a}");
        }
    }
    // And one step from the start, before iterations could drift apart.
    let mut model = SparseModel::of(&w);
    model.couple();
    let current = Iterate::of(start, &m, &w, &wanted, Some(&importance));
    let normal = model.normal_equations(
        &m,
        &current,
        &wanted,
        Some(&importance),
        &|k, _| k % 4 != 1,
        true,
    );
    let free: Vec<usize> = (0..w.leds()).filter(|k| k % 4 != 1).collect();
    assert_eq!(normal.free, free);
    let steps = SOLVERS.map(|factorisation| {
        StepSystem::new(&model, &normal, factorisation, usize::MAX, &mut None)
            .unwrap()
            .step(1e-3)
            .unwrap()
    });
    let scale = steps[0].amax();
    assert!(scale > 0.0);
    assert!((&steps[0] - &steps[1]).amax() <= 1e-10 * scale);
    assert!((&steps[0] - &steps[2]).amax() <= 1e-10 * scale);
}

/// LEDs whose spots each cover the whole screen: forming their normal matrix would
/// take `K^2 N` work, so the fitter solves without it, and still reaches a stationary
/// point of the box problem (judged, on a sample of LEDs, by central differences of
/// the cost alone).
#[test]
fn wide_spots_are_fitted_without_forming_the_normal_matrix() {
    let (m, n, k) = (material(), 2000, SPARSE_FROM_LEDS + 20);
    let w: Vec<f32> = (0..k * n)
        .map(|at| {
            let (led, x) = (at / n, at % n);
            let centre = (led as f64 + 0.5) / k as f64;
            let p = x as f64 / n as f64;
            (0.2 + (-(p - centre).powi(2) / (2.0 * 0.05f64.powi(2))).exp()) as f32
        })
        .collect();
    let w = LedWeights::new(k, n, w);
    let wanted = RgbField::from_fn(n, |c, x| {
        let p = x as f64 / n as f64;
        m.r_max[c] - (m.r_max[c] - m.r_min[c]) * 0.6 * (p * 9.0).sin().abs()
    });
    let fitter = LedFitter::new(&w);
    assert!(fitter.model.forming_work() > MOST_FORMING_WORK);
    assert_eq!(fitter.solver(), "matrix-free conjugate gradients");
    assert!(
        fitter.model.coupled.is_empty(),
        "the couplings were worked out"
    );
    let fit = fitter.fit(&m, &wanted, None, None, &LedFitOptions::default());
    let cost = |v: &[f64]| cost_of(&display(&m, &w, v).1, &wanted, None);
    let off = cost(&vec![0.0; k]);
    assert!(
        fit.cost < 0.5 * off,
        "{} of {off} with every LED off",
        fit.cost
    );
    let tolerance = 1e-4 * fit.cost / k as f64;
    check_stationary(&cost, &fit.values, (0..k).step_by(11), tolerance, "wide");
}

/// A sparse factor that would fill in beyond its limit sends the fit to matrix-free
/// steps, which reach the same fit, instead of stopping where it started.
#[test]
fn a_factor_over_its_limit_falls_back_to_matrix_free_steps() {
    let m = material();
    let (w, wanted) = coupled_line();
    let options = LedFitOptions::default();
    let mut limited = LedFitter::with_factorisation(&w, Factorisation::Sparse);
    limited.most_factor_entries = 10;
    let limited = limited.fit(&m, &wanted, None, None, &options);
    let free = LedFitter::with_factorisation(&w, Factorisation::MatrixFree)
        .fit(&m, &wanted, None, None, &options);
    assert!(limited.iterations > 2, "{} iterations", limited.iterations);
    assert_eq!(limited, free);
}

#[test]
fn displayed_reflectance_is_what_the_values_give() {
    let m = material();
    let w = two_leds();
    let wanted = RgbField::from_fn(60, |c, _| 0.5 * (m.r_max[c] + m.r_min[c]));
    let fit = fit(&m, &w, &wanted, None, &LedFitOptions::default());
    let (l, r) = display(&m, &w, &fit.values);
    assert_eq!(l, fit.illuminance);
    assert_eq!(r, fit.reflectance);
}
