//! `fit_source_scales`: each training source's baseline fitted to the reference's GT depth on
//! its own (SUN3D's sources disagree with each other as well as with its depth sensor), recorded
//! in the index and used by the trainer's patch cutting.

mod common;

use data_prep::index::IndexReader;
use mpsim::learned::config::TrainingConfig;
use mpsim::learned::data::{PatchSource, cut_batch};
use mpsim::prep::{IndexMetadata, SourceScale, fitted_sources, prepare};
use mpsim::readers::load_scene;
use mpsim::scene::Scene;
use mpsim::scene_check::{gt_warp_agreement, warp_agreement};

fn sun3d(scale: f64) -> Scene {
    load_scene(&common::shared_data().join("sun3d/fragment-1"), None)
        .unwrap()
        .scaled(scale)
}

/// The gain-compensated GT warp error of `src` seen through `camera`.
fn warp_error(scene: &Scene, r: usize, src: usize, camera: &mpsim::camera::Camera) -> f64 {
    let view = &scene.views[r];
    warp_agreement(view, &scene.views[src].image, camera, view.gt_depth.as_ref().unwrap())
        .unwrap()
        .mae_warped_gain_compensated
}

/// On SUN3D 000945 the four sources want different factors, and each one's moved camera warps
/// it onto the reference through the unscaled GT better than its own pose does.
#[test]
fn each_source_of_a_drifting_reference_gets_its_own_baseline_factor() {
    let scene = sun3d(0.5);
    let r = scene.view_index("000945").unwrap();
    let fit = fitted_sources(&scene, r, 4, 12.0).unwrap();
    assert_eq!((fit.sources.len(), fit.scales.len()), (4, 4));
    for (&s, &scale) in fit.sources.iter().zip(&fit.scales) {
        assert!(
            s != r && (0.8..1.25).contains(&scale),
            "{}: ×{scale}",
            scene.views[s].name
        );
        let moved = SourceScale {
            reference: r as u16,
            source: s as u16,
            scale,
        }
        .camera(&scene);
        let before = gt_warp_agreement(&scene, r, s, None)
            .unwrap()
            .mae_warped_gain_compensated;
        let after = warp_error(&scene, r, s, &moved);
        assert!(
            after <= 12.0 && after <= before,
            "{}: ×{scale:.3}: {before:.2} → {after:.2}",
            scene.views[s].name
        );
    }
    let (lo, hi) = fit
        .scales
        .iter()
        .fold((f64::MAX, 0f64), |(a, b), &f| (a.min(f), b.max(f)));
    assert!(hi / lo > 1.05, "one factor per reference would do: {:?}", fit.scales);
    // Too strict a bound is an error naming the reference and the option.
    let e = fitted_sources(&scene, r, 4, 0.5).unwrap_err().to_string();
    assert!(e.contains("000945") && e.contains("own scale"), "{e}");
}

/// On calibrated GT every source keeps (within the parabola's refinement) its pose.
#[test]
fn calibrated_sources_keep_their_baselines() {
    let scene = load_scene(
        &common::shared_data().join("middlebury2006/Baby1"),
        Some("middlebury2006"),
    )
    .unwrap()
    .scaled(0.5);
    let r = scene.view_index("1").unwrap();
    let fit = fitted_sources(&scene, r, 4, 12.0).unwrap();
    for &f in &fit.scales {
        assert!((f - 1.0).abs() < 0.0125, "{:?}", fit.scales);
    }
}

/// Through `mpsim prep` and the trainer's cutting: the index metadata names each moved source,
/// and positives cut through the moved cameras match better than through the poses as read.
#[test]
fn prep_records_the_factors_and_training_cuts_through_them() {
    let path_sun3d = common::shared_data().join("sun3d/fragment-1");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("srcfit.toml");
    let entry = |r: &str| {
        format!("{{ path = {path_sun3d:?}, scale = 0.25, fit_source_scales = true, references = [\"{r}\"] }}")
    };
    std::fs::write(
        &path,
        format!(
            "name = \"srcfit-test\"\n[data]\nscenes = [{}]\nvalidation = []\nsamples_per_reference = 200\n\
             max_hull_points = 20000\nmax_source_warp_error = 12.0\n",
            entry("000945")
        ),
    )
    .unwrap();
    let config = TrainingConfig::load(&path).unwrap();
    let out = dir.path().join("out");
    let summary = prepare(&config, &path, &out).unwrap();
    let reference = &summary.splits[0].scenes[0].references[0];
    assert_eq!(reference.source_scales.len(), 4, "{reference:?}");
    assert_eq!(reference.depth_scale, 1.0);
    assert!(reference.pairs > 0);

    let index = IndexReader::open(&out.join("train.idx")).unwrap();
    let meta = IndexMetadata::from_index(&out.join("train.idx"), &index).unwrap();
    let scales = &meta.scenes[0].source_scales;
    let scene = sun3d(0.25);
    let r = scene.view_index("000945").unwrap() as u16;
    let moved: Vec<_> = reference.source_scales.iter().filter(|&&f| f != 1.0).collect();
    assert_eq!(scales.len(), moved.len(), "{scales:?}");
    assert!(scales.iter().all(|s| s.reference == r));

    // Mean |reference − source| over the positives' patches, cut both ways.
    let positives: Vec<_> = index
        .read_range(0, index.len() as usize)
        .unwrap()
        .into_iter()
        .filter(|s| s.label == 1)
        .collect();
    let mismatch = |source: PatchSource| {
        let window = 11;
        let batch = cut_batch(std::slice::from_ref(&source), &positives, window);
        let ww = window * window;
        let per = batch.views * ww;
        let mut sum = 0.0f64;
        for tuple in batch.patches.chunks(per) {
            for k in 1..batch.views {
                sum += (0..ww)
                    .map(|i| (tuple[i] - tuple[k * ww + i]).abs() as f64)
                    .sum::<f64>();
            }
        }
        sum / (positives.len() * (batch.views - 1) * ww) as f64
    };
    let as_read = mismatch(PatchSource::new(scene.clone()));
    let fitted = mismatch(PatchSource::new(scene).with_source_scales(scales));
    assert!(fitted < as_read, "fitted {fitted:.4} against as read {as_read:.4}");
}

#[test]
fn one_factor_per_reference_and_one_per_source_exclude_each_other() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("both.toml");
    std::fs::write(
        &path,
        "name = \"both\"\n[data]\nscenes = [{ path = \"x\", fit_depth_scale = true, fit_source_scales = true }]\n",
    )
    .unwrap();
    let e = TrainingConfig::load(&path).unwrap_err().to_string();
    assert!(e.contains("fit_depth_scale") && e.contains("fit_source_scales"), "{e}");
}
