//! Screens, the smooth surfaces they are made of, and the patches those are split into.
//!
//! Conventions (shared with the renderer): metres, right-handed, +Y up, the audience on the
//! +Z side of a screen in its local frame. Every surface is a map from the unit square
//! (u, v) to space; `u` runs left to right as the audience sees it, `v` bottom to top (or
//! from the pole outward on spheres). Normals point toward the audience, i.e. into the
//! concave side.
//!
//! * [`pose`]: rigid placements;
//! * [`bvh`]: triangle BVHs that a ray traversal walks whole, whatever the triangles;
//! * [`surface`]: rectangles, cylinder sections and sphere zones over the unit square;
//! * [`shape`]: the screen shapes and the surfaces each consists of;
//! * [`patches`]: every surface split into patches (centres, normals, exact areas);
//! * [`overlap`]: screens lying on or passing through each other (a scene mistake);
//! * [`quadrature`]: Gauss–Legendre rules for integrating over patches.

pub mod bvh;
pub mod overlap;
pub mod patches;
pub mod pose;
pub mod quadrature;
pub mod shape;
pub mod surface;

pub use patches::{PatchTable, SamplePoint, SurfaceGrid};
pub use pose::Pose;
pub use shape::{CaveFaces, LocalSurface, PlacedScreen, ScreenShape};
pub use surface::{Surface, SurfacePoint};
