//! The displayable reflectance (paper Sec. 3.3): the LED drive values `0 <= v_k <= 1` whose
//! UV light comes closest to a wanted reflectance pattern,
//! `min_v sum_x sum_c (r~_cx - f_c(l_x))^2`, `l = W^T v`.
//!
//! Bound-constrained Levenberg–Marquardt: Gauss–Newton steps on the variables that are free
//! (not held at a bound by the gradient), projected onto the box, with the damping raised
//! on a rejected step and lowered on an accepted one. The K x K normal matrix is small
//! (a few hundred LEDs), so each step is one Cholesky factorisation.

use nalgebra::{DMatrix, DVector};

use crate::Rgb;
use crate::phc::PhcMaterial;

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
    pub reflectance: Rgb,
    /// Sum of squared reflectance errors.
    pub cost: f64,
    /// Levenberg–Marquardt iterations taken.
    pub iterations: usize,
}

/// UV illuminance `l = W^T v` for K x N row-major weights.
pub fn illuminance(weights: &[f32], patches: usize, values: &[f64]) -> Vec<f64> {
    let mut l = vec![0.0; patches];
    for (k, &v) in values.iter().enumerate() {
        if v != 0.0 {
            for (lx, &w) in l.iter_mut().zip(&weights[k * patches..(k + 1) * patches]) {
                *lx += v * f64::from(w);
            }
        }
    }
    l
}

/// What drive values `values` display: `(illuminance, reflectance)`.
pub fn display(
    material: &PhcMaterial,
    weights: &[f32],
    patches: usize,
    values: &[f64],
) -> (Vec<f64>, Rgb) {
    let l = illuminance(weights, patches, values);
    let r = std::array::from_fn(|c| l.iter().map(|&lx| material.reflectance(c, lx)).collect());
    (l, r)
}

fn cost_of(reflectance: &Rgb, wanted: &Rgb, importance: Option<&Rgb>) -> f64 {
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
    weights: &[f32],
    wanted: &Rgb,
    initial: Option<&[f64]>,
    options: &LedFitOptions,
) -> LedFit {
    fit_weighted(material, weights, wanted, None, initial, options)
}

