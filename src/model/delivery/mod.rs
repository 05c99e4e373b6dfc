//! What the projector images deliver, at the projectors' own resolution: the native image
//! every projector pixel must show for a patch-level solution, the light those images put
//! on the screens, and that light at any point (for the perceived image and the viewer).
//!
//! * [`footprint`]: where each pixel's light lands and how it divides among the patches;
//! * [`compose`]: the pixel inputs (the patch solution's light plus the target's detail,
//!   balanced per patch), quantised, integrated back, and brought into agreement;
//! * [`light`]: the delivered light at a surface point.

pub mod compose;
pub mod footprint;
pub mod light;

pub use compose::{
    Delivery, DeliveryInputs, HELD_PER_PIXEL, HELD_PER_SHARE, LightScene, ProjectorImage,
    ResponseTable, deliver, delivered_emission, reached_taps, response_table,
};
pub use footprint::{PixelFootprint, ProjectorFootprints};
pub use light::{DeliveredLight, PointLight};
