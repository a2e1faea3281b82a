//! Geometry of `mpsim synth`: rendered depth is the analytic depth, the written calibration
//! is the rig, the GT cloud agrees with the GT depth maps, and the files follow DTU's layout.

mod common;

use mpsim::camera::Camera;
use mpsim::io::pfm::read_pfm;
use mpsim::synth::dtu_layout::read_projection;
use mpsim::synth::light::PointLight;
use mpsim::synth::material::Material;
use mpsim::synth::rect::Rect;
use mpsim::synth::rig::{arc_cameras, intrinsics, look_at};
use mpsim::synth::shape::Shape;
use mpsim::synth::texture::{Pattern, Texture};
use mpsim::synth::{
    DtuLayout, Exposure, RenderSettings, SynthConfig, SynthObject, SynthWorld, render_view, write_scan,
};
use nalgebra::{Point3, Rotation3, Vector3};
use std::path::Path;

const TINY: &str = "seed = 5
[cameras]
views = 4
arcs = 2
width = 64
height = 48
[render]
cloud_spacing_mm = 2.0
";

fn tiny_config() -> SynthConfig {
    SynthConfig::from_toml(TINY, Path::new("tiny.toml")).unwrap()
}

fn plain_material() -> Material {
    Material {
        texture: Texture {
            pattern: Pattern::Noise,
            wavelength: 10.0,
            light: [0.8, 0.7, 0.6],
            dark: [0.2, 0.2, 0.2],
            frame: Rotation3::identity(),
            offset: Vector3::zeros(),
            seed: 1,
        },
        specular: 0.0,
        shininess: 10.0,
    }
}

#[test]
fn rendered_depth_equals_the_analytic_depth_of_a_plane() {
    // A large tilted plane through (10, −20, 5) with normal n, seen obliquely.
    let n = Vector3::new(0.2, -0.3, 1.0).normalize();
    let u = n.cross(&Vector3::x()).normalize();
    let v = n.cross(&u);
    let c = Point3::new(10.0, -20.0, 5.0);
    let plane = Rect {
        center: c,
        u,
        v,
        half_u: 2000.0,
        half_v: 2000.0,
    };
    let world = SynthWorld {
        objects: vec![SynthObject::new(Shape::Rect(plane), plain_material())],
        lights: vec![PointLight {
            position: Point3::new(0.0, 0.0, 800.0),
            intensity: 0.8,
            reference_distance: 800.0,
        }],
        ambient: 0.1,
        shadows: true,
    };
    let mut rig = SynthConfig::default().cameras;
    rig.width = 64;
    rig.height = 48;
    let cam = look_at(intrinsics(&rig), &Point3::new(450.0, 250.0, 380.0), &c, 64, 48);
    let settings = RenderSettings {
        samples_per_axis: 2,
        background: 0.0,
    };
    let view = render_view(&world, &cam, &settings, &Exposure::ideal());
    let mut worst = 0f64;
    for y in 0..48 {
        for x in 0..64 {
            // unproject is affine in the depth z: X(z) = A + z·B; solve n·(X(z) − c) = 0.
            let a = cam.unproject(x as f64, y as f64, 0.0);
            let b = cam.unproject(x as f64, y as f64, 1.0) - a;
            let z = n.dot(&(c - a)) / n.dot(&b);
            let rendered = view.depth.get(x, y) as f64;
            let err = (rendered - z).abs() / z;
            worst = worst.max(err);
        }
    }
    // f32 storage: relative error at most half an ulp (6e-8), plus f64 round-off.
    assert!(worst < 1.2e-7, "relative depth error {worst:e}");
    assert!(view.depth.data.iter().all(|d| *d > 300.0 && *d < 1200.0));
}

#[test]
fn written_projections_decompose_to_the_rig_cameras() {
    let config = tiny_config();
    let dir = tempfile::tempdir().unwrap();
    let summary = write_scan(&config, dir.path(), 3).unwrap();
    assert_eq!(summary.views, 4);
    let layout = DtuLayout::new(dir.path());
    for (i, cam) in arc_cameras(&config.cameras).iter().enumerate() {
        let p = read_projection(&layout.calibration(i + 1)).unwrap();
        let back = Camera::from_projection(&p, 64, 48).unwrap();
        assert!((back.k - cam.k).abs().max() < 1e-9, "K of position {}", i + 1);
        assert!((back.r - cam.r).abs().max() < 1e-12, "R of position {}", i + 1);
        assert!((back.t - cam.t).abs().max() < 1e-9, "t of position {}", i + 1);
        // The image and the depth map have the calibrated size.
        let img = image::open(layout.image(3, i + 1)).unwrap();
        assert_eq!((img.width(), img.height()), (64, 48));
        let d = read_pfm(&layout.depth(3, i + 1)).unwrap();
        assert_eq!((d.width, d.height), (64, 48));
        assert!(d.valid_count() > 64 * 48 / 2, "position {} sees little surface", i + 1);
    }
    assert!(!layout.calibration(5).exists());
}

