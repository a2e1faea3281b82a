//! `--align-sources` on real data: a Middlebury 2006 rig, whose cameras agree exactly, with one
//! source's baseline stretched on purpose. The estimate must find the stretch and undo it, and
//! leave the unstretched sources where they are.
mod common;

use mpsim::readers::load_scene;
use mpsim::source_scale::{SourceScaleOptions, apply_source_scales, estimate_source_scales};
use mpsim::sweep::depth_planes::DepthPlanes;

#[test]
fn a_stretched_baseline_is_found_and_undone() {
    let mut scene = load_scene(
        &common::shared_data().join("middlebury2006/Rocks1"),
        Some("middlebury2006"),
    )
    .unwrap();
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let index = |s: &mpsim::scene::Scene, n: &str| s.view_index(n).unwrap();
    let (r, stretched) = (index(&scene, "1"), index(&scene, "3"));
    let c_ref = scene.views[r].camera.center();
    let original = scene.views[stretched].camera.center();
    // View 3's centre 12 % further from view 1's: its pair alone sees the scene 12 % deeper.
    let moved = c_ref + (original - c_ref) * 1.12;
    let cam = &mut scene.views[stretched].camera;
    cam.t = -(cam.r * moved.coords);

    let sources: Vec<usize> = ["0", "2", "3", "4"].iter().map(|n| index(&scene, n)).collect();
    let scales = estimate_source_scales(&scene, r, &sources, &planes, &SourceScaleOptions::default()).unwrap();
    eprintln!("factors {:?}, pixels {:?}", scales.factors, scales.pixels);
    assert_eq!(
        scales.applied,
        vec![false, false, true, false],
        "only view 3 moves: {scales:?}"
    );
    assert!((scales.factors[2] / 1.12 - 1.0).abs() < 0.02, "view 3: {scales:?}");
    for k in [0, 1, 3] {
        assert!((scales.factors[k] - 1.0).abs() < 0.02, "source {k}: {scales:?}");
    }

    let reference = scene.views[r].camera.clone();
    let before: Vec<_> = sources.iter().map(|&i| scene.views[i].camera.center()).collect();
    let mut views: Vec<&mut mpsim::scene::View> = scene
        .views
        .iter_mut()
        .enumerate()
        .filter(|(i, _)| sources.contains(i))
        .map(|(_, v)| v)
        .collect();
    // The filter keeps the scene's order, which is the sources' order here (0, 2, 3, 4).
    apply_source_scales(&reference, &mut views, &scales);
    let baseline = (original - c_ref).norm();
    let restored = scene.views[stretched].camera.center();
    assert!(
        (restored - original).norm() < 0.02 * baseline,
        "view 3 back within 2 % of its baseline: {restored} vs {original}"
    );
    for (k, &i) in sources.iter().enumerate() {
        let moved_by = (scene.views[i].camera.center() - before[k]).norm();
        let b = (before[k] - c_ref).norm();
        assert!(k == 2 || moved_by < 0.02 * b, "source {k} moved {moved_by} of {b}");
    }
}

#[test]
fn one_source_has_nothing_to_agree_with() {
    let scene = load_scene(
        &common::shared_data().join("middlebury2006/Rocks1"),
        Some("middlebury2006"),
    )
    .unwrap();
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 64).unwrap();
    let (r, s) = (scene.view_index("1").unwrap(), scene.view_index("2").unwrap());
    let scales = estimate_source_scales(&scene, r, &[s], &planes, &SourceScaleOptions::default()).unwrap();
    assert_eq!(scales.factors, vec![1.0]);
    assert_eq!(scales.applied, vec![false]);
}

#[test]
fn infer_records_the_factors_in_sweep_json() {
    let out = tempfile::tempdir().unwrap();
    let run = out.path().join("run");
    let status = std::process::Command::new(common::mpsim_bin())
        .args(["infer", "--scene"])
        .arg(common::shared_data().join("sun3d/fragment-1"))
        .args([
            "--ref",
            "000960",
            "--scale",
            "0.25",
            "--planes",
            "64",
            "--window",
            "5",
            "--align-sources",
        ])
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&status.stderr);
    assert!(status.status.success(), "{stderr}");
    assert!(stderr.contains("align sources: depth scale of each source"), "{stderr}");
    let record: serde_json::Value = serde_json::from_slice(&std::fs::read(run.join("sweep.json")).unwrap()).unwrap();
    let scales = record["source_scales"].as_array().expect("source_scales in sweep.json");
    assert_eq!(scales.len(), record["sources"].as_array().unwrap().len());
    assert!(
        scales.iter().all(|s| s.as_f64().is_some_and(|f| f > 0.5 && f < 2.0)),
        "{scales:?}"
    );
    // 000960's sources include 000935, 25 frames back, whose pose `check-gt` finds ≥ 25 % off.
    assert!(scales.iter().any(|s| s.as_f64() != Some(1.0)), "{scales:?}");
}
