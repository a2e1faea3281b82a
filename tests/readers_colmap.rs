mod common;
mod readers_support;

use mpsim::camera::Camera;
use mpsim::readers::{Format, detect, load_scene};
use mpsim::scene::Scene;
use mpsim::scene_check::gt_warp_agreement;
use nalgebra::{Point3, Rotation3, UnitQuaternion, Vector3};
use readers_support::write_file;
use std::fmt::Write;
use std::path::Path;

fn art() -> Scene {
    load_scene(&common::shared_data().join("middlebury2005/Art"), None).unwrap()
}

/// A change of world frame X' = Q·X + s: the images stay the same, the cameras get a real
/// rotation (Art's own are R = I), so the quaternion path is exercised.
fn moved_world() -> (Rotation3<f64>, Vector3<f64>) {
    (
        Rotation3::from_euler_angles(0.3, -0.5, 1.1),
        Vector3::new(120.0, -40.0, 900.0),
    )
}

fn moved(c: &Camera) -> Camera {
    let (q, s) = moved_world();
    let r = c.r * q.inverse().into_inner();
    Camera::new(c.k, r, c.t - r * s, c.width, c.height)
}

/// Art exported as a COLMAP undistorted workspace (`sparse/*.txt`, `images/` linked), with
/// 3D points sampled from view 1's GT depth and tracked in every view they project into.
fn art_as_colmap(scene: &Scene, model_dir: &str) -> tempfile::TempDir {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    let sparse = d.join(model_dir);
    std::fs::create_dir_all(&sparse).unwrap();
    std::fs::create_dir_all(d.join("images")).unwrap();
    let mut cameras = String::from(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: 7\n",
    );
    let mut images = String::from(
        "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n",
    );
    for (i, v) in scene.views.iter().enumerate() {
        let name = v.path.file_name().unwrap().to_string_lossy().to_string();
        std::os::unix::fs::symlink(&v.path, d.join("images").join(&name)).unwrap();
        let c = moved(&v.camera);
        // COLMAP's pixel centres are at +0.5.
        writeln!(
            cameras,
            "{} PINHOLE {} {} {} {} {} {}",
            i + 1,
            c.width,
            c.height,
            c.k[(0, 0)],
            c.k[(1, 1)],
            c.k[(0, 2)] + 0.5,
            c.k[(1, 2)] + 0.5
        )
        .unwrap();
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(c.r));
        writeln!(
            images,
            "{} {} {} {} {} {} {} {} {} {name}",
            i + 10,
            q.w,
            q.i,
            q.j,
            q.k,
            c.t.x,
            c.t.y,
            c.t.z,
            i + 1
        )
        .unwrap();
        // COLMAP writes an empty line for an image without 2D points; one of each here.
        images += if i % 2 == 0 {
            "12.5 30.25 -1 100.0 7.5 3\n"
        } else {
            "\n"
        };
    }
    let (q, s) = moved_world();
    let gt = scene.views[1].gt_depth.as_ref().unwrap();
    let mut points = String::from(
        "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
    );
    let mut id = 1;
    for y in (0..gt.height).step_by(40) {
        for x in (0..gt.width).step_by(40) {
            let z = gt.get(x, y);
            if z <= 0.0 {
                continue;
            }
            let p = scene.views[1].camera.unproject(x as f64, y as f64, z as f64);
            let pw = Point3::from(q * p.coords + s);
            write!(points, "{id} {} {} {} 128 128 128 0.5", pw.x, pw.y, pw.z).unwrap();
            for (i, v) in scene.views.iter().enumerate() {
                let (px, depth) = v.camera.project(&p);
                if depth > 0.0
                    && px.x >= 0.0
                    && px.y >= 0.0
                    && px.x < v.camera.width as f64
                    && px.y < v.camera.height as f64
                {
                    write!(points, " {} {}", i + 10, id).unwrap();
                }
            }
            points.push('\n');
            id += 1;
        }
    }
    std::fs::write(sparse.join("cameras.txt"), cameras).unwrap();
    std::fs::write(sparse.join("images.txt"), images).unwrap();
    std::fs::write(sparse.join("points3D.txt"), points).unwrap();
    t
}

