//! Middlebury 2006 ThirdSize copies (disparities and dmin in full-size pixels) against the
//! official 2005 releases (disparities in the images' pixels): detection, GT warp, metric depth.
mod common;

use mpsim::readers::middlebury2005::{self, DisparityUnits};
use mpsim::readers::middlebury2006::{self, disparity_evidence};
use mpsim::readers::{Format, detect, load_scene};
use mpsim::scene::Scene;
use mpsim::scene_check::gt_warp_agreement;
use std::path::{Path, PathBuf};

const SCENES_2006: [&str; 15] = [
    "Baby1",
    "Baby3",
    "Bowling2",
    "Cloth1",
    "Cloth2",
    "Cloth4",
    "Lampshade1",
    "Lampshade2",
    "Midd1",
    "Midd2",
    "Monopoly",
    "Plastic",
    "Rocks1",
    "Wood1",
    "Wood2",
];

fn dir_2006(name: &str) -> PathBuf {
    common::shared_data().join("middlebury2006").join(name)
}

fn art_third() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third")
}

fn dmin(dir: &Path) -> f64 {
    std::fs::read_to_string(dir.join("dmin.txt"))
        .unwrap()
        .trim()
        .parse()
        .unwrap()
}

/// Warp errors of `src` → `reference` through the reference's GT depth.
fn warp(scene: &Scene, reference: &str, src: &str) -> mpsim::scene_check::WarpAgreement {
    let (r, s) = (scene.view_index(reference).unwrap(), scene.view_index(src).unwrap());
    gt_warp_agreement(scene, r, s, None).unwrap()
}

#[test]
fn every_shared_middlebury_folder_is_detected_with_its_convention() {
    let d = common::shared_data();
    let mut cases: Vec<(PathBuf, Format)> = vec![
        (art_third(), Format::Middlebury2005),
        (d.join("middlebury2005/Art"), Format::Middlebury2005),
        (d.join("middlebury2005/Dolls"), Format::Middlebury2005),
    ];
    cases.extend(SCENES_2006.iter().map(|n| (dir_2006(n), Format::Middlebury2006)));
    // Every 2006 folder shared is listed above.
    let on_disk = std::fs::read_dir(d.join("middlebury2006")).unwrap().count();
    assert_eq!(on_disk, SCENES_2006.len());
    for (dir, want) in &cases {
        assert_eq!(detect(dir).unwrap(), *want, "{}", dir.display());
        let scene = load_scene(dir, None).unwrap();
        assert_eq!(scene.format, want.name(), "{}", dir.display());
        // The recorded format reloads the same scene (prep's index stores it).
        let again = load_scene(dir, Some(&scene.format)).unwrap();
        assert_eq!(again.depth_range, scene.depth_range);
    }
    // The photometric evidence is decisive everywhere: the losing reading errs ≥ 2.5× more.
    for (dir, want) in &cases {
        let Some(e) = disparity_evidence(dir).unwrap() else {
            // Full-size images: both readings coincide, nothing to test.
            assert!(dir.ends_with("Art") || dir.ends_with("Dolls"), "{}", dir.display());
            continue;
        };
        let (win, lose) = match want {
            Format::Middlebury2006 => (e.mae_full_size, e.mae_image_pixels),
            _ => (e.mae_image_pixels, e.mae_full_size),
        };
        assert!(e.pixels > 50_000 && lose > 2.5 * win, "{}: {e:?}", dir.display());
    }
}

#[test]
fn gt_warp_agrees_for_2006_scenes_and_the_2005_reading_does_not() {
    for name in [
        "Baby1",
        "Cloth1",
        "Lampshade2",
        "Midd1",
        "Monopoly",
        "Plastic",
        "Rocks1",
        "Wood2",
    ] {
        let dir = dir_2006(name);
        let scene = load_scene(&dir, None).unwrap();
        assert_eq!((scene.format.as_str(), scene.unit.as_str()), ("middlebury2006", "mm"));
        assert_eq!(scene.views.len(), 7);
        assert!(scene.views[0].image.width < 500, "{name}: ThirdSize images");
        // View 1's GT onto views 0, 2 (neighbours) and 5 (the GT pair); view 5's GT back onto 1.
        for (r, s) in [("1", "0"), ("1", "2"), ("1", "5"), ("5", "1"), ("5", "6")] {
            let a = warp(&scene, r, s);
            assert!(a.pixels > 50_000, "{name} {r}→{s}: {a:?}");
            assert!(a.mae_warped < 0.5 * a.mae_identity, "{name} {r}→{s}: {a:?}");
            assert!(a.mae_warped < 13.0, "{name} {r}→{s}: {a:?}");
        }
        // Read as a 2005 release, the disparities are 3× too large and the warp breaks.
        let wrong = load_scene(&dir, Some("middlebury2005")).unwrap();
        let (good, bad) = (warp(&scene, "1", "5"), warp(&wrong, "1", "5"));
        assert!(bad.mae_warped > 1.8 * good.mae_warped, "{name}: {good:?} vs {bad:?}");
    }
}

