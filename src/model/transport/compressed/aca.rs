//! Adaptive cross approximation (Bebendorf 2000) with partial pivoting: a low-rank
//! `U V^T` of an m x n block built from a few of its rows and columns, so that a far-field
//! block costs `O(k (m + n))` entries of the exact pair integrator instead of `m n`.
//!
//! The stopping rule is the usual one: stop when the newest cross `|u_k| |v_k|` falls below
//! `tolerance` times the estimated Frobenius norm of the approximation. Partial pivoting
//! only sees the rows and columns it picked, so it can stop early on a block whose light is
//! concentrated where it did not look (a shadow edge, a back-facing part of a curved
//! surface). Every result is therefore checked against entries at random positions: the
//! sampled error, scaled to the whole block, must be within twice the tolerance, or the
//! approximation continues from the worst sample's row.

/// A block `U V^T` in single precision, stored as the rows of `U^T` and `V^T`.
#[derive(Clone, Debug)]
pub(super) struct LowRank {
    /// Number of crosses.
    pub rank: usize,
    /// `rank` rows of length m.
    pub u: Vec<f32>,
    /// `rank` rows of length n.
    pub v: Vec<f32>,
}

impl LowRank {
    /// Entry `(i, j)` of the m x n block.
    pub fn entry(&self, m: usize, n: usize, i: usize, j: usize) -> f64 {
        (0..self.rank)
            .map(|l| f64::from(self.u[l * m + i]) * f64::from(self.v[l * n + j]))
            .sum()
    }
}

/// Random entries each approximation is checked against.
const SAMPLES: usize = 64;

/// Rounds of continuing after a failed check before the block is declared too rich.
const CHECK_ROUNDS: usize = 8;

/// Consecutive zero residual rows tried before the pivoting stops looking.
const ZERO_ROWS: usize = 4;

/// A small deterministic generator (SplitMix64): the check must be reproducible.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, bound: usize) -> usize {
        (self.next() % bound as u64) as usize
    }
}

/// Approximates the m x n block `entry(i, j)` to relative Frobenius `tolerance` with at most
/// `max_rank` crosses; `None` when that is not enough (the caller splits the block or
/// stores it densely). A block that is zero everywhere the pivoting and the check looked
/// comes back with rank 0.
pub(super) fn approximate(
    m: usize,
    n: usize,
    entry: impl Fn(usize, usize) -> f64,
    tolerance: f64,
    max_rank: usize,
    seed: u64,
) -> Option<LowRank> {
    let mut us: Vec<Vec<f64>> = Vec::new();
    let mut vs: Vec<Vec<f64>> = Vec::new();
    let mut used_row = vec![false; m];
    let mut norm2 = 0.0f64;
    let mut pivot = m / 2;
    let mut random = SplitMix(seed);
    let approximation = |us: &[Vec<f64>], vs: &[Vec<f64>], i: usize, j: usize| -> f64 {
        us.iter().zip(vs).map(|(u, v)| u[i] * v[j]).sum()
    };
    for _ in 0..CHECK_ROUNDS {
        let mut zero_rows = 0;
        loop {
            if us.len() >= max_rank {
                return None;
            }
            used_row[pivot] = true;
            let mut row: Vec<f64> = (0..n).map(|j| entry(pivot, j)).collect();
            for (u, v) in us.iter().zip(&vs) {
                let ui = u[pivot];
                if ui != 0.0 {
                    row.iter_mut().zip(v).for_each(|(r, vj)| *r -= ui * vj);
                }
            }
            let (column, &largest) = row
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .expect("a block has columns");
            if largest == 0.0 || !largest.is_finite() {
                zero_rows += 1;
                match (1..m).map(|k| (pivot + k) % m).find(|&r| !used_row[r]) {
                    Some(next) if zero_rows < ZERO_ROWS => {
                        pivot = next;
                        continue;
                    }
                    _ => break,
                }
            }
            zero_rows = 0;
            let v: Vec<f64> = row.iter().map(|r| r / largest).collect();
            let mut u: Vec<f64> = (0..m).map(|i| entry(i, column)).collect();
            for (ul, vl) in us.iter().zip(&vs) {
                let vj = vl[column];
                if vj != 0.0 {
                    u.iter_mut().zip(ul).for_each(|(x, uli)| *x -= vj * uli);
                }
            }
            let uu: f64 = u.iter().map(|x| x * x).sum();
            let vv: f64 = v.iter().map(|x| x * x).sum();
            let cross: f64 = us
                .iter()
                .zip(&vs)
                .map(|(ul, vl)| {
                    let a: f64 = ul.iter().zip(&u).map(|(p, q)| p * q).sum();
                    let b: f64 = vl.iter().zip(&v).map(|(p, q)| p * q).sum();
                    a * b
                })
                .sum();
            norm2 = (norm2 + uu * vv + 2.0 * cross).max(0.0);
            let next = (0..m)
                .filter(|&i| !used_row[i])
                .max_by(|&a, &b| u[a].abs().total_cmp(&u[b].abs()));
            us.push(u);
            vs.push(v);
            if (uu * vv).sqrt() <= tolerance * norm2.sqrt() {
                break;
            }
            match next {
                Some(i) => pivot = i,
                None => break,
            }
        }
        // The check: the sampled squared error, scaled to all m n entries.
        let mut error2 = 0.0;
        let mut worst = (0.0, 0usize);
        for _ in 0..SAMPLES {
            let (i, j) = (random.below(m), random.below(n));
            let e = entry(i, j) - approximation(&us, &vs, i, j);
            error2 += e * e;
            if e.abs() > worst.0 {
                worst = (e.abs(), i);
            }
        }
        let estimate = error2 * (m * n) as f64 / SAMPLES as f64;
        if estimate <= 4.0 * tolerance * tolerance * norm2 {
            return Some(pack(m, n, &us, &vs));
        }
        pivot = worst.1;
    }
    None
}

