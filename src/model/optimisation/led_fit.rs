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

use faer::dyn_stack::StackReq;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::matrix_free::conjugate_gradient::{
    CgError, CgParams, conjugate_gradient, conjugate_gradient_scratch,
};
use faer::matrix_free::{InitialGuessStatus, LinOp};
use faer::sparse::linalg::cholesky::{SymbolicCholesky, factorize_symbolic_cholesky};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{ColRef, Conj, MatMut, MatRef, Par, Side};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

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

/// The relative residual at which a matrix-free step counts as solved: small systems (the
/// last free LEDs of a fit) are solved as exactly as a factorisation would, so the fit
/// ends where the formed ones do (`every_solver_takes_the_same_steps`).
const MATRIX_FREE_TOLERANCE: f64 = 1e-10;

/// The most conjugate-gradient iterations of one matrix-free step: a truncated Newton
/// step. Conjugate gradients from zero lower the damped quadratic model at every
/// iteration, first along the directions that lower it most, and the cost test judges the
/// step; as LEDs settle at their bounds the free system shrinks and is solved to the
/// tolerance. On 10,030 LEDs with 6 mm spots behind one wall of the corner (42 x 60
/// patches) a fit took 81 s with 500, 6.2 s with 50, to the same cost in every digit. A
/// `proposed` run on the corner behind 2 x 2,520 such LEDs: 106 s with 20 (most fits then
/// ran to their iteration limit), 136 s with 50, 250 s with 100, MSE 7.95 each.
const MATRIX_FREE_ITERATIONS: usize = 50;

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
        let model = SparseModel::new(weights, MODELLED_WEIGHT * weights.largest());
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
        let model = SparseModel::new(weights, MODELLED_WEIGHT * weights.largest());
        Self::from_model(weights, model, factorisation)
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
            let normal = model.normal_equations(material, &current, wanted, importance, &|i, g| {
                !pinned(i, g)
            });
            let free = &normal.free;
            if free.is_empty() {
                break;
            }
            let limit = self.most_factor_entries;
            let system = match StepSystem::new(model, &normal, factorisation, limit, &mut analysed)
            {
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
    lit_by: Vec<(usize, f64)>,
    /// Per LED k: `(patch x, w_kx, where (k, w_kx) is in lit_by)`, patches ascending.
    lights: Vec<Vec<(usize, f64, usize)>>,
    /// Per LED i: the LEDs `j >= i` it shares a lit patch with, ascending, i itself first
    /// (column i of the normal matrix's upper triangle; the diagonal is always there,
    /// because the damping goes there). Empty until [`couple`](Self::couple), and for
    /// matrix-free fits never worked out.
    coupled: Vec<Vec<usize>>,
}

