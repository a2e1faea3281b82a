//! The learned cost in the sweep, with the shipped tiny model (runs/tiny, trained by
//! configs/tiny.toml on Art) on held-out Dolls: the tiled, fully convolutional scores must be
//! exactly the network's scores of training-style patches, and winner-take-all over them must
//! recover the ground-truth depth far better than chance.

mod common;

use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use data_prep::sample::{MAX_SOURCES, SampleSpec};
use mpsim::depth_map::DepthMap;
use mpsim::gray_image::GrayImage;
use mpsim::learned::backend::to_vec;
use mpsim::learned::data::{PatchSource, cut_tuple};
use mpsim::learned::inference::{LearnedCost, LearnedCostOptions};
use mpsim::learned::model::Fusion;
use mpsim::readers::load_scene;
use mpsim::scene::{Scene, View};
use mpsim::sweep::cost::{PlaneCost, SweepViews};
use mpsim::sweep::depth_planes::DepthPlanes;
use mpsim::sweep::plane_sweep::{PlaneSweep, SweepOptions};
use std::path::PathBuf;

fn tiny_model() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("runs/tiny/model.bpk")
}

fn dolls() -> Scene {
    load_scene(&common::shared_data().join("middlebury2005/Dolls"), None)
        .unwrap()
        .scaled(0.5)
}

/// A sub-window of a view (a smaller reference keeps the test fast; sources stay whole).
fn crop(v: &View, x0: usize, y0: usize, w: usize, h: usize) -> View {
    let img = GrayImage::from_vec(
        w,
        h,
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| v.image.get(x0 + x, y0 + y))
            .collect(),
    );
    let mut camera = v.camera.clone();
    camera.k[(0, 2)] -= x0 as f64;
    camera.k[(1, 2)] -= y0 as f64;
    camera.width = w;
    camera.height = h;
    let gt = v.gt_depth.as_ref().map(|d| {
        DepthMap::from_vec(
            w,
            h,
            (0..h)
                .flat_map(|y| (0..w).map(move |x| d.get(x0 + x, y0 + y)))
                .collect(),
        )
    });
    View {
        name: v.name.clone(),
        path: v.path.clone(),
        image: img,
        rgb: image::imageops::crop_imm(&v.rgb, x0 as u32, y0 as u32, w as u32, h as u32).to_image(),
        camera,
        gt_depth: gt,
        depth_range: v.depth_range,
    }
}

#[test]
fn tiled_scores_equal_the_network_on_training_patches() {
    let scene = dolls();
    let r = scene.view_index("1").unwrap();
    let sources = [0usize, 2, 3, 4];
    let cost = LearnedCost::load(&tiny_model(), LearnedCostOptions::default()).unwrap();
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let views = SweepViews {
        reference: &scene.views[r],
        sources: sources.iter().map(|&s| &scene.views[s]).collect(),
    };
    let (w, h) = (scene.views[r].image.width, scene.views[r].image.height);
    let first = 60usize;
    let mut out = vec![0f32; 2 * w * h];
    cost.cost_planes(&views, &planes, first..first + 2, &mut out).unwrap();

    let device = Device::flex();
    let (model, _) = mpsim::learned::checkpoint::load_model(&tiny_model(), &device).unwrap();
    let source = PatchSource::new(scene.clone());
    let mut src = [0u16; MAX_SOURCES];
    for (k, &s) in sources.iter().enumerate() {
        src[k] = s as u16;
    }
    let mut checked = 0;
    // Anchor pixels (multiples of 4) across the image, including windows that leave it.
    for &(x, y) in &[
        (0usize, 0usize),
        (8, 200),
        (320, 260),
        (400, 100),
        (w - 3, h - 3),
        (600, 500),
    ] {
        let (ax, ay) = (x / 4 * 4, y / 4 * 4);
        for k in 0..2 {
            let p = first + k;
            let spec = SampleSpec {
                scene: 0,
                reference: r as u16,
                source_count: 4,
                sources: src,
                x: ax as f32,
                y: ay as f32,
                depth: planes.depth(p) as f32,
                label: 0,
            };
            let mut patches = vec![0f32; 5 * 32 * 32];
            cut_tuple(&source, &spec, 32, &mut patches);
            let logits = model.forward(Tensor::from_data(TensorData::new(patches, [1, 5, 32, 32]), &device));
            let want = -to_vec(log_softmax(logits.reshape([1, 2]), 1)).unwrap()[1];
            let got = out[k * w * h + ay * w + ax];
            if got.is_finite() {
                assert!(
                    (got - want).abs() < 1e-3 * want.abs().max(1.0),
                    "({ax},{ay}) plane {p}: tile {got} vs patch {want}"
                );
                checked += 1;
            }
        }
    }
    assert!(checked >= 8, "only {checked} comparisons had a score");
    assert!(out.iter().all(|c| !c.is_nan()));
}

