//! `[data] max_source_warp_error`: on a posed video whose poses drift, the parallax-band view
//! selection picks sources that GT geometry no longer maps onto the reference; prep skips them.

mod common;

use mpsim::prep::gt_consistent_sources;
use mpsim::readers::load_scene;
use mpsim::scene_check::gt_warp_agreement;
use mpsim::view_selection::{ViewSelectionOptions, select_sources};

#[test]
fn video_sources_that_disagree_with_the_gt_depth_are_skipped() {
    let scene = load_scene(&common::shared_data().join("sun3d/fragment-1"), None).unwrap();
    let r = scene.view_index("000935").unwrap();
    let warp = |s: usize| {
        gt_warp_agreement(&scene, r, s, None)
            .unwrap()
            .mae_warped_gain_compensated
    };
    // The plain selection takes frames 17–36 apart, where the GT warp errs by 17–32 grey levels
    // (as much as pairing unrelated patches: the training tuples were at chance).
    let plain = select_sources(&scene, r, 4, &ViewSelectionOptions::default()).unwrap();
    assert!(plain.iter().any(|&s| warp(s) > 12.0), "{plain:?}");
    let checked = gt_consistent_sources(&scene, r, 4, 12.0).unwrap();
    assert_eq!(checked.len(), 4);
    for &s in &checked {
        assert!(warp(s) <= 12.0, "{}: {}", scene.views[s].name, warp(s));
        assert_ne!(s, r);
    }
    // Too strict a bound is an error naming the reference and the rejected views.
    let e = gt_consistent_sources(&scene, r, 4, 0.5).unwrap_err().to_string();
    assert!(e.contains("000935") && e.contains("max_source_warp_error"), "{e}");
}
