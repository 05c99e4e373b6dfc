//! The compensation methods (paper Sec. 3–4, and ours) on one common [`Problem`]:
//!
//! * [`problem`]: the problem, the solution, and the evaluation every method shares;
//! * [`baseline`]: `direct` and `projection` (the paper's references);
//! * [`proposed`]: the paper's iteration over reflectance and projector input;
//! * [`joint`]: ours, adjoint gradients over projector input and LED values (and, with the
//!   LEDs frozen, Sheng et al.'s `projection-qp`);
//! * [`detail`]: the target's detail finer than the patches, as `joint` weighs it;
//! * [`frame`]: a movie frame's projector light for the reflectance the screen has;
//! * [`led_fit`]: the LED drive values that display a wanted reflectance best;
//! * [`method`]: a method with its settings, and [`solve`], which runs any of them.

pub mod baseline;
pub mod detail;
pub mod frame;
pub mod joint;
pub mod led_fit;
pub mod method;
pub mod placement;
pub mod problem;
pub mod proposed;

pub use detail::SubPatchDetail;
pub use frame::{
    CompensatedRange, FrameCompensation, ReflectanceModel, compensate_frame, reflectance_model,
    reflectance_sensitivity,
};
pub use joint::JointOptions;
pub use led_fit::LedFitOptions;
pub use method::{Method, solve};
pub use problem::{
    InvalidOption, MethodError, MethodKind, Objective, Problem, Solution, Timings, median_positive,
};
pub use proposed::{LedWeighting, ProposedOptions, UpdateRule};
