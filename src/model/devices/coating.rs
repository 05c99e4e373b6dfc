//! The coating's reflectance between patch centres, on the node grid of a [`UvField`]: at
//! its steady state under the LEDs' UV (a still image), or as the kinetics have made it
//! after a history of LED drives (a movie, where the screen lags behind the content).

use rayon::prelude::*;

use super::led::{UvField, node_taps};
use super::phc::PhcMaterial;

/// Reflectance per channel at every node of a [`UvField`]'s grid (one grid per surface).
#[derive(Clone, Debug, PartialEq)]
pub struct CoatingField {
    /// Per surface: nodes along u and v, and the reflectance at each node (row-major).
    grids: Vec<(usize, usize, Vec<[f64; 3]>)>,
}

impl CoatingField {
    /// The steady state under `uv`: `f(l)` at every node.
    pub fn steady(material: &PhcMaterial, uv: &UvField) -> Self {
        Self::from_uv(uv, |l| std::array::from_fn(|c| material.reflectance(c, l)))
    }

    /// A screen no UV has reached: `r_max` everywhere, on `uv`'s grid.
    pub fn unexposed(material: &PhcMaterial, uv: &UvField) -> Self {
        Self::from_uv(uv, |_| material.r_max)
    }

    fn from_uv(uv: &UvField, node: impl Fn(f64) -> [f64; 3] + Sync) -> Self {
        let grids = uv
            .grids()
            .iter()
            .map(|(nu, nv, values)| (*nu, *nv, values.par_iter().map(|&l| node(l)).collect()))
            .collect();
        Self { grids }
    }

    /// Advances every node by `dt` seconds of the exact kinetics under the constant UV
    /// `uv` (which must be sampled on the same grid).
    pub fn evolve(&mut self, material: &PhcMaterial, uv: &UvField, dt: f64) {
        for ((nu, nv, nodes), (unu, unv, l)) in self.grids.iter_mut().zip(uv.grids()) {
            assert_eq!((*nu, *nv), (*unu, *unv), "the UV field's grid differs");
            nodes.par_iter_mut().zip(l).for_each(|(r, &l)| {
                for (c, rc) in r.iter_mut().enumerate() {
                    *rc = material.evolve(c, *rc, l, dt);
                }
            });
        }
    }

    /// The reflectance at parameter point `(u, v)` of surface `surface` (bilinear).
    pub fn at(&self, surface: usize, u: f64, v: f64) -> [f64; 3] {
        let (nu, nv, nodes) = &self.grids[surface];
        let mut r = [0.0; 3];
        for (node, w) in node_taps(*nu, *nv, u, v) {
            for c in 0..3 {
                r[c] += w * nodes[node][c];
            }
        }
        r
    }

    /// Every node's reflectance, surface after surface (for saving a screen's state).
    pub fn nodes(&self) -> impl Iterator<Item = &[f64; 3]> {
        self.grids.iter().flat_map(|(_, _, nodes)| nodes.iter())
    }

    /// Replaces every node's reflectance with `values` (in [`nodes`](Self::nodes)' order);
    /// `false`, changing nothing, when the count differs.
    pub fn set_nodes(&mut self, values: &[[f64; 3]]) -> bool {
        if values.len() != self.nodes().count() {
            return false;
        }
        let mut values = values.iter();
        for (_, _, nodes) in &mut self.grids {
            for (node, value) in nodes.iter_mut().zip(&mut values) {
                *node = *value;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::devices::led::{self, LedArray, LedSpread};
    use crate::geometry::{PatchTable, PlacedScreen};

    #[test]
    fn evolving_long_enough_reaches_the_steady_state_and_starts_at_r_max() {
        let patches = PatchTable::build(&[PlacedScreen::paper_corner(8, 6)]);
        let array = LedArray {
            leds: led::honeycomb(&patches, 0, 0.02, 3, 4, (0.0, 0.0), 0.01),
            spread: LedSpread::Gaussian { sigma: 0.01 },
            peak: 1.0,
        };
        let values: Vec<f64> = (0..array.leds.len()).map(|k| k as f64 * 0.1).collect();
        let uv = UvField::new(&patches, std::slice::from_ref(&array), &values, 2);
        let material = PhcMaterial {
            r_max: [0.8, 0.7, 0.6],
            r_min: [0.4, 0.35, 0.3],
            sensitivity: 4.0,
            recovery_rate: 0.05,
        };
        let steady = CoatingField::steady(&material, &uv);
        let mut coating = CoatingField::unexposed(&material, &uv);
        let fresh = coating.at(0, 0.3, 0.7);
        for c in 0..3 {
            assert!((fresh[c] - material.r_max[c]).abs() < 1e-15);
        }
        coating.evolve(&material, &uv, 0.5);
        let early = coating.clone();
        coating.evolve(&material, &uv, 1e4);
        for (a, b) in coating.nodes().zip(steady.nodes()) {
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-12);
            }
        }
        // Part way, each node is between r_max and its steady state.
        for (e, s) in early.nodes().zip(steady.nodes()) {
            for c in 0..3 {
                assert!(e[c] <= material.r_max[c] + 1e-15 && e[c] >= s[c] - 1e-15);
            }
        }
        let saved: Vec<[f64; 3]> = early.nodes().copied().collect();
        let mut restored = CoatingField::unexposed(&material, &uv);
        assert!(restored.set_nodes(&saved));
        assert_eq!(restored, early);
        assert!(!restored.set_nodes(&saved[1..]));
    }
}
