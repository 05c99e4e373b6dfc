//! The one hot loop of every solver: a row of the f32 form-factor matrix against three
//! f64 vectors (R, G, B in one pass over memory), accumulated in f64 so that residuals of
//! 1e-6 and below stay meaningful. Compiled for several instruction sets and picked at run
//! time, so a portable binary still uses AVX2 or AVX-512 where the CPU has them.

use multiversion::multiversion;

const LANES: usize = 16;

/// `[row . x[0], row . x[1], row . x[2]]`; every `x[c]` must be at least as long as `row`.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx2+fma",
    "x86_64+avx2+fma",
    "x86_64+sse4.1",
    "aarch64+neon"
))]
pub fn dot3(row: &[f32], x: [&[f64]; 3]) -> [f64; 3] {
    dot3_body(row, x)
}

#[inline(always)]
fn dot3_body(row: &[f32], x: [&[f64]; 3]) -> [f64; 3] {
    let n = row.len();
    let (x0, x1, x2) = (&x[0][..n], &x[1][..n], &x[2][..n]);
    let mut a0 = [0.0f64; LANES];
    let mut a1 = [0.0f64; LANES];
    let mut a2 = [0.0f64; LANES];
    let (rc, _) = row.as_chunks::<LANES>();
    let (x0c, _) = x0.as_chunks::<LANES>();
    let (x1c, _) = x1.as_chunks::<LANES>();
    let (x2c, _) = x2.as_chunks::<LANES>();
    for i in 0..rc.len() {
        let (f, v0, v1, v2) = (&rc[i], &x0c[i], &x1c[i], &x2c[i]);
        for k in 0..LANES {
            let fk = f64::from(f[k]);
            a0[k] += fk * v0[k];
            a1[k] += fk * v1[k];
            a2[k] += fk * v2[k];
        }
    }
    let mut out = [a0.iter().sum(), a1.iter().sum(), a2.iter().sum::<f64>()];
    for j in rc.len() * LANES..n {
        let f = f64::from(row[j]);
        out[0] += f * x0[j];
        out[1] += f * x1[j];
        out[2] += f * x2[j];
    }
    out
}

/// For one stored row segment `s` of a symmetric matrix: returns `[s . x[0], s . x[1],
/// s . x[2]]` and adds `s * xi[c]` to `y[c]` (the transposed half), in one pass.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx2+fma",
    "x86_64+avx2+fma",
    "x86_64+sse4.1",
    "aarch64+neon"
))]
pub fn dot_axpy3(s: &[f32], x: [&[f64]; 3], xi: [f64; 3], y: [&mut [f64]; 3]) -> [f64; 3] {
    dot_axpy3_body(s, x, xi, y)
}

#[inline(always)]
fn dot_axpy3_body(s: &[f32], x: [&[f64]; 3], xi: [f64; 3], y: [&mut [f64]; 3]) -> [f64; 3] {
    let n = s.len();
    let [y0, y1, y2] = y;
    let (y0, y1, y2) = (&mut y0[..n], &mut y1[..n], &mut y2[..n]);
    let (x0, x1, x2) = (&x[0][..n], &x[1][..n], &x[2][..n]);
    let mut a0 = [0.0f64; LANES];
    let mut a1 = [0.0f64; LANES];
    let mut a2 = [0.0f64; LANES];
    let (sc, _) = s.as_chunks::<LANES>();
    let (x0c, _) = x0.as_chunks::<LANES>();
    let (x1c, _) = x1.as_chunks::<LANES>();
    let (x2c, _) = x2.as_chunks::<LANES>();
    let (y0c, _) = y0.as_chunks_mut::<LANES>();
    let (y1c, _) = y1.as_chunks_mut::<LANES>();
    let (y2c, _) = y2.as_chunks_mut::<LANES>();
    for i in 0..sc.len() {
        let (f, v0, v1, v2) = (&sc[i], &x0c[i], &x1c[i], &x2c[i]);
        let (w0, w1, w2) = (&mut y0c[i], &mut y1c[i], &mut y2c[i]);
        for k in 0..LANES {
            let fk = f64::from(f[k]);
            a0[k] += fk * v0[k];
            a1[k] += fk * v1[k];
            a2[k] += fk * v2[k];
            w0[k] += fk * xi[0];
            w1[k] += fk * xi[1];
            w2[k] += fk * xi[2];
        }
    }
    let mut out = [a0.iter().sum(), a1.iter().sum(), a2.iter().sum::<f64>()];
    for j in sc.len() * LANES..n {
        let f = f64::from(s[j]);
        out[0] += f * x0[j];
        out[1] += f * x1[j];
        out[2] += f * x2[j];
        y0[j] += f * xi[0];
        y1[j] += f * xi[1];
        y2[j] += f * xi[2];
    }
    out
}

