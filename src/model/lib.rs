//! interreflect's numeric core: how light bounces inside a concave projection screen and
//! how a projector image and a photochromic screen are optimised against it.
//!
//! Plain data in, plain data out; no Bevy, no files. The pipeline, in the order the
//! application runs it:
//!
//! 1. [`geometry`]: screens -> surfaces -> patches (centre, normal, area);
//! 2. [`form_factor`]: the N x N form factors, with [`visibility`] for occluders;
//! 3. [`projector`]: each patch's gain `G_x` and the projector's forward and inverse map;
//! 4. [`led`]: the UV LED array's influence `w_kx` on the photochromic layer;
//! 5. [`radiosity`]: forward solve `(I - diag(r) F) B = E` and reverse step `E = K B~`.
//!
//! Units: metres, square metres; radiosity and emission share the projector's unit of
//! irradiance times reflectance. Per-patch colour quantities are [`Rgb`] fields:
//! one `Vec<f64>` per channel (struct-of-arrays, as the solvers want them).

// Numeric loops index several parallel arrays (struct-of-arrays per patch and channel);
// an index reads better there than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod camera;
pub mod compensation;
pub mod form_factor;
pub mod geometry;
pub mod joint;
pub mod led;
pub mod led_fit;
pub mod metrics;
pub mod phc;
pub mod progress;
pub mod projector;
pub mod quadrature;
pub mod radiosity;
pub mod render;
mod simd;
pub mod visibility;

/// A per-patch colour quantity: one vector per channel (R, G, B), each of length N.
pub type Rgb = [Vec<f64>; 3];

/// A per-patch colour quantity filled with one value per channel.
pub fn rgb_filled(n: usize, value: [f64; 3]) -> Rgb {
    value.map(|v| vec![v; n])
}