#[test]
fn depth_of_2006_scenes_is_metric_in_full_size_units() {
    for name in ["Baby1", "Plastic", "Wood2"] {
        let dir = dir_2006(name);
        let dmin = dmin(&dir);
        let scene = load_scene(&dir, Some("middlebury2006")).unwrap();
        let v1 = &scene.views[scene.view_index("1").unwrap()];
        let stored = middlebury2005::read_disparity(&dir.join("disp1.png"), v1.image.width, v1.image.height).unwrap();
        let gt = v1.gt_depth.as_ref().unwrap();
        let mut checked = 0;
        for (i, &d) in stored.iter().enumerate().step_by(97) {
            let z = gt.data[i] as f64;
            if d == 0 {
                assert_eq!(z, 0.0);
                continue;
            }
            // Z[mm] = 3740 · 160 / (stored + dmin), stored and dmin in full-size pixels.
            let want = 3740.0 * 160.0 / (d as f64 + dmin);
            assert!((z / want - 1.0).abs() < 1e-5, "{name} pixel {i}: {z} vs {want}");
            checked += 1;
        }
        assert!(checked > 500, "{name}");
        // Indoor table-top scenes about 1–2.5 m from the rig.
        let mut z: Vec<f32> = gt.data.iter().copied().filter(|z| *z > 0.0).collect();
        z.sort_by(f32::total_cmp);
        let median = z[z.len() / 2];
        assert!((1000.0..2500.0).contains(&median), "{name}: median {median} mm");
        // Depth range: full-size disparities 0–255 with the full-size dmin.
        let r = scene.depth_range.unwrap();
        assert!((r.min - 3740.0 * 160.0 / (255.0 + dmin)).abs() < 1e-6, "{name}: {r:?}");
        assert!((r.max - 3740.0 * 160.0 / dmin).abs() < 1e-6, "{name}: {r:?}");
        assert!(
            r.min < z[0] as f64 && r.max > *z.last().unwrap() as f64,
            "{name}: {r:?}"
        );
        // ThirdSize cameras: focal 3740/3, principal point shifted by (dmin/3)·(k−1)/4.
        let cam = |k: &str| &scene.views[scene.view_index(k).unwrap()].camera;
        assert!((cam("1").k[(0, 0)] - 3740.0 / 3.0).abs() < 1e-9);
        let shift = cam("5").k[(0, 2)] - cam("1").k[(0, 2)];
        assert!((shift - dmin / 3.0).abs() < 1e-9, "{name}: {shift}");
        assert!((cam("5").center().x - 160.0).abs() < 1e-9);
    }
}

