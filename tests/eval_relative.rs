//! `mpsim eval`'s relative threshold ("within P % of the GT depth") on a real video frame
//! (SUN3D fragment-1, metres): GT scaled by 1.03 is within 5 % everywhere and within 1 % nowhere.

mod common;

use mpsim::io::pfm::write_pfm;
use mpsim::readers::load_scene;
use std::process::Command;

#[test]
fn relative_threshold_column_on_a_video_frame() {
    let scene_dir = common::shared_data().join("sun3d/fragment-1");
    let scene = load_scene(&scene_dir, None).unwrap();
    let i = scene.view_index("000945").unwrap();
    let mut pred = scene.views[i].gt_depth.clone().unwrap();
    for v in pred.data.iter_mut() {
        *v *= 1.03;
    }
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("depth.pfm");
    write_pfm(&file, &pred).unwrap();
    let run = |extra: &[&str]| {
        let json = dir.path().join("m.json");
        let out = Command::new(common::mpsim_bin())
            .args(["eval", "--depth", file.to_str().unwrap(), "--scene"])
            .arg(&scene_dir)
            .args(["--ref", "000945", "--json", json.to_str().unwrap()])
            .args(extra)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        if !out.status.success() {
            return Err(stderr);
        }
        let rows: Vec<serde_json::Map<String, serde_json::Value>> =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        Ok(rows[0].clone())
    };
    // Default: 5 % only.
    let r = run(&[]).unwrap();
    assert_eq!(r["≤5% of depth %"], "100.000", "{r:?}");
    assert!(!r.contains_key("≤1% of depth %"));
    let r = run(&["--relative", "1,5"]).unwrap();
    assert_eq!(r["≤1% of depth %"], "0.000", "{r:?}");
    assert_eq!(r["≤5% of depth %"], "100.000", "{r:?}");
    let r = run(&["--relative", "none"]).unwrap();
    assert!(!r.keys().any(|k| k.contains("of depth")), "{r:?}");
    let e = run(&["--relative", "5,x"]).unwrap_err();
    assert!(e.contains("--relative") && e.contains("'x'"), "{e}");
}