#[inline(always)]
fn axpy3_body(row: &[f32], a: [f64; 3], y: [&mut [f64]; 3]) {
    let [y0, y1, y2] = y;
    let n = row.len();
    let (y0, y1, y2) = (&mut y0[..n], &mut y1[..n], &mut y2[..n]);
    for j in 0..n {
        let f = f64::from(row[j]);
        y0[j] += f * a[0];
        y1[j] += f * a[1];
        y2[j] += f * a[2];
    }
}

/// A block of a symmetric matrix on its diagonal, stored whole (row-major, `x.len()`
/// square): `y += S x`, three channels.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx2+fma",
    "x86_64+avx2+fma",
    "x86_64+sse4.1",
    "aarch64+neon"
))]
pub fn diagonal_block(data: &[f32], x: [&[f64]; 3], y: [&mut [f64]; 3]) {
    let m = x[0].len();
    let [y0, y1, y2] = y;
    for (r, row) in data.chunks_exact(m).enumerate() {
        let sum = dot3_body(row, x);
        y0[r] += sum[0];
        y1[r] += sum[1];
        y2[r] += sum[2];
    }
}

/// A block of a symmetric matrix off its diagonal (rows s, columns t, row-major): `y_s += S
/// x_t` and `y_t += S^T x_s` in one pass, three channels.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx2+fma",
    "x86_64+avx2+fma",
    "x86_64+sse4.1",
    "aarch64+neon"
))]
pub fn off_diagonal_block(
    data: &[f32],
    xs: [&[f64]; 3],
    xt: [&[f64]; 3],
    ys: [&mut [f64]; 3],
    yt: [&mut [f64]; 3],
) {
    let n = xt[0].len();
    let [ys0, ys1, ys2] = ys;
    let [yt0, yt1, yt2] = yt;
    for (r, row) in data.chunks_exact(n).enumerate() {
        let xi = [xs[0][r], xs[1][r], xs[2][r]];
        let sum = dot_axpy3_body(row, xt, xi, [&mut *yt0, &mut *yt1, &mut *yt2]);
        ys0[r] += sum[0];
        ys1[r] += sum[1];
        ys2[r] += sum[2];
    }
}

/// A low-rank block `U V^T` off the diagonal of a symmetric matrix (`u`: the rows of `U^T`,
/// `v`: the rows of `V^T`): `y_s += U V^T x_t` and `y_t += V U^T x_s`, three channels.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx2+fma",
    "x86_64+avx2+fma",
    "x86_64+sse4.1",
    "aarch64+neon"
))]
pub fn low_rank_block(
    u: &[f32],
    v: &[f32],
    xs: [&[f64]; 3],
    xt: [&[f64]; 3],
    ys: [&mut [f64]; 3],
    yt: [&mut [f64]; 3],
) {
    let (m, n) = (xs[0].len(), xt[0].len());
    let [ys0, ys1, ys2] = ys;
    let [yt0, yt1, yt2] = yt;
    for (ul, vl) in u.chunks_exact(m).zip(v.chunks_exact(n)) {
        let through_v = dot3_body(vl, xt);
        let through_u = dot3_body(ul, xs);
        axpy3_body(ul, through_v, [&mut *ys0, &mut *ys1, &mut *ys2]);
        axpy3_body(vl, through_u, [&mut *yt0, &mut *yt1, &mut *yt2]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_plain_loop_for_every_tail_length() {
        for n in [0, 1, 7, 8, 9, 31, 100] {
            let row: Vec<f32> = (0..n).map(|j| (j as f32 * 0.37).sin()).collect();
            let x: [Vec<f64>; 3] =
                std::array::from_fn(|c| (0..n).map(|j| (j + c) as f64 * 0.5 - 3.0).collect());
            let got = dot3(&row, [&x[0], &x[1], &x[2]]);
            for c in 0..3 {
                let want: f64 = row.iter().zip(&x[c]).map(|(f, v)| f64::from(*f) * v).sum();
                assert!((got[c] - want).abs() <= 1e-12 * want.abs().max(1.0));
            }
            let mut y: [Vec<f64>; 3] = std::array::from_fn(|c| vec![c as f64; n]);
            let [y0, y1, y2] = &mut y;
            let xi = [2.0, -1.0, 0.5];
            let got = dot_axpy3(&row, [&x[0], &x[1], &x[2]], xi, [y0, y1, y2]);
            for c in 0..3 {
                let want: f64 = row.iter().zip(&x[c]).map(|(f, v)| f64::from(*f) * v).sum();
                assert!((got[c] - want).abs() <= 1e-12 * want.abs().max(1.0));
                for j in 0..n {
                    let expected = c as f64 + f64::from(row[j]) * xi[c];
                    assert!((y[c][j] - expected).abs() < 1e-12);
                }
            }
        }
    }
}
