//! The target's detail finer than the patches, as a patch-level objective can weigh it.
//!
//! The projector images carry the target's detail on top of each patch's light (see
//! [`crate::delivery`]): a pixel at a point `y` of patch `x` gets the patch's direct
//! irradiance plus `d(y) / r`, where `d(y) = T(y) - T~(y)` (radiosity) is the sharp target
//! less its patch-level interpolation. In radiosity, a pixel can add at most the patch's
//! headroom above, `h+ = r G1 - E` (its light at full white, less what the patch already
//! emits), and take away at most its headroom below, `h- = E - r G0` (down to black). Detail beyond the headroom is clipped,
//! and the image loses it. So a patch-level solution that spends every patch's headroom on
//! its mean light (a dark coating, the projector near full white) can reach a lower per-patch
//! MSE and deliver a worse image.
//!
//! [`SubPatchDetail`] keeps, per patch and channel, the detail of the viewer pixels that see
//! the patch, sorted, so that the mean squared clipped detail
//! `P(h+, h-) = (1/n) sum_y [max(0, d(y) - h+)^2 + max(0, -d(y) - h-)^2]` and its slopes cost
//! a binary search. Added to the per-patch squared error, it makes the objective the image's
//! squared error within each patch, but for the light the patch balance moves from the
//! clipped pixels to the others, so that the patch keeps its mean (which adds at most
//! `P k / (n - k)`, `k` of the `n` pixels clipped: a term of second order in the clipped
//! fraction, left out). The balance is also why there is no cross term with the patch's
//! own error: the clipped light does not change the patch's mean.

/// Per patch and channel, the detail above and below the target's patch-level
/// interpolation at the viewer pixels that see the patch (radiosity units).
#[derive(Clone, Debug)]
pub struct SubPatchDetail {
    /// Detail above the interpolation, per channel.
    above: [Tails; 3],
    /// Detail below it (as positive values), per channel.
    below: [Tails; 3],
    /// Viewer pixels that see each patch.
    pixels: Vec<usize>,
}

/// The clipped detail of one patch and channel at given headroom, with its slopes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ClippedDetail {
    /// The mean squared detail the headroom cannot carry, `P`.
    pub penalty: f64,
    /// `dP/dh+`.
    pub slope_above: f64,
    /// `dP/dh-`.
    pub slope_below: f64,
}

/// Positive values per patch, sorted largest first, with running sums of the values and of
/// their squares (compressed rows: patch `x`'s values are `values[start[x]..start[x + 1]]`).
#[derive(Clone, Debug)]
struct Tails {
    start: Vec<usize>,
    values: Vec<f64>,
    /// `sum[start[x] + x + k]`: the sum of the first `k` values of patch `x`'s row (each
    /// row's sums begin with its 0, so a row has one more sum than values).
    sum: Vec<f64>,
    /// The same for the squares of the values.
    sum_squares: Vec<f64>,
}

impl Tails {
    /// The positive values of `entries` (patch, value) for `n` patches, in compressed rows
    /// (a count per patch, then each row filled and sorted: no vector per patch, which on
    /// a million patches would cost more than the values).
    fn new(n: usize, entries: impl Iterator<Item = (usize, f64)> + Clone) -> Self {
        let mut start = vec![0usize; n + 1];
        for (x, _) in entries.clone() {
            start[x + 1] += 1;
        }
        for x in 0..n {
            start[x + 1] += start[x];
        }
        let mut next = start.clone();
        let mut values = vec![0.0; start[n]];
        for (x, d) in entries {
            values[next[x]] = d;
            next[x] += 1;
        }
        // Running sums per row, with the row's leading 0 at `start[x] + x`.
        let mut sum = Vec::with_capacity(values.len() + n);
        let mut sum_squares = Vec::with_capacity(values.len() + n);
        for x in 0..n {
            let row = &mut values[start[x]..start[x + 1]];
            row.sort_unstable_by(|a, b| b.total_cmp(a));
            let (mut s, mut s2) = (0.0, 0.0);
            sum.push(0.0);
            sum_squares.push(0.0);
            for &d in row.iter() {
                s += d;
                s2 += d * d;
                sum.push(s);
                sum_squares.push(s2);
            }
        }
        Tails {
            start,
            values,
            sum,
            sum_squares,
        }
    }

    /// `(sum_y max(0, d - h)^2, sum_y max(0, d - h))` over patch `x`'s values: the
    /// excess and half its slope's magnitude in `h`.
    fn excess(&self, x: usize, headroom: f64) -> (f64, f64) {
        let row = &self.values[self.start[x]..self.start[x + 1]];
        if row.is_empty() {
            return (0.0, 0.0);
        }
        // The values are the positive detail only, so negative headroom (light beyond its
        // bounds, which the methods' clamped light never has) is taken as none: the excess
        // there is that at 0, and flat.
        let h = headroom.max(0.0);
        let k = row.partition_point(|&d| d > h);
        let base = self.start[x] + x;
        let (s, s2) = (self.sum[base + k], self.sum_squares[base + k]);
        let count = k as f64;
        let linear = if headroom < 0.0 { 0.0 } else { s - count * h };
        ((s2 - 2.0 * h * s + count * h * h).max(0.0), linear)
    }
}

