//! DTU observability mask (`ObsMask/ObsMaskNNN_10.mat`): a logical voxel grid `ObsMask` over
//! the bounding box `BB` (2×3: min row, max row) with voxel size `Res` (mm). Only reconstructed
//! points inside an observed voxel count for accuracy (the structured-light scanner saw there).

use crate::error::{Error, Result};
use crate::io::mat::read_mat;
use nalgebra::Point3;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
pub struct ObsMask {
    pub path: PathBuf,
    /// Voxel counts along x, y, z.
    pub dims: [usize; 3],
    /// Column-major (x fastest), as MATLAB stores `ObsMask`.
    pub voxels: Vec<bool>,
    pub bb_min: [f64; 3],
    pub bb_max: [f64; 3],
    pub res: f64,
}

impl ObsMask {
    /// Reads `ObsMask`, `BB` and `Res` from a MAT-file.
    pub fn load(path: &Path) -> Result<ObsMask> {
        let mat = read_mat(path)?;
        let mask = mat.get("ObsMask")?;
        let dims = match mask.dims.as_slice() {
            [x, y] => [*x, *y, 1], // MATLAB drops a trailing singleton dimension
            [x, y, z] => [*x, *y, *z],
            other => {
                return Err(Error::invalid(
                    path,
                    format!("ObsMask has dimensions {other:?}, expected a 3-D voxel grid"),
                ));
            }
        };
        let voxels = mask.to_bool();
        let (bb_dims, bb) = mat.numeric("BB")?;
        if bb_dims != [2, 3] {
            return Err(Error::invalid(
                path,
                format!("BB has dimensions {bb_dims:?}, expected 2×3"),
            ));
        }
        // Column-major 2×3: BB(1,:) = [bb[0], bb[2], bb[4]], BB(2,:) = [bb[1], bb[3], bb[5]].
        let bb_min = [bb[0], bb[2], bb[4]];
        let bb_max = [bb[1], bb[3], bb[5]];
        let (_, res) = mat.numeric("Res")?;
        let res = match res.as_slice() {
            [r] => *r,
            other => {
                return Err(Error::invalid(
                    path,
                    format!("Res holds {} values, expected one", other.len()),
                ));
            }
        };
        let mask = ObsMask {
            path: path.to_path_buf(),
            dims,
            voxels,
            bb_min,
            bb_max,
            res,
        };
        mask.validate()?;
        Ok(mask)
    }

    pub fn validate(&self) -> Result<()> {
        if !(self.res.is_finite() && self.res > 0.0) {
            return Err(Error::invalid(
                &self.path,
                format!("Res must be finite and > 0, got {}", self.res),
            ));
        }
        for a in 0..3 {
            if !(self.bb_min[a].is_finite() && self.bb_max[a].is_finite() && self.bb_min[a] <= self.bb_max[a]) {
                return Err(Error::invalid(
                    &self.path,
                    format!(
                        "bounding box BB is malformed: min {:?}, max {:?}",
                        self.bb_min, self.bb_max
                    ),
                ));
            }
        }
        if self.voxels.len() != self.dims.iter().product::<usize>() {
            return Err(Error::invalid(&self.path, "ObsMask size disagrees with its dimensions"));
        }
        Ok(())
    }

    /// Whether `p` falls in an observed voxel: index round((p − BB_min)/Res + 1), 1-based, as in
    /// the official `PointCompareMain.m` (MATLAB's round, half away from zero, like f64::round).
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        let mut idx = [0usize; 3];
        for a in 0..3 {
            let v = ((p[a] - self.bb_min[a]) / self.res + 1.0).round();
            if !(v >= 1.0 && v <= self.dims[a] as f64) {
                return false;
            }
            idx[a] = v as usize - 1;
        }
        self.voxels[idx[0] + self.dims[0] * (idx[1] + self.dims[1] * idx[2])]
    }

    /// Whether `p` is inside the bounding box (the region the official code measures distances in).
    pub fn in_bounding_box(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|a| p[a] >= self.bb_min[a] && p[a] <= self.bb_max[a])
    }

    pub fn observed_voxels(&self) -> usize {
        self.voxels.iter().filter(|v| **v).count()
    }
}
