//! data_prep's own pinhole camera (mpsim converts its `Camera` into this), so data_prep does not
//! depend on mpsim. Same conventions: `x_cam = R·X + t`, `pixel ~ K·x_cam`, integer pixel
//! coordinates are pixel centres (the top-left pixel's centre is (0, 0)).

use crate::error::{PrepResult, invalid};
use nalgebra::{Matrix3, Point3, Vector2, Vector3};

#[derive(Clone, Debug, PartialEq)]
pub struct PinholeCamera {
    /// Intrinsics (upper triangular, K[2][2] = 1).
    pub k: Matrix3<f64>,
    /// World→camera rotation.
    pub r: Matrix3<f64>,
    /// World→camera translation.
    pub t: Vector3<f64>,
    pub width: usize,
    pub height: usize,
}

impl PinholeCamera {
    /// Checks finiteness, an invertible K and a non-empty image (the caller names the view).
    pub fn validate(&self) -> PrepResult<()> {
        if !self
            .k
            .iter()
            .chain(self.r.iter())
            .chain(self.t.iter())
            .all(|v| v.is_finite())
        {
            return invalid("camera has non-finite values");
        }
        if self.k.determinant().abs() < 1e-12 || self.k[(2, 2)] == 0.0 {
            return invalid("camera intrinsics K are singular");
        }
        if self.width == 0 || self.height == 0 {
            return invalid("camera image size is zero");
        }
        Ok(())
    }

    /// Camera centre in world coordinates, C = −Rᵀt.
    pub fn center(&self) -> Point3<f64> {
        Point3::from(-(self.r.transpose() * self.t))
    }

    /// World point → camera frame.
    #[inline]
    pub fn to_camera(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.r * p.coords + self.t
    }

    /// World point → (pixel, depth z). The pixel is meaningless when z ≤ 0; callers check.
    #[inline]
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

    /// Whether pixel `(x, y)` lies within `margin` pixels inside the image's pixel-centre
    /// rectangle [0, W−1] × [0, H−1] (a negative margin reaches outside it).
    #[inline]
    pub fn contains(&self, x: f64, y: f64, margin: f64) -> bool {
        x >= margin && y >= margin && x <= self.width as f64 - 1.0 - margin && y <= self.height as f64 - 1.0 - margin
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unproject_inverts_project_and_centre_projects_nowhere() {
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
        let r = nalgebra::Rotation3::from_euler_angles(0.1, -0.2, 0.3).into_inner();
        let cam = PinholeCamera {
            k,
            r,
            t: Vector3::new(1.0, 2.0, 3.0),
            width: 640,
            height: 480,
        };
        let p = cam.unproject(100.5, 17.25, 7.0);
        let (px, z) = cam.project(&p);
        assert!((px.x - 100.5).abs() < 1e-9 && (px.y - 17.25).abs() < 1e-9 && (z - 7.0).abs() < 1e-12);
        assert!(cam.to_camera(&cam.center()).norm() < 1e-12);
        assert!(cam.contains(0.0, 479.0, 0.0) && !cam.contains(-0.1, 5.0, 0.0) && !cam.contains(10.0, 10.0, 15.5));
    }
}
