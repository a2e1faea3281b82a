//! Bad input to prep gives a clear error naming the problem (and the file or view), and
//! `mpsim prep` reports it and exits non-zero; a good config prints its summary.

mod common;

use data_prep::camera::PinholeCamera;
use data_prep::hpr::HprOptions;
use data_prep::visibility::visible_from;
use mpsim::learned::config::TrainingConfig;
use mpsim::prep::prepare;
use nalgebra::{Matrix3, Point3, Vector3};
use std::path::PathBuf;

fn art() -> PathBuf {
    common::shared_data().join("middlebury2005/Art")
}

fn config_with(dir: &std::path::Path, scene_line: &str) -> (TrainingConfig, PathBuf) {
    let path = dir.join("c.toml");
    std::fs::write(
        &path,
        format!("name = \"e\"\n[data]\nscenes = [{scene_line}]\nsamples_per_reference = 50\nmax_hull_points = 5000\n"),
    )
    .unwrap();
    (TrainingConfig::load(&path).unwrap(), path)
}

#[test]
fn unknown_reference_and_reference_without_gt_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let (c, p) = config_with(
        dir.path(),
        &format!("{{ path = {:?}, scale = 0.25, references = [\"9\"] }}", art()),
    );
    let e = prepare(&c, &p, &dir.path().join("o")).unwrap_err().to_string();
    assert!(
        e.contains("no view named '9'") && e.contains("0, 1, 2, 3, 4, 5, 6"),
        "{e}"
    );

    let (c, p) = config_with(
        dir.path(),
        &format!("{{ path = {:?}, scale = 0.25, references = [\"3\"] }}", art()),
    );
    let e = prepare(&c, &p, &dir.path().join("o")).unwrap_err().to_string();
    assert!(
        e.contains("Art") && e.contains("'3' has no ground-truth depth") && e.contains("views with GT: 1, 5"),
        "{e}"
    );
    assert!(!dir.path().join("o/train.idx").exists(), "no index after a failed prep");
}

#[test]
fn bad_configs_are_rejected_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(
        &path,
        "name = \"e\"\n[data]\nscenes = [{ path = \"x\" }]\ndepth_check = 1.5\n",
    )
    .unwrap();
    let e = TrainingConfig::load(&path).unwrap_err().to_string();
    assert!(e.contains("bad.toml") && e.contains("depth_check"), "{e}");
    std::fs::write(
        &path,
        "name = \"e\"\n[data]\nscenes = [{ path = \"x\" }]\nmax_hull_points = 2\n",
    )
    .unwrap();
    let e = TrainingConfig::load(&path).unwrap_err().to_string();
    assert!(e.contains("max_hull_points"), "{e}");
    let (c, p) = config_with(dir.path(), "{ path = \"/no/such/scene\" }");
    let e = prepare(&c, &p, &dir.path().join("o")).unwrap_err().to_string();
    assert!(e.contains("/no/such/scene"), "{e}");
}

#[test]
fn empty_and_non_finite_clouds_are_errors() {
    let k = Matrix3::new(100.0, 0.0, 50.0, 0.0, 100.0, 50.0, 0.0, 0.0, 1.0);
    let cam = PinholeCamera {
        k,
        r: Matrix3::identity(),
        t: Vector3::zeros(),
        width: 101,
        height: 101,
    };
    let o = HprOptions::default();
    let e = visible_from(&cam, &[], &o, 0.0).unwrap_err().to_string();
    assert!(e.contains("empty"), "{e}");
    let mut cloud: Vec<Point3<f64>> = (0..100)
        .map(|i| Point3::new((i % 10) as f64 * 0.1, (i / 10) as f64 * 0.1, 5.0))
        .collect();
    cloud[42].y = f64::NAN;
    let e = visible_from(&cam, &cloud, &o, 0.0).unwrap_err().to_string();
    assert!(e.contains("point 42") && e.contains("not finite"), "{e}");
    let behind: Vec<Point3<f64>> = cloud.iter().map(|p| Point3::new(p.x, 0.0, -5.0)).collect();
    let e = visible_from(&cam, &behind, &o, 0.0).unwrap_err().to_string();
    assert!(e.contains("in front of the camera"), "{e}");
}

#[test]
fn cli_prints_the_summary_and_fails_loudly() {
    let dir = tempfile::tempdir().unwrap();
    let (_, p) = config_with(
        dir.path(),
        &format!("{{ path = {:?}, scale = 0.25, references = [\"1\"] }}", art()),
    );
    let out = std::process::Command::new(common::mpsim_bin())
        .args([
            "prep".as_ref(),
            p.as_os_str(),
            "--out".as_ref(),
            dir.path().join("idx").as_os_str(),
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("| train | Art") && stdout.contains("50 positives + 50 negatives"),
        "{stdout}"
    );
    assert!(dir.path().join("idx/train.idx").is_file() && dir.path().join("idx/val.idx").is_file());

    let out = std::process::Command::new(common::mpsim_bin())
        .args(["prep", "/no/such/config.toml"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("/no/such/config.toml"),
        "{stderr}"
    );
}