#[test]
fn art_third_and_full_size_2005_scenes_load_as_before() {
    // Bundled official ThirdSize release: dmin 67 in ThirdSize pixels.
    let small = load_scene(&art_third(), None).unwrap();
    assert_eq!(small.format, "middlebury2005");
    let s = 1.0 / 3.0;
    let r = small.depth_range.unwrap();
    assert!((r.min - 3740.0 * s * 160.0 / (255.0 * s + 67.0)).abs() < 1e-6, "{r:?}");
    assert!((r.max - 3740.0 * s * 160.0 / 67.0).abs() < 1e-6, "{r:?}");
    let a = warp(&small, "1", "5");
    assert!(a.mae_warped < 0.5 * a.mae_identity, "{a:?}");
    let v1 = &small.views[1];
    let stored =
        middlebury2005::read_disparity(&art_third().join("disp1.png"), v1.image.width, v1.image.height).unwrap();
    let i = stored.iter().position(|&d| d > 0).unwrap();
    let want = 3740.0 * s * 160.0 / (stored[i] as f64 + 67.0);
    assert!((v1.gt_depth.as_ref().unwrap().data[i] as f64 / want - 1.0).abs() < 1e-5);
    // Read with the 2006 convention the same folder warps badly.
    let wrong = load_scene(&art_third(), Some("middlebury2006")).unwrap();
    assert!(warp(&wrong, "1", "5").mae_warped > 1.8 * a.mae_warped);

    // Full size: both conventions coincide, 2005 is detected and nothing changes.
    for name in ["Art", "Dolls"] {
        let dir = common::shared_data().join("middlebury2005").join(name);
        let full = load_scene(&dir, None).unwrap();
        assert_eq!(full.format, "middlebury2005");
        let d = dmin(&dir);
        let r = full.depth_range.unwrap();
        assert!((r.min - 3740.0 * 160.0 / (255.0 + d)).abs() < 1e-6 && (r.max - 3740.0 * 160.0 / d).abs() < 1e-6);
        let as_2006 = load_scene(&dir, Some("middlebury2006")).unwrap();
        assert_eq!(as_2006.depth_range, full.depth_range);
        assert_eq!(
            as_2006.views[1].gt_depth.as_ref().unwrap(),
            full.views[1].gt_depth.as_ref().unwrap()
        );
        assert_eq!(as_2006.views[5].camera, full.views[5].camera);
    }
    // Same metric range for the ThirdSize and full-size Art (within dmin's rounding).
    let rf = load_scene(&common::shared_data().join("middlebury2005/Art"), None)
        .unwrap()
        .depth_range
        .unwrap();
    assert!((r.min / rf.min - 1.0).abs() < 0.01 && (r.max / rf.max - 1.0).abs() < 0.01);
}

/// A ThirdSize 7-view set of flat grey images: every warp agrees, so the data cannot tell.
fn featureless_set() -> tempfile::TempDir {
    let t = tempfile::tempdir().unwrap();
    for k in 0..7 {
        image::RgbImage::from_pixel(120, 90, image::Rgb([90, 90, 90]))
            .save(t.path().join(format!("view{k}.png")))
            .unwrap();
    }
    for k in [1, 5] {
        image::GrayImage::from_pixel(120, 90, image::Luma([30]))
            .save(t.path().join(format!("disp{k}.png")))
            .unwrap();
    }
    std::fs::write(t.path().join("dmin.txt"), "200\n").unwrap();
    t
}

#[test]
fn an_undecidable_folder_is_an_error_naming_it_and_format_resolves_it() {
    let t = featureless_set();
    let e = detect(t.path()).unwrap_err().to_string();
    assert!(e.contains(&t.path().display().to_string()), "{e}");
    assert!(
        e.contains("--format middlebury2005") && e.contains("--format middlebury2006"),
        "{e}"
    );
    let e = load_scene(t.path(), None).unwrap_err().to_string();
    assert!(e.contains("cannot tell"), "{e}");
    // Naming the convention loads it, each with its own depth scale.
    let a = load_scene(t.path(), Some("middlebury2005")).unwrap();
    let b = load_scene(t.path(), Some("middlebury2006")).unwrap();
    assert_eq!(
        (a.format.as_str(), b.format.as_str()),
        ("middlebury2005", "middlebury2006")
    );
    let (za, zb) = (
        a.views[1].gt_depth.as_ref().unwrap().get(5, 5),
        b.views[1].gt_depth.as_ref().unwrap().get(5, 5),
    );
    assert!((za as f64 - 3740.0 / 3.0 * 160.0 / 230.0).abs() < 1e-2, "{za}");
    assert!((zb as f64 - 3740.0 * 160.0 / 230.0).abs() < 1e-2, "{zb}");
    // Without any GT disparity the convention cannot be told either.
    std::fs::remove_file(t.path().join("disp1.png")).unwrap();
    std::fs::remove_file(t.path().join("disp5.png")).unwrap();
    let e = detect(t.path()).unwrap_err().to_string();
    assert!(
        e.contains("without disp1.png or disp5.png") && e.contains("--format"),
        "{e}"
    );
    assert_eq!(
        middlebury2006::detect_units(&art_third()).unwrap(),
        DisparityUnits::ImagePixels
    );
}

#[test]
fn format_names_include_middlebury2006() {
    assert_eq!(Format::parse("middlebury2006").unwrap(), Format::Middlebury2006);
    assert!(Format::ALL.contains(&Format::Middlebury2006));
    // The 2006 reader and detection agree with the name used in configs and `--format`.
    let scene = load_scene(&dir_2006("Wood1"), Some("middlebury2006")).unwrap();
    assert_eq!(scene.format, Format::Middlebury2006.name());
}
