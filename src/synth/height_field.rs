//! Height field z = h(x, y) over a rectangle: a smooth relief of Gaussian bumps lying on the
//! ground (a draped cloth, a terrain model). Only the top surface exists; its edges sit
//! `base` above the ground.

use super::ray::{Hit, Ray, T_MIN, ray_box};
use super::shape::{SurfacePoint, grid_1d};
use nalgebra::{Point3, Rotation3, Vector2, Vector3};

#[derive(Clone, Debug)]
pub struct Bump {
    /// Centre in the patch's local xy (mm).
    pub center: Vector2<f64>,
    /// Height (mm, positive).
    pub amplitude: f64,
    /// Standard deviation (mm).
    pub sigma: f64,
}

#[derive(Clone, Debug)]
pub struct HeightField {
    /// Patch centre on the ground (z is the ground height).
    pub center: Point3<f64>,
    /// Patch local axes → world (a yaw about z).
    pub rotation: Rotation3<f64>,
    pub half_x: f64,
    pub half_y: f64,
    /// Height of the flat part above `center.z`.
    pub base: f64,
    pub bumps: Vec<Bump>,
    /// Per-cell bounds of a CELLS×CELLS grid over the patch, row-major (y, x).
    cells: Vec<CellBound>,
    /// Upper bound of h over the whole patch.
    top: f64,
    /// Smallest march step (mm), see [`MIN_STEP_SIGMAS`].
    min_step: f64,
}

/// Rigorous bounds of h and |∇h| over one grid cell, from each bump's distance range to it.
#[derive(Clone, Copy, Debug)]
struct CellBound {
    top: f64,
    slope: f64,
}

/// Grid cells per side. Rays skip the cells they pass above and march the others with the
/// cell's own slope bound, which is far tighter than a global one.
const CELLS: usize = 16;

/// Smallest march step as a fraction of the narrowest bump's σ. The march bisects as soon as
/// it crosses the surface, so the only thing a step can jump over is a sliver where the ray
/// dips into a bump for less than a step (grazing a silhouette); at σ/8 that is far below a
/// pixel.
const MIN_STEP_SIGMAS: f64 = 0.125;

/// The hit is located to this distance along the ray (mm).
const ROOT_TOL_MM: f64 = 1e-7;

impl HeightField {
    pub fn new(center: Point3<f64>, yaw: f64, half_x: f64, half_y: f64, base: f64, bumps: Vec<Bump>) -> Self {
        let (cw, ch) = (2.0 * half_x / CELLS as f64, 2.0 * half_y / CELLS as f64);
        let mut cells = Vec::with_capacity(CELLS * CELLS);
        for j in 0..CELLS {
            for i in 0..CELLS {
                let lo = Vector2::new(-half_x + i as f64 * cw, -half_y + j as f64 * ch);
                let hi = lo + Vector2::new(cw, ch);
                cells.push(cell_bound(&bumps, base, &lo, &hi));
            }
        }
        let top = cells.iter().map(|c| c.top).fold(base, f64::max);
        let sigma_min = bumps.iter().map(|b| b.sigma).fold(f64::INFINITY, f64::min);
        let min_step = if sigma_min.is_finite() {
            MIN_STEP_SIGMAS * sigma_min
        } else {
            half_x.min(half_y)
        };
        HeightField {
            center,
            rotation: Rotation3::from_axis_angle(&Vector3::z_axis(), yaw),
            half_x,
            half_y,
            base,
            bumps,
            cells,
            top,
            min_step,
        }
    }

    /// Upper bound of |∇h| over the patch.
    pub fn slope_bound(&self) -> f64 {
        self.cells.iter().map(|c| c.slope).fold(0.0, f64::max)
    }

    pub fn bounding_sphere(&self) -> (Point3<f64>, f64) {
        let mid = self.center + Vector3::z() * (0.5 * self.top);
        (mid, Vector3::new(self.half_x, self.half_y, 0.5 * self.top).norm())
    }

    /// Height above `center.z` at local (x, y), and its gradient.
    pub fn height(&self, x: f64, y: f64) -> (f64, Vector2<f64>) {
        let mut h = self.base;
        let mut g = Vector2::zeros();
        for b in &self.bumps {
            let d = Vector2::new(x, y) - b.center;
            let r2 = d.norm_squared() / (2.0 * b.sigma * b.sigma);
            if r2 > 40.0 {
                continue; // e^-40 ≈ 4e-18 of the amplitude: nothing
            }
            let e = b.amplitude * (-r2).exp();
            h += e;
            g -= d * (e / (b.sigma * b.sigma));
        }
        (h, g)
    }

