mod common;

use mpsim::readers::load_scene;
use mpsim::scene_check::gt_warp_agreement;

#[test]
fn art_gt_warp_agrees_photometrically() {
    let dir = common::shared_data().join("middlebury2005/Art");
    let scene = load_scene(&dir, None).unwrap();
    assert_eq!(scene.format, "middlebury2005");
    assert_eq!(scene.views.len(), 7);
    let r = scene.view_index("1").unwrap();
    for src in ["0", "2", "5"] {
        let s = scene.view_index(src).unwrap();
        let a = gt_warp_agreement(&scene, r, s, None).unwrap();
        assert!(a.pixels > 500_000, "{a:?}");
        assert!(
            a.mae_warped < 12.0 && a.mae_identity > 2.0 * a.mae_warped,
            "view 1 → {src}: {a:?}"
        );
    }
    // View 5 has its own GT, warped back to view 1.
    let r5 = scene.view_index("5").unwrap();
    let a = gt_warp_agreement(&scene, r5, r, None).unwrap();
    assert!(a.mae_warped < 12.0 && a.mae_identity > 2.0 * a.mae_warped, "{a:?}");
}

#[test]
fn half_scale_scene_still_agrees() {
    let scene = load_scene(
        &common::shared_data().join("middlebury2005/Dolls"),
        Some("middlebury2005"),
    )
    .unwrap()
    .scaled(0.5);
    let r = scene.view_index("1").unwrap();
    assert_eq!(scene.views[r].image.width, 695);
    let a = gt_warp_agreement(&scene, r, scene.view_index("3").unwrap(), None).unwrap();
    assert!(a.mae_warped < 12.0 && a.mae_identity > 2.0 * a.mae_warped, "{a:?}");
}

#[test]
fn unknown_format_and_missing_folder_are_named() {
    let e = load_scene(std::path::Path::new("/nonexistent/scene"), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/scene") && e.contains("does not exist"), "{e}");
    let e = load_scene(&common::shared_data().join("middlebury2005/Art"), Some("nope"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("unknown scene format 'nope'") && e.contains("middlebury2005"),
        "{e}"
    );
}

#[test]
fn bundled_third_size_sample_agrees_and_keeps_metric_depth() {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third");
    let small = load_scene(&dir, None).unwrap();
    let full = load_scene(&common::shared_data().join("middlebury2005/Art"), None).unwrap();
    let r = small.view_index("1").unwrap();
    assert_eq!(small.views[r].image.width, 463);
    let a = gt_warp_agreement(&small, r, small.view_index("3").unwrap(), None).unwrap();
    assert!(a.mae_warped < 12.0 && a.mae_identity > 2.0 * a.mae_warped, "{a:?}");
    // Same metric depth range as the full-size release (within dmin's rounding).
    let (rs, rf) = (small.depth_range.unwrap(), full.depth_range.unwrap());
    assert!(
        (rs.min / rf.min - 1.0).abs() < 0.01 && (rs.max / rf.max - 1.0).abs() < 0.01,
        "{rs:?} vs {rf:?}"
    );
}
