//! Ground truth → training samples for mpsim: GT point clouds, Katz hidden-point removal and
//! balanced positive/negative tuple sampling. Knows nalgebra types only, not mpsim's, so mpsim
//! can depend on it without a cycle.
//!
//! Pipeline (driven by mpsim's `prep`): [`lift`] GT depth maps into a world cloud (or read one
//! with [`ply`]), keep the points [`visibility`] finds visible from each reference ([`hpr`]),
//! draw positive/negative [`sample::SampleSpec`]s with [`sampling`] and stream them into an
//! [`index`].

pub mod atomic;
pub mod camera;
pub mod depth;
pub mod error;
pub mod hpr;
pub mod index;
pub mod lift;
pub mod ply;
pub mod sample;
pub mod sampling;
pub mod visibility;