#[test]
fn art_round_trips_through_a_colmap_model() {
    let art = art();
    let t = art_as_colmap(&art, "sparse");
    assert_eq!(detect(t.path()).unwrap(), Format::Colmap);
    let s = load_scene(t.path(), None).unwrap();
    assert_eq!(s.format, "colmap");
    let names: Vec<&str> = s.views.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["view0", "view1", "view2", "view3", "view4", "view5", "view6"]);
    for (a, b) in art.views.iter().zip(&s.views) {
        let want = moved(&a.camera);
        assert!((want.k - b.camera.k).abs().max() < 1e-9, "{}", b.name);
        assert!((want.r - b.camera.r).abs().max() < 1e-12, "{}", b.name);
        assert!((want.t - b.camera.t).norm() < 1e-9 * want.t.norm(), "{}", b.name);
        assert_eq!(a.image, b.image);
    }
    // Depth ranges from the tracked points: view 1's covers its GT depth percentiles.
    let mut z: Vec<f32> = art.views[1]
        .gt_depth
        .as_ref()
        .unwrap()
        .data
        .iter()
        .copied()
        .filter(|d| *d > 0.0)
        .collect();
    z.sort_by(f32::total_cmp);
    let (p5, p95) = (z[z.len() / 20] as f64, z[z.len() * 19 / 20] as f64);
    let r1 = s.views[1].depth_range.unwrap();
    assert!(
        r1.min < p5 && r1.max > p95 && r1.min > 0.5 * p5 && r1.max < 2.0 * p95,
        "{r1:?} vs {p5}..{p95}"
    );
    assert!(s.views.iter().all(|v| v.depth_range.is_some()) && s.depth_range.is_some());
    // GT warp through the loaded model (Art's GT depth is camera-frame, unchanged by the move).
    let mut with_gt = s.clone();
    with_gt.views[1].gt_depth = art.views[1].gt_depth.clone();
    for src in [0, 2, 5] {
        let a = gt_warp_agreement(&with_gt, 1, src, None).unwrap();
        assert!(a.mae_warped < 12.0 && a.mae_identity > 2.0 * a.mae_warped, "{a:?}");
    }
}

#[test]
fn model_files_directly_in_the_folder_or_in_sparse_0_load_too() {
    let art = art();
    for layout in [".", "sparse/0"] {
        let t = art_as_colmap(&art, layout);
        let s = load_scene(t.path(), None).unwrap();
        assert_eq!(s.views.len(), 7, "{layout}");
    }
}

fn err(dir: &Path) -> String {
    load_scene(dir, Some("colmap")).unwrap_err().to_string()
}

fn edit(path: &Path, f: impl FnOnce(&mut Vec<String>)) {
    let mut lines: Vec<String> = std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    f(&mut lines);
    write_file(path, &(lines.join("\n") + "\n"));
}

/// Replaces field `k` (0-based) of line `n` (1-based).
fn set_field(lines: &mut [String], n: usize, k: usize, v: &str) {
    let mut toks: Vec<String> = lines[n - 1].split_whitespace().map(String::from).collect();
    toks[k] = v.into();
    lines[n - 1] = toks.join(" ");
}

