//! `[data] max_source_warp_error`: on a posed video whose poses drift, the parallax-band view
//! selection picks sources that GT geometry no longer maps onto the reference; prep skips them.

mod common;

use data_prep::index::IndexReader;
use mpsim::learned::config::TrainingConfig;
use mpsim::prep::{gt_consistent_sources, prepare, scale_consistent_sources};
use mpsim::readers::load_scene;
use mpsim::scene_check::{depth_scales, gt_depth_scale_errors, gt_warp_agreement};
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

/// `fit_depth_scale`: SUN3D's photo-consistent depth lies 10–25 % beyond its sensor depth on the
/// training frames (its poses and depth disagree, `mpsim check-gt`). The unscaled GT passes the
/// 12-grey-level check with four sources, misaligned; the fit finds one factor at which four
/// sources agree better.
#[test]
fn a_drifting_video_reference_is_kept_at_the_depth_scale_its_sources_agree_on() {
    let scene = load_scene(&common::shared_data().join("sun3d/fragment-1"), None)
        .unwrap()
        .scaled(0.5);
    let r = scene.view_index("000945").unwrap();
    let fit = scale_consistent_sources(&scene, r, 4, 12.0).unwrap();
    assert_eq!(fit.sources.len(), 4);
    assert!(fit.depth_scale > 1.1, "{fit:?}");
    let k = depth_scales().position(|f| f == fit.depth_scale).unwrap();
    for &s in &fit.sources {
        let (at_gt, errors) = gt_depth_scale_errors(&scene, r, s).unwrap();
        assert!(errors[k].1 <= 12.0, "{}: {:?}", scene.views[s].name, errors[k]);
        assert!(errors[k].1 < at_gt.mae_warped_gain_compensated);
    }
    let e = scale_consistent_sources(&scene, r, 4, 0.5).unwrap_err().to_string();
    assert!(e.contains("000945") && e.contains("GT depth scale"), "{e}");
}

/// On calibrated GT the fit keeps the depth as it is.
#[test]
fn calibrated_gt_fits_at_scale_one() {
    let scene = load_scene(
        &common::shared_data().join("middlebury2006/Baby1"),
        Some("middlebury2006"),
    )
    .unwrap();
    let r = scene.view_index("1").unwrap();
    let fit = scale_consistent_sources(&scene, r, 4, 12.0).unwrap();
    assert_eq!(fit.depth_scale, 1.0, "{fit:?}");
    assert_eq!(fit.sources, gt_consistent_sources(&scene, r, 4, 12.0).unwrap());
}

/// Through `mpsim prep`: the summary reports the factor, and the samples are cut at the
/// rescaled depth (a positive lies within prep's 2 % depth check of factor × GT).
#[test]
fn prep_cuts_the_samples_at_the_fitted_depth() {
    let sun3d = common::shared_data().join("sun3d/fragment-1");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fit.toml");
    let entry =
        |r: &str| format!("{{ path = {sun3d:?}, scale = 0.25, fit_depth_scale = true, references = [\"{r}\"] }}");
    std::fs::write(
        &path,
        format!(
            "name = \"fit-test\"\n[data]\nscenes = [{}]\nvalidation = [{}]\nsamples_per_reference = 100\n\
             max_hull_points = 20000\nmax_source_warp_error = 12.0\n",
            entry("000945"),
            entry("000940")
        ),
    )
    .unwrap();
    let config = TrainingConfig::load(&path).unwrap();
    let out = dir.path().join("out");
    let summary = prepare(&config, &path, &out).unwrap();
    let reference = &summary.splits[0].scenes[0].references[0];
    assert_eq!(reference.name, "000945");
    assert!(reference.depth_scale > 1.1 && reference.pairs > 0, "{reference:?}");

    let scene = load_scene(&sun3d, None).unwrap().scaled(0.25);
    let gt = scene.views[scene.view_index("000945").unwrap()]
        .gt_depth
        .as_ref()
        .unwrap();
    let index = IndexReader::open(&out.join("train.idx")).unwrap();
    let samples = index.read_range(0, index.len() as usize).unwrap();
    let positives: Vec<_> = samples.iter().filter(|s| s.label == 1).collect();
    assert!(!positives.is_empty());
    for s in positives {
        let z = gt.get(s.x.round() as usize, s.y.round() as usize) as f64;
        let ratio = s.depth as f64 / z / reference.depth_scale;
        assert!((ratio - 1.0).abs() < 0.03, "{s:?}: depth {} against GT {z}", s.depth);
    }
}