    fn local_normal(&self, x: f64, y: f64) -> Vector3<f64> {
        let (_, g) = self.height(x, y);
        Vector3::new(-g.x, -g.y, 1.0).normalize()
    }

    pub fn intersect(&self, ray: &Ray, t_max: f64) -> Option<Hit> {
        let inv = self.rotation.inverse();
        let o = inv * (ray.origin - self.center);
        let d = inv * ray.dir;
        let lo = Vector3::new(-self.half_x, -self.half_y, 0.0);
        let hi = Vector3::new(self.half_x, self.half_y, self.top);
        let (t0, t1, _, _) = ray_box(&o, &d, &lo, &hi, t_max)?;
        let t0 = t0.max(T_MIN);
        let f = |t: f64| {
            let p = o + d * t;
            p.z - self.height(p.x, p.y).0
        };
        let above = f(t0) > 0.0;
        let min_step = self.min_step / d.norm();
        let dxy = d.xy().norm();

        // 2-D DDA over the cells the ray's ground track crosses, in order.
        let (cw, ch) = (2.0 * self.half_x / CELLS as f64, 2.0 * self.half_y / CELLS as f64);
        let p0 = o + d * t0;
        let cell_of = |v: f64, lo: f64, size: f64| (((v - lo) / size).floor().max(0.0) as usize).min(CELLS - 1);
        let (mut ix, mut iy) = (cell_of(p0.x, -self.half_x, cw), cell_of(p0.y, -self.half_y, ch));
        let next_boundary = |i: usize, lo: f64, size: f64, p: f64, dv: f64| {
            if dv > 0.0 {
                (lo + (i + 1) as f64 * size - p) / dv
            } else if dv < 0.0 {
                (lo + i as f64 * size - p) / dv
            } else {
                f64::INFINITY
            }
        };
        let mut tx = t0 + next_boundary(ix, -self.half_x, cw, p0.x, d.x);
        let mut ty = t0 + next_boundary(iy, -self.half_y, ch, p0.y, d.y);
        let (dtx, dty) = (cw / d.x.abs(), ch / d.y.abs());
        let mut ta = t0;
        loop {
            let tb = tx.min(ty).min(t1);
            let cell = self.cells[iy * CELLS + ix];
            let z_low = (o.z + d.z * ta).min(o.z + d.z * tb);
            // A ray from above that stays above the cell's top cannot meet the surface here.
            if !(above && z_low > cell.top) {
                // |df/dt| ≤ |d_z| + slope·|d_xy| inside the cell: stepping f/that never jumps
                // over a crossing.
                let rate = d.z.abs() + cell.slope * dxy;
                let mut t = ta;
                let mut ft = f(t);
                while t < tb {
                    let step = (ft.abs() / rate).max(min_step);
                    let tn = (t + step).min(tb);
                    let fn_ = f(tn);
                    if (fn_ > 0.0) != above {
                        let th = bisect(&f, t, tn, above, ROOT_TOL_MM / d.norm());
                        let p = o + d * th;
                        return Some(Hit {
                            t: th,
                            normal: self.rotation * self.local_normal(p.x, p.y),
                        });
                    }
                    t = tn;
                    ft = fn_;
                }
            }
            if tb >= t1 {
                return None;
            }
            ta = tb;
            if tx < ty {
                if (d.x > 0.0 && ix + 1 >= CELLS) || (d.x < 0.0 && ix == 0) {
                    return None;
                }
                ix = if d.x > 0.0 { ix + 1 } else { ix - 1 };
                tx += dtx;
            } else {
                if (d.y > 0.0 && iy + 1 >= CELLS) || (d.y < 0.0 && iy == 0) {
                    return None;
                }
                iy = if d.y > 0.0 { iy + 1 } else { iy - 1 };
                ty += dty;
            }
        }
    }

    pub fn surface_samples(&self, spacing: f64) -> Vec<SurfacePoint> {
        let mut out = Vec::new();
        for x in grid_1d(self.half_x, spacing) {
            for y in grid_1d(self.half_y, spacing) {
                let (h, _) = self.height(x, y);
                out.push(SurfacePoint {
                    p: self.center + self.rotation * Vector3::new(x, y, h),
                    normal: self.rotation * self.local_normal(x, y),
                });
            }
        }
        out
    }
}

