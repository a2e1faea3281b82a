//! Pinhole camera: `x_cam = R·X_world + t`, `pixel ~ K·x_cam`.
//!
//! Pixel convention: integer coordinates are pixel *centres* (the centre of the top-left pixel
//! is (0, 0)). Readers of formats with the corner convention (COLMAP) shift the principal
//! point by −0.5 when loading.

use nalgebra::{Matrix3, Matrix3x4, Point3, Vector2, Vector3};

#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// Intrinsics, upper triangular with K[2][2] = 1.
    pub k: Matrix3<f64>,
    /// World→camera rotation (orthonormal, det +1).
    pub r: Matrix3<f64>,
    /// World→camera translation.
    pub t: Vector3<f64>,
    pub width: usize,
    pub height: usize,
}

impl Camera {
    pub fn new(k: Matrix3<f64>, r: Matrix3<f64>, t: Vector3<f64>, width: usize, height: usize) -> Self {
        Camera { k, r, t, width, height }
    }

    /// Checks that the numbers are finite, K is a sane intrinsic matrix and R is a rotation.
    /// Returns a human-readable reason on failure (the caller adds the file name).
    pub fn validate(&self) -> Result<(), String> {
        let finite = self
            .k
            .iter()
            .chain(self.r.iter())
            .chain(self.t.iter())
            .all(|v| v.is_finite());
        if !finite {
            return Err("camera has non-finite values".into());
        }
        if self.k[(0, 0)] <= 0.0 || self.k[(1, 1)] <= 0.0 {
            return Err(format!(
                "focal lengths must be positive, got fx={} fy={}",
                self.k[(0, 0)],
                self.k[(1, 1)]
            ));
        }
        if (self.k[(2, 2)] - 1.0).abs() > 1e-9
            || self.k[(2, 0)] != 0.0
            || self.k[(2, 1)] != 0.0
            || self.k[(1, 0)] != 0.0
        {
            return Err("K must be upper triangular with K[2][2] = 1".into());
        }
        let orth = (self.r.transpose() * self.r - Matrix3::identity()).abs().max();
        if orth > 1e-4 || self.r.determinant() < 0.0 {
            return Err(format!(
                "R is not a rotation (|RᵀR − I| = {orth:.2e}, det = {:.4})",
                self.r.determinant()
            ));
        }
        if self.width == 0 || self.height == 0 {
            return Err("image size is zero".into());
        }
        Ok(())
    }

    /// Camera centre in world coordinates, C = −Rᵀt.
    pub fn center(&self) -> Point3<f64> {
        Point3::from(-(self.r.transpose() * self.t))
    }

    /// Unit viewing direction (optical axis) in world coordinates.
    pub fn axis(&self) -> Vector3<f64> {
        self.r.row(2).transpose()
    }

