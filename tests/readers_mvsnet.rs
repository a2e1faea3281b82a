mod common;
mod readers_support;

use mpsim::camera::Camera;
use mpsim::io::pfm::write_pfm;
use mpsim::readers::{Format, detect, load_scene, mvsnet};
use mpsim::scene::Scene;
use mpsim::scene_check::gt_warp_agreement;
use mpsim::view_selection::{ViewSelectionOptions, select_sources};
use readers_support::write_file;
use std::fmt::Write;
use std::path::Path;

fn art() -> Scene {
    load_scene(&common::shared_data().join("middlebury2005/Art"), None).unwrap()
}

/// An MVSNet cam file of `c` (`{}` prints f64 so that it parses back exactly).
fn cam_text(c: &Camera, depth_line: &str) -> String {
    let mut s = String::from("extrinsic\n");
    for i in 0..3 {
        writeln!(s, "{} {} {} {}", c.r[(i, 0)], c.r[(i, 1)], c.r[(i, 2)], c.t[i]).unwrap();
    }
    s += "0.0 0.0 0.0 1.0\n\nintrinsic\n";
    for i in 0..3 {
        writeln!(s, "{} {} {}", c.k[(i, 0)], c.k[(i, 1)], c.k[(i, 2)]).unwrap();
    }
    writeln!(s, "\n{depth_line}").unwrap();
    s
}

/// Middlebury Art exported in the MVSNet layout: images linked, cams, a pair file (each view's
/// neighbours, farthest first, so that honouring it is visible), GT depth of view 1.
fn art_as_mvsnet(scene: &Scene) -> tempfile::TempDir {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    for sub in ["images", "cams", "depths"] {
        std::fs::create_dir_all(d.join(sub)).unwrap();
    }
    let range = scene.depth_range.unwrap();
    let mut pairs = format!("{}\n", scene.views.len());
    for (i, v) in scene.views.iter().enumerate() {
        std::os::unix::fs::symlink(&v.path, d.join(format!("images/{i:08}.png"))).unwrap();
        let depth_line = format!("{} {} 128 {}", range.min, (range.max - range.min) / 127.0, range.max);
        std::fs::write(d.join(format!("cams/{i:08}_cam.txt")), cam_text(&v.camera, &depth_line)).unwrap();
        let mut others: Vec<usize> = (0..scene.views.len()).filter(|&j| j != i).collect();
        others.sort_by_key(|&j| std::cmp::Reverse(j.abs_diff(i)));
        write!(pairs, "{i}\n{}", others.len()).unwrap();
        for j in others {
            write!(pairs, " {j} {}", 100.0 / (1 + j.abs_diff(i)) as f64).unwrap();
        }
        pairs.push('\n');
    }
    std::fs::write(d.join("pair.txt"), pairs).unwrap();
    write_pfm(
        &d.join("depths/00000001.pfm"),
        scene.views[1].gt_depth.as_ref().unwrap(),
    )
    .unwrap();
    t
}

#[test]
fn art_round_trips_through_the_mvsnet_layout() {
    let art = art();
    let t = art_as_mvsnet(&art);
    assert_eq!(detect(t.path()).unwrap(), Format::Mvsnet);
    let s = load_scene(t.path(), None).unwrap();
    assert_eq!(s.format, "mvsnet");
    assert_eq!(s.views.len(), 7);
    assert_eq!(s.views[3].name, "00000003");
    for (a, b) in art.views.iter().zip(&s.views) {
        assert_eq!(a.camera, b.camera, "view {}", a.name);
        assert_eq!(a.image, b.image);
        let r = b.depth_range.unwrap();
        let ar = art.depth_range.unwrap();
        assert!((r.min - ar.min).abs() < 1e-9 * ar.min && (r.max - ar.max).abs() < 1e-9 * ar.max);
    }
    assert_eq!(s.views[1].gt_depth, art.views[1].gt_depth);
    assert!(s.views[0].gt_depth.is_none());
    // pair.txt order is kept and honoured by view selection.
    assert_eq!(s.pairs[1], vec![6, 5, 4, 3, 0, 2]);
    let sel = select_sources(&s, 1, 3, &ViewSelectionOptions::default()).unwrap();
    assert_eq!(sel, vec![6, 5, 4]);
    // And the GT warp through the loaded fixture agrees as it does on the original.
    for src in [0, 2, 5] {
        let a = gt_warp_agreement(&s, 1, src, None).unwrap();
        assert!(a.mae_warped < 12.0 && a.mae_identity > 2.0 * a.mae_warped, "{a:?}");
    }
}

