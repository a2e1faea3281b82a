//! The homography a fronto-parallel reference-frame plane z = d induces from reference pixels to
//! source pixels. The sweep and the training-patch cutter both warp through this one function,
//! so the learned similarity is trained on exactly what it scores at test time.

use crate::camera::Camera;
use nalgebra::{Matrix3, Vector3};

/// Everything of the (reference, source) pair that does not depend on the plane depth.
#[derive(Clone, Debug)]
pub struct PlaneHomography {
    /// K_s · R_rel · K_r⁻¹
    rotation_part: Matrix3<f64>,
    /// K_s · t_rel · (0 0 1) · K_r⁻¹  (divided by d per plane)
    translation_part: Matrix3<f64>,
}

impl PlaneHomography {
    pub fn new(reference: &Camera, source: &Camera) -> Self {
        let r_rel = source.r * reference.r.transpose();
        let t_rel = source.t - r_rel * reference.t;
        let k_r_inv = reference.k.try_inverse().unwrap_or_else(Matrix3::identity);
        let n = Vector3::new(0.0, 0.0, 1.0);
        PlaneHomography {
            rotation_part: source.k * r_rel * k_r_inv,
            translation_part: source.k * (t_rel * n.transpose()) * k_r_inv,
        }
    }

    /// H(d): reference pixel (homogeneous) → source pixel, for the plane at depth d.
    pub fn at_depth(&self, depth: f64) -> Matrix3<f64> {
        self.rotation_part + self.translation_part / depth
    }
}

/// Maps a reference pixel through H.
#[inline]
pub fn apply(h: &Matrix3<f64>, x: f64, y: f64) -> (f64, f64) {
    let w = h[(2, 0)] * x + h[(2, 1)] * y + h[(2, 2)];
    (
        (h[(0, 0)] * x + h[(0, 1)] * y + h[(0, 2)]) / w,
        (h[(1, 0)] * x + h[(1, 1)] * y + h[(1, 2)]) / w,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_matches_unproject_then_project() {
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 505.0, 240.0, 0.0, 0.0, 1.0);
        let r0 = nalgebra::Rotation3::from_euler_angles(0.05, 0.1, -0.02).into_inner();
        let r1 = nalgebra::Rotation3::from_euler_angles(-0.02, 0.2, 0.03).into_inner();
        let a = Camera::new(k, r0, Vector3::new(0.1, 0.0, 1.0), 640, 480);
        let b = Camera::new(k, r1, Vector3::new(-0.3, 0.05, 1.1), 640, 480);
        let h = PlaneHomography::new(&a, &b).at_depth(3.5);
        let (u, v) = apply(&h, 123.0, 321.5);
        let (p, _) = b.project(&a.unproject(123.0, 321.5, 3.5));
        assert!((u - p.x).abs() < 1e-8 && (v - p.y).abs() < 1e-8);
    }
}
