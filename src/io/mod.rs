//! File formats: atomic writes, PFM depth maps, PLY point clouds, PNG visualisations.

pub mod atomic;
pub mod mat;
pub mod output_dir;
pub mod pfm;
