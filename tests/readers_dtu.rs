mod common;
mod readers_support;

use mpsim::depth_map::DepthMap;
use mpsim::io::pfm::write_pfm;
use mpsim::readers::{Format, detect, dtu, load_scene};
use readers_support::*;
use std::path::{Path, PathBuf};

fn dtu_root() -> PathBuf {
    common::shared_data().join("dtu")
}

#[test]
fn dtu_root_and_scan_folder_give_the_same_scene() {
    let root = dtu_root();
    assert_eq!(detect(&root).unwrap(), Format::Dtu);
    let scan_dir = root.join("Rectified/scan24");
    assert_eq!(detect(&scan_dir).unwrap(), Format::Dtu);
    let a = load_scene(&root, None).unwrap();
    let b = load_scene(&scan_dir, None).unwrap();
    assert_eq!(
        (a.name.as_str(), a.unit.as_str(), a.format.as_str()),
        ("scan24", "mm", "dtu")
    );
    let names: Vec<&str> = a.views.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["1", "2", "3", "9", "10", "11", "12", "13", "14", "15"]);
    assert!(
        a.views
            .iter()
            .all(|v| v.path.to_string_lossy().ends_with("_3_r5000.png"))
    );
    assert_eq!(a.views.len(), b.views.len());
    for (x, y) in a.views.iter().zip(&b.views) {
        assert_eq!(x.camera, y.camera);
    }
    // No GT depth in the shared subset: the paper's range.
    let r = a.depth_range.unwrap();
    assert_eq!((r.min, r.max), dtu::PAPER_DEPTH_RANGE_MM);
    assert!(a.gt_files.cloud.is_none() && a.gt_files.obs_mask.is_none());
}

#[test]
fn dtu_decomposition_round_trips_to_the_files_projection() {
    let scene = load_scene(&dtu_root(), None).unwrap();
    for v in &scene.views {
        let file = dtu_root().join(format!(
            "Calibration/cal18/pos_{:03}.txt",
            v.name.parse::<u32>().unwrap()
        ));
        let p = dtu::read_projection(&file).unwrap();
        let d = projection_difference(&v.camera.projection(), &p);
        assert!(d < 1e-9 * p.abs().max(), "view {}: {d}", v.name);
        // A plausible pinhole for 1600×1200: principal point near the centre.
        let k = v.camera.k;
        assert!(
            (k[(0, 2)] - 800.0).abs() < 100.0 && (k[(1, 2)] - 600.0).abs() < 100.0,
            "{k}"
        );
    }
}

#[test]
fn dtu_cameras_look_at_a_common_point_within_the_paper_range() {
    let scene = load_scene(&dtu_root(), None).unwrap();
    let (_, per_view) = axes_meeting_point(&scene);
    for (v, (miss, depth)) in scene.views.iter().zip(per_view) {
        assert!(
            miss < 60.0,
            "view {}: axis misses the common point by {miss} mm",
            v.name
        );
        assert!(depth > 450.0 && depth < 1000.0, "view {}: depth {depth}", v.name);
    }
}

#[test]
fn dtu_epipolar_matches_reproject_into_a_third_view() {
    let scene = load_scene(&dtu_root(), None).unwrap().scaled(0.25);
    let range = scene.depth_range.unwrap();
    assert_epipolar_consistent(&scene, &["2", "10", "13"], range, 0.5);
}

/// A DTU root in a temp folder: `positions` linked from the shared images (light 3, unless
/// renamed by `light`), all calibration files copied.
fn dtu_copy(positions: &[u32], light: u32) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    let scan = tmp.path().join("Rectified/scan24");
    std::fs::create_dir_all(&scan).unwrap();
    for p in positions {
        std::os::unix::fs::symlink(
            dtu_root().join(format!("Rectified/scan24/rect_{p:03}_3_r5000.png")),
            scan.join(format!("rect_{p:03}_{light}_r5000.png")),
        )
        .unwrap();
    }
    let cal = tmp.path().join("Calibration/cal18");
    std::fs::create_dir_all(&cal).unwrap();
    for e in std::fs::read_dir(dtu_root().join("Calibration/cal18")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, cal.join(p.file_name().unwrap())).unwrap();
    }
    tmp
}

fn err(dir: &Path) -> String {
    load_scene(dir, Some("dtu")).unwrap_err().to_string()
}

