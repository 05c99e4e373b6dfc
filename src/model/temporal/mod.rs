//! The screen over time: a movie on a coating that needs seconds to minutes to switch.
//!
//! A frame's reflectance is whatever the UV history has made of it. Frame `k` is shown over
//! `[k / fps, (k + 1) / fps)`; the LED drive chosen for it is held over that interval, and
//! the reflectance evolves by the exact kinetics ([`PhcMaterial::evolve`]). The projector
//! is then compensated for the reflectance at the end of the frame (the coating moves by a
//! fraction `b dt` of its way within one frame: at 30 fps and a one-minute coating, 0.2 %).
//!
//! * [`evolve_patches`]: one step of the kinetics on every patch and channel;
//! * [`planner`]: which LED drive each frame gets: `greedy` (the frame's own ideal) or
//!   `lookahead` (a receding horizon over the coming frames, which starts switching before
//!   the content needs it).

pub mod planner;

pub use planner::{
    Ideal, IdealTable, Ideals, LookaheadOptions, Planner, PlannerState, Schedule, switching_time,
};

use crate::devices::PhcMaterial;
use crate::field::RgbField;

/// Advances every patch's reflectance by `dt` seconds under the constant UV illuminance
/// `uv` (per patch): the closed form of `dr/dt = -a l (r - r_min) + b (r_max - r)`.
pub fn evolve_patches(material: &PhcMaterial, reflectance: &mut RgbField, uv: &[f64], dt: f64) {
    for c in 0..3 {
        for (r, &l) in reflectance[c].iter_mut().zip(uv) {
            *r = material.evolve(c, *r, l, dt);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_compose_exactly() {
        let material = PhcMaterial {
            r_max: [0.8, 0.7, 0.6],
            r_min: [0.4, 0.35, 0.3],
            sensitivity: 4.0,
            recovery_rate: 0.05,
        };
        let uv = [0.0, 0.3, 2.0];
        let mut stepped = RgbField::filled(3, material.r_max);
        for _ in 0..300 {
            evolve_patches(&material, &mut stepped, &uv, 1.0 / 30.0);
        }
        let mut once = RgbField::filled(3, material.r_max);
        evolve_patches(&material, &mut once, &uv, 10.0);
        for c in 0..3 {
            for x in 0..3 {
                assert!((stepped[c][x] - once[c][x]).abs() < 1e-12);
            }
        }
        assert_eq!(stepped[1][0], material.r_max[1], "no UV, no change");
    }
}
