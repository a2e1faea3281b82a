mod common;

use mpsim::readers::load_scene;
use mpsim::view_selection::{ViewSelectionOptions, select_sources, source_geometry, sources_by_name};

#[test]
fn middlebury_view_1_selects_its_nearest_neighbours() {
    let scene = load_scene(&common::shared_data().join("middlebury2005/Art"), None).unwrap();
    let r = scene.view_index("1").unwrap();
    let sel = select_sources(&scene, r, 4, &ViewSelectionOptions::default()).unwrap();
    let names: Vec<&str> = sel.iter().map(|&i| scene.views[i].name.as_str()).collect();
    // 0 and 2 are both 40 mm away (either first), then 3 (80 mm) and 4 (120 mm).
    let mut first_two = names[..2].to_vec();
    first_two.sort();
    assert_eq!(first_two, ["0", "2"]);
    assert_eq!(&names[2..], ["3", "4"]);
}

#[test]
fn near_duplicate_hololens_frames_are_skipped() {
    let scene = load_scene(&common::shared_data().join("hololens/000"), None).unwrap();
    let opts = ViewSelectionOptions::default();
    for name in ["00050", "00123"] {
        let r = scene.view_index(name).unwrap();
        let geo = source_geometry(&scene, r);
        let parallax = |i: usize| geo.iter().find(|g| g.index == i).unwrap().parallax.unwrap();
        let c = scene.views[r].camera.center();
        let dist = |i: usize| (scene.views[i].camera.center() - c).norm();
        let sel = select_sources(&scene, r, 4, &opts).unwrap();
        let in_band = |i: usize| (opts.min_parallax..=opts.max_parallax).contains(&parallax(i));
        // The immediate neighbours (a few cm away) move a point at the reference's depth by
        // less than 3 % of the width...
        for n in [r - 1, r + 1] {
            assert!(parallax(n) < opts.min_parallax, "{name}: {n}");
        }
        // ...so the sources in the band come first (at least three here; a fill-up is the
        // candidate nearest the band)...
        let k = sel.iter().take_while(|&&i| in_band(i)).count();
        assert!(k >= 3 && sel[k..].iter().all(|&i| !in_band(i)), "{name}: {sel:?}");
        assert!(sel[..k].iter().all(|&i| i.abs_diff(r) >= 2), "{name}: {sel:?}");
        // ...nearest-first among themselves.
        let d: Vec<f64> = sel[..k].iter().map(|&i| dist(i)).collect();
        assert!(d.windows(2).all(|w| w[0] <= w[1]), "{d:?}");
    }
}

#[test]
fn a_view_taken_twice_from_the_same_place_is_not_a_source() {
    // templeSR0001 and templeSR0011 share their camera centre (the gantry's two configurations).
    let scene = load_scene(&common::shared_data().join("middlebury_mview/templeSparseRing"), None).unwrap();
    let (a, b) = (
        scene.view_index("templeSR0001").unwrap(),
        scene.view_index("templeSR0011").unwrap(),
    );
    assert!((scene.views[a].camera.center() - scene.views[b].camera.center()).norm() < 1e-6);
    let sel = select_sources(&scene, a, 4, &ViewSelectionOptions::default()).unwrap();
    assert!(!sel.contains(&b), "{sel:?}");
}

#[test]
fn too_few_views_and_bad_options_are_errors() {
    let scene = load_scene(&common::shared_data().join("middlebury2005/Art"), None).unwrap();
    let e = select_sources(&scene, 1, 7, &ViewSelectionOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("reference '1' has only 6 usable source views, 7 requested"),
        "{e}"
    );
    // Views turned away are rejected: sources rotated by 17° against a 10° limit.
    let mut turned = scene.clone();
    for v in turned.views.iter_mut().filter(|v| v.name != "1" && v.name != "2") {
        v.camera.r = nalgebra::Rotation3::from_euler_angles(0.0, 0.3, 0.0).into_inner() * v.camera.r;
    }
    let strict = ViewSelectionOptions {
        max_axis_angle_deg: 10.0,
        ..Default::default()
    };
    let e = select_sources(&turned, 1, 2, &strict).unwrap_err().to_string();
    assert!(e.contains("only 1 usable"), "{e}");
    let bad = ViewSelectionOptions {
        min_baseline_ratio: f64::NAN,
        ..Default::default()
    };
    assert!(
        select_sources(&scene, 1, 2, &bad)
            .unwrap_err()
            .to_string()
            .contains("min_baseline_ratio")
    );
    let mut single = scene.clone();
    single.views.truncate(1);
    assert!(
        select_sources(&single, 0, 1, &ViewSelectionOptions::default())
            .unwrap_err()
            .to_string()
            .contains("single view")
    );
    let e = sources_by_name(&scene, 1, &["1".into()]).unwrap_err().to_string();
    assert!(e.contains("is the reference"), "{e}");
    let e = sources_by_name(&scene, 1, &["9".into()]).unwrap_err().to_string();
    assert!(e.contains("no view named '9'") && e.contains("0, 1, 2"), "{e}");
}
