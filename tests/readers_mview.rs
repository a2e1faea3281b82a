mod common;
mod readers_support;

use mpsim::readers::{Format, detect, load_scene, mview};
use mpsim::scene::Scene;
use nalgebra::{Matrix3, Matrix3x4, Point3, Vector3};
use readers_support::*;
use std::path::{Path, PathBuf};

fn temple_dir() -> PathBuf {
    common::shared_data().join("middlebury_mview/templeSparseRing")
}

fn temple() -> Scene {
    load_scene(&temple_dir(), None).unwrap()
}

#[test]
fn temple_loads_with_names_and_bounding_box_range() {
    assert_eq!(detect(&temple_dir()).unwrap(), Format::Mview);
    let s = temple();
    assert_eq!((s.format.as_str(), s.unit.as_str(), s.views.len()), ("mview", "m", 16));
    assert_eq!(s.views[0].name, "templeSR0001");
    assert_eq!(s.views[15].name, "templeSR0016");
    // Every corner of the README's box lies within each view's range; the range is tight.
    let b = mview::read_bounding_box(&temple_dir()).unwrap().unwrap();
    assert!((b[0] - Point3::new(-0.073568, 0.021728, -0.012445)).norm() < 1e-12);
    for v in &s.views {
        let r = v.depth_range.unwrap();
        for i in 0..8 {
            let p = Point3::new(b[i & 1].x, b[(i >> 1) & 1].y, b[(i >> 2) & 1].z);
            let z = v.camera.to_camera(&p).z;
            assert!(z >= r.min - 1e-12 && z <= r.max + 1e-12);
        }
        assert!(r.max - r.min < 0.25 && r.min > 0.3, "{}: {r:?}", v.name);
    }
    let sr = s.depth_range.unwrap();
    assert!(s.views.iter().all(|v| v.depth_range.unwrap().min >= sr.min));
}

#[test]
fn temple_cameras_match_the_files_projection_and_see_the_box() {
    let s = temple();
    let text = std::fs::read_to_string(temple_dir().join("templeSR_par.txt")).unwrap();
    let b = mview::read_bounding_box(&temple_dir()).unwrap().unwrap();
    let centre = Point3::from((b[0].coords + b[1].coords) / 2.0);
    for (line, v) in text.lines().skip(1).zip(&s.views) {
        let n: Vec<f64> = line.split_whitespace().skip(1).map(|t| t.parse().unwrap()).collect();
        let k = Matrix3::from_row_slice(&n[0..9]);
        let mut rt = Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::from_row_slice(&n[9..18]));
        rt.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&Vector3::new(n[18], n[19], n[20]));
        let p = k * rt;
        assert!(projection_difference(&v.camera.projection(), &p) < 1e-12 * p.abs().max());
        // The object's centre projects well inside every image.
        let (px, z) = v.camera.project(&centre);
        assert!(
            z > 0.0 && px.x > 100.0 && px.x < 540.0 && px.y > 80.0 && px.y < 400.0,
            "{}: {px}",
            v.name
        );
    }
    let (meet, per_view) = axes_meeting_point(&s);
    assert!(
        (meet - centre).norm() < 0.05,
        "axes meet at {meet}, box centre {centre}"
    );
    assert!(per_view.iter().all(|(miss, _)| *miss < 0.05), "{per_view:?}");
}

#[test]
fn temple_epipolar_matches_reproject_into_a_third_view() {
    let s = temple();
    let range = s.depth_range.unwrap();
    // Views on the shadowed side of the ring (templeSR0003–0005, 0013, 0014) agree less
    // (30–50 %), with the same calibration quality; these three reach 60–95 %.
    assert_epipolar_consistent(&s, &["templeSR0002", "templeSR0007", "templeSR0010"], range, 0.5);
}

fn temple_copy(edit: impl FnOnce(&Path)) -> tempfile::TempDir {
    let t = tempfile::tempdir().unwrap();
    link_dir(&temple_dir(), t.path(), &["templeSR_par.txt", "README.txt"]);
    std::fs::copy(temple_dir().join("templeSR_par.txt"), t.path().join("templeSR_par.txt")).unwrap();
    std::fs::copy(temple_dir().join("README.txt"), t.path().join("README.txt")).unwrap();
    edit(t.path());
    t
}

fn err(dir: &Path) -> String {
    load_scene(dir, Some("mview")).unwrap_err().to_string()
}

fn edit_par(dir: &Path, f: impl FnOnce(&mut Vec<String>)) {
    let p = dir.join("templeSR_par.txt");
    let mut lines: Vec<String> = std::fs::read_to_string(&p).unwrap().lines().map(String::from).collect();
    f(&mut lines);
    write_file(&p, &(lines.join("\n") + "\n"));
}

#[test]
fn bad_mview_inputs_name_file_and_line() {
    let t = temple_copy(|d| edit_par(d, |l| l[0] = "17".into()));
    let e = err(t.path());
    assert!(
        e.contains("templeSR_par.txt") && e.contains("says 17 images") && e.contains("16"),
        "{e}"
    );

    let t = temple_copy(|d| edit_par(d, |l| l[3] = l[3].replacen(" 0.000000", " nan", 1)));
    let e = err(t.path());
    assert!(e.contains("templeSR_par.txt:4") && e.contains("non-finite"), "{e}");

    let t = temple_copy(|d| edit_par(d, |l| l[5] = l[5].rsplit_once(' ').unwrap().0.to_string()));
    let e = err(t.path());
    assert!(e.contains("templeSR_par.txt:6") && e.contains("21 numbers"), "{e}");

    let t = temple_copy(|d| edit_par(d, |l| l[2] = l[2].replacen("templeSR0002", "missing.png", 1)));
    let e = err(t.path());
    assert!(e.contains("templeSR_par.txt:3") && e.contains("missing.png"), "{e}");

    // R scaled by 2 is not a rotation.
    let t = temple_copy(|d| {
        edit_par(d, |l| {
            let mut toks: Vec<String> = l[7].split_whitespace().map(String::from).collect();
            for t in &mut toks[10..19] {
                *t = (t.parse::<f64>().unwrap() * 2.0).to_string();
            }
            l[7] = toks.join(" ");
        })
    });
    let e = err(t.path());
    assert!(e.contains("templeSR_par.txt:8") && e.contains("not a rotation"), "{e}");

    let t = temple_copy(|d| {
        let p = d.join("README.txt");
        let s = std::fs::read_to_string(&p).unwrap().replace("(0.028855", "(0.0288x55");
        write_file(&p, &s);
    });
    let e = err(t.path());
    assert!(e.contains("README.txt:7") && e.contains("not a number"), "{e}");

    // Without the README's box there is no range.
    let t = temple_copy(|d| std::fs::remove_file(d.join("README.txt")).unwrap());
    let s = load_scene(t.path(), None).unwrap();
    assert!(s.depth_range.is_none() && s.views.iter().all(|v| v.depth_range.is_none()));

    let t = temple_copy(|d| {
        std::fs::copy(d.join("templeSR_par.txt"), d.join("other_par.txt"))
            .map(|_| ())
            .unwrap()
    });
    let e = err(t.path());
    assert!(e.contains("several camera files"), "{e}");
}
