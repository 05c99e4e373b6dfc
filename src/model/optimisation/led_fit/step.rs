//! The Levenberg–Marquardt step of the LED fit: its damped normal equations on the free
//! LEDs, solved by a dense or a sparse Cholesky factorisation of the formed matrix, or
//! matrix-free by conjugate gradients on the operator it is made of, from one Krylov basis
//! for every damping the step tries.

use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{SymbolicCholesky, factorize_symbolic_cholesky};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, Par, Side};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::{Factorisation, NormalEquations, SparseModel};

/// The relative residual at which a matrix-free step counts as solved: small systems (the
/// last free LEDs of a fit) are solved as exactly as a factorisation would, so the fit
/// ends where the formed ones do (`every_solver_takes_the_same_steps`).
const MATRIX_FREE_TOLERANCE: f64 = 1e-10;

/// The most conjugate-gradient iterations (Lanczos steps) of one matrix-free step: a
/// truncated Newton step. Conjugate gradients from zero lower the damped quadratic model
/// at every iteration, first along the directions that lower it most, and the cost test
/// judges the step; as LEDs settle at their bounds the free system shrinks and is solved
/// to the tolerance. On 10,030 LEDs with 6 mm spots behind one wall of the corner (42 x 60
/// patches) a fit took 81 s with 500, 6.2 s with 50, to the same cost in every digit. A
/// `proposed` run on the corner behind 2 x 2,520 such LEDs: 106 s with 20 (most fits then
/// ran to their iteration limit), 136 s with 50, 250 s with 100, MSE 7.95 each (faer's
/// conjugate gradients, before [`Krylov`]).
pub(super) const MATRIX_FREE_ITERATIONS: usize = 50;

/// One iteration's damped normal equations on its free variables, ready to be solved for
/// any damping: `(A + damping (diag(A) + 1e-12)) step = -J^T res`.
pub(super) enum StepSystem<'a> {
    Dense {
        matrix: DMatrix<f64>,
        rhs: DVector<f64>,
    },
    Sparse(Box<SparseSystem>),
    MatrixFree(MatrixFreeSystem<'a>),
}

/// [`StepSystem::Sparse`]: the lower triangle of the free variables' matrix (in `free`'s
/// order) by column, and its symbolic factorisation (shared by every damping tried).
pub(super) struct SparseSystem {
    pattern: SymbolicSparseColMat<usize>,
    values: Vec<f64>,
    symbolic: Arc<SymbolicCholesky<usize>>,
    rhs: faer::Mat<f64>,
}

/// [`StepSystem::MatrixFree`]: the model and this iteration's slopes the operator is
/// applied from, and the Krylov basis every damping tried shares.
pub(super) struct MatrixFreeSystem<'a> {
    model: &'a SparseModel,
    normal: &'a NormalEquations,
    /// Per LED, its place in `normal.free`, or `usize::MAX` when it is pinned.
    index_of: Vec<usize>,
    /// `-J^T res` on the free LEDs.
    rhs: Vec<f64>,
    /// Built by the first step asked for.
    krylov: Option<Krylov>,
}

impl<'a> StepSystem<'a> {
    /// The system of one iteration, `None` when the sparse analysis fails or its factor
    /// would hold more than `most_factor_entries` (a matrix-free one always exists).
    pub(super) fn new(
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
                rhs: free.iter().map(|&i| -normal.jt_res[i]).collect(),
                krylov: None,
            })),
        }
    }

    /// The Levenberg–Marquardt step on the free variables (in `free`'s order), `None` when
    /// the damped matrix is not positive definite.
    pub(super) fn step(&mut self, damping: f64) -> Option<DVector<f64>> {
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
    /// The truncated conjugate-gradient step for `damping`, from this iteration's Krylov
    /// basis, extended only as far as this damping needs.
    fn step(&mut self, damping: f64) -> Option<DVector<f64>> {
        let mut krylov = match self.krylov.take() {
            Some(krylov) => krylov,
            None => Krylov::start(&self.normal.diagonal, self.rhs.as_slice()),
        };
        let step = loop {
            let Some(coefficients) = krylov.coefficients(damping) else {
                break None;
            };
            let steps = krylov.alpha.len();
            if krylov.exhausted
                || steps >= MATRIX_FREE_ITERATIONS
                || krylov.residual(&coefficients) <= MATRIX_FREE_TOLERANCE * krylov.rhs_norm
            {
                break Some(krylov.solution(&coefficients));
            }
            if !krylov.extend(|q| self.normal_product(q)) {
                break None;
            }
        };
        self.krylov = Some(krylov);
        step
    }

    /// `W_F diag(d) W_F^T s` on the free LEDs, applied by patch then by LED (both in
    /// parallel, without races), never formed.
    fn normal_product(&self, s: &[f64]) -> Vec<f64> {
        let MatrixFreeSystem {
            model,
            normal,
            index_of,
            ..
        } = self;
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
                let sum: f64 = by
                    .iter()
                    .map(|&(led, w)| f64::from(w) * every[led as usize])
                    .sum();
                normal.slopes[x] * sum
            })
            .collect();
        normal
            .free
            .par_iter()
            .map(|&i| {
                model.lights[i]
                    .iter()
                    .map(|&(x, w, _)| f64::from(w) * lit[x as usize])
                    .sum()
            })
            .collect()
    }
}