/// Compresses a block whose entries are all known (row-major `data`), with the error
/// measured over every entry: `None` when rank `max_rank` does not reach `tolerance`.
pub(super) fn compress_known(
    m: usize,
    n: usize,
    data: &[f32],
    tolerance: f64,
    max_rank: usize,
) -> Option<LowRank> {
    let entry = |i: usize, j: usize| f64::from(data[i * n + j]);
    let factors = approximate(m, n, entry, tolerance, max_rank, (m * n) as u64)?;
    let (error, total) = frobenius_error(m, n, &entry, &factors);
    (error <= tolerance * total).then_some(factors)
}

/// `(|A - U V^T|_F, |A|_F)` over every entry of an m x n block `A`.
pub(super) fn frobenius_error(
    m: usize,
    n: usize,
    entry: &impl Fn(usize, usize) -> f64,
    factors: &LowRank,
) -> (f64, f64) {
    let (mut error, mut total) = (0.0, 0.0);
    for i in 0..m {
        for j in 0..n {
            let a = entry(i, j);
            error += (a - factors.entry(m, n, i, j)).powi(2);
            total += a * a;
        }
    }
    (error.sqrt(), total.sqrt())
}

fn pack(m: usize, n: usize, us: &[Vec<f64>], vs: &[Vec<f64>]) -> LowRank {
    let mut u = Vec::with_capacity(us.len() * m);
    let mut v = Vec::with_capacity(vs.len() * n);
    for (ul, vl) in us.iter().zip(vs) {
        // Balance the two factors so neither underflows in single precision.
        let (a, b) = (norm(ul), norm(vl));
        let scale = if a > 0.0 && b > 0.0 {
            (b / a).sqrt()
        } else {
            1.0
        };
        u.extend(ul.iter().map(|x| (x * scale) as f32));
        v.extend(vl.iter().map(|x| (x / scale) as f32));
    }
    LowRank {
        rank: us.len(),
        u,
        v,
    }
}

fn norm(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_smooth_kernel_between_separated_clusters_has_low_rank() {
        // 1 / (1 + |x - y|^2) between [0, 1] and [3, 4]: separated by twice their size.
        let (m, n) = (60, 50);
        let f = |i: usize, j: usize| {
            let (x, y) = (i as f64 / m as f64, 3.0 + j as f64 / n as f64);
            1.0 / (1.0 + (x - y).powi(2))
        };
        let lr = approximate(m, n, f, 1e-6, 25, 1).expect("low rank");
        assert!(lr.rank <= 8, "rank {}", lr.rank);
        let (error, total) = frobenius_error(m, n, &f, &lr);
        assert!(error <= 1e-5 * total, "{error} of {total}");
    }

    #[test]
    fn light_the_pivoting_does_not_see_is_found_by_the_check() {
        // Zero except a lit corner (a sixteenth of the block) the first pivot rows miss.
        let (m, n) = (64, 64);
        let f = |i: usize, j: usize| if i >= 48 && j >= 48 { 1.0 } else { 0.0 };
        let lr = approximate(m, n, f, 1e-4, 30, 7).expect("rank one");
        let (error, total) = frobenius_error(m, n, &f, &lr);
        assert!(
            error <= 1e-4 * total,
            "{error} of {total} at rank {}",
            lr.rank
        );
    }

    #[test]
    fn a_zero_block_has_rank_zero_and_a_full_rank_one_is_refused() {
        let zero = approximate(40, 40, |_, _| 0.0, 1e-4, 10, 3).expect("zero");
        assert_eq!(zero.rank, 0);
        let identity = |i: usize, j: usize| if i == j { 1.0 } else { 0.0 };
        assert!(approximate(40, 40, identity, 1e-4, 10, 3).is_none());
    }
}
