//! The displayable reflectance (paper Sec. 3.3): the LED drive values `0 <= v_k <= 1` whose
//! UV light comes closest to a wanted reflectance pattern,
//! `min_v sum_x sum_c (r~_cx - f_c(l_x))^2`, `l = W^T v`.
//!
//! Bound-constrained Levenberg–Marquardt: Gauss–Newton steps on the variables that are free
//! (not held at a bound by the gradient), projected onto the box, with the damping raised
//! on a rejected step and lowered on an accepted one. Each step solves the K x K damped
//! normal equations: by a dense Cholesky factorisation for a few hundred LEDs, a sparse one
//! for more (an LED couples only to the LEDs whose spots overlap its own), and by
//! preconditioned conjugate gradients on the operator `W diag(d) W^T`, never formed, where
//! the spots overlap so widely that forming or factorising the matrix would cost more time
//! or memory than a few hundred products with `W`.

use std::sync::Arc;

use faer::sparse::linalg::cholesky::SymbolicCholesky;
use nalgebra::DVector;
use rayon::prelude::*;

use crate::devices::{LedWeights, PhcMaterial};
use crate::field::RgbField;

mod step;

use step::StepSystem;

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

/// From this many LEDs up, a step factorises the sparse normal matrix. An LED couples only
/// to the LEDs whose spots overlap its own, so for a dense array (thousands of LEDs behind
/// a wall) the K x K matrix is nearly all zeros and its dense factorisation, cubic in K,
/// would be most of the fit's time. Below it the dense one takes milliseconds.
pub const SPARSE_FROM_LEDS: usize = 400;

/// From this much work forming the normal matrix, `sum_x c_x^2` multiply-adds for `c_x`
/// LEDs modelled at patch x (about a second a step on two cores, and at most about 2 GiB
/// of couplings), a fit of [`SPARSE_FROM_LEDS`] or more LEDs solves its steps without
/// forming it ([`Factorisation::MatrixFree`]). Twenty thousand LEDs with spots as wide as
/// their wall would need 10^11.
pub const MOST_FORMING_WORK: u64 = 1 << 28;

/// The largest sparse Cholesky factor, in entries, a step may hold (1 GiB of values and as
/// much of row indices). A factor that would fill in beyond it sends the fit to
/// [`Factorisation::MatrixFree`] instead.
pub const MOST_FACTOR_ENTRIES: usize = 1 << 27;

/// The most memory the fit's formed normal matrix and factor take before it solves
/// without them (about 7 GiB): at most half [`MOST_FORMING_WORK`] couplings, each an index
/// in the model, a value in the normal equations, an index and a value in the step's
/// matrix and a value in its copy per damping; and the factor's values and row indices.
pub const MOST_FORMED_BYTES: u64 = (MOST_FORMING_WORK / 2) * 40 + MOST_FACTOR_ENTRIES as u64 * 16;

/// The memory per LED of a matrix-free step: its Krylov basis (one vector per iteration
/// and the next direction) and the scaling, one `f64` each.
pub const MATRIX_FREE_BYTES_PER_LED: u64 = (step::MATRIX_FREE_ITERATIONS as u64 + 2) * 8;

/// How each Levenberg–Marquardt step solves its damped normal equations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Factorisation {
    /// Dense Cholesky of the free variables' matrix.
    Dense,
    /// Supernodal sparse Cholesky (faer, in its approximate minimum degree order).
    Sparse,
    /// Jacobi-preconditioned conjugate gradients (faer's) on the damped normal operator,
    /// applied through the sparse model: memory linear in the model, whatever the overlap.
    MatrixFree,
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
    LedFitter::new(weights).fit(material, wanted, importance, initial, options)
}

/// The smallest weight, relative to the largest, the Gauss–Newton model is assembled from.
pub const MODELLED_WEIGHT: f32 = 1e-7;

/// Fits LEDs of one set of weights, again and again: which weights count at each patch,
/// how the LEDs couple and how a step is factorised are worked out once (the proposed
/// method fits every iteration, the placement every target of a round).
pub struct LedFitter<'a> {
    weights: &'a LedWeights,
    model: SparseModel,
    factorisation: Factorisation,
    /// [`MOST_FACTOR_ENTRIES`], but for tests.
    most_factor_entries: usize,
}