/// The crossing of `f` in `[a, b]` (where it changes sign), by the Illinois variant of
/// regula falsi: superlinear on the smooth relief, bracketing (so it cannot escape the
/// interval), stopped when the bracket is below `tol`.
fn bisect(f: &impl Fn(f64) -> f64, mut a: f64, mut b: f64, above: bool, tol: f64) -> f64 {
    let (mut fa, mut fb) = (f(a), f(b));
    let mut side = 0i8;
    for _ in 0..100 {
        if (b - a).abs() <= tol {
            break;
        }
        let m = if fa != fb {
            ((a * fb - b * fa) / (fb - fa)).clamp(a.min(b), a.max(b))
        } else {
            0.5 * (a + b)
        };
        let fm = f(m);
        if fm == 0.0 {
            return m;
        }
        if (fm > 0.0) == above {
            a = m;
            fa = fm;
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            b = m;
            fb = fm;
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
    }
    0.5 * (a + b)
}

/// Bounds of h and |∇h| over the rectangle `[lo, hi]`. A bump's height A·e^{−r²/2σ²} falls
/// with the distance r from its centre and its slope A·r/σ²·e^{−r²/2σ²} peaks at r = σ, so
/// the distance range of the rectangle from the centre bounds both.
fn cell_bound(bumps: &[Bump], base: f64, lo: &Vector2<f64>, hi: &Vector2<f64>) -> CellBound {
    let mut top = base;
    let mut slope = 0.0;
    for b in bumps {
        let nearest = Vector2::new(b.center.x.clamp(lo.x, hi.x), b.center.y.clamp(lo.y, hi.y));
        let r_min = (nearest - b.center).norm();
        let far = Vector2::new(
            if (b.center.x - lo.x).abs() > (b.center.x - hi.x).abs() {
                lo.x
            } else {
                hi.x
            },
            if (b.center.y - lo.y).abs() > (b.center.y - hi.y).abs() {
                lo.y
            } else {
                hi.y
            },
        );
        let r_max = (far - b.center).norm();
        let s2 = b.sigma * b.sigma;
        let g = |r: f64| b.amplitude * r / s2 * (-r * r / (2.0 * s2)).exp();
        top += b.amplitude * (-r_min * r_min / (2.0 * s2)).exp();
        slope += if r_min <= b.sigma && b.sigma <= r_max {
            g(b.sigma)
        } else if r_max < b.sigma {
            g(r_max)
        } else {
            g(r_min)
        };
    }
    // A little headroom against rounding.
    CellBound {
        top: top * (1.0 + 1e-9) + 1e-9,
        slope: slope * (1.0 + 1e-9),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bumpy() -> HeightField {
        HeightField::new(
            Point3::new(10.0, -5.0, 0.0),
            0.3,
            40.0,
            30.0,
            1.0,
            vec![
                Bump {
                    center: Vector2::new(5.0, 3.0),
                    amplitude: 15.0,
                    sigma: 8.0,
                },
                Bump {
                    center: Vector2::new(-12.0, -6.0),
                    amplitude: 7.0,
                    sigma: 4.0,
                },
            ],
        )
    }

    #[test]
    fn march_lands_on_the_surface() {
        let hf = bumpy();
        let cam = Point3::new(-300.0, 200.0, 500.0);
        for target in [(5.0, 3.0), (-12.0, -6.0), (20.0, 20.0), (-30.0, 10.0)] {
            let local = Vector3::new(target.0, target.1, hf.height(target.0, target.1).0);
            let p = hf.center + hf.rotation * local;
            let ray = Ray::new(cam, p - cam);
            let hit = hf.intersect(&ray, 10.0).expect("ray towards a surface point hits");
            // The first crossing is at or before the target (something may occlude it).
            assert!(hit.t <= 1.0 + 1e-9, "{}", hit.t);
            let q = hf.rotation.inverse() * (ray.at(hit.t) - hf.center);
            assert!((q.z - hf.height(q.x, q.y).0).abs() < 1e-6);
        }
        // Straight down onto the top of the big bump: no occluder, so exactly the target.
        let top = hf.center + hf.rotation * Vector3::new(5.0, 3.0, 0.0);
        let hit = hf
            .intersect(&Ray::new(top + Vector3::z() * 100.0, -Vector3::z()), 1000.0)
            .unwrap();
        assert!((100.0 - hit.t - hf.height(5.0, 3.0).0).abs() < 1e-6);
        assert!(hit.normal.z > 0.99);
    }
}
