//! How light moves between patches: the form factors `F_xy` (paper Eq. 4), the operator
//! that applies them, and the radiosity solves built on it (Eq. 5–8, 12).
//!
//! * [`visibility`]: occluders in a BVH; the visibility term `H`;
//! * [`form_factor`]: the pair integrator (exact near field, reciprocal by construction);
//! * [`matrix`]: [`FormFactors`], the packed symmetric storage and its products;
//! * [`compressed`]: [`CompressedTransport`], the hierarchical matrix for rooms;
//! * [`choice`]: [`Operator`], the one a scene uses, dense or compressed, and its figures;
//! * [`operator`]: [`LightTransport`], the interface everything that needs `F v` uses;
//! * [`radiosity`]: forward solve `(I - diag(r) F) B = E` and reverse step `E = K B~`;
//! * `simd`: the two hot loops of the products, dispatched at run time.

pub mod choice;
pub mod compressed;
pub mod form_factor;
pub mod matrix;
pub mod operator;
pub mod radiosity;
mod simd;
pub mod visibility;

pub use choice::{Operator, OperatorChoice, OperatorInfo};
pub use compressed::{CompressedTransport, CompressionStats};
pub use matrix::{FormFactors, RowSegments};
pub use operator::LightTransport;
pub use radiosity::{SolveError, SolveReport, SolverOptions};