impl SubPatchDetail {
    /// Collects the detail `(patch, d)` of every viewer pixel that sees a patch, for `n`
    /// patches. Non-finite detail is left out.
    pub fn new(n: usize, pixels: impl IntoIterator<Item = (usize, [f64; 3])>) -> Self {
        let pixels: Vec<(usize, [f64; 3])> = pixels
            .into_iter()
            .filter(|(x, detail)| *x < n && detail.iter().all(|d| d.is_finite()))
            .collect();
        let mut count = vec![0; n];
        for &(x, _) in &pixels {
            count[x] += 1;
        }
        let side = |c: usize, sign: f64| {
            let entries = pixels
                .iter()
                .map(move |&(x, d)| (x, sign * d[c]))
                .filter(|&(_, d)| d > 0.0);
            Tails::new(n, entries)
        };
        Self {
            above: std::array::from_fn(|c| side(c, 1.0)),
            below: std::array::from_fn(|c| side(c, -1.0)),
            pixels: count,
        }
    }

    /// The number of patches.
    pub fn n(&self) -> usize {
        self.pixels.len()
    }

    /// The detail of patch `x`, channel `c` that headroom `above` and `below` cannot carry.
    /// A patch no viewer pixel sees has none.
    pub fn clipped(&self, c: usize, x: usize, above: f64, below: f64) -> ClippedDetail {
        let pixels = self.pixels[x];
        if pixels == 0 {
            return ClippedDetail::default();
        }
        let scale = 1.0 / pixels as f64;
        let (up, up_linear) = self.above[c].excess(x, above);
        let (down, down_linear) = self.below[c].excess(x, below);
        ClippedDetail {
            penalty: scale * (up + down),
            slope_above: -2.0 * scale * up_linear,
            slope_below: -2.0 * scale * down_linear,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The penalty summed pixel by pixel, as its definition reads.
    fn by_definition(values: &[f64], above: f64, below: f64) -> f64 {
        values
            .iter()
            .map(|&d| (d - above).max(0.0).powi(2) + (-d - below).max(0.0).powi(2))
            .sum::<f64>()
            / values.len() as f64
    }

    #[test]
    fn the_clipped_detail_is_its_definition_with_its_slopes() {
        let first = [0.3, -0.2, 0.05, 0.0, 0.7, -0.9, 0.12];
        let second = [0.4, 0.4, -0.1];
        let pixels = first
            .iter()
            .map(|&d| (0, [d, 2.0 * d, -d]))
            .chain(second.iter().map(|&d| (2, [d, d, d])));
        let detail = SubPatchDetail::new(3, pixels);
        for (above, below) in [
            (0.0, 0.0),
            (0.1, 0.25),
            (0.35, 0.05),
            (1.0, 1.0),
            (0.4, 0.1),
        ] {
            let clipped = detail.clipped(0, 0, above, below);
            assert!((clipped.penalty - by_definition(&first, above, below)).abs() < 1e-12);
            let doubled: Vec<f64> = first.iter().map(|d| 2.0 * d).collect();
            let green = detail.clipped(1, 0, above, below).penalty;
            assert!((green - by_definition(&doubled, above, below)).abs() < 1e-12);
            let flipped: Vec<f64> = first.iter().map(|d| -d).collect();
            let blue = detail.clipped(2, 0, above, below).penalty;
            assert!((blue - by_definition(&flipped, above, below)).abs() < 1e-12);
            let other = detail.clipped(0, 2, above, below).penalty;
            assert!((other - by_definition(&second, above, below)).abs() < 1e-12);
            // Slopes against central differences (away from the kinks at the values).
            let e = 1e-7;
            let up = (by_definition(&first, above + e, below)
                - by_definition(&first, above - e, below))
                / (2.0 * e);
            let down = (by_definition(&first, above, below + e)
                - by_definition(&first, above, below - e))
                / (2.0 * e);
            assert!((clipped.slope_above - up).abs() < 1e-6, "{above} {below}");
            assert!((clipped.slope_below - down).abs() < 1e-6, "{above} {below}");
        }
        // No pixel sees patch 1: nothing to clip.
        assert_eq!(detail.clipped(0, 1, 0.0, 0.0), ClippedDetail::default());
    }

    #[test]
    fn headroom_beyond_the_largest_detail_clips_nothing() {
        let detail = SubPatchDetail::new(1, [(0, [0.2, -0.3, 0.0]), (0, [-0.1, 0.3, 0.0])]);
        for c in 0..3 {
            let clipped = detail.clipped(c, 0, 0.3, 0.3);
            assert_eq!(clipped.penalty, 0.0);
            assert_eq!(clipped.slope_above, 0.0);
            assert_eq!(clipped.slope_below, 0.0);
        }
        assert!(detail.clipped(0, 0, 0.1, 0.0).penalty > 0.0);
    }
}
