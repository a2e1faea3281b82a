//! A synthetic scan as an in-memory `Scene`: the rest of mpsim sees calibrated views with
//! GT depth, and the project's own photometric check accepts the GT.

use mpsim::scene_check::gt_warp_agreement;
use mpsim::synth::{SynthConfig, SynthScene};
use std::path::Path;

#[test]
fn in_memory_scene_passes_the_gt_warp_check() {
    let text = "seed = 3
[cameras]
views = 4
arcs = 2
azimuth_span_deg = 30.0
width = 128
height = 96
[exposure]
gain = [1.0, 1.0]
noise_sigma = 0.5
";
    let config = SynthConfig::from_toml(text, Path::new("scene.toml")).unwrap();
    let scene = SynthScene::new(&config, 7)
        .unwrap()
        .to_scene(&config, Path::new("/nowhere"));
    assert_eq!(scene.views.len(), 4);
    assert_eq!(scene.name, "scan7");
    assert_eq!(scene.view_index("2"), Some(1));
    let range = scene.depth_range.unwrap();
    assert!(range.min > 400.0 && range.max < 1100.0, "{range:?}");
    for v in &scene.views {
        v.camera.validate().unwrap();
        let d = v.gt_depth.as_ref().unwrap();
        assert_eq!((d.width, d.height), (128, 96));
        assert_eq!((v.image.width, v.image.height), (128, 96));
    }
    // Neighbouring positions on the first arc.
    let a = gt_warp_agreement(&scene, 0, 1, None).unwrap();
    assert!(a.pixels > 128 * 96 / 2, "{} pixels", a.pixels);
    assert!(a.mae_warped < 3.0, "warped MAE {:.2}", a.mae_warped);
    assert!(
        a.mae_identity > 2.0 * a.mae_warped,
        "identity {:.2} vs warped {:.2}",
        a.mae_identity,
        a.mae_warped
    );
}