/// MVSNet's own DTU cam file equals mpsim's decomposition of DTU's projection matrix (to the
/// 6 digits MVSNet printed), and its 2-number depth line means 192 planes.
#[test]
fn mvsnets_dtu_cam_matches_the_dtu_decomposition() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mvsnet/dtu_pos001_cam.txt");
    let cam = mvsnet::read_cam(&fixture).unwrap();
    let p =
        mpsim::readers::dtu::read_projection(&common::shared_data().join("dtu/Calibration/cal18/pos_001.txt")).unwrap();
    let dtu = Camera::from_projection(&p, 1600, 1200).unwrap();
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1.0);
    for i in 0..3 {
        for j in 0..3 {
            assert!((cam.intrinsic[(i, j)] - dtu.k[(i, j)]).abs() < 0.01, "K {i}{j}");
            assert!((cam.extrinsic[(i, j)] - dtu.r[(i, j)]).abs() < 1e-5, "R {i}{j}");
        }
        assert!(rel(cam.extrinsic[(i, 3)], dtu.t[i]) < 1e-4, "t {i}");
    }
    assert_eq!(cam.depth_range.min, 425.0);
    assert_eq!(cam.depth_range.max, 425.0 + 2.5 * 191.0);
}

fn err(dir: &Path) -> String {
    load_scene(dir, Some("mvsnet")).unwrap_err().to_string()
}

#[test]
fn bad_mvsnet_inputs_name_file_and_line() {
    let art = art();
    let t = art_as_mvsnet(&art);
    let cam2 = t.path().join("cams/00000002_cam.txt");
    let good = std::fs::read_to_string(&cam2).unwrap();
    let with_line = |n: usize, new: &str| {
        let mut l: Vec<String> = good.lines().map(String::from).collect();
        l[n - 1] = new.into();
        l.join("\n") + "\n"
    };

    write_file(&cam2, &with_line(3, "0 1 0 oops"));
    let e = err(t.path());
    assert!(
        e.contains("00000002_cam.txt:3") && e.contains("'oops' is not a number"),
        "{e}"
    );

    write_file(&cam2, &with_line(4, "0 0 1 NaN"));
    let e = err(t.path());
    assert!(e.contains("00000002_cam.txt:4") && e.contains("non-finite"), "{e}");

    write_file(&cam2, &with_line(9, "3740 0"));
    let e = err(t.path());
    assert!(
        e.contains("00000002_cam.txt:9") && e.contains("expected 3 numbers"),
        "{e}"
    );

    write_file(&cam2, &with_line(7, "intrinsics"));
    let e = err(t.path());
    assert!(
        e.contains("00000002_cam.txt:7") && e.contains("expected 'intrinsic'"),
        "{e}"
    );

    write_file(&cam2, &with_line(12, "900 -1 128"));
    let e = err(t.path());
    assert!(e.contains("00000002_cam.txt:12") && e.contains("0 < min < max"), "{e}");

    write_file(&cam2, &with_line(2, "2 0 0 -40"));
    let e = err(t.path());
    assert!(e.contains("00000002_cam.txt") && e.contains("not a rotation"), "{e}");
    write_file(&cam2, &good);

    let pair = t.path().join("pair.txt");
    let good_pair = std::fs::read_to_string(&pair).unwrap();
    write_file(&pair, &good_pair.replacen("\n6 ", "\n5 ", 1));
    let e = err(t.path());
    assert!(e.contains("pair.txt:3") && e.contains("says 5 sources"), "{e}");
    write_file(&pair, &good_pair.replacen(" 6 ", " 9 ", 1));
    let e = err(t.path());
    assert!(
        e.contains("pair.txt:3") && e.contains("view id 9 has no cam file"),
        "{e}"
    );
    write_file(&pair, &good_pair.replacen("7\n", "8\n", 1));
    let e = err(t.path());
    assert!(e.contains("pair.txt") && e.contains("says 8 views"), "{e}");
    write_file(&pair, &good_pair);

    std::fs::remove_file(t.path().join("images/00000004.png")).unwrap();
    let e = err(t.path());
    assert!(e.contains("00000004_cam.txt") && e.contains("no image 00000004"), "{e}");

    let t = art_as_mvsnet(&art);
    write_pfm(
        &t.path().join("depths/00000001.pfm"),
        &mpsim::depth_map::DepthMap::new(10, 10),
    )
    .unwrap();
    let e = err(t.path());
    assert!(
        e.contains("00000001.pfm") && e.contains("10×10") && e.contains("1390×1110"),
        "{e}"
    );
}
