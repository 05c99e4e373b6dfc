//! How the N x N form factors are stored and multiplied.
//!
//! Every forward solve is a handful of passes over this matrix, and at 84 x 60 patches a
//! pass is bound by memory bandwidth, not arithmetic. So a reciprocal matrix is kept as the
//! upper triangle of the symmetric exchange `S = diag(A) F` (half the bytes of F), packed
//! row by row over the column ranges that can be non-zero (patches of one plane never see
//! each other: the corner stores one wall-to-wall block, a quarter of F). A product reads
//! each stored entry once and uses it twice, for `S_xy x_y` and for `S_yx x_x`.

use rayon::prelude::*;
use std::ops::Range;

use super::operator::LightTransport;
use super::simd;

/// Form factors `F_xy`: the fraction of light leaving patch x that reaches patch y.
#[derive(Clone, Debug)]
pub struct FormFactors {
    n: usize,
    storage: Storage,
}

#[derive(Clone, Debug)]
enum Storage {
    Symmetric(Exchange),
    Dense(Vec<f32>),
}

/// Upper triangle of `S = diag(A) F`, packed.
#[derive(Clone, Debug)]
struct Exchange {
    areas: Vec<f64>,
    /// Column ranges that may be non-zero, one list per row group.
    group_spans: Vec<Vec<Range<usize>>>,
    /// The row group of every row.
    group_of_row: Vec<u32>,
    /// Start of every row's entries in `data` (length n + 1).
    row_start: Vec<usize>,
    data: Vec<f32>,
    /// Row ranges of about equal stored size, one per thread: each task needs its own
    /// N-long accumulator, so fewer, larger tasks move less memory.
    partition: Vec<Range<usize>>,
}

impl Exchange {
    /// The stored column ranges of row x: the group's spans clipped to columns >= x.
    fn segments(&self, x: usize) -> impl Iterator<Item = Range<usize>> + '_ {
        self.group_spans[self.group_of_row[x] as usize]
            .iter()
            .filter_map(move |span| {
                let start = span.start.max(x);
                (start < span.end).then_some(start..span.end)
            })
    }

    /// `S_xy` for x <= y.
    fn upper(&self, x: usize, y: usize) -> f32 {
        let mut offset = self.row_start[x];
        for segment in self.segments(x) {
            if segment.contains(&y) {
                return self.data[offset + y - segment.start];
            }
            offset += segment.len();
        }
        0.0
    }
}

/// A row-major square matrix being filled row by row: what [`FormFactors::build_symmetric`]
/// hands the integrator.
pub struct RowSegments<'a> {
    /// The row's index.
    pub row: usize,
    /// `(columns, values)` pairs to fill with `S_row,column`.
    pub parts: Vec<(Range<usize>, &'a mut [f32])>,
}

