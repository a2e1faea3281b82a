//! Sphere primitive.

use super::ray::{Hit, Ray, T_MIN};
use super::shape::SurfacePoint;
use nalgebra::{Point3, Vector3};

#[derive(Clone, Debug)]
pub struct Sphere {
    pub center: Point3<f64>,
    pub radius: f64,
}

impl Sphere {
    pub fn intersect(&self, ray: &Ray, t_max: f64) -> Option<Hit> {
        let oc = ray.origin - self.center;
        let a = ray.dir.norm_squared();
        let b = oc.dot(&ray.dir);
        let c = oc.norm_squared() - self.radius * self.radius;
        let disc = b * b - a * c;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        // Stable form of the two roots (avoids cancellation when b ≈ ±s).
        let q = if b > 0.0 { -(b + s) } else { -b + s };
        let (mut t0, mut t1) = (c / q, q / a);
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
        }
        let t = if t0 > T_MIN { t0 } else { t1 };
        if !(t > T_MIN && t <= t_max) {
            return None;
        }
        let normal = (ray.at(t) - self.center) / self.radius;
        Some(Hit { t, normal })
    }

    /// Fibonacci-lattice samples, one per `spacing²` of area.
    pub fn surface_samples(&self, spacing: f64) -> Vec<SurfacePoint> {
        let area = 4.0 * std::f64::consts::PI * self.radius * self.radius;
        let n = ((area / (spacing * spacing)).ceil() as usize).max(12);
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).max(0.0).sqrt();
                let phi = golden * i as f64;
                let normal = Vector3::new(r * phi.cos(), r * phi.sin(), z);
                SurfacePoint {
                    p: self.center + normal * self.radius,
                    normal,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_hits_near_side_and_misses_beside() {
        let s = Sphere {
            center: Point3::new(0.0, 0.0, 10.0),
            radius: 2.0,
        };
        let hit = s
            .intersect(&Ray::new(Point3::origin(), Vector3::new(0.0, 0.0, 2.0)), 100.0)
            .unwrap();
        assert!((hit.t - 4.0).abs() < 1e-12);
        assert!((hit.normal - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        assert!(
            s.intersect(&Ray::new(Point3::new(2.1, 0.0, 0.0), Vector3::z()), 100.0)
                .is_none()
        );
        // From inside, the far wall.
        let inside = s.intersect(&Ray::new(s.center, Vector3::x()), 100.0).unwrap();
        assert!((inside.t - 2.0).abs() < 1e-12);
    }

    #[test]
    fn samples_lie_on_the_surface() {
        let s = Sphere {
            center: Point3::new(1.0, 2.0, 3.0),
            radius: 5.0,
        };
        let pts = s.surface_samples(0.5);
        assert!(pts.len() >= 1256);
        for q in &pts {
            assert!(((q.p - s.center).norm() - 5.0).abs() < 1e-9);
        }
    }
}
