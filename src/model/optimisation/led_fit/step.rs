//! The Levenberg–Marquardt step of the LED fit: its damped normal equations on the free
//! LEDs, solved by a dense or a sparse Cholesky factorisation of the formed matrix, or
//! matrix-free by conjugate gradients on the operator it is made of.

use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::matrix_free::conjugate_gradient::{
    CgError, CgParams, conjugate_gradient, conjugate_gradient_scratch,
};
use faer::matrix_free::{InitialGuessStatus, LinOp};
use faer::sparse::linalg::cholesky::{SymbolicCholesky, factorize_symbolic_cholesky};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{ColRef, Conj, MatMut, MatRef, Par, Side};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::{Factorisation, NormalEquations, SparseModel};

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
/// applied from.
pub(super) struct MatrixFreeSystem<'a> {
    model: &'a SparseModel,
    normal: &'a NormalEquations,
    /// Per LED, its place in `normal.free`, or `usize::MAX` when it is pinned.
    index_of: Vec<usize>,
    rhs: faer::Mat<f64>,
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
                rhs: rhs(),
            })),
        }
    }

    /// The Levenberg–Marquardt step on the free variables (in `free`'s order), `None` when
    /// the damped matrix is not positive definite.
    pub(super) fn step(&self, damping: f64) -> Option<DVector<f64>> {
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
