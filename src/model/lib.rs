//! interreflect's numeric core: how light bounces inside a concave projection screen and
//! how a projector image and a photochromic screen are optimised against it.
//!
//! Plain data in, plain data out; no Bevy, no files. The modules, in the order the
//! application runs them:
//!
//! 1. [`geometry`]: screens -> surfaces -> patches (centre, normal, area);
//! 2. [`transport`]: the form factors between patches (with occluders), the
//!    [`LightTransport`](transport::LightTransport) operator that applies them, and the
//!    forward and reverse radiosity solves;
//! 3. [`devices`]: the projector's gains and response, the UV LEDs' influence, the
//!    photochromic coating;
//! 4. [`optimisation`]: the compensation methods (`direct`, `projection`,
//!    `projection-qp`, `proposed`, `joint`) and the LED fit;
//! 5. [`imaging`]: cameras, rendering per-patch fields into images, MSE and SSIM;
//! 6. [`delivery`]: the projector images at their own resolution, the light they deliver,
//!    and that light at any point of the screens;
//! 7. [`temporal`]: a movie on a coating that lags behind the content: the kinetics over
//!    frames and the planners that choose each frame's LED drive.
//!
//! Each layer uses only those above it. Units: metres, square metres; radiosity and
//! emission share the projector's unit of irradiance times reflectance. Per-patch colour
//! quantities are [`RgbField`]s: one vector per channel (struct-of-arrays, as the solvers
//! want them).

// Numeric loops index several parallel arrays (struct-of-arrays per patch and channel);
// an index reads better there than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod delivery;
pub mod devices;
pub mod field;
pub mod geometry;
pub mod imaging;
pub mod optimisation;
pub mod progress;
pub mod temporal;
pub mod transport;

pub use field::RgbField;