    /// 3×4 projection matrix P = K [R | t].
    pub fn projection(&self) -> Matrix3x4<f64> {
        let mut rt = Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.r);
        rt.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.t);
        self.k * rt
    }

    /// World point → camera coordinates.
    pub fn to_camera(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.r * p.coords + self.t
    }

    /// World point → (pixel, depth). Depth is the camera-frame z; callers check z > 0.
    pub fn project(&self, p: &Point3<f64>) -> (Vector2<f64>, f64) {
        let c = self.to_camera(p);
        let h = self.k * c;
        (Vector2::new(h.x / h.z, h.y / h.z), c.z)
    }

    /// Pixel and depth (camera z) → world point.
    pub fn unproject(&self, px: f64, py: f64, depth: f64) -> Point3<f64> {
        let ray = self.k.try_inverse().unwrap_or_else(Matrix3::identity) * Vector3::new(px, py, 1.0);
        let c = ray * (depth / ray.z);
        Point3::from(self.r.transpose() * (c - self.t))
    }

    /// The camera for the image resampled by `s` (0.5 = half resolution). Keeps the
    /// pixel-centre convention: x' = (x + 0.5)·s − 0.5.
    pub fn scaled(&self, s: f64, width: usize, height: usize) -> Camera {
        let mut k = self.k;
        k[(0, 0)] *= s;
        k[(0, 1)] *= s;
        k[(1, 1)] *= s;
        k[(0, 2)] = (k[(0, 2)] + 0.5) * s - 0.5;
        k[(1, 2)] = (k[(1, 2)] + 0.5) * s - 0.5;
        Camera {
            k,
            r: self.r,
            t: self.t,
            width,
            height,
        }
    }

    /// Decomposes P = K [R | t] (RQ decomposition of the left 3×3 block), normalising K so
    /// that its diagonal is positive and K[2][2] = 1. Fails on a singular or non-finite P.
    pub fn from_projection(p: &Matrix3x4<f64>, width: usize, height: usize) -> Result<Camera, String> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err("projection matrix has non-finite values".into());
        }
        let m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into_owned();
        if m.determinant().abs() < 1e-12 * m.norm().powi(3) {
            return Err("projection matrix is singular".into());
        }
        let (mut k, mut r) = rq3(&m);
        // Make diag(K) positive: K·D, D·R with D = diag(sign).
        for i in 0..3 {
            if k[(i, i)] < 0.0 {
                for row in 0..3 {
                    k[(row, i)] = -k[(row, i)];
                }
                for col in 0..3 {
                    r[(i, col)] = -r[(i, col)];
                }
            }
        }
        let scale = k[(2, 2)];
        let mut t = k.try_inverse().ok_or("K is singular")? * p.column(3);
        // P is defined up to scale (possibly negative): fix the sign so that det(R) = +1.
        if r.determinant() < 0.0 {
            r = -r;
            t = -t;
        }
        let k = k / scale;
        let cam = Camera { k, r, t, width, height };
        cam.validate()?;
        Ok(cam)
    }
}

/// RQ decomposition of a 3×3 matrix: M = K·R with K upper triangular and R orthonormal.
fn rq3(m: &Matrix3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    // With the row-reversal permutation J: M = K R  ⇔  (J Mᵀ J) = (J Rᵀ J)(J Kᵀ J) is a QR.
    let j = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let a = j * m.transpose() * j;
    let qr = a.qr();
    let q = qr.q();
    let r = qr.r();
    let k = j * r.transpose() * j;
    let rot = j * q.transpose() * j;
    (k, rot)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_camera() -> Camera {
        let k = Matrix3::new(800.0, 0.5, 320.0, 0.0, 810.0, 240.0, 0.0, 0.0, 1.0);
        let r = nalgebra::Rotation3::from_euler_angles(0.1, -0.3, 0.2).into_inner();
        Camera::new(k, r, Vector3::new(0.3, -0.2, 2.0), 640, 480)
    }

    #[test]
    fn projection_round_trips_through_rq() {
        let cam = sample_camera();
        for sign in [1.0, -3.5] {
            let back = Camera::from_projection(&(cam.projection() * sign), 640, 480).unwrap();
            assert!((back.k - cam.k).abs().max() < 1e-9, "{}", back.k);
            assert!((back.r - cam.r).abs().max() < 1e-9);
            assert!((back.t - cam.t).abs().max() < 1e-9);
        }
    }

    #[test]
    fn unproject_inverts_project() {
        let cam = sample_camera();
        let p = cam.unproject(100.25, 33.5, 4.2);
        let (px, z) = cam.project(&p);
        assert!((px - Vector2::new(100.25, 33.5)).norm() < 1e-9);
        assert!((z - 4.2).abs() < 1e-12);
    }

    #[test]
    fn scaling_keeps_pixel_centres() {
        let cam = sample_camera();
        let half = cam.scaled(0.5, 320, 240);
        let p = cam.unproject(10.0, 20.0, 3.0);
        let (a, _) = cam.project(&p);
        let (b, _) = half.project(&p);
        assert!(((a.x + 0.5) * 0.5 - 0.5 - b.x).abs() < 1e-9);
        assert!(((a.y + 0.5) * 0.5 - 0.5 - b.y).abs() < 1e-9);
    }

    #[test]
    fn singular_projection_is_rejected() {
        let p = Matrix3x4::zeros();
        assert!(Camera::from_projection(&p, 10, 10).is_err());
    }
}
