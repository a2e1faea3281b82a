//! mpsim — learned multi-patch similarity (Hartmann et al., ICCV 2017) and classic plane-sweep
//! multi-view stereo, in pure Rust.
//!
//! Pipeline: [`readers`] load a calibrated [`scene::Scene`]; [`sweep`] scores depth planes with
//! a [`sweep::cost::PlaneCost`] and picks the best per pixel; [`eval`] compares with ground truth.

pub mod bench;
pub mod camera;
pub mod commands;
pub mod depth_job;
pub mod depth_map;
pub mod error;
pub mod eval;
pub mod fusion;
pub mod gray_image;
pub mod io;
pub mod learned;
pub mod limits;
pub mod output;
pub mod prep;
pub mod readers;
pub mod reconstruct;
pub mod resources;
pub mod scene;
pub mod scene_check;
pub mod source_scale;
pub mod sweep;
pub mod sweep_preset;
pub mod synth;
pub mod table;
pub mod view_selection;

pub use error::{Error, Result};
