//! Source selection on posed videos (SUN3D, HoloLens): sources with a useful parallax instead of
//! the adjacent frames, while rectified Middlebury rigs keep their nearest-neighbour order.
mod common;

use mpsim::readers::load_scene;
use mpsim::scene::Scene;
use mpsim::scene_check::gt_warp_agreement;
use mpsim::view_selection::{
    SourceGeometry, ViewSelectionOptions, is_rectified_rig, reference_depth, select_sources, source_geometry,
};
use std::sync::OnceLock;

fn sun3d() -> &'static Scene {
    static SCENE: OnceLock<Scene> = OnceLock::new();
    SCENE.get_or_init(|| load_scene(&common::shared_data().join("sun3d/fragment-1"), None).unwrap())
}

fn hololens() -> &'static Scene {
    static SCENE: OnceLock<Scene> = OnceLock::new();
    SCENE.get_or_init(|| load_scene(&common::shared_data().join("hololens/000"), None).unwrap())
}

/// The ranking before the parallax band: nearest camera centres first.
fn nearest_first() -> ViewSelectionOptions {
    ViewSelectionOptions {
        min_parallax: 0.0,
        max_parallax: f64::MAX,
        min_useful_parallax: 0.0,
        min_overlap: 0.0,
        min_source_separation: 0.0,
        ..Default::default()
    }
}

fn geometry_of(scene: &Scene, reference: usize, i: usize) -> SourceGeometry {
    *source_geometry(scene, reference).iter().find(|g| g.index == i).unwrap()
}

/// References with at least four in-band candidates: every chosen source lies in the band.
const VIDEO_REFERENCES: [(&str, &str); 5] = [
    ("sun3d", "000945"),
    ("sun3d", "000960"),
    ("sun3d", "000975"),
    ("hololens", "00050"),
    ("hololens", "00180"),
];

fn scene_named(name: &str) -> &'static Scene {
    match name {
        "sun3d" => sun3d(),
        _ => hololens(),
    }
}

#[test]
fn video_sources_have_useful_parallax_and_skip_adjacent_frames() {
    let opts = ViewSelectionOptions::default();
    for (set, name) in VIDEO_REFERENCES {
        let scene = scene_named(set);
        let r = scene.view_index(name).unwrap();
        let sel = select_sources(scene, r, 4, &opts).unwrap();
        let z = reference_depth(scene, r).unwrap();
        for &i in &sel {
            let g = geometry_of(scene, r, i);
            let (p, b) = (g.parallax.unwrap(), g.baseline_to_depth.unwrap());
            // Not an adjacent frame, and inside the parallax band.
            assert!(
                i.abs_diff(r) >= 2,
                "{set} {name}: adjacent frame {}",
                scene.views[i].name
            );
            assert!(
                (opts.min_parallax..=opts.max_parallax).contains(&p),
                "{set} {name} → {}: parallax {p}",
                scene.views[i].name
            );
            // In baseline terms: 3–20 % of the reference's median depth (z m).
            assert!(
                (0.03..0.2).contains(&b),
                "{set} {name} → {}: B/Z {b} (Z {z})",
                scene.views[i].name
            );
            assert!(g.overlap.unwrap() >= opts.min_overlap);
        }
        // The sources are not near-duplicates of each other.
        let k = scene.views[r].camera.k[(0, 0)] / (z * scene.views[r].camera.width as f64);
        for (a, &i) in sel.iter().enumerate() {
            for &j in &sel[a + 1..] {
                let d = (scene.views[i].camera.center() - scene.views[j].camera.center()).norm();
                assert!(d * k >= opts.min_source_separation, "{set} {name}: {i} and {j}");
            }
        }
    }
}

#[test]
fn fill_ups_beyond_the_band_are_the_candidates_nearest_to_it() {
    // HoloLens 00123 has three in-band candidates that see enough of it and are not
    // near-duplicates of each other (00121, 00119, 00125); the fourth source is the candidate
    // nearest the band: 00124 (2.6 %, sharp, 87 % overlap) rather than the motion-blurred 00126
    // (12 %) a nearest-first fill-up above the band would take (ZNCC MAE 0.40 vs 0.43 m).
    let scene = hololens();
    let opts = ViewSelectionOptions::default();
    let r = scene.view_index("00123").unwrap();
    let names: Vec<&str> = select_sources(scene, r, 4, &opts)
        .unwrap()
        .into_iter()
        .map(|i| scene.views[i].name.as_str())
        .collect();
    assert_eq!(names, ["00121", "00119", "00125", "00124"]);
    let p = geometry_of(scene, r, r + 1).parallax.unwrap();
    assert!(p < opts.min_parallax && p > 0.8 * opts.min_parallax, "{p}");
}