#[test]
fn dtu_light_choice_gt_files_and_gt_depth() {
    // Only light 5 present: it is used.
    let t = dtu_copy(&[1, 2], 5);
    let s = load_scene(t.path(), None).unwrap();
    assert!(
        s.views
            .iter()
            .all(|v| v.path.to_string_lossy().ends_with("_5_r5000.png"))
    );

    let t = dtu_copy(&[1, 2], 3);
    for f in [
        "Points/stl/stl024_total.ply",
        "ObsMask/ObsMask24_10.mat",
        "ObsMask/Plane24.mat",
    ] {
        let p = t.path().join(f);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"").unwrap();
    }
    let depths = t.path().join("Depths/scan24");
    std::fs::create_dir_all(&depths).unwrap();
    let mut d = DepthMap::from_vec(1600, 1200, vec![600.0; 1600 * 1200]);
    d.data[..1000].iter_mut().for_each(|z| *z = 0.0);
    write_pfm(&depths.join("depth_002.pfm"), &d).unwrap();
    let s = load_scene(t.path(), None).unwrap();
    assert!(
        s.gt_files
            .cloud
            .as_ref()
            .unwrap()
            .ends_with("Points/stl/stl024_total.ply")
    );
    assert!(
        s.gt_files
            .obs_mask
            .as_ref()
            .unwrap()
            .ends_with("ObsMask/ObsMask24_10.mat")
    );
    assert!(s.gt_files.plane.as_ref().unwrap().ends_with("ObsMask/Plane24.mat"));
    assert!(s.views[0].gt_depth.is_none());
    assert_eq!(s.views[1].gt_depth.as_ref().unwrap().get(800, 600), 600.0);
    let r = s.depth_range.unwrap();
    assert!((r.min - 540.0).abs() < 1e-3 && (r.max - 660.0).abs() < 1e-3, "{r:?}");

    write_pfm(&depths.join("depth_001.pfm"), &DepthMap::new(400, 300)).unwrap();
    let e = err(t.path());
    assert!(
        e.contains("depth_001.pfm") && e.contains("400×300") && e.contains("1600×1200"),
        "{e}"
    );
}

#[test]
fn bad_dtu_inputs_name_file_and_line() {
    let t = dtu_copy(&[1, 2], 3);
    let cal = t.path().join("Calibration/cal18/pos_002.txt");
    let good = std::fs::read_to_string(&cal).unwrap();

    write_file(&cal, &good.replacen(' ', " x", 1));
    let e = err(t.path());
    assert!(e.contains("pos_002.txt:1") && e.contains("is not a number"), "{e}");

    let lines: Vec<&str> = good.lines().collect();
    write_file(&cal, &format!("{}\n{}\n{} nan\n", lines[0], lines[1], lines[2]));
    let e = err(t.path());
    assert!(e.contains("pos_002.txt:3") && e.contains("non-finite"), "{e}");

    write_file(&cal, &format!("{}\n{}\n", lines[0], lines[1]));
    let e = err(t.path());
    assert!(e.contains("pos_002.txt") && e.contains("expected 3 rows"), "{e}");

    write_file(&cal, "1 0 0 0\n0 1 0 0\n0 0 0 0\n");
    let e = err(t.path());
    assert!(e.contains("pos_002.txt") && e.contains("singular"), "{e}");

    std::fs::remove_file(&cal).unwrap();
    let e = err(t.path());
    assert!(e.contains("pos_002.txt"), "{e}");

    // Two scans: the root is ambiguous, each scan folder is fine.
    let t = dtu_copy(&[1, 2], 3);
    let other = t.path().join("Rectified/scan37");
    std::fs::create_dir_all(&other).unwrap();
    std::os::unix::fs::symlink(
        dtu_root().join("Rectified/scan24/rect_001_3_r5000.png"),
        other.join("rect_001_3_r5000.png"),
    )
    .unwrap();
    let e = err(t.path());
    assert!(
        e.contains("several scans") && e.contains("scan24") && e.contains("scan37"),
        "{e}"
    );
    let s = load_scene(&other, None).unwrap();
    assert_eq!((s.name.as_str(), s.views.len()), ("scan37", 1));

    let t = dtu_copy(&[], 3);
    let e = err(t.path());
    assert!(e.contains("scan24") && e.contains("no rect_PPP_L_r5000.png"), "{e}");
}