/// The Krylov basis of one iteration's normal matrix `A`, shared by every damping the
/// cost test tries (multi-shift conjugate gradients).
///
/// With `D = diag(A) + 1e-12` and `S = D^(-1/2)`, the damped system
/// `(A + damping D) step = b` is `(S A S + damping I) y = S b`, `step = S y`: one Krylov
/// space serves every damping. Lanczos builds its orthonormal basis `Q` and tridiagonal
/// `T` once; the Jacobi-preconditioned conjugate-gradient iterate after `m` steps for any
/// damping is `S Q_m (T_m + damping I)^(-1) |S b| e_1`, a tridiagonal solve. A step the
/// cost test rejects then costs no product (faer's conjugate gradients started over for
/// each damping: on 10,030 LEDs of one wall most iterations tried two to eight). The
/// basis is reorthogonalised in full, so it stays a basis where plain conjugate gradients
/// lose orthogonality; it holds at most [`MATRIX_FREE_ITERATIONS`] + 1 vectors.
struct Krylov {
    /// `S`, per free LED.
    scale: Vec<f64>,
    /// `q_1 .. q_(m+1)`: the last is the next direction (absent once exhausted).
    basis: Vec<Vec<f64>>,
    /// The diagonal of `T_m`.
    alpha: Vec<f64>,
    /// `beta[j]` couples `q_(j+1)` and `q_(j+2)`: the off-diagonal of `T_m`, and last the
    /// coupling to the next direction.
    beta: Vec<f64>,
    /// `|S b|`.
    start_norm: f64,
    /// `|b|`, which the tolerance is relative to.
    rhs_norm: f64,
    /// The basis spans an invariant subspace: the solution in it is exact.
    exhausted: bool,
}

impl Krylov {
    fn start(diagonal: &[f64], rhs: &[f64]) -> Self {
        let scale: Vec<f64> = diagonal.iter().map(|a| 1.0 / (a + 1e-12).sqrt()).collect();
        let scaled: Vec<f64> = rhs.iter().zip(&scale).map(|(b, s)| b * s).collect();
        let start_norm = norm(&scaled);
        let exhausted = start_norm == 0.0;
        Self {
            basis: if exhausted {
                Vec::new()
            } else {
                vec![scaled.iter().map(|v| v / start_norm).collect()]
            },
            scale,
            alpha: Vec::new(),
            beta: Vec::new(),
            start_norm,
            rhs_norm: norm(rhs),
            exhausted,
        }
    }

    /// One Lanczos step with `product(q) = A q`; false when it gives no finite direction.
    fn extend(&mut self, product: impl Fn(&[f64]) -> Vec<f64>) -> bool {
        let q = self
            .basis
            .last()
            .expect("an unexhausted basis has a next direction");
        let scaled: Vec<f64> = q.iter().zip(&self.scale).map(|(v, s)| v * s).collect();
        let mut w: Vec<f64> = product(&scaled)
            .iter()
            .zip(&self.scale)
            .map(|(v, s)| v * s)
            .collect();
        let alpha = dot(q, &w);
        // Twice (Gram–Schmidt's "twice is enough"), against the whole basis.
        for _ in 0..2 {
            for q in &self.basis {
                let along = dot(q, &w);
                w.iter_mut().zip(q).for_each(|(w, q)| *w -= along * q);
            }
        }
        let beta = norm(&w);
        if !(alpha.is_finite() && beta.is_finite()) {
            return false;
        }
        self.alpha.push(alpha);
        self.beta.push(beta);
        // Relative to the largest Ritz value so far (the scaled matrix is of order one).
        let size = self.alpha.iter().fold(alpha.abs(), |m, a| m.max(a.abs()));
        if beta <= 1e-14 * size {
            self.exhausted = true;
        } else {
            w.iter_mut().for_each(|v| *v /= beta);
            self.basis.push(w);
        }
        true
    }

    /// `(T_m + damping I)^(-1) |S b| e_1` by the Thomas algorithm (the matrix is
    /// positive definite, so it needs no pivoting); `None` when it is not.
    fn coefficients(&self, damping: f64) -> Option<Vec<f64>> {
        let m = self.alpha.len();
        let mut diagonal = Vec::with_capacity(m);
        let mut value = Vec::with_capacity(m);
        for j in 0..m {
            let (mut d, mut v) = (
                self.alpha[j] + damping,
                if j == 0 { self.start_norm } else { 0.0 },
            );
            if j > 0 {
                let factor = self.beta[j - 1] / diagonal[j - 1];
                d -= factor * self.beta[j - 1];
                v -= factor * value[j - 1];
            }
            if !(d > 0.0 && d.is_finite()) {
                return None;
            }
            diagonal.push(d);
            value.push(v);
        }
        let mut z = vec![0.0; m];
        for j in (0..m).rev() {
            let next = if j + 1 < m {
                self.beta[j] * z[j + 1]
            } else {
                0.0
            };
            z[j] = (value[j] - next) / diagonal[j];
        }
        Some(z)
    }

    /// `|b - (A + damping D) step|` of the step with these coefficients:
    /// `beta_m |z_m| |S^(-1) q_(m+1)|`, no product needed.
    fn residual(&self, z: &[f64]) -> f64 {
        match (z.last(), self.beta.last(), self.basis.last()) {
            (Some(z), Some(beta), Some(next)) if !self.exhausted => {
                let unscaled = next.iter().zip(&self.scale).map(|(q, s)| (q / s).powi(2));
                beta * z.abs() * unscaled.sum::<f64>().sqrt()
            }
            (None, ..) => self.rhs_norm,
            _ => 0.0,
        }
    }

    /// `S Q_m z`.
    fn solution(&self, z: &[f64]) -> DVector<f64> {
        let mut y = vec![0.0; self.scale.len()];
        for (q, &c) in self.basis.iter().zip(z) {
            y.iter_mut().zip(q).for_each(|(y, q)| *y += c * q);
        }
        DVector::from_iterator(y.len(), y.iter().zip(&self.scale).map(|(y, s)| y * s))
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}
