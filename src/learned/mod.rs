//! The learned multi-patch similarity: the network ([`model`]), training patches cut with the
//! sweep's warp ([`data`]), the trainer ([`training`]) and the network as a sweep cost
//! ([`inference`]).

pub mod backend;
pub mod bench;
pub mod checkpoint;
pub mod curves;
pub mod data;
pub mod gt_samples;
pub mod inference;
pub mod model;
pub mod stereo;
pub mod training;
