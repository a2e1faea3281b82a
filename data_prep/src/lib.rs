//! Ground truth → training samples for mpsim: GT point clouds, Katz hidden-point removal and
//! balanced positive/negative tuple sampling. Knows nalgebra types only, not mpsim's, so mpsim
//! can depend on it without a cycle.

pub mod atomic;
pub mod index;
pub mod ply;
pub mod sample;
