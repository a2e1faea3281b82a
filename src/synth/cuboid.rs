//! Box primitive, standing upright and turned by a yaw angle about the world z axis.

use super::ray::{Hit, Ray, T_MIN, ray_box};
use super::shape::{SurfacePoint, grid_1d};
use nalgebra::{Point3, Rotation3, Vector3};

#[derive(Clone, Debug)]
pub struct Cuboid {
    pub center: Point3<f64>,
    /// Half edge lengths along the box's own axes.
    pub half: Vector3<f64>,
    /// Box axes → world.
    pub rotation: Rotation3<f64>,
}

impl Cuboid {
    pub fn new(center: Point3<f64>, half: Vector3<f64>, yaw: f64) -> Self {
        Cuboid {
            center,
            half,
            rotation: Rotation3::from_axis_angle(&Vector3::z_axis(), yaw),
        }
    }

    pub fn bounding_sphere(&self) -> (Point3<f64>, f64) {
        (self.center, self.half.norm())
    }

    pub fn intersect(&self, ray: &Ray, t_max: f64) -> Option<Hit> {
        let inv = self.rotation.inverse();
        let o = inv * (ray.origin - self.center);
        let d = inv * ray.dir;
        let (t0, _t1, axis, side) = ray_box(&o, &d, &(-self.half), &self.half, t_max)?;
        if t0 <= T_MIN {
            return None; // origin inside: never happens for cameras or offset shadow rays
        }
        let mut n = Vector3::zeros();
        n[axis] = side;
        Some(Hit {
            t: t0,
            normal: self.rotation * n,
        })
    }

    pub fn surface_samples(&self, spacing: f64) -> Vec<SurfacePoint> {
        let mut out = Vec::new();
        for axis in 0..3 {
            let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
            for side in [-1.0, 1.0] {
                let mut n = Vector3::zeros();
                n[axis] = side;
                for u in grid_1d(self.half[a], spacing) {
                    for v in grid_1d(self.half[b], spacing) {
                        let mut p = Vector3::zeros();
                        p[axis] = side * self.half[axis];
                        p[a] = u;
                        p[b] = v;
                        out.push(SurfacePoint {
                            p: self.center + self.rotation * p,
                            normal: self.rotation * n,
                        });
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turned_box_is_hit_on_its_rotated_face() {
        let b = Cuboid::new(
            Point3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 1.0, 1.0),
            45f64.to_radians(),
        );
        // Along −x towards the box: the rotated box's vertical edge is at x = √2.
        let hit = b
            .intersect(&Ray::new(Point3::new(10.0, 0.0, 0.0), -Vector3::x()), 100.0)
            .unwrap();
        assert!((hit.t - (10.0 - 2f64.sqrt())).abs() < 1e-9, "{}", hit.t);
        let top = b
            .intersect(&Ray::new(Point3::new(0.3, 0.2, 5.0), -Vector3::z()), 100.0)
            .unwrap();
        assert!((top.t - 4.0).abs() < 1e-12 && (top.normal - Vector3::z()).norm() < 1e-12);
    }
}
