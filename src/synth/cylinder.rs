//! Capped cylinder, possibly tilted: the thin sticks and stems of the "thin structure" case.

use super::ray::{Hit, Ray, T_MIN};
use super::shape::SurfacePoint;
use nalgebra::{Point3, Vector3};

#[derive(Clone, Debug)]
pub struct Cylinder {
    /// Centre of the bottom cap.
    pub base: Point3<f64>,
    /// Unit axis from the bottom cap to the top cap.
    pub axis: Vector3<f64>,
    pub length: f64,
    pub radius: f64,
}

impl Cylinder {
    pub fn bounding_sphere(&self) -> (Point3<f64>, f64) {
        (
            self.base + self.axis * (0.5 * self.length),
            (0.5 * self.length).hypot(self.radius),
        )
    }

    pub fn intersect(&self, ray: &Ray, t_max: f64) -> Option<Hit> {
        let a = self.axis;
        let w = ray.origin - self.base;
        let (wa, da) = (w.dot(&a), ray.dir.dot(&a));
        let wp = w - a * wa; // components across the axis
        let dp = ray.dir - a * da;
        let mut best: Option<Hit> = None;
        let mut consider = |t: f64, normal: Vector3<f64>| {
            if t > T_MIN && t <= t_max && best.is_none_or(|b| t < b.t) {
                best = Some(Hit { t, normal });
            }
        };
        // Side: |wp + t·dp|² = r².
        let qa = dp.norm_squared();
        if qa > 0.0 {
            let qb = wp.dot(&dp);
            let qc = wp.norm_squared() - self.radius * self.radius;
            let disc = qb * qb - qa * qc;
            if disc >= 0.0 {
                let s = disc.sqrt();
                for t in [(-qb - s) / qa, (-qb + s) / qa] {
                    let h = wa + t * da;
                    if (0.0..=self.length).contains(&h) {
                        consider(t, (wp + dp * t) / self.radius);
                    }
                }
            }
        }
        // Caps at h = 0 and h = length.
        if da != 0.0 {
            for (h, n) in [(0.0, -a), (self.length, a)] {
                let t = (h - wa) / da;
                if (wp + dp * t).norm_squared() <= self.radius * self.radius {
                    consider(t, n);
                }
            }
        }
        best
    }

    pub fn surface_samples(&self, spacing: f64) -> Vec<SurfacePoint> {
        let a = self.axis;
        let helper = if a.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let e1 = a.cross(&helper).normalize();
        let e2 = a.cross(&e1);
        let mut out = Vec::new();
        let n_around = ((2.0 * std::f64::consts::PI * self.radius / spacing).ceil() as usize).max(6);
        let n_along = ((self.length / spacing).ceil() as usize).max(1);
        for i in 0..n_along {
            let h = (i as f64 + 0.5) * self.length / n_along as f64;
            for j in 0..n_around {
                let phi = 2.0 * std::f64::consts::PI * j as f64 / n_around as f64;
                let normal = e1 * phi.cos() + e2 * phi.sin();
                out.push(SurfacePoint {
                    p: self.base + a * h + normal * self.radius,
                    normal,
                });
            }
        }
        // Caps: square grid clipped to the disc (the centre always included).
        let n = ((self.radius / spacing).ceil() as i64).max(0);
        for (h, normal) in [(0.0, -a), (self.length, a)] {
            for i in -n..=n {
                for j in -n..=n {
                    let (x, y) = (i as f64 * spacing, j as f64 * spacing);
                    if x * x + y * y <= self.radius * self.radius {
                        out.push(SurfacePoint {
                            p: self.base + a * h + e1 * x + e2 * y,
                            normal,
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
    fn side_and_cap_hits() {
        let c = Cylinder {
            base: Point3::origin(),
            axis: Vector3::z(),
            length: 10.0,
            radius: 1.0,
        };
        let side = c
            .intersect(&Ray::new(Point3::new(5.0, 0.0, 3.0), -Vector3::x()), 100.0)
            .unwrap();
        assert!((side.t - 4.0).abs() < 1e-12 && (side.normal - Vector3::x()).norm() < 1e-12);
        let cap = c
            .intersect(&Ray::new(Point3::new(0.5, 0.0, 20.0), -Vector3::z()), 100.0)
            .unwrap();
        assert!((cap.t - 10.0).abs() < 1e-12 && (cap.normal - Vector3::z()).norm() < 1e-12);
        assert!(
            c.intersect(&Ray::new(Point3::new(5.0, 0.0, 11.0), -Vector3::x()), 100.0)
                .is_none()
        );
    }
}
