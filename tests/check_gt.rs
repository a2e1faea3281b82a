//! `mpsim check-gt` on real data: a rectified Middlebury rig fits its GT depth unscaled, while
//! SUN3D fragment-1's drifting poses want the GT depth scaled by up to ~1.2 (the reason its
//! "within 5 % of the depth" scores stay low for every cost).

mod common;

use common::{mpsim_bin, shared_data};
use mpsim::readers::load_scene;
use mpsim::scene_check::{gt_depth_scale_fit, gt_pose_fit};
use nalgebra::Vector3;
use std::process::Command;

fn check_gt(args: &[&str]) -> std::process::Output {
    Command::new(mpsim_bin()).arg("check-gt").args(args).output().unwrap()
}

#[test]
fn middlebury_fits_unscaled_and_sun3d_drift_is_found() {
    let data = shared_data();
    let rocks = load_scene(&data.join("middlebury2006/Rocks1"), Some("middlebury2006")).unwrap();
    let r = rocks.view_index("1").unwrap();
    for src in ["0", "2", "3"] {
        let fit = gt_depth_scale_fit(&rocks, r, rocks.view_index(src).unwrap()).unwrap();
        assert_eq!(fit.scale, 1.0, "Rocks1 1←{src}: {fit:?}");
        assert!(fit.at_gt.mae_warped_gain_compensated < 5.0, "Rocks1 1←{src}: {fit:?}");
    }
    // Measured at half resolution: 000965←000944 fits 1.218, 000975←000966 0.976.
    let sun3d = load_scene(&data.join("sun3d/fragment-1"), None).unwrap().scaled(0.5);
    let v = |n: &str| sun3d.view_index(n).unwrap();
    let drift = gt_depth_scale_fit(&sun3d, v("000965"), v("000944")).unwrap();
    assert!(
        drift.scale > 1.15 && drift.error < drift.at_gt.mae_warped_gain_compensated,
        "{drift:?}"
    );
    let good = gt_depth_scale_fit(&sun3d, v("000975"), v("000966")).unwrap();
    assert!((good.scale - 1.0).abs() <= 0.05, "{good:?}");
}

#[test]
fn cli_prints_the_table_and_writes_csv() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("check.csv");
    let scene = shared_data().join("sun3d/fragment-1");
    let out = check_gt(&[
        "--scene",
        scene.to_str().unwrap(),
        "--ref",
        "000965",
        "--sources",
        "000944,000974",
        "--scale",
        "0.5",
        "--out",
        csv.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("| best depth scale |"), "{stdout}");
    assert!(
        stdout.contains("2 of 2 pairs fit a depth more than 5 % off the GT"),
        "{stdout}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 3, "{text}");
    assert!(text.starts_with("reference,source,baseline,no warp,warp at GT,best depth scale,warp at best"));
}

#[test]
fn bad_input_is_refused_with_the_reason() {
    let data = shared_data();
    let scene = data.join("middlebury2006/Rocks1");
    let s = scene.to_str().unwrap();
    for (args, want) in [
        (
            vec!["--scene", s, "--format", "middlebury2006", "--ref", "0"],
            "has no GT depth",
        ),
        (
            vec!["--scene", s, "--format", "middlebury2006", "--ref", "9"],
            "no view named '9'",
        ),
        (
            vec!["--scene", s, "--format", "middlebury2006", "--scale", "0"],
            "--scale 0",
        ),
        (vec!["--scene", "/nonexistent/scene"], "/nonexistent/scene"),
    ] {
        let out = check_gt(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(stderr.contains(want), "{args:?}: {stderr}");
    }
    // A scene without any GT depth (DTU scan 24 ships none here).
    let out = check_gt(&["--scene", data.join("dtu").to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no view has GT depth"));
}

#[test]
fn a_turned_source_is_fitted_back_and_a_true_rig_is_not_turned() {
    let mut rocks = load_scene(&shared_data().join("middlebury2006/Rocks1"), Some("middlebury2006"))
        .unwrap()
        .scaled(0.5);
    let (r, s) = (rocks.view_index("1").unwrap(), rocks.view_index("3").unwrap());
    let exact = gt_pose_fit(&rocks, r, s, &gt_depth_scale_fit(&rocks, r, s).unwrap()).unwrap();
    assert!(
        exact.turn.norm().to_degrees() < 0.05,
        "the rig's cameras agree: {exact:?}"
    );
    assert!((exact.scale - 1.0).abs() < 0.01, "{exact:?}");
    // View 3 tilted by 0.3° about its x axis and rolled by 0.5° about its optical axis, its
    // centre kept: the kind of drift SUN3D's poses show.
    let turn = Vector3::new(0.3f64.to_radians(), 0.0, 0.5f64.to_radians());
    let cam = &mut rocks.views[s].camera;
    let centre = cam.center();
    cam.r = nalgebra::Rotation3::from_scaled_axis(turn).into_inner() * cam.r;
    cam.t = -(cam.r * centre.coords);
    let scale_only = gt_depth_scale_fit(&rocks, r, s).unwrap();
    let fit = gt_pose_fit(&rocks, r, s, &scale_only).unwrap();
    assert!(
        (fit.turn + turn).norm().to_degrees() < 0.06,
        "turned back within 0.06°: {fit:?}"
    );
    assert!((fit.scale - 1.0).abs() < 0.01, "{fit:?}");
    assert!(
        fit.error < 0.5 * scale_only.error,
        "{fit:?} against the scale alone {scale_only:?}"
    );
}

#[test]
fn cli_turns_adds_the_fitted_turn() {
    let scene = shared_data().join("middlebury2006/Rocks1");
    let out = check_gt(&[
        "--scene",
        scene.to_str().unwrap(),
        "--format",
        "middlebury2006",
        "--ref",
        "1",
        "--scale",
        "0.5",
        "--turns",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("| turn x / y / z (°)"), "{stdout}");
    assert!(
        stdout.contains("0 of 4 pairs fit better by more than 10 % after a turn"),
        "{stdout}"
    );
}
