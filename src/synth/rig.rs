//! Camera positions on DTU-like arcs: cameras on a sphere around a look-at point, arranged
//! in arcs of constant elevation, all facing the point with the world z axis up.

use super::config::RigConfig;
use super::dtu_rig::dtu_cameras;
use crate::camera::Camera;
use crate::error::Result;
use nalgebra::{Matrix3, Point3, Vector3};

/// The cameras of the rig, in file order (position 1 first): DTU's own poses when
/// `dtu_calibration` names a calibration folder, generated arcs otherwise.
pub fn rig_cameras(rig: &RigConfig) -> Result<Vec<Camera>> {
    match &rig.dtu_calibration {
        Some(dir) => dtu_cameras(dir, rig.views, rig.width, rig.height, rig.look_at_height_mm),
        None => Ok(arc_cameras(rig)),
    }
}

/// The generated arcs, in file order (position 1 first).
pub fn arc_cameras(rig: &RigConfig) -> Vec<Camera> {
    let target = Point3::new(0.0, 0.0, rig.look_at_height_mm);
    let k = intrinsics(rig);
    let elevations = arc_elevations(rig);
    let counts = cameras_per_arc(rig.views, &elevations);
    let mut cameras = Vec::with_capacity(rig.views);
    for (arc, (&el, &n)) in elevations.iter().zip(&counts).enumerate() {
        let span = rig.azimuth_span_deg.to_radians();
        let mut azimuths: Vec<f64> = (0..n)
            .map(|j| {
                if n == 1 {
                    0.0
                } else {
                    -0.5 * span + span * j as f64 / (n - 1) as f64
                }
            })
            .collect();
        // Snake order, like the robot's path: neighbouring positions stay neighbours.
        if arc % 2 == 1 {
            azimuths.reverse();
        }
        for az in azimuths {
            let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let center = target + dir * rig.radius_mm;
            cameras.push(look_at(k, &center, &target, rig.width, rig.height));
        }
    }
    cameras
}

/// K with square pixels, the horizontal field of view of the config and the principal point
/// at the image centre (pixel-centre convention: (w−1)/2, (h−1)/2).
pub fn intrinsics(rig: &RigConfig) -> Matrix3<f64> {
    let f = 0.5 * rig.width as f64 / (0.5 * rig.fov_x_deg.to_radians()).tan();
    Matrix3::new(
        f,
        0.0,
        0.5 * (rig.width as f64 - 1.0),
        0.0,
        f,
        0.5 * (rig.height as f64 - 1.0),
        0.0,
        0.0,
        1.0,
    )
}

/// Elevation of each arc (radians), highest first.
fn arc_elevations(rig: &RigConfig) -> Vec<f64> {
    let [lo, hi] = rig.elevation_deg.map(f64::to_radians);
    if rig.arcs == 1 {
        return vec![0.5 * (lo + hi)];
    }
    (0..rig.arcs)
        .map(|i| hi - (hi - lo) * i as f64 / (rig.arcs - 1) as f64)
        .collect()
}

/// Splits `views` over the arcs in proportion to their length (∝ cos elevation) by largest
/// remainder, then gives every empty arc one camera from the fullest. 49 views on 6 arcs over
/// 25°–65° gives DTU's 5, 6, 8, 9, 10, 11.
fn cameras_per_arc(views: usize, elevations: &[f64]) -> Vec<usize> {
    let arcs = elevations.len();
    let weights: Vec<f64> = elevations.iter().map(|e| e.cos().max(1e-6)).collect();
    let total: f64 = weights.iter().sum();
    let shares: Vec<f64> = weights.iter().map(|w| w / total * views as f64).collect();
    let mut counts: Vec<usize> = shares.iter().map(|s| s.floor() as usize).collect();
    let mut order: Vec<usize> = (0..arcs).collect();
    order.sort_by(|&a, &b| (shares[b] - shares[b].floor()).total_cmp(&(shares[a] - shares[a].floor())));
    let left = views - counts.iter().sum::<usize>();
    for &i in order.iter().take(left) {
        counts[i] += 1;
    }
    // Validated: arcs ≤ views, so a donor with ≥ 2 exists while an arc is empty.
    while let Some(empty) = counts.iter().position(|&c| c == 0) {
        let donor = (0..arcs).max_by_key(|&i| counts[i]).unwrap_or(0);
        counts[donor] -= 1;
        counts[empty] += 1;
    }
    counts
}

/// Camera at `center` looking at `target`, image x to the right and y down with world +z up.
pub fn look_at(k: Matrix3<f64>, center: &Point3<f64>, target: &Point3<f64>, width: usize, height: usize) -> Camera {
    let z = (target - center).normalize();
    let up = Vector3::z();
    let x = z.cross(&up).normalize();
    let y = z.cross(&x);
    let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let t = -(r * center.coords);
    Camera::new(k, r, t, width, height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_rig_matches_dtu_arc_sizes_and_faces_the_target() {
        let rig = RigConfig::default();
        let el = arc_elevations(&rig);
        assert_eq!(cameras_per_arc(49, &el), vec![5, 6, 8, 9, 10, 11]);
        let cams = arc_cameras(&rig);
        assert_eq!(cams.len(), 49);
        let target = Point3::new(0.0, 0.0, rig.look_at_height_mm);
        for c in &cams {
            c.validate().unwrap();
            assert!(((c.center() - target).norm() - rig.radius_mm).abs() < 1e-9);
            let (px, z) = c.project(&target);
            assert!((px.x - 319.5).abs() < 1e-9 && (px.y - 255.5).abs() < 1e-9);
            assert!((z - rig.radius_mm).abs() < 1e-9);
            // World up appears as image up (negative y).
            let (above, _) = c.project(&(target + Vector3::z() * 10.0));
            assert!(above.y < px.y);
        }
        // Neighbouring positions are close (snake order): no jump across the rig.
        for w in cams.windows(2) {
            assert!((w[0].center() - w[1].center()).norm() < 0.5 * rig.radius_mm);
        }
    }

    #[test]
    fn every_arc_gets_a_camera() {
        let el: Vec<f64> = [80.0f64, 10.0].iter().map(|d| d.to_radians()).collect();
        assert_eq!(cameras_per_arc(2, &el), vec![1, 1]);
        assert_eq!(cameras_per_arc(3, &el).iter().sum::<usize>(), 3);
    }
}
