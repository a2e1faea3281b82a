//! Rays and ray–surface hits shared by every synthetic shape.

use nalgebra::{Point3, Vector3};

/// `origin + t·dir`. `dir` need not be unit length: primary rays use the direction whose
/// camera-frame z is 1, so that the hit parameter `t` *is* the camera depth, exactly.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: Point3<f64>,
    pub dir: Vector3<f64>,
}

impl Ray {
    pub fn new(origin: Point3<f64>, dir: Vector3<f64>) -> Self {
        Ray { origin, dir }
    }

    #[inline]
    pub fn at(&self, t: f64) -> Point3<f64> {
        self.origin + self.dir * t
    }
}

/// The nearest intersection of a ray with one shape.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Ray parameter of the hit (in units of `Ray::dir`).
    pub t: f64,
    /// Outward unit surface normal at the hit (for one-sided surfaces, either side).
    pub normal: Vector3<f64>,
}

/// Smallest `t` accepted as a hit, so a ray leaving a surface does not hit it again at t ≈ 0.
pub const T_MIN: f64 = 1e-9;

/// Entry and exit parameters of a ray through an axis-aligned box `[lo, hi]` (slab method),
/// clipped to `[T_MIN, t_max]`; `None` when it misses. Also returns the axis (0–2) and side
/// (−1 low / +1 high face) of the entry face, which the box shape uses for its normal.
pub fn ray_box(
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    lo: &Vector3<f64>,
    hi: &Vector3<f64>,
    t_max: f64,
) -> Option<(f64, f64, usize, f64)> {
    let mut t0 = f64::NEG_INFINITY;
    let mut t1 = f64::INFINITY;
    let mut axis = 0;
    let mut side = -1.0;
    for i in 0..3 {
        if dir[i] == 0.0 {
            if origin[i] < lo[i] || origin[i] > hi[i] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / dir[i];
        let (mut a, mut b) = ((lo[i] - origin[i]) * inv, (hi[i] - origin[i]) * inv);
        let mut s = -1.0;
        if a > b {
            std::mem::swap(&mut a, &mut b);
            s = 1.0;
        }
        if a > t0 {
            t0 = a;
            axis = i;
            side = s;
        }
        t1 = t1.min(b);
    }
    if t0 > t1 || t1 < T_MIN || t0 > t_max {
        return None;
    }
    Some((t0, t1.min(t_max), axis, side))
}

/// Whether a ray can come closer than `radius` to `center` within `(T_MIN, t_max)`: the cheap
/// bounding-sphere test that runs before every exact shape intersection.
#[inline]
pub fn may_hit_sphere(ray: &Ray, center: &Point3<f64>, radius: f64, t_max: f64) -> bool {
    let oc = ray.origin - center;
    let a = ray.dir.norm_squared();
    let b = oc.dot(&ray.dir);
    let c = oc.norm_squared() - radius * radius;
    if c <= 0.0 {
        return true; // the origin is inside
    }
    if b > 0.0 {
        return false; // moving away
    }
    let disc = b * b - a * c;
    if disc < 0.0 {
        return false;
    }
    // Nearest entry parameter.
    let t_enter = (-b - disc.sqrt()) / a;
    t_enter <= t_max
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_slab_reports_entry_face() {
        let (t0, t1, axis, side) = ray_box(
            &Vector3::new(-5.0, 0.5, 0.5),
            &Vector3::new(2.0, 0.0, 0.0),
            &Vector3::zeros(),
            &Vector3::new(1.0, 1.0, 1.0),
            100.0,
        )
        .unwrap();
        assert!((t0 - 2.5).abs() < 1e-12 && (t1 - 3.0).abs() < 1e-12);
        assert_eq!((axis, side), (0, -1.0));
        assert!(
            ray_box(
                &Vector3::new(-5.0, 2.0, 0.5),
                &Vector3::new(1.0, 0.0, 0.0),
                &Vector3::zeros(),
                &Vector3::new(1.0, 1.0, 1.0),
                100.0
            )
            .is_none()
        );
    }

    #[test]
    fn bounding_sphere_test_is_conservative() {
        let ray = Ray::new(Point3::new(0.0, 0.0, -10.0), Vector3::new(0.0, 0.0, 1.0));
        assert!(may_hit_sphere(&ray, &Point3::new(0.9, 0.0, 0.0), 1.0, 100.0));
        assert!(!may_hit_sphere(&ray, &Point3::new(1.1, 0.0, 0.0), 1.0, 100.0));
        assert!(!may_hit_sphere(&ray, &Point3::new(0.0, 0.0, 0.0), 1.0, 5.0));
        assert!(!may_hit_sphere(&ray, &Point3::new(0.0, 0.0, -20.0), 1.0, 100.0));
    }
}
