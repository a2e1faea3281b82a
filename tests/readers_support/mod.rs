//! Checks shared by the reader tests of calibrated sets without ground-truth depth.
#![allow(dead_code)]

use mpsim::scene::{DepthRange, Scene};
use mpsim::scene_check::{EpipolarCheckOptions, epipolar_agreement};
use mpsim::view_selection::{ViewSelectionOptions, select_sources};
use nalgebra::{Matrix3, Matrix3x4, Point3};
use std::path::Path;

/// Largest elementwise difference of two projection matrices after normalising each to
/// ‖P[2, 0..3]‖ = 1 with a positive determinant of the left block (P is defined up to scale).
pub fn projection_difference(a: &Matrix3x4<f64>, b: &Matrix3x4<f64>) -> f64 {
    let norm = |p: &Matrix3x4<f64>| {
        let m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into_owned();
        let s = m.row(2).norm() * m.determinant().signum();
        p / s
    };
    (norm(a) - norm(b)).abs().max()
}

/// The point nearest (least squares) to every camera's optical axis, and each axis' distance
/// to it along with the point's depth in that camera.
pub fn axes_meeting_point(scene: &Scene) -> (Point3<f64>, Vec<(f64, f64)>) {
    let mut a = Matrix3::zeros();
    let mut b = nalgebra::Vector3::zeros();
    for v in &scene.views {
        let d = v.camera.axis();
        let p = Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * v.camera.center().coords;
    }
    let x = Point3::from(a.try_inverse().expect("axes are not all parallel") * b);
    let per_view = scene
        .views
        .iter()
        .map(|v| {
            let rel = x - v.camera.center();
            let along = rel.dot(&v.camera.axis());
            ((rel - v.camera.axis() * along).norm(), v.camera.to_camera(&x).z)
        })
        .collect();
    (x, per_view)
}

/// For each named reference, the epipolar check with its two nearest sources: at least
/// `min_fraction` of textured patches agree, and rotating the third camera by ~1.6° breaks that.
pub fn assert_epipolar_consistent(scene: &Scene, references: &[&str], range: DepthRange, min_fraction: f64) {
    let opts = EpipolarCheckOptions::default();
    for name in references {
        let r = scene.view_index(name).unwrap();
        let s = select_sources(scene, r, 2, &ViewSelectionOptions::default()).unwrap();
        let a = epipolar_agreement(scene, r, s[0], s[1], range, &opts).unwrap().unwrap();
        assert!(a.patches >= 40, "{name}: {a:?}");
        assert!(a.consistent_fraction() >= min_fraction, "{name}: {a:?}");
        let mut bad = scene.clone();
        let rot = nalgebra::Rotation3::from_euler_angles(0.02, 0.02, 0.0).into_inner();
        bad.views[s[1]].camera.r = rot * bad.views[s[1]].camera.r;
        let b = epipolar_agreement(&bad, r, s[0], s[1], range, &opts).unwrap().unwrap();
        assert!(
            b.consistent_fraction() < 0.5 * a.consistent_fraction(),
            "{name}: a perturbed camera still agrees: {a:?} vs {b:?}"
        );
    }
}

/// Symlinks every entry of `from` into `to` (created), except the names in `skip`.
pub fn link_dir(from: &Path, to: &Path, skip: &[&str]) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap();
        if skip.iter().any(|s| name == *s) {
            continue;
        }
        std::os::unix::fs::symlink(&p, to.join(name)).unwrap();
    }
}

/// Replaces `path` (possibly a symlink) by a file with `contents`.
pub fn write_file(path: &Path, contents: &str) {
    let _ = std::fs::remove_file(path);
    std::fs::write(path, contents).unwrap();
}
