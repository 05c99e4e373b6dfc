//! The displayable reflectance (paper Sec. 3.3): the LED drive values `0 <= v_k <= 1` whose
//! UV light comes closest to a wanted reflectance pattern,
//! `min_v sum_x sum_c (r~_cx - f_c(l_x))^2`, `l = W^T v`.
//!
//! Bound-constrained Levenberg–Marquardt: Gauss–Newton steps on the variables that are free
//! (not held at a bound by the gradient), projected onto the box, with the damping raised
//! on a rejected step and lowered on an accepted one. The K x K normal matrix is small
//! (a few hundred LEDs), so each step is one Cholesky factorisation.

use nalgebra::{DMatrix, DVector};

use crate::devices::{LedWeights, PhcMaterial};
use crate::field::RgbField;

/// Stopping rule of the LED fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LedFitOptions {
    /// Iteration limit.
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction.
    pub relative_tolerance: f64,
}

impl Default for LedFitOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            relative_tolerance: 1e-9,
        }
    }
}

/// Result of an LED fit.
#[derive(Clone, Debug, PartialEq)]
pub struct LedFit {
    /// Drive values in [0, 1], one per LED.
    pub values: Vec<f64>,
    /// UV illuminance per patch, `W^T v`.
    pub illuminance: Vec<f64>,
    /// The reflectance those values display.
    pub reflectance: RgbField,
    /// Sum of squared reflectance errors.
    pub cost: f64,
    /// Levenberg–Marquardt iterations taken.
    pub iterations: usize,
}

/// What drive values `values` display: `(illuminance, reflectance)`.
pub fn display(
    material: &PhcMaterial,
    weights: &LedWeights,
    values: &[f64],
) -> (Vec<f64>, RgbField) {
    let l = weights.illuminance(values);
    let r = RgbField::from_fn(l.len(), |c, x| material.reflectance(c, l[x]));
    (l, r)
}

fn cost_of(reflectance: &RgbField, wanted: &RgbField, importance: Option<&RgbField>) -> f64 {
    (0..3)
        .map(|c| {
            reflectance[c]
                .iter()
                .zip(&wanted[c])
                .enumerate()
                .map(|(x, (r, w))| importance.map_or(1.0, |i| i[c][x]) * (r - w) * (r - w))
                .sum::<f64>()
        })
        .sum()
}

/// Fits LED drive values to `wanted` (per patch, per channel), starting from `initial`
/// (all off when `None`).
pub fn fit(
    material: &PhcMaterial,
    weights: &LedWeights,
    wanted: &RgbField,
    initial: Option<&[f64]>,
    options: &LedFitOptions,
) -> LedFit {
    fit_weighted(material, weights, wanted, None, initial, options)
}

/// The current iterate of a fit: drive values, what they display, and its cost.
struct Iterate {
    values: Vec<f64>,
    illuminance: Vec<f64>,
    reflectance: RgbField,
    cost: f64,
}

impl Iterate {
    fn of(
        values: Vec<f64>,
        material: &PhcMaterial,
        weights: &LedWeights,
        wanted: &RgbField,
        importance: Option<&RgbField>,
    ) -> Self {
        let (illuminance, reflectance) = display(material, weights, &values);
        let cost = cost_of(&reflectance, wanted, importance);
        Self {
            values,
            illuminance,
            reflectance,
            cost,
        }
    }

    fn into_fit(self, iterations: usize) -> LedFit {
        LedFit {
            values: self.values,
            illuminance: self.illuminance,
            reflectance: self.reflectance,
            cost: self.cost,
            iterations,
        }
    }
}

/// [`fit`] with a non-negative importance per patch and channel multiplying each squared
/// error: `min_v sum_x sum_c i_cx (r~_cx - f_c(l_x))^2`.
pub fn fit_weighted(
    material: &PhcMaterial,
    weights: &LedWeights,
    wanted: &RgbField,
    importance: Option<&RgbField>,
    initial: Option<&[f64]>,
    options: &LedFitOptions,
) -> LedFit {
    let k = weights.leds();
    let values: Vec<f64> = match initial {
        Some(v) => v.iter().map(|x| x.clamp(0.0, 1.0)).collect(),
        None => vec![0.0; k],
    };
    let mut current = Iterate::of(values, material, weights, wanted, importance);
    if k == 0 {
        return current.into_fit(0);
    }
    // Each LED lights a small part of the screen: the Gauss–Newton model is assembled
    // from the non-negligible weights of each patch. Costs and the displayed pattern always
    // use every weight.
    let lit_by = weights.columns_above(1e-7 * weights.largest());
    let mut damping = 1e-3;
    let mut iterations = 0;
    while iterations < options.max_iterations {
        iterations += 1;
        let (normal, jt_res) = normal_equations(material, &lit_by, &current, wanted, importance);
        // Variables pinned at a bound by the gradient stay there this step.
        let free: Vec<usize> = (0..k)
            .filter(|&i| {
                let v = current.values[i];
                !((v <= 0.0 && jt_res[i] > 0.0) || (v >= 1.0 && jt_res[i] < 0.0))
            })
            .collect();
        if free.is_empty() {
            break;
        }
        let mut accepted = false;
        for _ in 0..30 {
            let Some(step) = damped_step(&normal, &jt_res, &free, damping) else {
                damping *= 4.0;
                continue;
            };
            let mut trial = current.values.clone();
            for (p, &i) in free.iter().enumerate() {
                trial[i] = (trial[i] + step[p]).clamp(0.0, 1.0);
            }
            let trial = Iterate::of(trial, material, weights, wanted, importance);
            if trial.cost < current.cost {
                let decrease = (current.cost - trial.cost) / current.cost.max(f64::MIN_POSITIVE);
                current = trial;
                damping = (damping / 3.0).max(1e-12);
                accepted = true;
                if decrease < options.relative_tolerance {
                    return current.into_fit(iterations);
                }
                break;
            }
            damping *= 4.0;
        }
        if !accepted {
            break;
        }
    }
    current.into_fit(iterations)
}