impl FormFactors {
    /// Builds a reciprocal matrix: `groups` are contiguous patch ranges (one per surface),
    /// `nonzero(a, b)` says whether group a can see group b, and `fill` writes the exchange
    /// `S_xy = A_x F_xy` of one row for the columns `y >= x` it is given (in parallel, rows in
    /// any order).
    pub fn build_symmetric<E: Send>(
        areas: Vec<f64>,
        groups: &[Range<usize>],
        nonzero: impl Fn(usize, usize) -> bool,
        fill: impl Fn(RowSegments<'_>) -> Result<(), E> + Sync,
    ) -> Result<Self, E> {
        let n = areas.len();
        let group_spans: Vec<Vec<Range<usize>>> = (0..groups.len())
            .map(|a| {
                let mut spans: Vec<Range<usize>> = Vec::new();
                for (b, columns) in groups.iter().enumerate() {
                    if nonzero(a, b) && !columns.is_empty() {
                        match spans.last_mut() {
                            Some(last) if last.end == columns.start => last.end = columns.end,
                            _ => spans.push(columns.clone()),
                        }
                    }
                }
                spans
            })
            .collect();
        let mut group_of_row = vec![0u32; n];
        for (g, rows) in groups.iter().enumerate() {
            group_of_row[rows.clone()].fill(g as u32);
        }
        let mut exchange = Exchange {
            areas,
            group_spans,
            group_of_row,
            row_start: Vec::with_capacity(n + 1),
            data: Vec::new(),
            partition: Vec::new(),
        };
        let mut total = 0usize;
        for x in 0..n {
            exchange.row_start.push(total);
            total += exchange.segments(x).map(|s| s.len()).sum::<usize>();
        }
        exchange.row_start.push(total);
        exchange.partition = balanced_partition(&exchange.row_start, rayon::current_num_threads());
        exchange.data = vec![0.0; total];

        // Hand every row its own disjoint slices of `data`.
        let mut rows: Vec<RowSegments<'_>> = Vec::with_capacity(n);
        {
            let mut rest: &mut [f32] = &mut exchange.data;
            for x in 0..n {
                let mut parts = Vec::new();
                for segment in exchange.group_spans[exchange.group_of_row[x] as usize]
                    .iter()
                    .filter_map(|span| {
                        let start = span.start.max(x);
                        (start < span.end).then_some(start..span.end)
                    })
                {
                    let (head, tail) = std::mem::take(&mut rest).split_at_mut(segment.len());
                    parts.push((segment, head));
                    rest = tail;
                }
                rows.push(RowSegments { row: x, parts });
            }
        }
        rows.into_par_iter().try_for_each(&fill)?;
        Ok(Self {
            n,
            storage: Storage::Symmetric(exchange),
        })
    }

    /// Wraps a dense row-major N x N matrix (e.g. one read back from `form_factors.npy`).
    /// With `areas`, the matrix is taken as reciprocal for them and stored symmetrically
    /// (from its upper triangle).
    ///
    /// # Panics
    /// If `data.len() != n * n` or `areas` has the wrong length.
    pub fn from_dense(n: usize, data: Vec<f32>, areas: Option<Vec<f64>>) -> Self {
        assert_eq!(data.len(), n * n, "form factor matrix must be {n} x {n}");
        match areas {
            None => Self {
                n,
                storage: Storage::Dense(data),
            },
            Some(areas) => {
                assert_eq!(areas.len(), n, "one area per patch");
                let scaled = areas.clone();
                let all_rows = 0..n;
                let whole = std::slice::from_ref(&all_rows);
                Self::build_symmetric::<()>(
                    areas,
                    whole,
                    |_, _| true,
                    |row| {
                        for (columns, values) in row.parts {
                            for (y, v) in columns.zip(values.iter_mut()) {
                                *v = (f64::from(data[row.row * n + y]) * scaled[row.row]) as f32;
                            }
                        }
                        Ok(())
                    },
                )
                .expect("infallible")
            }
        }
    }

    /// Entry `F_xy`.
    pub fn get(&self, x: usize, y: usize) -> f32 {
        match &self.storage {
            Storage::Dense(d) => d[x * self.n + y],
            Storage::Symmetric(s) => {
                let exchange = s.upper(x.min(y), x.max(y));
                (f64::from(exchange) / s.areas[x]) as f32
            }
        }
    }

    /// The whole matrix F, dense and row-major (what `form_factors.npy` holds).
    pub fn to_dense(&self) -> Vec<f32> {
        let n = self.n;
        match &self.storage {
            Storage::Dense(d) => d.clone(),
            Storage::Symmetric(s) => {
                let mut dense = vec![0.0f32; n * n];
                for x in 0..n {
                    let mut offset = s.row_start[x];
                    for segment in s.segments(x) {
                        let values = &s.data[offset..offset + segment.len()];
                        for (y, &v) in segment.clone().zip(values) {
                            let v = f64::from(v);
                            dense[x * n + y] = (v / s.areas[x]) as f32;
                            dense[y * n + x] = (v / s.areas[y]) as f32;
                        }
                        offset += segment.len();
                    }
                }
                dense
            }
        }
    }

    /// Bytes a dense N x N `f32` matrix of `patches` patches takes (what export writes and
    /// the upper bound of what is stored).
    pub fn dense_bytes(patches: u64) -> u128 {
        u128::from(patches) * u128::from(patches) * std::mem::size_of::<f32>() as u128
    }
}

impl LightTransport for FormFactors {
    fn n(&self) -> usize {
        self.n
    }

    fn areas(&self) -> Option<&[f64]> {
        match &self.storage {
            Storage::Symmetric(s) => Some(&s.areas),
            Storage::Dense(_) => None,
        }
    }

    fn apply_rgb(&self, x: [&[f64]; 3], out: [&mut [f64]; 3]) {
        let n = self.n;
        assert!(x.iter().all(|v| v.len() == n) && out.iter().all(|v| v.len() == n));
        match &self.storage {
            Storage::Dense(d) => dense_product(d, n, x, out),
            Storage::Symmetric(s) => {
                let [o0, o1, o2] = out;
                symmetric_product(s, n, x, [&mut *o0, &mut *o1, &mut *o2]);
                for o in [o0, o1, o2] {
                    for (v, a) in o.iter_mut().zip(&s.areas) {
                        *v /= a;
                    }
                }
            }
        }
    }

    fn apply_exchange_rgb(&self, x: [&[f64]; 3], out: [&mut [f64]; 3]) -> Option<()> {
        match &self.storage {
            Storage::Dense(_) => None,
            Storage::Symmetric(s) => {
                symmetric_product(s, self.n, x, out);
                Some(())
            }
        }
    }