#[test]
fn tiny_model_recovers_depth_on_held_out_dolls() {
    let scene = dolls();
    let r = scene.view_index("1").unwrap();
    let reference = crop(&scene.views[r], 260, 200, 160, 128);
    let sources: Vec<&View> = [0usize, 2, 3, 4].iter().map(|&s| &scene.views[s]).collect();
    let views = SweepViews {
        reference: &reference,
        sources,
    };
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 128).unwrap();
    let cost = LearnedCost::load(
        &tiny_model(),
        LearnedCostOptions {
            planes_per_call: 16,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(cost.name(), "learned-mean");
    // The sweep's own winner-take-all, without sub-plane refinement.
    let sweep = PlaneSweep::new(SweepOptions {
        box_filter: 0,
        subpixel: false,
        ..Default::default()
    });
    let depth = sweep.run(&views, &planes, &cost).unwrap().depth;
    let gt = reference.gt_depth.as_ref().unwrap();
    let (mut good, mut valid) = (0usize, 0usize);
    for (d, g) in depth.data.iter().zip(&gt.data) {
        if DepthMap::is_valid(*g) {
            valid += 1;
            if DepthMap::is_valid(*d) && (planes.index_of(*d as f64) - planes.index_of(*g as f64)).abs() <= 2.0 {
                good += 1;
            }
        }
    }
    let frac = good as f64 / valid as f64;
    eprintln!(
        "within ±2 of 128 planes: {:.1} % of {valid} GT pixels (chance ≈ 3.9 %)",
        100.0 * frac
    );
    assert!(valid > 10_000);
    assert!(frac > 0.4, "only {:.1} % within ±2 planes", 100.0 * frac);

    // The mean model scores 3 views (and the 2-view pair) without retraining.
    let three = SweepViews {
        reference: &reference,
        sources: views.sources[..2].to_vec(),
    };
    let d3 = sweep.run(&three, &planes, &cost).unwrap().depth;
    assert_eq!((d3.width, d3.height), (160, 128));
    let mut pair = vec![0f32; 160 * 128];
    cost.pair_cost_planes(&reference, views.sources[0], &planes, 50..51, &mut pair)
        .unwrap();
    assert!(pair.iter().filter(|c| c.is_finite()).count() > 160 * 100);
}

/// The dense (pool = false) network scores every pixel: its tiled scores at arbitrary pixels
/// must equal the network on the 11×11 training tuple cut at that pixel.
#[test]
fn dense_model_scores_every_pixel_like_its_training_patches() {
    dense_scores_equal_training_patches(0, Fusion::Mean);
}

/// Mean-and-variance fusion, summed in one pass by the host engine.
#[test]
fn mean_var_dense_model_scores_like_its_training_patches() {
    dense_scores_equal_training_patches(11, Fusion::MeanVar);
}

/// The same with local contrast normalisation: inference must normalise as training does.
#[test]
fn locally_normalised_dense_model_scores_like_its_training_patches() {
    dense_scores_equal_training_patches(11, Fusion::Mean);
}

fn dense_scores_equal_training_patches(normalization_window: usize, fusion: Fusion) {
    use mpsim::learned::model::{BranchConfig, MultiPatchNetConfig};
    let scene = dolls();
    let r = scene.view_index("1").unwrap();
    let sources = [0usize, 2, 3, 4];
    let device = Device::flex();
    device.seed(21);
    let cfg = MultiPatchNetConfig::new()
        .with_branch(
            BranchConfig::new()
                .with_channels1(8)
                .with_channels2(16)
                .with_pool(false),
        )
        .with_head_channels(32)
        .with_head_kernel(3)
        .with_normalization_window(normalization_window)
        .with_fusion(fusion);
    assert_eq!((cfg.patch_size(), cfg.stride()), (11, 1));
    let model = cfg.init(&device);
    let cost = LearnedCost::new(
        model.clone(),
        cfg.clone(),
        LearnedCostOptions::default(),
        device.clone(),
    )
    .unwrap();
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let views = SweepViews {
        reference: &scene.views[r],
        sources: sources.iter().map(|&s| &scene.views[s]).collect(),
    };
    let (w, h) = (scene.views[r].image.width, scene.views[r].image.height);
    let first = 90usize;
    let mut out = vec![0f32; w * h];
    cost.cost_planes(&views, &planes, first..first + 1, &mut out).unwrap();
    let source = PatchSource::with_normalization(scene.clone(), cfg.input_norm());
    let mut src = [0u16; MAX_SOURCES];
    for (k, &s) in sources.iter().enumerate() {
        src[k] = s as u16;
    }
    // How many of `pixels` have a score in `map`, each checked against the per-patch network
    // on the same tuple of `views` (the reference and the first `views − 1` sources).
    let agree = |map: &[f32], pixels: &[(usize, usize)], views: usize, what: &str| {
        let mut checked = 0;
        for &(x, y) in pixels {
            let spec = SampleSpec {
                scene: 0,
                reference: r as u16,
                source_count: (views - 1) as u8,
                sources: src,
                x: x as f32,
                y: y as f32,
                depth: planes.depth(first) as f32,
                label: 0,
            };
            let mut patches = vec![0f32; views * 11 * 11];
            cut_tuple(&source, &spec, 11, &mut patches);
            let input = TensorData::new(patches, [1, views, 11, 11]);
            let logits = model.forward(Tensor::from_data(input, &device));
            let want = -to_vec(log_softmax(logits.reshape([1, 2]), 1)).unwrap()[1];
            let got = map[y * w + x];
            if got.is_finite() {
                assert!(
                    (got - want).abs() < 1e-4 * want.abs().max(1.0),
                    "{what} ({x},{y}): {got} vs patch {want}"
                );
                checked += 1;
            }
        }
        checked
    };
    // Odd pixels too (no anchor grid), tile seams (118 scores per 128² tile) and image borders.
    let pixels = [(0, 0), (117, 118), (118, 117), (333, 251), (w - 1, h - 1), (601, 499)];
    let checked = agree(&out, &pixels, 5, "tile");
    assert!(checked >= 4, "only {checked} comparisons had a score");

    // The pairwise path (learned-stereo): reference and one source as a 2-view tuple.
    let mut pair = vec![0f32; w * h];
    cost.pair_cost_planes(
        &scene.views[r],
        &scene.views[sources[0]],
        &planes,
        first..first + 1,
        &mut pair,
    )
    .unwrap();
    let checked = agree(&pair, &[(117, 118), (333, 251), (601, 499)], 2, "pair");
    assert!(checked >= 2, "only {checked} pair comparisons had a score");
}
