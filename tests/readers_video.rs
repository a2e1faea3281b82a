mod common;

use mpsim::readers::{Format, detect, load_scene};
use mpsim::scene::Scene;
use mpsim::scene_check::gt_warp_agreement;
use std::path::Path;
use std::sync::OnceLock;

/// The 200-frame HoloLens sequence, loaded once for all tests of this file.
fn hololens() -> &'static Scene {
    static SCENE: OnceLock<Scene> = OnceLock::new();
    SCENE.get_or_init(|| load_scene(&common::shared_data().join("hololens/000"), None).unwrap())
}

#[test]
fn hololens_loads_every_frame_with_metric_gt() {
    let dir = common::shared_data().join("hololens/000");
    assert_eq!(detect(&dir).unwrap(), Format::Video);
    let scene = hololens();
    assert_eq!((scene.format.as_str(), scene.unit.as_str()), ("video", "m"));
    assert_eq!(scene.views.len(), 200);
    assert_eq!(scene.views[0].name, "00003");
    assert_eq!(scene.views[199].name, "00202");
    assert!(scene.views.iter().all(|v| v.gt_depth.is_some()));
    // An indoor sequence: the robust GT range is a few decimetres to a few metres.
    let r = scene.depth_range.unwrap();
    assert!(r.min > 0.3 && r.min < 1.5 && r.max > 3.0 && r.max < 12.0, "{r:?}");
    // Intrinsics from K.txt, poses inverted to world→camera: the centre is the pose's translation.
    let v = &scene.views[0];
    assert!((v.camera.k[(0, 0)] - 495.5677570093457).abs() < 1e-9);
    let c = v.camera.center();
    assert!((c.x + 1.94312).abs() < 1e-4 && (c.y - 0.112344).abs() < 1e-4 && (c.z - 4.67999).abs() < 1e-4);
}

#[test]
fn hololens_gt_warp_agrees_photometrically() {
    let scene = hololens();
    // Hand-held HoloLens frames with motion blur and sensor depth: looser than Middlebury.
    for reference in ["00050", "00123"] {
        let r = scene.view_index(reference).unwrap();
        for src in [r - 1, r + 1, r + 2] {
            let a = gt_warp_agreement(scene, r, src, None).unwrap();
            assert!(a.pixels > 40_000, "{a:?}");
            assert!(
                a.mae_warped < 20.0 && a.mae_identity > 2.5 * a.mae_warped,
                "{reference} → {}: {a:?}",
                scene.views[src].name
            );
        }
    }
}

/// The poses are in metres (the GT depth converted from mm fits them best at scale 1) and in
/// sorted file-name order (shifting the poses by one frame is much worse).
#[test]
fn hololens_pose_order_and_metric_scale_are_right() {
    let scene = hololens();
    let r = scene.view_index("00050").unwrap();
    let src = r + 2;
    let gt = scene.views[r].gt_depth.as_ref().unwrap();
    let mae = |scene: &Scene, s: f32| {
        let mut d = gt.clone();
        d.data.iter_mut().for_each(|z| *z *= s);
        gt_warp_agreement(scene, r, src, Some(&d)).unwrap().mae_warped
    };
    let exact = mae(scene, 1.0);
    assert!(mae(scene, 0.8) > 1.2 * exact && mae(scene, 1.25) > 1.2 * exact);
    for offset in [-1i64, 1] {
        let mut shifted = scene.clone();
        for (i, v) in shifted.views.iter_mut().enumerate() {
            let j = (i as i64 + offset).clamp(0, 199) as usize;
            v.camera = scene.views[j].camera.clone();
        }
        assert!(mae(&shifted, 1.0) > 1.5 * exact, "offset {offset}");
    }
}

/// A three-frame video of 8×6 images with valid poses; `edit` breaks it.
fn tiny_video(edit: impl FnOnce(&Path)) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::create_dir_all(d.join("images")).unwrap();
    std::fs::create_dir_all(d.join("depth")).unwrap();
    for i in 0..3 {
        image::RgbImage::from_pixel(8, 6, image::Rgb([10 * i, 20, 30]))
            .save(d.join(format!("images/{i:05}.png")))
            .unwrap();
        image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(8, 6, image::Luma([1500u16]))
            .save(d.join(format!("depth/{i:05}.png")))
            .unwrap();
    }
    std::fs::write(d.join("K.txt"), "10 0 3.5\n0 10 2.5\n0 0 1\n").unwrap();
    let poses: String = (0..3)
        .map(|i| format!("1 0 0 {} 0 1 0 0 0 0 1 0 0 0 0 1\n", 0.1 * i as f64))
        .collect();
    std::fs::write(d.join("poses.txt"), poses).unwrap();
    edit(d);
    tmp
}

