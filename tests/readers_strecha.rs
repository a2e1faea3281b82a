mod common;
mod readers_support;

use mpsim::readers::{Format, detect, load_scene, strecha};
use mpsim::scene::{DepthRange, Scene};
use nalgebra::{Matrix3, Matrix3x4, Vector3};
use readers_support::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn fountain_dir() -> PathBuf {
    common::shared_data().join("strecha/fountain-P11")
}

fn fountain() -> &'static Scene {
    static SCENE: OnceLock<Scene> = OnceLock::new();
    SCENE.get_or_init(|| load_scene(&fountain_dir(), None).unwrap())
}

#[test]
fn fountain_loads_with_names_unit_and_no_range() {
    assert_eq!(detect(&fountain_dir()).unwrap(), Format::Strecha);
    let s = fountain();
    assert_eq!((s.format.as_str(), s.unit.as_str()), ("strecha", "m"));
    let names: Vec<String> = (0..11).map(|i| format!("{i:04}")).collect();
    assert_eq!(s.views.iter().map(|v| v.name.clone()).collect::<Vec<_>>(), names);
    assert!(s.depth_range.is_none());
    assert_eq!((s.views[0].image.width, s.views[0].image.height), (3072, 2048));
}

/// P = K [Rᵀ | −RᵀC] from the file's own numbers equals the loaded camera's projection.
#[test]
fn fountain_cameras_match_the_files_projection() {
    for v in &fountain().views {
        let file = fountain_dir().join(format!("gt_dense_cameras/{}.jpg.camera", v.name));
        let n: Vec<f64> = std::fs::read_to_string(&file)
            .unwrap()
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
        let k = Matrix3::from_row_slice(&n[0..9]);
        let r = Matrix3::from_row_slice(&n[12..21]);
        let c = Vector3::new(n[21], n[22], n[23]);
        let mut rt = Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&r.transpose());
        rt.fixed_view_mut::<3, 1>(0, 3).copy_from(&(-(r.transpose() * c)));
        let p = k * rt;
        assert!(
            projection_difference(&v.camera.projection(), &p) < 1e-9 * p.abs().max(),
            "{}",
            v.name
        );
        // R in the file is orthonormal to ~1e-6 only, so the centre round-trips to that precision.
        assert!((v.camera.center() - nalgebra::Point3::from(c)).norm() < 1e-4);
    }
}

#[test]
fn fountain_cameras_look_at_a_common_point() {
    let (_, per_view) = axes_meeting_point(fountain());
    for (v, (miss, depth)) in fountain().views.iter().zip(per_view) {
        // The fountain is ~8–12 m from the cameras; the axes meet within a metre.
        assert!(miss < 1.0, "{}: axis misses by {miss} m", v.name);
        assert!(depth > 3.0 && depth < 30.0, "{}: depth {depth}", v.name);
    }
}

#[test]
fn fountain_epipolar_matches_reproject_into_a_third_view() {
    let scene = fountain().scaled(0.125);
    // No range in the data: a generous one around the observed scene (2–100 m).
    assert_epipolar_consistent(
        &scene,
        &["0000", "0005", "0010"],
        DepthRange::new(2.0, 100.0).unwrap(),
        0.6,
    );
}

/// A fountain copy with only images 0000 and 0001 (and their cameras), `edit` applied.
fn fountain_copy(edit: impl FnOnce(&Path)) -> tempfile::TempDir {
    let t = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(t.path().join("images")).unwrap();
    std::fs::create_dir_all(t.path().join("gt_dense_cameras")).unwrap();
    for n in ["0000", "0001"] {
        std::os::unix::fs::symlink(
            fountain_dir().join(format!("images/{n}.jpg")),
            t.path().join(format!("images/{n}.jpg")),
        )
        .unwrap();
        std::fs::copy(
            fountain_dir().join(format!("gt_dense_cameras/{n}.jpg.camera")),
            t.path().join(format!("gt_dense_cameras/{n}.jpg.camera")),
        )
        .unwrap();
    }
    edit(t.path());
    t
}

fn err(dir: &Path) -> String {
    load_scene(dir, Some("strecha")).unwrap_err().to_string()
}

fn edit_line(path: &Path, line: usize, new: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[line - 1] = new.to_string();
    write_file(path, &(lines.join("\n") + "\n"));
}

#[test]
fn bad_strecha_inputs_name_file_and_line() {
    let cam = |d: &Path| d.join("gt_dense_cameras/0001.jpg.camera");
    let t = fountain_copy(|d| edit_line(&cam(d), 4, "0.1 0 0"));
    let e = err(t.path());
    assert!(e.contains("0001.jpg.camera:4") && e.contains("distortion"), "{e}");

    let t = fountain_copy(|d| edit_line(&cam(d), 2, "0 2764.16"));
    let e = err(t.path());
    assert!(
        e.contains("0001.jpg.camera:2") && e.contains("expected 3 numbers"),
        "{e}"
    );

    let t = fountain_copy(|d| edit_line(&cam(d), 8, "NaN 1 2"));
    let e = err(t.path());
    assert!(e.contains("0001.jpg.camera:8") && e.contains("non-finite"), "{e}");

    let t = fountain_copy(|d| edit_line(&cam(d), 5, "2 0 0"));
    let e = err(t.path());
    assert!(e.contains("0001.jpg.camera") && e.contains("not a rotation"), "{e}");

    let t = fountain_copy(|d| edit_line(&cam(d), 9, "3072 1024"));
    let e = err(t.path());
    assert!(
        e.contains("0001.jpg") && e.contains("3072×2048") && e.contains("3072×1024"),
        "{e}"
    );

    let t = fountain_copy(|d| std::fs::remove_file(cam(d)).unwrap());
    let e = err(t.path());
    assert!(e.contains("0001.jpg.camera"), "{e}");

    let t = fountain_copy(|d| {
        let text = std::fs::read_to_string(cam(d)).unwrap();
        write_file(&cam(d), &text.lines().take(8).collect::<Vec<_>>().join("\n"));
    });
    let e = err(t.path());
    assert!(
        e.contains("0001.jpg.camera") && e.contains("expected 9 non-empty lines"),
        "{e}"
    );
    // The parser alone, on the good file.
    assert!(strecha::read_camera(&fountain_dir().join("gt_dense_cameras/0003.jpg.camera")).is_ok());
}