/// The Gauss–Newton model at `current`: `J^T J = W diag(d) W^T` (K x K, per-channel
/// slopes times `W^T`) and `J^T res`, from each patch's few non-negligible weights.
fn normal_equations(
    material: &PhcMaterial,
    lit_by: &[Vec<(usize, f64)>],
    current: &Iterate,
    wanted: &RgbField,
    importance: Option<&RgbField>,
) -> (DMatrix<f64>, DVector<f64>) {
    let k = current.values.len();
    let mut normal = DMatrix::<f64>::zeros(k, k);
    let mut jt_res = DVector::<f64>::zeros(k);
    for (x, leds) in lit_by.iter().enumerate() {
        let mut d = 0.0;
        let mut g = 0.0;
        for c in 0..3 {
            let weight = importance.map_or(1.0, |i| i[c][x]);
            let slope = material.slope(c, current.illuminance[x]);
            d += weight * slope * slope;
            g += weight * slope * (current.reflectance[c][x] - wanted[c][x]);
        }
        for (p, &(i, wi)) in leds.iter().enumerate() {
            jt_res[i] += wi * g;
            let dwi = d * wi;
            for &(j, wj) in &leds[p..] {
                normal[(i, j)] += dwi * wj;
            }
        }
    }
    for i in 0..k {
        for j in 0..i {
            normal[(i, j)] = normal[(j, i)];
        }
    }
    (normal, jt_res)
}

/// The Levenberg–Marquardt step on the free variables, `None` when the damped normal
/// matrix is not positive definite.
fn damped_step(
    normal: &DMatrix<f64>,
    jt_res: &DVector<f64>,
    free: &[usize],
    damping: f64,
) -> Option<DVector<f64>> {
    let m = free.len();
    let mut a = DMatrix::from_fn(m, m, |p, q| normal[(free[p], free[q])]);
    for p in 0..m {
        a[(p, p)] += damping * (normal[(free[p], free[p])] + 1e-12);
    }
    let b = DVector::from_fn(m, |p, _| -jt_res[free[p]]);
    Some(a.cholesky()?.solve(&b))
}

#[cfg(test)]
mod tests {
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

    /// Forty overlapping LEDs on a line of 400 patches: enough couplings for the
    /// normal matrix to matter. The fit must be a stationary point of the box-constrained
    /// problem, judged by central differences of the cost alone.
    #[test]
    fn many_coupled_leds_reach_a_stationary_point_of_the_box_problem() {
        let (m, n, k) = (material(), 400, 40);
        let mut w = vec![0.0f32; k * n];
        for led in 0..k {
            let centre = (led as f64 + 0.5) / k as f64;
            for x in 0..n {
                let p = x as f64 / n as f64;
                w[led * n + x] = (-(p - centre).powi(2) / (2.0 * 0.03f64.powi(2))).exp() as f32;
            }
        }
        let w = LedWeights::new(k, n, w);
        // Dark bands the LEDs cannot all reach, beside parts that want no UV at all.
        let wanted = RgbField::from_fn(n, |c, x| {
            let p = x as f64 / n as f64;
            let band = (p * 7.0).sin().max(0.0) * (p * 2.0).cos().abs();
            m.r_max[c] - (m.r_max[c] - m.r_min[c]) * 0.9 * band
        });
        let fit = fit(&m, &w, &wanted, None, &LedFitOptions::default());
        let cost = |v: &[f64]| cost_of(&display(&m, &w, v).1, &wanted, None);
        assert!((cost(&fit.values) - fit.cost).abs() <= 1e-12 * fit.cost.max(1e-300));
        let (mut interior, mut at_bounds) = (0, 0);
        for led in 0..k {
            let h = 1e-6;
            let v = fit.values[led];
            let (lo, hi) = ((v - h).max(0.0), (v + h).min(1.0));
            let at = |value: f64| {
                let mut values = fit.values.clone();
                values[led] = value;
                cost(&values)
            };
            let slope = (at(hi) - at(lo)) / (hi - lo);
            if v <= 0.0 {
                at_bounds += 1;
                assert!(
                    slope >= -1e-6,
                    "LED {led} off but its cost falls when lit: {slope}"
                );
            } else if v >= 1.0 {
                at_bounds += 1;
                assert!(slope <= 1e-6, "LED {led} at full but wants more: {slope}");
            } else {
                interior += 1;
                assert!(slope.abs() <= 1e-6, "LED {led} at {v}: slope {slope}");
            }
        }
        assert!(
            interior > 0 && at_bounds > 0,
            "{interior} interior, {at_bounds} at bounds"
        );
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
}