    fn stored_bytes(&self) -> usize {
        std::mem::size_of::<f32>()
            * match &self.storage {
                Storage::Dense(d) => d.len(),
                Storage::Symmetric(s) => s.data.len(),
            }
    }
}

fn dense_product(d: &[f32], n: usize, x: [&[f64]; 3], out: [&mut [f64]; 3]) {
    const ROWS_PER_TASK: usize = 32;
    let [o0, o1, o2] = out;
    o0.par_chunks_mut(ROWS_PER_TASK)
        .zip(o1.par_chunks_mut(ROWS_PER_TASK))
        .zip(o2.par_chunks_mut(ROWS_PER_TASK))
        .enumerate()
        .for_each(|(task, ((c0, c1), c2))| {
            for k in 0..c0.len() {
                let row = task * ROWS_PER_TASK + k;
                let r = simd::dot3(&d[row * n..(row + 1) * n], x);
                c0[k] = r[0];
                c1[k] = r[1];
                c2[k] = r[2];
            }
        });
}

/// `out = S x` from the packed upper triangle: each task accumulates into its own buffer
/// (the transposed half scatters into rows other tasks own), and the buffers are summed.
fn symmetric_product(s: &Exchange, n: usize, x: [&[f64]; 3], out: [&mut [f64]; 3]) {
    let partials: Vec<[Vec<f64>; 3]> = s
        .partition
        .par_iter()
        .map(|rows| {
            let mut acc: [Vec<f64>; 3] = std::array::from_fn(|_| vec![0.0; n]);
            for row in rows.clone() {
                let xi = [x[0][row], x[1][row], x[2][row]];
                let mut offset = s.row_start[row];
                let mut dot = [0.0; 3];
                for segment in s.segments(row) {
                    let mut values = &s.data[offset..offset + segment.len()];
                    offset += segment.len();
                    let mut columns = segment;
                    if columns.start == row {
                        // The diagonal counts once, not once per triangle.
                        let d = f64::from(values[0]);
                        for c in 0..3 {
                            dot[c] += d * xi[c];
                        }
                        values = &values[1..];
                        columns.start += 1;
                    }
                    let [a0, a1, a2] = &mut acc;
                    let part = simd::dot_axpy3(
                        values,
                        [
                            &x[0][columns.clone()],
                            &x[1][columns.clone()],
                            &x[2][columns.clone()],
                        ],
                        xi,
                        [
                            &mut a0[columns.clone()],
                            &mut a1[columns.clone()],
                            &mut a2[columns.clone()],
                        ],
                    );
                    for c in 0..3 {
                        dot[c] += part[c];
                    }
                }
                for c in 0..3 {
                    acc[c][row] += dot[c];
                }
            }
            acc
        })
        .collect();
    let [o0, o1, o2] = out;
    for (c, o) in [o0, o1, o2].into_iter().enumerate() {
        o.fill(0.0);
        for partial in &partials {
            for (v, p) in o.iter_mut().zip(&partial[c]) {
                *v += p;
            }
        }
    }
}

/// Splits rows `0..n` (with `row_start` their cumulative sizes) into at most `parts`
/// contiguous ranges of about equal stored size.
fn balanced_partition(row_start: &[usize], parts: usize) -> Vec<Range<usize>> {
    let n = row_start.len() - 1;
    let total = row_start[n];
    let parts = parts.max(1);
    let mut out = Vec::with_capacity(parts);
    let mut start = 0;
    for p in 1..=parts {
        let goal = total * p / parts;
        let mut end = start;
        while end < n && (row_start[end + 1] <= goal || p == parts) {
            end += 1;
        }
        if end > start {
            out.push(start..end);
            start = end;
        }
    }
    if start < n {
        out.push(start..n);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reciprocal(n: usize) -> (Vec<f32>, Vec<f64>) {
        let areas: Vec<f64> = (0..n).map(|x| 1.0 + (x % 3) as f64).collect();
        let mut f = vec![0.0f32; n * n];
        for x in 0..n {
            for y in 0..n {
                let s = 0.01 / (1.0 + (x as f64 - y as f64).abs());
                f[x * n + y] = (s / areas[x]) as f32;
            }
        }
        (f, areas)
    }

    #[test]
    fn symmetric_and_dense_products_agree() {
        let n = 37;
        let (f, areas) = reciprocal(n);
        let dense = FormFactors::from_dense(n, f.clone(), None);
        let symmetric = FormFactors::from_dense(n, f, Some(areas));
        let x: [Vec<f64>; 3] =
            std::array::from_fn(|c| (0..n).map(|j| (j * (c + 1)) as f64 - 5.0).collect());
        let mut a: [Vec<f64>; 3] = std::array::from_fn(|_| vec![0.0; n]);
        let mut b = a.clone();
        {
            let [a0, a1, a2] = &mut a;
            dense.apply_rgb([&x[0], &x[1], &x[2]], [a0, a1, a2]);
            let [b0, b1, b2] = &mut b;
            symmetric.apply_rgb([&x[0], &x[1], &x[2]], [b0, b1, b2]);
        }
        for c in 0..3 {
            for j in 0..n {
                assert!((a[c][j] - b[c][j]).abs() <= 1e-6 * a[c][j].abs().max(1.0));
            }
        }
        let back = symmetric.to_dense();
        for (p, q) in back.iter().zip(dense.to_dense()) {
            assert!((p - q).abs() <= 1e-6 * q.abs());
        }
    }

    #[test]
    fn partition_covers_every_row_once() {
        let row_start: Vec<usize> = (0..=100).map(|x| x * (201 - x) / 2).collect();
        let parts = balanced_partition(&row_start, 7);
        assert_eq!(parts.first().unwrap().start, 0);
        assert_eq!(parts.last().unwrap().end, 100);
        assert!(parts.windows(2).all(|w| w[0].end == w[1].start));
    }
}