#[test]
fn nearest_first_would_pick_frames_with_too_little_parallax() {
    // The old ranking on SUN3D: the ±1, ±2 frames, 1–2 cm away (parallax < 1 % of the width).
    let scene = sun3d();
    let opts = ViewSelectionOptions::default();
    for name in ["000945", "000960", "000975"] {
        let r = scene.view_index(name).unwrap();
        let old = select_sources(scene, r, 4, &nearest_first()).unwrap();
        assert!(old.iter().all(|&i| i.abs_diff(r) <= 3), "{name}: {old:?}");
        assert!(
            old.iter()
                .all(|&i| geometry_of(scene, r, i).parallax.unwrap() < 0.5 * opts.min_parallax),
            "{name}"
        );
        let new = select_sources(scene, r, 4, &opts).unwrap();
        assert!(new.iter().all(|&i| i.abs_diff(r) >= 5), "{name}: {new:?}");
        // Several times the old parallax.
        let mean = |s: &[usize]| {
            s.iter()
                .map(|&i| geometry_of(scene, r, i).parallax.unwrap())
                .sum::<f64>()
                / 4.0
        };
        assert!(
            mean(&new) > 5.0 * mean(&old),
            "{name}: {} vs {}",
            mean(&new),
            mean(&old)
        );
    }
    // Where the trajectory allows, the sources lie on both sides of the reference.
    let r = scene.view_index("000960").unwrap();
    let new = select_sources(scene, r, 4, &opts).unwrap();
    assert!(new.iter().any(|&i| i < r) && new.iter().any(|&i| i > r), "{new:?}");
}

#[test]
fn chosen_video_sources_still_agree_with_the_gt_warp() {
    let mut ratios = Vec::new();
    for (set, name) in VIDEO_REFERENCES.iter().copied().chain([("hololens", "00123")]) {
        let scene = scene_named(set);
        let r = scene.view_index(name).unwrap();
        for i in select_sources(scene, r, 4, &ViewSelectionOptions::default()).unwrap() {
            let a = gt_warp_agreement(scene, r, i, None).unwrap();
            assert!(a.pixels > 20_000, "{set} {name} → {}: {a:?}", scene.views[i].name);
            // Wider baselines than the ±1 frames: more occlusion, blur and exposure change, so
            // the warped error is higher than next door (10–30 grey levels against 31–110
            // unwarped; SUN3D 000945's sources, 19–33 frames ahead, are the worst at 0.52–0.65).
            assert!(
                a.mae_warped < 0.7 * a.mae_identity && a.mae_warped < 32.0,
                "{set} {name} → {}: {a:?}",
                scene.views[i].name
            );
            ratios.push(a.mae_warped / a.mae_identity);
        }
    }
    ratios.sort_by(f64::total_cmp);
    assert!(ratios[ratios.len() / 2] < 0.45, "{ratios:?}");
}

#[test]
fn views_seeing_little_of_the_reference_are_dropped() {
    // HoloLens 00123: the old ranking took 00115 and 00114, which see ~10 % of the reference.
    let scene = hololens();
    let r = scene.view_index("00123").unwrap();
    let old = select_sources(scene, r, 4, &nearest_first()).unwrap();
    assert!(
        old.iter().any(|&i| geometry_of(scene, r, i).overlap.unwrap() < 0.2),
        "{old:?}"
    );
    let new = select_sources(scene, r, 4, &ViewSelectionOptions::default()).unwrap();
    assert!(
        new.iter().all(|&i| geometry_of(scene, r, i).overlap.unwrap() >= 0.3),
        "{new:?}"
    );
}