fn load_err(dir: &Path) -> String {
    load_scene(dir, Some("video")).unwrap_err().to_string()
}

#[test]
fn tiny_video_loads_with_depth_in_metres() {
    let tmp = tiny_video(|_| {});
    let scene = load_scene(tmp.path(), None).unwrap();
    assert_eq!(scene.views.len(), 3);
    assert_eq!(scene.views[2].gt_depth.as_ref().unwrap().get(4, 3), 1.5);
    // camera→world translation 0.2 along x: the centre is at x = 0.2.
    assert!((scene.views[2].camera.center().x - 0.2).abs() < 1e-12);
}

#[test]
fn bad_video_inputs_name_file_and_line() {
    let t = tiny_video(|d| std::fs::remove_file(d.join("K.txt")).unwrap());
    let e = load_err(t.path());
    assert!(e.contains("K.txt"), "{e}");

    let t = tiny_video(|d| std::fs::write(d.join("K.txt"), "10 0 3.5\n0 10 2.5\n").unwrap());
    let e = load_err(t.path());
    assert!(e.contains("K.txt") && e.contains("expected 9 numbers"), "{e}");

    let t = tiny_video(|d| {
        let p = d.join("poses.txt");
        let s = std::fs::read_to_string(&p)
            .unwrap()
            .replacen("0 1 0 0 0 0 1 0", "0 1 0 0 0 zero 1 0", 2);
        std::fs::write(p, s).unwrap();
    });
    let e = load_err(t.path());
    assert!(e.contains("poses.txt:1") && e.contains("'zero' is not a number"), "{e}");

    let t = tiny_video(|d| {
        let p = d.join("poses.txt");
        let mut s = std::fs::read_to_string(&p).unwrap();
        s.push_str("1 0 0 NaN 0 1 0 0 0 0 1 0 0 0 0 1\n");
        std::fs::write(p, s).unwrap();
    });
    let e = load_err(t.path());
    assert!(e.contains("poses.txt:4") && e.contains("non-finite"), "{e}");

    let t = tiny_video(|d| std::fs::write(d.join("poses.txt"), "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n").unwrap());
    let e = load_err(t.path());
    assert!(e.contains("poses.txt") && e.contains("1 poses for 3 frames"), "{e}");

    let t = tiny_video(|d| {
        let p = d.join("poses.txt");
        let s = std::fs::read_to_string(&p).unwrap();
        let s = s.replacen("0 0 0 1\n", "0 0 1 1\n", 1);
        std::fs::write(p, s).unwrap();
    });
    let e = load_err(t.path());
    assert!(e.contains("poses.txt:1") && e.contains("bottom row"), "{e}");

    // A scaled rotation is not a rotation.
    let t = tiny_video(|d| {
        let p = d.join("poses.txt");
        let s = std::fs::read_to_string(&p).unwrap();
        let s = s.replacen("1 0 0 0.2", "2 0 0 0.2", 1);
        std::fs::write(p, s).unwrap();
    });
    let e = load_err(t.path());
    assert!(e.contains("poses.txt:3") && e.contains("not a rotation"), "{e}");

    let t = tiny_video(|d| {
        image::ImageBuffer::<image::Luma<u16>, _>::new(4, 3)
            .save(d.join("depth/00001.png"))
            .unwrap()
    });
    let e = load_err(t.path());
    assert!(e.contains("00001.png") && e.contains("4×3") && e.contains("8×6"), "{e}");

    let t = tiny_video(|d| image::GrayImage::new(8, 6).save(d.join("depth/00001.png")).unwrap());
    let e = load_err(t.path());
    assert!(e.contains("00001.png") && e.contains("16-bit"), "{e}");

    let t = tiny_video(|d| image::RgbImage::new(9, 6).save(d.join("images/00002.png")).unwrap());
    let e = load_err(t.path());
    assert!(e.contains("00002.png") && e.contains("9×6"), "{e}");
}