impl SparseModel {
    fn new(weights: &LedWeights, cutoff: f32) -> Self {
        let (k, n) = (weights.leds(), weights.patches());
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
        let lights: Vec<Vec<(usize, f64, usize)>> = (0..k)
            .map(|led| {
                above(led)
                    .map(|(x, w)| {
                        let (at, w) = (next[x], f64::from(w));
                        next[x] += 1;
                        lit_by[at] = (led, w);
                        (x, w, at)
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
                        for &(j, _) in &lit_by[at..lit_from[x + 1]] {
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
    /// (given each LED and its gradient): a step moves only those.
    fn normal_equations(
        &self,
        material: &PhcMaterial,
        current: &Iterate,
        wanted: &RgbField,
        importance: Option<&RgbField>,
        free: &(dyn Fn(usize, f64) -> bool + Sync),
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
            self.lights
                .iter()
                .map(|row| row.iter().fold(0.0, |sum, &(x, w, _)| sum + w * g[x])),
        );
        let is_free: Vec<bool> = (0..k).map(|i| free(i, jt_res[i])).collect();
        let free: Vec<usize> = (0..k).filter(|&i| is_free[i]).collect();
        if self.coupled.is_empty() {
            let diagonal = free
                .par_iter()
                .map(|&i| self.lights[i].iter().map(|&(x, w, _)| d[x] * w * w).sum())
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
                        let dwi = d[x] * wi;
                        for &(j, wj) in &self.lit_by[at..self.lit_from[x + 1]] {
                            work[j] += dwi * wj;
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

/// One iteration's damped normal equations on its free variables, ready to be solved for
/// any damping: `(A + damping (diag(A) + 1e-12)) step = -J^T res`.
enum StepSystem<'a> {
    Dense {
        matrix: DMatrix<f64>,
        rhs: DVector<f64>,
    },
    Sparse(Box<SparseSystem>),
    MatrixFree(MatrixFreeSystem<'a>),
}

/// [`StepSystem::Sparse`]: the lower triangle of the free variables' matrix (in `free`'s
/// order) by column, and its symbolic factorisation (shared by every damping tried).
struct SparseSystem {
    pattern: SymbolicSparseColMat<usize>,
    values: Vec<f64>,
    symbolic: Arc<SymbolicCholesky<usize>>,
    rhs: faer::Mat<f64>,
}

/// [`StepSystem::MatrixFree`]: the model and this iteration's slopes the operator is
/// applied from.
struct MatrixFreeSystem<'a> {
    model: &'a SparseModel,
    normal: &'a NormalEquations,
    /// Per LED, its place in `normal.free`, or `usize::MAX` when it is pinned.
    index_of: Vec<usize>,
    rhs: faer::Mat<f64>,
}

impl<'a> StepSystem<'a> {
    /// The system of one iteration, `None` when the sparse analysis fails or its factor
    /// would hold more than `most_factor_entries` (a matrix-free one always exists).
    fn new(
        model: &'a SparseModel,
        normal: &'a NormalEquations,
        factorisation: Factorisation,
        most_factor_entries: usize,
        analysed: &mut Option<(Vec<usize>, Arc<SymbolicCholesky<usize>>)>,
    ) -> Option<Self> {
        let free = &normal.free;
        let column = |i: usize| {
            model.coupled[i]
                .iter()
                .copied()
                .zip(normal.upper[i].iter().copied())
        };
        let m = free.len();
        let mut index_of = vec![usize::MAX; model.lights.len()];
        for (p, &i) in free.iter().enumerate() {
            index_of[i] = p;
        }
        let rhs = || faer::Mat::from_fn(m, 1, |p, _| -normal.jt_res[free[p]]);
        match factorisation {
            Factorisation::Dense => {
                let mut matrix = DMatrix::zeros(m, m);
                for (p, &i) in free.iter().enumerate() {
                    for (j, value) in column(i) {
                        let q = index_of[j];
                        if q != usize::MAX {
                            matrix[(p, q)] = value;
                            matrix[(q, p)] = value;
                        }
                    }
                }
                let rhs = DVector::from_fn(m, |p, _| -normal.jt_res[free[p]]);
                Some(StepSystem::Dense { matrix, rhs })
            }
            Factorisation::Sparse => {
                // `free` ascends, so column p holds LED free[p]'s couplings to later free
                // LEDs in ascending rows, its diagonal first: the lower triangle as it is.
                let mut column_starts = Vec::with_capacity(m + 1);
                let mut rows = Vec::new();
                let mut values = Vec::new();
                for &i in free {
                    column_starts.push(rows.len());
                    for (j, value) in column(i) {
                        let q = index_of[j];
                        if q != usize::MAX {
                            rows.push(q);
                            values.push(value);
                        }
                    }
                }
                column_starts.push(rows.len());
                let pattern = SymbolicSparseColMat::new_checked(m, m, column_starts, None, rows);
                let symbolic = match analysed.take() {
                    Some((previous, symbolic)) if previous == *free => symbolic,
                    _ => Arc::new(
                        factorize_symbolic_cholesky(
                            pattern.as_ref(),
                            Side::Lower,
                            Default::default(),
                            Default::default(),
                        )
                        .ok()?,
                    ),
                };
                if symbolic.len_val() > most_factor_entries {
                    return None;
                }
                *analysed = Some((free.to_vec(), symbolic.clone()));
                Some(StepSystem::Sparse(Box::new(SparseSystem {
                    pattern,
                    values,
                    symbolic,
                    rhs: rhs(),
                })))
            }
            Factorisation::MatrixFree => Some(StepSystem::MatrixFree(MatrixFreeSystem {
                model,
                normal,
                index_of,
                rhs: rhs(),
            })),
        }
    }

    /// The Levenberg–Marquardt step on the free variables (in `free`'s order), `None` when
    /// the damped matrix is not positive definite.
    fn step(&self, damping: f64) -> Option<DVector<f64>> {
        match self {
            StepSystem::Dense { matrix, rhs } => {
                let mut a = matrix.clone();
                for p in 0..a.nrows() {
                    a[(p, p)] += damping * (matrix[(p, p)] + 1e-12);
                }
                Some(a.cholesky()?.solve(rhs))
            }
            StepSystem::Sparse(system) => {
                let mut values = system.values.clone();
                for &start in &system.pattern.col_ptr()[..system.rhs.nrows()] {
                    values[start] += damping * (system.values[start] + 1e-12);
                }
                let matrix = SparseColMatRef::new(system.pattern.as_ref(), &values);
                // Sequential: the supernodes of an LED array are small, and faer's parallel
                // factorisation of them was slower than one thread (the fits of a
                // placement run in parallel anyway).
                let symbolic = &system.symbolic;
                let mut factor = vec![0.0; symbolic.len_val()];
                let mut workspace = MemBuffer::try_new(
                    symbolic
                        .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                        .or(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq)),
                )
                .ok()?;
                let llt = symbolic
                    .factorize_numeric_llt(
                        &mut factor,
                        matrix,
                        Side::Lower,
                        Default::default(),
                        Par::Seq,
                        MemStack::new(&mut workspace),
                        Default::default(),
                    )
                    .ok()?;
                let mut solution = system.rhs.clone();
                llt.solve_in_place_with_conj(
                    Conj::No,
                    solution.as_mut(),
                    Par::Seq,
                    MemStack::new(&mut workspace),
                );
                Some(DVector::from_fn(solution.nrows(), |p, _| solution[(p, 0)]))
            }
            StepSystem::MatrixFree(system) => system.step(damping),
        }
    }
}

impl MatrixFreeSystem<'_> {
    fn step(&self, damping: f64) -> Option<DVector<f64>> {
        let operator = DampedNormal {
            system: self,
            shift: self
                .normal
                .diagonal
                .iter()
                .map(|a| damping * (a + 1e-12))
                .collect(),
        };
        let inverse: Vec<f64> = self
            .normal
            .diagonal
            .iter()
            .zip(&operator.shift)
            .map(|(a, shift)| 1.0 / (a + shift))
            .collect();
        let jacobi = ColRef::from_slice(&inverse).as_diagonal();
        let m = inverse.len();
        let mut solution = faer::Mat::<f64>::zeros(m, 1);
        let mut workspace =
            MemBuffer::try_new(conjugate_gradient_scratch(jacobi, &operator, 1, Par::Seq)).ok()?;
        let params = CgParams {
            // Not `Zero`: faer 0.24 then leaves the first residual unset (it must be the
            // right-hand side); from the zero start it costs one more product.
            initial_guess: InitialGuessStatus::MaybeNonZero,
            rel_tolerance: MATRIX_FREE_TOLERANCE,
            max_iters: MATRIX_FREE_ITERATIONS,
            ..Default::default()
        };
        let result = conjugate_gradient(
            solution.as_mut(),
            jacobi,
            &operator,
            self.rhs.as_ref(),
            params,
            |_| {},
            Par::Seq,
            MemStack::new(&mut workspace),
        );
        match result {
            // Conjugate gradients from zero lower the quadratic model at every iteration:
            // an unconverged iterate is still a step the cost test can take.
            Ok(_) | Err(CgError::NoConvergence { .. }) => {}
            Err(_) => return None,
        }
        Some(DVector::from_fn(m, |p, _| solution[(p, 0)]))
    }
}

/// The damped normal matrix of one iteration as an operator on the free LEDs,
/// `s -> W_F diag(d) W_F^T s + shift * s`, applied by patch then by LED (both in
/// parallel, without races) and never formed.
struct DampedNormal<'a> {
    system: &'a MatrixFreeSystem<'a>,
    /// Per free LED, `damping (diag(A) + 1e-12)`.
    shift: Vec<f64>,
}

impl std::fmt::Debug for DampedNormal<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DampedNormal")
            .field("free", &self.shift.len())
            .finish_non_exhaustive()
    }
}

impl LinOp<f64> for DampedNormal<'_> {
    fn apply_scratch(&self, _rhs_ncols: usize, _par: Par) -> StackReq {
        StackReq::EMPTY
    }

    fn nrows(&self) -> usize {
        self.shift.len()
    }

    fn ncols(&self) -> usize {
        self.shift.len()
    }

    fn apply(&self, mut out: MatMut<'_, f64>, rhs: MatRef<'_, f64>, _par: Par, _: &mut MemStack) {
        let MatrixFreeSystem {
            model,
            normal,
            index_of,
            ..
        } = self.system;
        let m = self.shift.len();
        for column in 0..rhs.ncols() {
            let s: Vec<f64> = (0..m).map(|p| rhs[(p, column)]).collect();
            // Every LED's entry, zero where it is pinned: the sum by patch then needs no
            // branch (a test per weight, free or not, took four fifths of the product).
            let every: Vec<f64> = index_of
                .iter()
                .map(|&p| if p == usize::MAX { 0.0 } else { s[p] })
                .collect();
            let lit: Vec<f64> = (0..model.lit_from.len() - 1)
                .into_par_iter()
                .map(|x| {
                    let by = &model.lit_by[model.lit_from[x]..model.lit_from[x + 1]];
                    let sum: f64 = by.iter().map(|&(led, w)| w * every[led]).sum();
                    normal.slopes[x] * sum
                })
                .collect();
            let product: Vec<f64> = normal
                .free
                .par_iter()
                .enumerate()
                .map(|(p, &i)| {
                    let sum: f64 = model.lights[i].iter().map(|&(x, w, _)| w * lit[x]).sum();
                    sum + self.shift[p] * s[p]
                })
                .collect();
            for (p, value) in product.into_iter().enumerate() {
                out[(p, column)] = value;
            }
        }
    }

    fn conj_apply(
        &self,
        out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        par: Par,
        stack: &mut MemStack,
    ) {
        // Real and symmetric.
        self.apply(out, rhs, par, stack);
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
            let fit = LedFitter::with_factorisation(&w, factorisation)
                .fit(&m, &wanted, None, None, &options);
            let cost = |v: &[f64]| cost_of(&display(&m, &w, v).1, &wanted, None);
            assert!((cost(&fit.values) - fit.cost).abs() <= 1e-12 * fit.cost.max(1e-300));
            let what = format!("{factorisation:?}");
            let (interior, at_bounds) =
                check_stationary(&cost, &fit.values, 0..w.leds(), 1e-6, &what);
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
    /// matrix-free one to its tolerance).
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
        let mut model = SparseModel::new(&w, MODELLED_WEIGHT * w.largest());
        model.couple();
        let current = Iterate::of(start, &m, &w, &wanted, Some(&importance));
        let normal =
            model.normal_equations(&m, &current, &wanted, Some(&importance), &|k, _| k % 4 != 1);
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
        assert!((&steps[0] - &steps[2]).amax() <= 1e-7 * scale);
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
}
