//! What a camera sees of the screens, and how far it is from what it should see:
//!
//! * [`camera`]: the viewer and the projector as cameras (orthographic or pinhole);
//! * [`render`]: ray casting the patches once per camera and shading per-patch fields
//!   from the hits;
//! * [`metrics`]: the paper's per-patch MSE and SSIM as scikit-image computes it.

pub mod camera;
pub mod metrics;
pub mod render;

pub use camera::{Camera, Projection};
