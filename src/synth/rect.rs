//! Planar rectangle (a panel or the ground board), visible from both sides.

use super::ray::{Hit, Ray, T_MIN};
use super::shape::{SurfacePoint, grid_1d};
use nalgebra::{Point3, Vector3};

#[derive(Clone, Debug)]
pub struct Rect {
    pub center: Point3<f64>,
    /// Unit in-plane axes (orthogonal).
    pub u: Vector3<f64>,
    pub v: Vector3<f64>,
    pub half_u: f64,
    pub half_v: f64,
}

impl Rect {
    pub fn normal(&self) -> Vector3<f64> {
        self.u.cross(&self.v)
    }

    pub fn bounding_sphere(&self) -> (Point3<f64>, f64) {
        (self.center, self.half_u.hypot(self.half_v))
    }

    pub fn intersect(&self, ray: &Ray, t_max: f64) -> Option<Hit> {
        let n = self.normal();
        let denom = n.dot(&ray.dir);
        if denom.abs() < 1e-300 {
            return None;
        }
        let t = (self.center - ray.origin).dot(&n) / denom;
        if !(t > T_MIN && t <= t_max) {
            return None;
        }
        let q = ray.at(t) - self.center;
        if q.dot(&self.u).abs() > self.half_u || q.dot(&self.v).abs() > self.half_v {
            return None;
        }
        Some(Hit { t, normal: n })
    }

    pub fn surface_samples(&self, spacing: f64) -> Vec<SurfacePoint> {
        let n = self.normal();
        let mut out = Vec::new();
        for a in grid_1d(self.half_u, spacing) {
            for b in grid_1d(self.half_v, spacing) {
                out.push(SurfacePoint {
                    p: self.center + self.u * a + self.v * b,
                    normal: n,
                });
            }
        }
        out
    }
}
