//! The devices that put light on the screen and change how it reflects:
//!
//! * [`projector`]: gains `G_x`, the response curve and its clipped inverse (Eq. 9, 11);
//! * [`blend`]: several projectors on one screen: their light together and its split
//!   among them (edge blending, headroom, shadow filling);
//! * [`led`]: UV LED layouts behind a surface and their influence `w_kx` (Eq. 1);
//! * [`phc`]: the photochromic coating's reflectance under UV, steady state and over time
//!   (Eq. 2–3);
//! * [`coating`]: that reflectance between patch centres, steady or as its UV history left
//!   it.

pub mod blend;
pub mod coating;
pub mod led;
pub mod phc;
pub mod projector;

pub use blend::{Blend, BlendMode, Split, SplitReport};
pub use coating::CoatingField;
pub use led::{Led, LedArray, LedSpread, LedWeights, UvField};
pub use phc::PhcMaterial;
pub use projector::{Intensity, ProjectorModel};