impl<'a> LedFitter<'a> {
    /// A fitter for `weights`.
    pub fn new(weights: &'a LedWeights) -> Self {
        let model = SparseModel::of(weights);
        let factorisation = if weights.leds() < SPARSE_FROM_LEDS {
            Factorisation::Dense
        } else if model.forming_work() > MOST_FORMING_WORK {
            Factorisation::MatrixFree
        } else {
            Factorisation::Sparse
        };
        Self::from_model(weights, model, factorisation)
    }

    #[cfg(test)]
    fn with_factorisation(weights: &'a LedWeights, factorisation: Factorisation) -> Self {
        Self::from_model(weights, SparseModel::of(weights), factorisation)
    }

    fn from_model(
        weights: &'a LedWeights,
        mut model: SparseModel,
        factorisation: Factorisation,
    ) -> Self {
        if factorisation != Factorisation::MatrixFree {
            model.couple();
        }
        Self {
            weights,
            model,
            factorisation,
            most_factor_entries: MOST_FACTOR_ENTRIES,
        }
    }

    /// How this fitter's steps are solved, by name (for reports and tests).
    pub fn solver(&self) -> &'static str {
        match self.factorisation {
            Factorisation::Dense => "dense Cholesky",
            Factorisation::Sparse => "sparse Cholesky",
            Factorisation::MatrixFree => "matrix-free conjugate gradients",
        }
    }

    /// [`fit_weighted`] with this fitter's weights.
    pub fn fit(
        &self,
        material: &PhcMaterial,
        wanted: &RgbField,
        importance: Option<&RgbField>,
        initial: Option<&[f64]>,
        options: &LedFitOptions,
    ) -> LedFit {
        let (weights, model) = (self.weights, &self.model);
        // A sparse analysis that fails or would fill in too much sends the rest of this
        // fit to the matrix-free steps.
        let mut factorisation = self.factorisation;
        let k = weights.leds();
        let values: Vec<f64> = match initial {
            Some(v) => v.iter().map(|x| x.clamp(0.0, 1.0)).collect(),
            None => vec![0.0; k],
        };
        let mut current = Iterate::of(values, material, weights, wanted, importance);
        if k == 0 {
            return current.into_fit(0);
        }
        let mut damping = 1e-3;
        let mut iterations = 0;
        // The sparse factorisation's ordering and symbolic analysis depend only on which
        // variables are free, which seldom changes from one iteration to the next.
        let mut analysed: Option<(Vec<usize>, Arc<SymbolicCholesky<usize>>)> = None;
        while iterations < options.max_iterations {
            iterations += 1;
            // Variables pinned at a bound by the gradient stay there this step.
            let values = &current.values;
            let pinned =
                |i: usize, g: f64| (values[i] <= 0.0 && g > 0.0) || (values[i] >= 1.0 && g < 0.0);
            let formed = factorisation != Factorisation::MatrixFree;
            let normal = model.normal_equations(
                material,
                &current,
                wanted,
                importance,
                &|i, g| !pinned(i, g),
                formed,
            );
            let free = &normal.free;
            if free.is_empty() {
                break;
            }
            let limit = self.most_factor_entries;
            let mut system =
                match StepSystem::new(model, &normal, factorisation, limit, &mut analysed) {
                    Some(system) => system,
                    None => {
                        factorisation = Factorisation::MatrixFree;
                        StepSystem::new(model, &normal, factorisation, limit, &mut analysed)
                            .expect("a matrix-free system always exists")
                    }
                };
            let mut accepted = false;
            for _ in 0..30 {
                let Some(step) = system.step(damping) else {
                    damping *= 4.0;
                    continue;
                };
                let mut trial = current.values.clone();
                for (p, &i) in free.iter().enumerate() {
                    trial[i] = (trial[i] + step[p]).clamp(0.0, 1.0);
                }
                let trial = Iterate::of(trial, material, weights, wanted, importance);
                if trial.cost < current.cost {
                    let decrease =
                        (current.cost - trial.cost) / current.cost.max(f64::MIN_POSITIVE);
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
}

/// The non-negligible weights the Gauss–Newton model is built from, by patch and by LED,
/// and the pattern of the normal matrix they give. All fixed for a fit; only the values
/// change.
struct SparseModel {
    /// Per patch x, `lit_by[lit_from[x]..lit_from[x + 1]]`: `(LED, w_kx)`, LEDs ascending.
    lit_from: Vec<usize>,
    lit_by: Vec<(u32, f32)>,
    /// Per LED k: `(patch x, w_kx, where (k, w_kx) is in lit_by from lit_from[x])`, patches
    /// ascending.
    lights: Vec<Vec<(u32, f32, u32)>>,
    /// Per LED i: the LEDs `j >= i` it shares a lit patch with, ascending, i itself first
    /// (column i of the normal matrix's upper triangle; the diagonal is always there,
    /// because the damping goes there). Empty until [`couple`](Self::couple), and for
    /// matrix-free fits never worked out.
    coupled: Vec<Vec<usize>>,
}

impl SparseModel {
    /// The model of `weights` above [`MODELLED_WEIGHT`] of the largest.
    fn of(weights: &LedWeights) -> Self {
        Self::new(weights, MODELLED_WEIGHT * weights.largest())
    }

    fn new(weights: &LedWeights, cutoff: f32) -> Self {
        let (k, n) = (weights.leds(), weights.patches());
        // The weights are single precision: so is the model, exactly, in half the memory
        // (matrix-free steps are bound by reading it). Its indices are 32-bit: the memory
        // check refuses a scene with 2^32 LEDs or patches long before this.
        let index = |i: usize| u32::try_from(i).expect("fewer than 2^32 LEDs and patches");
        let above = |led: usize| weights.row(led).filter(move |(_, w)| w.abs() > cutoff);
        let mut lit_from = vec![0; n + 1];
        for led in 0..k {
            for (x, _) in above(led) {
                lit_from[x + 1] += 1;
            }
        }
        for x in 0..n {
            lit_from[x + 1] += lit_from[x];
        }
        let mut next = lit_from.clone();
        let mut lit_by = vec![(0, 0.0); lit_from[n]];
        let lights: Vec<Vec<(u32, f32, u32)>> = (0..k)
            .map(|led| {
                above(led)
                    .map(|(x, w)| {
                        let at = next[x];
                        next[x] += 1;
                        lit_by[at] = (index(led), w);
                        (index(x), w, index(at - lit_from[x]))
                    })
                    .collect()
            })
            .collect();
        Self {
            lit_from,
            lit_by,
            lights,
            coupled: Vec::new(),
        }
    }

    /// The multiply-adds of forming the normal matrix once, `sum_x c_x^2` for the `c_x`
    /// LEDs modelled at patch x; also twice the most couplings it can have.
    fn forming_work(&self) -> u64 {
        self.lit_from
            .windows(2)
            .map(|pair| (pair[1] - pair[0]) as u64)
            .fold(0u64, |sum, c| sum.saturating_add(c.saturating_mul(c)))
    }

    /// Works out [`coupled`](Self::coupled), which a formed normal matrix needs.
    fn couple(&mut self) {
        let k = self.lights.len();
        let (lit_from, lit_by) = (&self.lit_from, &self.lit_by);
        self.coupled = self
            .lights
            .par_iter()
            .enumerate()
            .map_init(
                || vec![usize::MAX; k],
                |seen_by, (i, row)| {
                    let mut column = vec![i];
                    seen_by[i] = i;
                    for &(x, _, at) in row {
                        let x = x as usize;
                        for &(j, _) in &lit_by[lit_from[x] + at as usize..lit_from[x + 1]] {
                            let j = j as usize;
                            if seen_by[j] != i {
                                seen_by[j] = i;
                                column.push(j);
                            }
                        }
                    }
                    column.sort_unstable();
                    column
                },
            )
            .collect();
    }

    /// The Gauss–Newton model at `current`: `J^T res`, and the columns of
    /// `J^T J = W diag(d) W^T` (per-channel slopes times `W^T`) of the LEDs `free` keeps
    /// (given each LED and its gradient): a step moves only those. The columns are formed
    /// only when `formed` (a matrix-free step needs only `d` and the diagonal; a fit that
    /// fell back to it stops forming them).
    fn normal_equations(
        &self,
        material: &PhcMaterial,
        current: &Iterate,
        wanted: &RgbField,
        importance: Option<&RgbField>,
        free: &(dyn Fn(usize, f64) -> bool + Sync),
        formed: bool,
    ) -> NormalEquations {
        let k = self.lights.len();
        let (d, g): (Vec<f64>, Vec<f64>) = (0..self.lit_from.len() - 1)
            .map(|x| {
                let mut d = 0.0;
                let mut g = 0.0;
                for c in 0..3 {
                    let weight = importance.map_or(1.0, |i| i[c][x]);
                    let slope = material.slope(c, current.illuminance[x]);
                    d += weight * slope * slope;
                    g += weight * slope * (current.reflectance[c][x] - wanted[c][x]);
                }
                (d, g)
            })
            .unzip();
        let jt_res = DVector::from_iterator(
            k,
            self.lights.iter().map(|row| {
                row.iter()
                    .fold(0.0, |sum, &(x, w, _)| sum + f64::from(w) * g[x as usize])
            }),
        );
        let is_free: Vec<bool> = (0..k).map(|i| free(i, jt_res[i])).collect();
        let free: Vec<usize> = (0..k).filter(|&i| is_free[i]).collect();
        if !formed {
            let diagonal = free
                .par_iter()
                .map(|&i| {
                    self.lights[i]
                        .iter()
                        .map(|&(x, w, _)| d[x as usize] * f64::from(w) * f64::from(w))
                        .sum()
                })
                .collect();
            return NormalEquations {
                upper: Vec::new(),
                diagonal,
                slopes: d,
                jt_res,
                free,
            };
        }
        // Column i of the upper triangle, Gustavson's way: LED i's patches, and at each
        // the LEDs j >= i lit there. Each entry sums over the patches in ascending order.
        // A pinned LED's column is not needed (its rows are dropped from the system too).
        let upper = self
            .lights
            .par_iter()
            .zip(&self.coupled)
            .zip(&is_free)
            .map_init(
                || vec![0.0; k],
                |work, ((row, column), &free)| {
                    if !free {
                        return Vec::new();
                    }
                    for &(x, wi, at) in row {
                        let x = x as usize;
                        let dwi = d[x] * f64::from(wi);
                        let from = self.lit_from[x] + at as usize;
                        for &(j, wj) in &self.lit_by[from..self.lit_from[x + 1]] {
                            work[j as usize] += dwi * f64::from(wj);
                        }
                    }
                    column
                        .iter()
                        .map(|&j| std::mem::take(&mut work[j]))
                        .collect()
                },
            )
            .collect::<Vec<Vec<f64>>>();
        // Each column starts at its diagonal.
        let diagonal = free.iter().map(|&i| upper[i][0]).collect();
        NormalEquations {
            upper,
            diagonal,
            slopes: d,
            jt_res,
            free,
        }
    }
}

/// `J^T J` (its upper triangle, by column, for the free LEDs, when the model is coupled),
/// what it is made of, and `J^T res` at one iterate.
struct NormalEquations {
    /// Per free LED i: the values of `J^T J` at [`SparseModel::coupled`]`[i]`; empty for
    /// the others, and all empty when the model is not coupled.
    upper: Vec<Vec<f64>>,
    /// The diagonal of `J^T J` on the free LEDs, in `free`'s order.
    diagonal: Vec<f64>,
    /// Per patch, `d_x = sum_c i_cx f_c'(l_x)^2`: `J^T J = W diag(d) W^T`.
    slopes: Vec<f64>,
    jt_res: DVector<f64>,
    /// The free LEDs, ascending.
    free: Vec<usize>,
}

#[cfg(test)]
mod tests;
