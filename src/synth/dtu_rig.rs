//! DTU's own 49 camera poses as the rig (`cameras.dtu_calibration`): the real robot
//! positions, moved into the generator's world (ground z = 0, look-at point above the
//! origin) and resampled to the configured image size.

use super::dtu_layout::read_projection;
use crate::camera::Camera;
use crate::error::{Error, Result};
use nalgebra::{Matrix3, Point3, Vector3};
use std::path::Path;

/// Size of DTU's rectified images, which the calibration files describe.
pub const DTU_IMAGE_SIZE: (usize, usize) = (1600, 1200);

/// Cameras `pos_001.txt … pos_{views}.txt` of `dir`. The point all optical axes pass
/// closest to becomes the look-at point, `look_at_height` above the origin, and the normal
/// of the robot's arcs becomes world up (+z), see [`world_up`]. Images are scaled to cover
/// `width`×`height` and centre-cropped (as MVSNet's 640×512 DTU images are made).
pub fn dtu_cameras(dir: &Path, views: usize, width: usize, height: usize, look_at_height: f64) -> Result<Vec<Camera>> {
    let mut real = Vec::with_capacity(views);
    for i in 1..=views {
        let path = dir.join(format!("pos_{i:03}.txt"));
        let p = read_projection(&path)?;
        let cam =
            Camera::from_projection(&p, DTU_IMAGE_SIZE.0, DTU_IMAGE_SIZE.1).map_err(|e| Error::invalid(&path, e))?;
        real.push(cam);
    }
    let focus = axes_focus(&real)
        .ok_or_else(|| Error::invalid(dir, "the cameras' optical axes are parallel: no common look-at point"))?;
    let up = world_up(&real, &focus);
    let first = real[0].center() - focus;
    let mut e1 = first - up * first.dot(&up);
    if e1.norm() < 1e-9 {
        e1 = up.cross(&Vector3::x());
    }
    let e1 = e1.normalize();
    let e2 = up.cross(&e1);
    // X_dtu = Rw·X + offset maps the generator's world into DTU's.
    let rw = Matrix3::from_columns(&[e1, e2, up]);
    let offset = focus.coords - rw * Vector3::new(0.0, 0.0, look_at_height);

    let s = (width as f64 / DTU_IMAGE_SIZE.0 as f64).max(height as f64 / DTU_IMAGE_SIZE.1 as f64);
    let crop_x = 0.5 * (DTU_IMAGE_SIZE.0 as f64 * s - width as f64);
    let crop_y = 0.5 * (DTU_IMAGE_SIZE.1 as f64 * s - height as f64);
    Ok(real
        .iter()
        .map(|c| {
            let mut k = c.scaled(s, width, height).k;
            k[(0, 2)] -= crop_x;
            k[(1, 2)] -= crop_y;
            Camera::new(k, c.r * rw, c.r * offset + c.t, width, height)
        })
        .collect())
}

/// World up for DTU's rig: the robot moves the camera along arcs of constant height above
/// the table, in snake order, so steps between consecutive positions are horizontal except
/// the few that change arc. Up is the direction most orthogonal to the steps (smallest
/// eigenvector of Σ Δ·Δᵀ), refitted without the steepest fifth (the arc changes), and signed
/// towards the cameras.
fn world_up(cameras: &[Camera], focus: &Point3<f64>) -> Vector3<f64> {
    let steps: Vec<Vector3<f64>> = cameras.windows(2).map(|w| w[1].center() - w[0].center()).collect();
    let fit = |steps: &[Vector3<f64>]| -> Vector3<f64> {
        let m: Matrix3<f64> = steps.iter().map(|d| d * d.transpose()).sum();
        let eig = m.symmetric_eigen();
        let i = (0..3)
            .min_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]))
            .unwrap_or(2);
        eig.eigenvectors.column(i).into_owned()
    };
    let mean_dir = cameras
        .iter()
        .map(|c| (c.center() - focus).normalize())
        .sum::<Vector3<f64>>()
        .normalize();
    if steps.len() < 3 {
        return mean_dir;
    }
    let first = fit(&steps);
    let mut by_tilt: Vec<&Vector3<f64>> = steps.iter().collect();
    by_tilt.sort_by(|a, b| {
        (a.dot(&first) / a.norm())
            .abs()
            .total_cmp(&(b.dot(&first) / b.norm()).abs())
    });
    let keep: Vec<Vector3<f64>> = by_tilt[..(steps.len() * 4).div_ceil(5)].iter().map(|v| **v).collect();
    let up = fit(&keep);
    let up = if up.dot(&mean_dir) < 0.0 { -up } else { up };
    if up.norm() > 0.5 { up.normalize() } else { mean_dir }
}

/// Least-squares point nearest to every camera's optical axis.
fn axes_focus(cameras: &[Camera]) -> Option<Point3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for c in cameras {
        let d = c.axis();
        let m = Matrix3::identity() - d * d.transpose();
        a += m;
        b += m * c.center().coords;
    }
    let inv = a.try_inverse()?;
    (a.determinant().abs() > 1e-9 * a.norm().powi(3)).then(|| Point3::from(inv * b))
}