#[test]
fn gt_cloud_agrees_with_gt_depth_maps() {
    let config = tiny_config();
    let dir = tempfile::tempdir().unwrap();
    write_scan(&config, dir.path(), 1).unwrap();
    let layout = DtuLayout::new(dir.path());
    let cloud = data_prep::ply::read_point_cloud(&layout.cloud(1)).unwrap();
    assert!(cloud.points.len() > 1000, "{} points", cloud.points.len());
    assert_eq!(cloud.colors.len(), cloud.points.len());
    let cams = arc_cameras(&config.cameras);
    let depths: Vec<_> = (1..=cams.len())
        .map(|p| read_pfm(&layout.depth(1, p)).unwrap())
        .collect();
    // Every point was kept because some camera sees it: there, the GT depth at its pixel (or
    // a neighbour) is its depth, within a pixel footprint (~5 mm at 64 px) on slanted surfaces. In no view
    // does the map see a surface *behind* a point that projects into it, except at silhouettes
    // where the nearest pixel centre misses the object (and sees what is behind it).
    let tol = 8.0;
    let (mut seen, mut behind, mut pairs) = (0usize, 0usize, 0usize);
    for p in &cloud.points {
        let mut agrees = false;
        for (cam, d) in cams.iter().zip(&depths) {
            let (px, z) = cam.project(p);
            let (x, y) = (px.x.round(), px.y.round());
            if z <= 0.0 || x < 0.0 || y < 0.0 || x >= 64.0 || y >= 48.0 {
                continue;
            }
            let map = d.get(x as usize, y as usize) as f64;
            pairs += 1;
            // The pixel or, at silhouettes and on sub-pixel sticks, one of its neighbours.
            let (xi, yi) = (x as usize, y as usize);
            agrees |= (xi.saturating_sub(1)..(xi + 2).min(64))
                .flat_map(|xx| (yi.saturating_sub(1)..(yi + 2).min(48)).map(move |yy| (xx, yy)))
                .any(|(xx, yy)| (d.get(xx, yy) as f64 - z).abs() < tol);
            // On surfaces seen at a grazing angle the depth changes by more than `tol` from
            // one pixel to the next: allow the map's own variation around the pixel.
            let (mut lo, mut hi) = (f64::INFINITY, 0f64);
            for xx in xi.saturating_sub(1)..(xi + 2).min(64) {
                for yy in yi.saturating_sub(1)..(yi + 2).min(48) {
                    let v = d.get(xx, yy) as f64;
                    if v > 0.0 {
                        lo = lo.min(v);
                        hi = hi.max(v);
                    }
                }
            }
            if map > z + tol + (hi - lo) {
                behind += 1;
            }
        }
        seen += agrees as usize;
    }
    let n = cloud.points.len();
    assert!(
        seen as f64 > 0.97 * n as f64,
        "{seen} of {n} points agree with some view"
    );
    assert!(
        (behind as f64) < 0.03 * pairs as f64,
        "{behind} of {pairs} behind the map"
    );
}

#[test]
fn dtu_calibration_rig_keeps_dtus_relative_poses() {
    let cal = common::shared_data().join("dtu/Calibration/cal18");
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        "[cameras]\nviews = 49\nwidth = 640\nheight = 512\ndtu_calibration = {:?}\n",
        cal.to_str().unwrap()
    );
    let path = dir.path().join("dtu_rig.toml");
    std::fs::write(&path, &text).unwrap();
    let config = SynthConfig::load(&path).unwrap();
    let cams = mpsim::synth::rig::rig_cameras(&config.cameras).unwrap();
    assert_eq!(cams.len(), 49);
    let target = Point3::new(0.0, 0.0, config.cameras.look_at_height_mm);
    for (i, cam) in cams.iter().enumerate() {
        cam.validate().unwrap();
        let real = Camera::from_projection(
            &read_projection(&cal.join(format!("pos_{:03}.txt", i + 1))).unwrap(),
            1600,
            1200,
        )
        .unwrap();
        // DTU's robot keeps every camera ≈608 mm from the common focus, and above the ground.
        let dist = (cam.center() - target).norm();
        assert!((dist - 608.0).abs() < 5.0, "position {}: {dist:.1} mm", i + 1);
        assert!(cam.center().z > 100.0, "position {} below the scene", i + 1);
        // Relative rotations and distances between cameras are DTU's.
        let first = Camera::from_projection(&read_projection(&cal.join("pos_001.txt")).unwrap(), 1600, 1200).unwrap();
        let rel_real = real.r * first.r.transpose();
        let rel_ours = cam.r * cams[0].r.transpose();
        assert!((rel_real - rel_ours).abs().max() < 1e-9);
        let d_real = (real.center() - first.center()).norm();
        let d_ours = (cam.center() - cams[0].center()).norm();
        assert!((d_real - d_ours).abs() < 1e-6);
        // 1600×1200 → 682.7×512, centre-cropped to 640×512: focal × 0.4267.
        assert!((cam.k[(0, 0)] / real.k[(0, 0)] - 512.0 / 1200.0).abs() < 1e-9);
        // The look-at point projects near the image centre, as in DTU.
        let (px, _) = cam.project(&target);
        assert!(
            (px.x - 320.0).abs() < 160.0 && (px.y - 256.0).abs() < 128.0,
            "position {}: {px:?}",
            i + 1
        );
    }
    // A missing calibration file is named.
    let text = format!(
        "[cameras]\nviews = 50\nwidth = 64\nheight = 48\ndtu_calibration = {:?}\n",
        cal.to_str().unwrap()
    );
    std::fs::write(&path, &text).unwrap();
    let config = SynthConfig::load(&path).unwrap();
    let e = mpsim::synth::rig::rig_cameras(&config.cameras).unwrap_err().to_string();
    assert!(e.contains("pos_050.txt"), "{e}");
}

#[test]
fn layout_paths_and_calibration_format_match_real_dtu() {
    let dtu = common::shared_data().join("dtu");
    let layout = DtuLayout::new(&dtu);
    assert!(layout.image(24, 1).is_file(), "{}", layout.image(24, 1).display());
    assert!(layout.calibration(49).is_file());
    // Our parser reads DTU's own files, and they decompose to sane cameras.
    let p = read_projection(&layout.calibration(1)).unwrap();
    let cam = Camera::from_projection(&p, 1600, 1200).unwrap();
    assert!(cam.k[(0, 0)] > 2000.0 && cam.k[(0, 0)] < 4000.0);
}
