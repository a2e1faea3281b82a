//! The GPU path, compiled only with `--features wgpu`: the learned cost run by burn-wgpu must
//! score like Flex, for the tiny model and for the shipped one (local normalisation, mean–variance
//! fusion). Without a GPU this runs on Mesa's llvmpipe software Vulkan (`.ci/run` installs it), so
//! the wgpu build and its shaders are exercised on every CI run.
#![cfg(feature = "wgpu")]

mod common;

use mpsim::learned::backend::BackendKind;
use mpsim::learned::inference::{Engine, LearnedCost, LearnedCostOptions};
use mpsim::readers::load_scene;
use mpsim::scene::Scene;
use mpsim::sweep::cost::{PlaneCost, SweepViews};
use mpsim::sweep::depth_planes::DepthPlanes;
use std::path::{Path, PathBuf};

fn model(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// Dolls (Middlebury 2005) at a quarter of its stored size: small enough for llvmpipe.
fn dolls() -> Scene {
    load_scene(&common::shared_data().join("middlebury2005/Dolls"), None)
        .expect("Dolls loads")
        .scaled(0.25)
}

/// Scores of planes `first..first + count` for reference view "1" against views 0, 2, 3, 4.
/// `model`: a model file, or None for the shipped model.
fn scores(
    scene: &Scene,
    model: Option<&Path>,
    backend: BackendKind,
    engine: Engine,
    first: usize,
    count: usize,
) -> Vec<f32> {
    let opts = LearnedCostOptions {
        backend,
        engine,
        ..LearnedCostOptions::default()
    };
    let cost = match model {
        Some(path) => LearnedCost::load(path, opts),
        None => LearnedCost::load_shipped(opts),
    }
    .expect("model loads");
    let r = scene.view_index("1").expect("view 1");
    let views = SweepViews {
        reference: &scene.views[r],
        sources: [0usize, 2, 3, 4].iter().map(|&s| &scene.views[s]).collect(),
    };
    let planes = DepthPlanes::new(scene.depth_range.expect("Dolls has a depth range"), 256).expect("planes");
    let (w, h) = (scene.views[r].image.width, scene.views[r].image.height);
    let mut out = vec![0f32; count * w * h];
    cost.cost_planes(&views, &planes, first..first + count, &mut out)
        .expect("the sweep call succeeds");
    out
}

fn assert_same(flex: &[f32], gpu: &[f32], what: &str) {
    assert_eq!(flex.len(), gpu.len());
    let mut compared = 0;
    let mut worst = 0f32;
    for (i, (&a, &b)) in flex.iter().zip(gpu).enumerate() {
        assert_eq!(a.is_finite(), b.is_finite(), "{what}: score {i}: flex {a}, wgpu {b}");
        if a.is_finite() {
            let err = (a - b).abs() / a.abs().max(1.0);
            worst = worst.max(err);
            assert!(err <= 1e-4, "{what}: score {i}: flex {a}, wgpu {b}");
            compared += 1;
        }
    }
    assert!(
        compared > flex.len() / 2,
        "{what}: only {compared} of {} scores are finite",
        flex.len()
    );
    eprintln!("{what}: {compared} scores, largest relative difference {worst:.2e}");
}

#[test]
fn wgpu_scores_equal_flex_for_the_tiny_model() {
    let scene = dolls();
    let m = model("runs/tiny/model.bpk");
    let flex = scores(&scene, Some(&m), BackendKind::Flex, Engine::Burn, 100, 2);
    let gpu = scores(&scene, Some(&m), BackendKind::Wgpu, Engine::Burn, 100, 2);
    assert_same(&flex, &gpu, "tiny model, burn forward");
}

#[test]
fn wgpu_scores_equal_the_host_engine_for_the_shipped_model() {
    let scene = dolls();
    // The CPU default (host engine) against burn's forward on the GPU: the whole chain of the
    // shipped recipe (LCN input, dense branch, mean–variance fusion, head).
    let host = scores(&scene, None, BackendKind::Flex, Engine::Host, 120, 2);
    let gpu = scores(&scene, None, BackendKind::Wgpu, Engine::Burn, 120, 2);
    assert_same(&host, &gpu, "shipped model, host engine vs wgpu");
}
