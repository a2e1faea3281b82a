//! DTU ground plane (`ObsMask/PlaneNNN.mat`, variable `P`, 4×1): GT points with
//! [x y z 1]·P > 0 are "above" the table and count for completeness (`StlAbovePlane` in the
//! official `PointCompareMain.m`); the table itself is not part of the object.

use crate::error::{Error, Result};
use crate::io::mat::read_mat;
use nalgebra::Point3;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundPlane {
    /// (a, b, c, d): above when a·x + b·y + c·z + d > 0.
    pub p: [f64; 4],
}

impl GroundPlane {
    pub fn load(path: &Path) -> Result<GroundPlane> {
        let mat = read_mat(path)?;
        let (dims, v) = mat.numeric("P")?;
        let p: [f64; 4] = v
            .as_slice()
            .try_into()
            .map_err(|_| Error::invalid(path, format!("P has dimensions {dims:?}, expected 4×1")))?;
        if p.iter().any(|x| !x.is_finite()) || p[..3].iter().all(|x| *x == 0.0) {
            return Err(Error::invalid(path, format!("P = {p:?} is not a plane")));
        }
        Ok(GroundPlane { p })
    }

    pub fn above(&self, q: &Point3<f64>) -> bool {
        self.p[0] * q.x + self.p[1] * q.y + self.p[2] * q.z + self.p[3] > 0.0
    }
}