/// [`fit`] with a non-negative importance per patch and channel multiplying each squared
/// error: `min_v sum_x sum_c i_cx (r~_cx - f_c(l_x))^2`.
pub fn fit_weighted(
    material: &PhcMaterial,
    weights: &[f32],
    wanted: &Rgb,
    importance: Option<&Rgb>,
    initial: Option<&[f64]>,
    options: &LedFitOptions,
) -> LedFit {
    let n = wanted[0].len();
    let k = weights.len().checked_div(n).unwrap_or(0);
    let mut values: Vec<f64> = match initial {
        Some(v) => v.iter().map(|x| x.clamp(0.0, 1.0)).collect(),
        None => vec![0.0; k],
    };
    let (mut l, mut r) = display(material, weights, n, &values);
    let mut cost = cost_of(&r, wanted, importance);
    if k == 0 {
        return LedFit {
            values,
            illuminance: l,
            reflectance: r,
            cost,
            iterations: 0,
        };
    }
    // Each LED lights a small part of the screen: the Gauss–Newton model is assembled
    // from the non-negligible weights of each patch. Costs and the displayed pattern always
    // use every weight.
    let largest = weights.iter().fold(0.0f32, |m, &w| m.max(w.abs()));
    let cutoff = 1e-7 * largest;
    let lit_by: Vec<Vec<(usize, f64)>> = (0..n)
        .map(|x| {
            (0..k)
                .filter_map(|i| {
                    let w = weights[i * n + x];
                    (w.abs() > cutoff).then_some((i, f64::from(w)))
                })
                .collect()
        })
        .collect();
    let mut damping = 1e-3;
    let mut iterations = 0;
    while iterations < options.max_iterations {
        iterations += 1;
        // Gauss–Newton model: J = per-channel slopes times W^T, J^T J = W diag(d) W^T.
        let mut normal = DMatrix::<f64>::zeros(k, k);
        let mut jt_res = DVector::<f64>::zeros(k);
        for x in 0..n {
            let mut d = 0.0;
            let mut g = 0.0;
            for c in 0..3 {
                let weight = importance.map_or(1.0, |i| i[c][x]);
                let slope = material.slope(c, l[x]);
                d += weight * slope * slope;
                g += weight * slope * (r[c][x] - wanted[c][x]);
            }
            let leds = &lit_by[x];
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
        // Variables pinned at a bound by the gradient stay there this step.
        let free: Vec<usize> = (0..k)
            .filter(|&i| {
                !((values[i] <= 0.0 && jt_res[i] > 0.0) || (values[i] >= 1.0 && jt_res[i] < 0.0))
            })
            .collect();
        if free.is_empty() {
            break;
        }
        let mut accepted = false;
        for _ in 0..30 {
            let m = free.len();
            let mut a = DMatrix::from_fn(m, m, |p, q| normal[(free[p], free[q])]);
            for p in 0..m {
                a[(p, p)] += damping * (normal[(free[p], free[p])] + 1e-12);
            }
            let b = DVector::from_fn(m, |p, _| -jt_res[free[p]]);
            let Some(chol) = a.cholesky() else {
                damping *= 4.0;
                continue;
            };
            let step = chol.solve(&b);
            let mut trial = values.clone();
            for (p, &i) in free.iter().enumerate() {
                trial[i] = (trial[i] + step[p]).clamp(0.0, 1.0);
            }
            let (trial_l, trial_r) = display(material, weights, n, &trial);
            let trial_cost = cost_of(&trial_r, wanted, importance);
            if trial_cost < cost {
                let decrease = (cost - trial_cost) / cost.max(f64::MIN_POSITIVE);
                values = trial;
                l = trial_l;
                r = trial_r;
                cost = trial_cost;
                damping = (damping / 3.0).max(1e-12);
                accepted = true;
                if decrease < options.relative_tolerance {
                    return LedFit {
                        values,
                        illuminance: l,
                        reflectance: r,
                        cost,
                        iterations,
                    };
                }
                break;
            }
            damping *= 4.0;
        }
        if !accepted {
            break;
        }
    }
    LedFit {
        values,
        illuminance: l,
        reflectance: r,
        cost,
        iterations,
    }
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
    fn two_leds() -> Vec<f32> {
        let n = 60;
        let mut w = vec![0.0f32; 2 * n];
        for x in 0..n {
            let p = x as f64 / n as f64;
            w[x] = (-(p - 0.35).powi(2) / (2.0 * 0.15f64.powi(2))).exp() as f32;
            w[n + x] = (1.2 * (-(p - 0.7).powi(2) / (2.0 * 0.1f64.powi(2))).exp()) as f32;
        }
        w
    }

    #[test]
    fn reaches_the_exhaustive_optimum() {
        let m = material();
        let w = two_leds();
        let n = 60;
        // A pattern no LED setting reproduces exactly, with optima inside and on the bounds.
        for (shift, depth) in [(0.0, 0.3), (0.2, 0.1), (-0.3, 0.35)] {
            let wanted: Rgb = std::array::from_fn(|c| {
                (0..n)
                    .map(|x| {
                        let p = x as f64 / n as f64;
                        m.r_max[c] - depth * (-(p - 0.5 - shift).powi(2) / 0.02).exp()
                    })
                    .collect()
            });
            let fit = fit(&m, &w, &wanted, None, &LedFitOptions::default());
            assert!(fit.values.iter().all(|v| (0.0..=1.0).contains(v)));
            let mut best = f64::INFINITY;
            let steps = 400;
            for a in 0..=steps {
                for b in 0..=steps {
                    let v = [a as f64 / steps as f64, b as f64 / steps as f64];
                    let (_, r) = display(&m, &w, n, &v);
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

    #[test]
    fn displayed_reflectance_is_what_the_values_give() {
        let m = material();
        let w = two_leds();
        let wanted: Rgb = std::array::from_fn(|c| vec![0.5 * (m.r_max[c] + m.r_min[c]); 60]);
        let fit = fit(&m, &w, &wanted, None, &LedFitOptions::default());
        let (l, r) = display(&m, &w, 60, &fit.values);
        assert_eq!(l, fit.illuminance);
        assert_eq!(r, fit.reflectance);
    }
}
