//! File formats: atomic writes, PFM depth maps, COLMAP dense arrays and workspaces, PLY point
//! clouds, PNG visualisations.

pub mod atomic;
pub mod colmap_array;
pub mod colmap_workspace;
pub mod mat;
pub mod output_dir;
pub mod pfm;

use crate::depth_map::DepthMap;
use crate::error::Result;
use std::path::Path;

/// Reads a depth map file: a COLMAP dense array when the name ends in `.bin`
/// ([`colmap_array`], e.g. `stereo/depth_maps/IMAGE.photometric.bin`), PFM otherwise.
pub fn read_depth_file(path: &Path) -> Result<DepthMap> {
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("bin")) {
        colmap_array::read_colmap_depth(path)
    } else {
        pfm::read_pfm(path)
    }
}
