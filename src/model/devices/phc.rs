//! The photochromic (PhC) coating (paper Eq. 2–3): reflectance falls under UV light.
//!
//! First-order kinetics, `dr/dt = -a l (r - r_min) + b (r_max - r)`, give both the temporal
//! model and, at steady state, the static curve
//! `f(l) = (b r_max + a l r_min) / (b + a l) = (r_max + s l r_min) / (1 + s l)` with the
//! sensitivity `s = a / b`: monotonically decreasing from `r_max` at `l = 0` toward `r_min`.
//! UV illuminance `l` is one number per patch; the reflectance is per colour channel.

/// A photochromic material, the same on every patch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhcMaterial {
    /// Reflectance without UV, per channel, in (0, 1).
    pub r_max: [f64; 3],
    /// Reflectance under saturating UV, per channel, in (0, r_max].
    pub r_min: [f64; 3],
    /// `a / b`: the UV illuminance `1 / s` goes half way from `r_max` to `r_min`.
    pub sensitivity: f64,
    /// Recovery rate `b`, 1/s (the switching time is a few times `1 / b`).
    pub recovery_rate: f64,
}

impl PhcMaterial {
    /// Steady-state reflectance of `channel` under UV illuminance `l >= 0`.
    pub fn reflectance(&self, channel: usize, l: f64) -> f64 {
        let sl = self.sensitivity * l.max(0.0);
        (self.r_max[channel] + sl * self.r_min[channel]) / (1.0 + sl)
    }

    /// `df/dl` of `channel` at `l` (negative).
    pub fn slope(&self, channel: usize, l: f64) -> f64 {
        let sl = self.sensitivity * l.max(0.0);
        self.sensitivity * (self.r_min[channel] - self.r_max[channel]) / ((1.0 + sl) * (1.0 + sl))
    }

    /// The UV illuminance that gives reflectance `r` on `channel` (the inverse of
    /// [`reflectance`](Self::reflectance)), `None` when `r` is below `r_min`; 0 above `r_max`.
    pub fn illuminance_for(&self, channel: usize, r: f64) -> Option<f64> {
        let (hi, lo) = (self.r_max[channel], self.r_min[channel]);
        if r >= hi || self.sensitivity == 0.0 {
            return Some(0.0);
        }
        if r <= lo {
            return None;
        }
        Some((hi - r) / (self.sensitivity * (r - lo)))
    }

    /// Contrast `r_max / r_min` of `channel`.
    pub fn contrast(&self, channel: usize) -> f64 {
        self.r_max[channel] / self.r_min[channel]
    }

    /// Reflectance after `dt` seconds under constant UV `l`, starting from `r`: the exact
    /// solution of the kinetics (relaxation toward `f(l)` at rate `b (1 + s l)`).
    pub fn evolve(&self, channel: usize, r: f64, l: f64, dt: f64) -> f64 {
        let target = self.reflectance(channel, l);
        target + (r - target) * self.remaining(l, dt)
    }

    /// The fraction of its distance from the steady state `f(l)` that a reflectance still
    /// has after `dt` seconds under UV `l`: `exp(-b (1 + s l) dt)`, the same for every
    /// channel (so a caller evolving all three computes it once).
    pub fn remaining(&self, l: f64, dt: f64) -> f64 {
        let rate = self.recovery_rate * (1.0 + self.sensitivity * l.max(0.0));
        (-rate * dt).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> PhcMaterial {
        PhcMaterial {
            r_max: [0.8, 0.7, 0.6],
            r_min: [0.4, 0.35, 0.3],
            sensitivity: 4.0,
            recovery_rate: 1.0 / 20.0,
        }
    }

    #[test]
    fn curve_falls_from_r_max_to_r_min_and_inverts() {
        let m = paper();
        for c in 0..3 {
            assert_eq!(m.reflectance(c, 0.0), m.r_max[c]);
            assert!((m.reflectance(c, 1e9) - m.r_min[c]).abs() < 1e-6);
            assert!((m.reflectance(c, 0.25) - 0.5 * (m.r_max[c] + m.r_min[c])).abs() < 1e-12);
            let mut previous = m.r_max[c];
            for k in 1..100 {
                let l = k as f64 * 0.05;
                let r = m.reflectance(c, l);
                assert!(r < previous);
                previous = r;
                assert!((m.illuminance_for(c, r).unwrap() - l).abs() < 1e-9);
                let h = 1e-6;
                let numeric = (m.reflectance(c, l + h) - m.reflectance(c, l - h)) / (2.0 * h);
                assert!((m.slope(c, l) - numeric).abs() < 1e-6);
            }
            assert!((m.contrast(c) - 2.0).abs() < 1e-12);
        }
    }

    #[test]
    fn kinetics_relax_to_the_steady_state() {
        let m = paper();
        // Integrate dr/dt = -a l (r - r_min) + b (r_max - r) with small explicit steps.
        let (b, l) = (m.recovery_rate, 0.7);
        let a = m.sensitivity * b;
        let mut r = m.r_max[0];
        let dt = 1e-3;
        for _ in 0..10_000 {
            r += dt * (-a * l * (r - m.r_min[0]) + b * (m.r_max[0] - r));
        }
        let exact = m.evolve(0, m.r_max[0], l, 10.0);
        assert!((r - exact).abs() < 1e-5, "{r} vs {exact}");
        assert!((m.evolve(0, 0.6, l, 1e6) - m.reflectance(0, l)).abs() < 1e-12);
    }
}