#[test]
fn distortion_models_need_zero_distortion() {
    let art = art();
    let t = art_as_colmap(&art, "sparse");
    let cams = t.path().join("sparse/cameras.txt");
    let good = std::fs::read_to_string(&cams).unwrap();
    // Line 5 = camera 2: "2 PINHOLE w h fx fy cx cy" → OPENCV with zero distortion loads.
    edit(&cams, |l| {
        l[4] = l[4].replace("PINHOLE", "OPENCV") + " 0 0 0 0";
    });
    assert!(load_scene(t.path(), None).is_ok());
    edit(&cams, |l| set_field(l, 5, 9, "0.01"));
    let e = err(t.path());
    assert!(
        e.contains("cameras.txt:5") && e.contains("undistort first: colmap image_undistorter"),
        "{e}"
    );
    write_file(&cams, &good.replace("\n4 PINHOLE", "\n4 OPENCV_FISHEYE"));
    edit(&cams, |l| l[6] += " 0 0 0 0");
    let e = err(t.path());
    assert!(e.contains("cameras.txt:7") && e.contains("fisheye"), "{e}");
    write_file(&cams, &good.replace("\n3 PINHOLE", "\n3 SIMPLE_PINHOLE"));
    let e = err(t.path());
    assert!(
        e.contains("cameras.txt:6") && e.contains("takes 3 parameters, found 4"),
        "{e}"
    );
    write_file(&cams, &good.replace("\n3 PINHOLE", "\n3 EQUIRECT"));
    let e = err(t.path());
    assert!(
        e.contains("cameras.txt:6") && e.contains("unsupported camera model 'EQUIRECT'"),
        "{e}"
    );
}

#[test]
fn bad_colmap_inputs_name_file_and_line() {
    let art = art();
    let t = art_as_colmap(&art, "sparse");
    let sp = t.path().join("sparse");
    let imgs = sp.join("images.txt");
    let good_images = std::fs::read_to_string(&imgs).unwrap();
    // Image entries start at line 4 (after 3 comment lines), two lines each: view2 is line 8.
    edit(&imgs, |l| set_field(l, 8, 1, "NaN"));
    let e = err(t.path());
    assert!(e.contains("images.txt:8") && e.contains("non-finite"), "{e}");
    write_file(&imgs, &good_images);
    edit(&imgs, |l| set_field(l, 8, 1, "0.5"));
    let e = err(t.path());
    assert!(e.contains("images.txt:8") && e.contains("quaternion"), "{e}");
    write_file(&imgs, &good_images);
    edit(&imgs, |l| set_field(l, 8, 8, "99"));
    let e = err(t.path());
    assert!(e.contains("images.txt:8") && e.contains("camera 99"), "{e}");
    write_file(&imgs, &good_images);
    edit(&imgs, |l| set_field(l, 8, 9, "nothere.png"));
    let e = err(t.path());
    assert!(e.contains("images.txt:8") && e.contains("nothere.png"), "{e}");
    write_file(&imgs, &good_images);

    let pts = sp.join("points3D.txt");
    let good_points = std::fs::read_to_string(&pts).unwrap();
    edit(&pts, |l| l[2] += " 77 5");
    let e = err(t.path());
    assert!(e.contains("points3D.txt:3") && e.contains("image 77"), "{e}");
    write_file(&pts, &good_points);

    let cams = sp.join("cameras.txt");
    edit(&cams, |l| set_field(l, 4, 2, "1000"));
    let e = err(t.path());
    assert!(
        e.contains("view0.png") && e.contains("1390×1110") && e.contains("1000×1110"),
        "{e}"
    );

    // Only a (here broken) binary model: it is read, and its error names the file and offset
    // (tests/colmap_binary.rs tests the binary reader itself).
    let t = art_as_colmap(&art, "sparse");
    for f in ["cameras", "images", "points3D"] {
        std::fs::remove_file(t.path().join(format!("sparse/{f}.txt"))).unwrap();
        std::fs::write(t.path().join(format!("sparse/{f}.bin")), b"\0").unwrap();
    }
    assert_eq!(detect(t.path()).unwrap(), Format::Colmap);
    let e = err(t.path());
    assert!(
        e.contains("cameras.bin: byte 0: truncated: the camera count needs 8 bytes"),
        "{e}"
    );
}
