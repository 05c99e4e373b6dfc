//! interreflect: inter-reflection compensation for immersive projection screens.
//!
//! The crate is layered (see ARCHITECTURE.md): [`model`] is the Bevy-free numeric core (a
//! crate of its own, so nothing in it can reach for Bevy); [`scene`] reads, validates and
//! builds scene files into the model's types; [`pipeline`] runs the computations a scene
//! needs and [`simulate`] the compensation methods on it; [`sim`] runs all of that as a Bevy
//! plugin (with or without a window); [`movie`] plays moving content on a coating that lags
//! behind it; [`study`] varies a scene over many points and [`placement`] places its LEDs;
//! [`export`], [`reproduce`] and [`bench`] back the command line.

pub use interreflect_model as model;

pub mod bench;
pub mod export;
pub mod hardware;
pub mod input;
pub mod movie;
pub mod output;
pub mod pipeline;
pub mod placement;
pub mod progress_lines;
pub mod reproduce;
pub mod scene;
pub mod sim;
pub mod simulate;
pub mod study;
pub mod view;