#[test]
fn without_any_depth_the_ranking_is_by_distance() {
    let mut scene = hololens().clone();
    scene.depth_range = None;
    scene.views.iter_mut().for_each(|v| v.gt_depth = None);
    let r = scene.view_index("00180").unwrap();
    assert_eq!(reference_depth(&scene, r), None);
    assert_eq!(
        select_sources(&scene, r, 4, &ViewSelectionOptions::default()).unwrap(),
        select_sources(&scene, r, 4, &nearest_first()).unwrap()
    );
    // With the scene's range alone (no GT) the depth is the range's inverse-depth middle.
    let mut ranged = scene.clone();
    ranged.depth_range = hololens().depth_range;
    let range = ranged.depth_range.unwrap();
    let z = reference_depth(&ranged, r).unwrap();
    assert!((z - 2.0 * range.min * range.max / (range.min + range.max)).abs() < 1e-12);
}

#[test]
fn middlebury_rigs_keep_nearest_first() {
    let d = common::shared_data();
    let names = |scene: &Scene, sel: Vec<usize>| -> Vec<String> {
        sel.into_iter().map(|i| scene.views[i].name.clone()).collect()
    };
    let sorted2 = |mut v: Vec<String>| {
        v[..2].sort();
        v
    };
    for dir in ["middlebury2005/Art", "middlebury2006/Baby1", "middlebury2006/Plastic"] {
        let scene = load_scene(&d.join(dir), None).unwrap();
        assert!(is_rectified_rig(&scene), "{dir}");
        let r1 = scene.view_index("1").unwrap();
        let r5 = scene.view_index("5").unwrap();
        let off = ViewSelectionOptions {
            nearest_first_for_rigs: false,
            ..Default::default()
        };
        for opts in [ViewSelectionOptions::default(), off] {
            // 7-view sets: the neighbours' parallax (6–8 % of the width) is inside the band, so
            // even the band ranking keeps the nearest-first order.
            let s1 = sorted2(names(&scene, select_sources(&scene, r1, 4, &opts).unwrap()));
            assert_eq!(s1, ["0", "2", "3", "4"], "{dir}");
            let s5 = sorted2(names(&scene, select_sources(&scene, r5, 4, &opts).unwrap()));
            assert_eq!(s5, ["4", "6", "3", "2"], "{dir}");
        }
    }
    // Cones (9 views, 1.8 % parallax per step): nearest first as before thanks to the rig rule.
    let cones = load_scene(&d.join("middlebury2003/cones"), None).unwrap();
    assert!(is_rectified_rig(&cones));
    let r = cones.view_index("2").unwrap();
    let s = names(
        &cones,
        select_sources(&cones, r, 4, &ViewSelectionOptions::default()).unwrap(),
    );
    let (mut a, mut b) = (s[..2].to_vec(), s[2..].to_vec());
    a.sort();
    b.sort();
    assert_eq!(
        (a, b),
        (vec!["1".to_string(), "3".into()], vec!["0".to_string(), "4".into()])
    );
    assert!(!is_rectified_rig(sun3d()) && !is_rectified_rig(hololens()));
}

#[test]
fn band_options_are_validated() {
    let scene = sun3d();
    for (opts, what) in [
        (
            ViewSelectionOptions {
                min_parallax: 0.2,
                max_parallax: 0.1,
                ..Default::default()
            },
            "parallax band",
        ),
        (
            ViewSelectionOptions {
                min_overlap: 1.5,
                ..Default::default()
            },
            "min_overlap",
        ),
        (
            ViewSelectionOptions {
                min_source_separation: f64::NAN,
                ..Default::default()
            },
            "min_source_separation",
        ),
    ] {
        let e = select_sources(scene, 10, 2, &opts).unwrap_err().to_string();
        assert!(e.contains(what), "{e}");
    }
}

#[test]
fn infer_uses_the_same_selection() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sun3d");
    let o = std::process::Command::new(common::mpsim_bin())
        .args(["infer", "--ref", "000960", "--similarity", "zncc", "--window", "8"])
        .args(["--planes", "16", "--scale", "0.25", "--scene"])
        .arg(common::shared_data().join("sun3d/fragment-1"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    let scene = sun3d();
    let r = scene.view_index("000960").unwrap();
    let want: Vec<String> = select_sources(scene, r, 4, &ViewSelectionOptions::default())
        .unwrap()
        .into_iter()
        .map(|i| scene.views[i].name.clone())
        .collect();
    let got: Vec<String> = meta["sources"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    assert_eq!(got, want);
}
