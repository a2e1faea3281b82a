mod common;

use mpsim::readers::{Format, detect, load_scene, middlebury2003};
use mpsim::scene_check::gt_warp_agreement;
use std::path::Path;

fn cones() -> std::path::PathBuf {
    common::shared_data().join("middlebury2003/cones")
}

#[test]
fn cones_gt_warp_agrees_photometrically() {
    let dir = cones();
    assert_eq!(detect(&dir).unwrap(), Format::Middlebury2003);
    let scene = load_scene(&dir, None).unwrap();
    assert_eq!(scene.format, "middlebury2003");
    assert_eq!(scene.unit, "arbitrary");
    assert_eq!(scene.views.len(), 9);
    let names: Vec<&str> = scene.views.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["0", "1", "2", "3", "4", "5", "6", "7", "8"]);
    let with_gt: Vec<&str> = scene
        .views
        .iter()
        .filter(|v| v.gt_depth.is_some())
        .map(|v| v.name.as_str())
        .collect();
    assert_eq!(with_gt, ["2", "6"]);
    let r2 = scene.view_index("2").unwrap();
    // Farther views see more occlusion, hence the looser bound for them.
    for (src, bound) in [
        ("0", 12.0),
        ("1", 12.0),
        ("3", 12.0),
        ("4", 12.0),
        ("5", 12.0),
        ("6", 12.0),
        ("7", 16.0),
        ("8", 18.0),
    ] {
        let s = scene.view_index(src).unwrap();
        let a = gt_warp_agreement(&scene, r2, s, None).unwrap();
        assert!(a.pixels > 100_000, "{a:?}");
        assert!(
            a.mae_warped < bound && a.mae_identity > 2.5 * a.mae_warped,
            "view 2 → {src}: {a:?}"
        );
    }
    // The scale of the pixel relation is right: 5 % more depth (5 % less disparity) is worse.
    let gt = scene.views[r2].gt_depth.as_ref().unwrap();
    let mut off = gt.clone();
    off.data.iter_mut().for_each(|d| *d *= 1.05);
    let s0 = scene.view_index("0").unwrap();
    let exact = gt_warp_agreement(&scene, r2, s0, None).unwrap();
    let wrong = gt_warp_agreement(&scene, r2, s0, Some(&off)).unwrap();
    assert!(wrong.mae_warped > 1.3 * exact.mae_warped, "{exact:?} vs {wrong:?}");
    // View 6's own GT, warped to views 2 and 8.
    let r6 = scene.view_index("6").unwrap();
    for src in ["2", "8"] {
        let a = gt_warp_agreement(&scene, r6, scene.view_index(src).unwrap(), None).unwrap();
        assert!(
            a.mae_warped < 12.0 && a.mae_identity > 2.0 * a.mae_warped,
            "view 6 → {src}: {a:?}"
        );
    }
}

#[test]
fn cones_gt_depth_lies_in_the_documented_range() {
    let scene = load_scene(&cones(), Some("middlebury2003")).unwrap();
    let range = scene.depth_range.unwrap();
    assert!((range.min - middlebury2003::depth_from_disparity(64.0)).abs() < 1e-9);
    assert!((range.max - middlebury2003::depth_from_disparity(1.0)).abs() < 1e-9);
    for v in scene.views.iter().filter_map(|v| v.gt_depth.as_ref()) {
        let valid: Vec<f32> = v.data.iter().copied().filter(|d| *d > 0.0).collect();
        assert!(valid.len() > v.data.len() / 2);
        assert!(valid.iter().all(|&d| d as f64 >= range.min && d as f64 <= range.max));
    }
}

/// A copy of Cones in a temp folder, with the images linked and `edit` applied.
fn cones_copy(edit: impl FnOnce(&Path)) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    for e in std::fs::read_dir(cones()).unwrap() {
        let p = e.unwrap().path();
        std::os::unix::fs::symlink(&p, tmp.path().join(p.file_name().unwrap())).unwrap();
    }
    edit(tmp.path());
    tmp
}

#[test]
fn missing_view_and_bad_gt_are_named() {
    let tmp = cones_copy(|d| std::fs::remove_file(d.join("im5.ppm")).unwrap());
    let e = load_scene(tmp.path(), Some("middlebury2003")).unwrap_err().to_string();
    assert!(e.contains("im5.ppm") && e.contains("missing view image"), "{e}");

    // A GT map of the wrong size.
    let tmp = cones_copy(|d| {
        std::fs::remove_file(d.join("disp2.pgm")).unwrap();
        image::GrayImage::new(10, 10).save(d.join("disp2.pgm")).unwrap();
    });
    let e = load_scene(tmp.path(), None).unwrap_err().to_string();
    assert!(
        e.contains("disp2.pgm") && e.contains("10×10") && e.contains("450×375"),
        "{e}"
    );

    // A view of a different size.
    let tmp = cones_copy(|d| {
        std::fs::remove_file(d.join("im7.ppm")).unwrap();
        image::RgbImage::new(20, 10).save(d.join("im7.ppm")).unwrap();
    });
    let e = load_scene(tmp.path(), None).unwrap_err().to_string();
    assert!(e.contains("im7.ppm") && e.contains("20×10"), "{e}");
}

#[test]
fn views_are_spaced_along_x_without_gt_files() {
    let tmp = cones_copy(|d| {
        std::fs::remove_file(d.join("disp2.pgm")).unwrap();
        std::fs::remove_file(d.join("disp6.pgm")).unwrap();
    });
    let scene = load_scene(tmp.path(), None).unwrap();
    assert!(scene.views.iter().all(|v| v.gt_depth.is_none()));
    for (k, v) in scene.views.iter().enumerate() {
        let c = v.camera.center();
        assert!((c.x - middlebury2003::STEP_BASELINE * (k as f64 - 2.0)).abs() < 1e-12);
        assert!(c.y.abs() < 1e-12 && c.z.abs() < 1e-12);
    }
}
