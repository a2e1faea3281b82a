//! `--similarity descriptor` (src/sweep/descriptor.rs) with the shipped `runs/descriptor` model
//! on real data, Middlebury 2005 Art (held out of its training) at quarter size: the dense
//! descriptors against the network run patch by patch, the pair cost, the depth job's wiring,
//! and a winner-take-all depth map of a held-out crop far better than chance.
mod common;

use burn::prelude::*;
use mpsim::depth_job::{DepthJobSpec, Similarity, build_cost};
use mpsim::eval::gt_check::gt_summary;
use mpsim::learned::data::{NormalizedImage, warp_window};
use mpsim::learned::descriptor::load_descriptor;
use mpsim::readers::load_scene;
use mpsim::scene::{Scene, View};
use mpsim::sweep::consensus::{Consensus, PairwiseConsensus};
use mpsim::sweep::cost::{PlaneCost, SweepViews};
use mpsim::sweep::depth_planes::DepthPlanes;
use mpsim::sweep::descriptor::DescriptorCost;
use mpsim::sweep::homography::{PlaneHomography, apply};
use mpsim::sweep::pairwise::PairwiseCost;
use mpsim::sweep::plane_sweep::{PlaneSweep, SweepOptions};
use mpsim::sweep::warp::WarpedSource;
use mpsim::sweep::zncc::Zncc;
use std::path::PathBuf;

fn model() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("runs/descriptor")
}

fn art_quarter() -> Scene {
    load_scene(&common::shared_data().join("middlebury2005/Art"), None)
        .unwrap()
        .scaled(0.25)
}

fn view<'a>(scene: &'a Scene, name: &str) -> &'a View {
    &scene.views[scene.view_index(name).unwrap()]
}

/// Pixels to check: all four borders and a scatter inside.
fn probe_pixels(w: usize, h: usize) -> Vec<(usize, usize)> {
    let mut px = Vec::new();
    for &y in &[0, 1, 7, 8, h / 2, h - 9, h - 8, h - 1] {
        for x in (0..w).step_by(13).chain([w - 1]) {
            px.push((x, y));
        }
    }
    for y in (0..h).step_by(17) {
        for &x in &[0, 1, 7, 8, w / 3, w / 2, w - 9, w - 8, w - 1] {
            px.push((x, y));
        }
    }
    px
}

#[test]
fn dense_descriptors_equal_the_network_run_per_patch() {
    let device = Device::flex();
    let (net, cfg) = load_descriptor(&model(), &device).unwrap();
    let cost = DescriptorCost::new(&net, &cfg).unwrap();
    let scene = art_quarter();
    let (r, s) = (view(&scene, "1"), view(&scene, "3"));
    let (w, h) = (r.image.width, r.image.height);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let hom = PlaneHomography::new(&r.camera, &s.camera).at_depth(planes.depth(200));
    let norm = cfg.input_norm();
    let cases = [
        ("reference", NormalizedImage::for_net(&r.image, norm), None),
        (
            "view 3 through plane 200",
            NormalizedImage::for_net(&s.image, norm),
            Some(hom),
        ),
    ];
    let (p, dim) = (cfg.patch, cfg.dimension);
    for (name, image, hm) in &cases {
        let t = std::time::Instant::now();
        let dense = cost.dense().descriptors(image, hm.as_ref(), w, h);
        let secs = t.elapsed().as_secs_f64();
        let px = probe_pixels(w, h);
        let mut patches = vec![0f32; px.len() * p * p];
        for (&(x, y), patch) in px.iter().zip(patches.chunks_exact_mut(p * p)) {
            let half = (p / 2) as f64;
            warp_window(image, hm.as_ref(), x as f64 - half, y as f64 - half, p, p, patch);
        }
        let x = Tensor::<4>::from_data(TensorData::new(patches, [px.len(), 1, p, p]), &device);
        let want = mpsim::learned::backend::to_vec(net.forward(x)).unwrap();
        let mut worst = 0f32;
        for (i, &(x, y)) in px.iter().enumerate() {
            let got = &dense[(y * w + x) * dim..(y * w + x + 1) * dim];
            for (a, b) in got.iter().zip(&want[i * dim..(i + 1) * dim]) {
                worst = worst.max((a - b).abs());
            }
        }
        eprintln!(
            "{name}: {} pixels, worst |dense − per patch| {worst:.2e}; dense {w}×{h} in {secs:.2} s",
            px.len()
        );
        assert!(worst <= 1e-4, "{name}: {worst}");
        assert!(px.len() > 300);
    }
}

#[test]
fn pair_cost_is_the_descriptor_distance_and_infinite_off_the_source() {
    let cost = DescriptorCost::load(&model()).unwrap();
    let cfg = cost.config().clone();
    let scene = art_quarter();
    let (r, s) = (view(&scene, "1"), view(&scene, "3"));
    let (w, h) = (r.image.width, r.image.height);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let prepared = cost.prepare(&r.image);
    let source = NormalizedImage::for_net(&s.image, cfg.input_norm());
    let dim = cfg.dimension;
    for plane in [30, 200] {
        let hom = PlaneHomography::new(&r.camera, &s.camera).at_depth(planes.depth(plane));
        let mut out = vec![0f32; w * h];
        cost.pair_cost(&r.image, &prepared, &WarpedSource::new(&s.image, hom, w, h), &mut out);
        let desc = cost.dense().descriptors(&source, Some(&hom), w, h);
        let (mut scored, mut unscored) = (0, 0);
        for y in (0..h).step_by(3) {
            for x in (0..w).step_by(3) {
                let (u, v) = apply(&hom, x as f64, y as f64);
                let inside = u >= 0.0 && v >= 0.0 && u <= (w - 1) as f64 && v <= (h - 1) as f64;
                let got = out[y * w + x];
                if !inside {
                    assert_eq!(got, f32::INFINITY, "plane {plane} ({x},{y})");
                    unscored += 1;
                    continue;
                }
                let i = (y * w + x) * dim;
                let want = prepared.data[i..i + dim]
                    .iter()
                    .zip(&desc[i..i + dim])
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f32>()
                    .sqrt();
                assert!((got - want).abs() < 1e-5, "plane {plane} ({x},{y}): {got} vs {want}");
                assert!((0.0..=2.0 + 1e-5).contains(&got));
                scored += 1;
            }
        }
        eprintln!("plane {plane}: {scored} scored, {unscored} off the source");
        assert!(scored > 5000, "plane {plane}: {scored}");
    }
}

#[test]
fn the_depth_job_builds_it_from_model_and_window() {
    let job = |model: Option<PathBuf>, window: Option<usize>| {
        let spec = DepthJobSpec {
            model,
            window,
            ..DepthJobSpec::new("/s", "1", Similarity::Descriptor)
        };
        build_cost(&spec, 4).map(|c| c.name()).map_err(|e| e.to_string())
    };
    let e = job(None, None).unwrap_err();
    assert!(e.contains("--model"), "{e}");
    assert_eq!(job(Some(model()), None).unwrap(), "descriptor-16-mean");
    assert_eq!(job(Some(model()), Some(16)).unwrap(), "descriptor-16-mean");
    let e = job(Some(model()), Some(32)).unwrap_err();
    assert!(e.contains("--window 16"), "{e}");
    // A multi-patch model is refused, naming the similarity it serves.
    let tiny = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("runs/tiny");
    let e = job(Some(tiny), None).unwrap_err();
    assert!(e.contains("not a learned descriptor"), "{e}");
}

/// The reference cut to `w`×`h` at (x0, y0): image, camera (principal point shifted) and GT.
fn crop(v: &View, x0: usize, y0: usize, w: usize, h: usize) -> View {
    let mut c = v.clone();
    let cut = |data: &[f32], stride: usize| -> Vec<f32> {
        (0..h)
            .flat_map(|y| data[(y0 + y) * stride + x0..(y0 + y) * stride + x0 + w].to_vec())
            .collect()
    };
    c.image = mpsim::gray_image::GrayImage::from_vec(w, h, cut(&v.image.data, v.image.width));
    let gt = v.gt_depth.as_ref().unwrap();
    c.gt_depth = Some(mpsim::depth_map::DepthMap::from_vec(w, h, cut(&gt.data, gt.width)));
    c.camera.k[(0, 2)] -= x0 as f64;
    c.camera.k[(1, 2)] -= y0 as f64;
    (c.camera.width, c.camera.height) = (w, h);
    c
}

#[test]
fn winner_take_all_on_a_held_out_crop_is_far_better_than_chance() {
    let scene = art_quarter();
    let r = crop(view(&scene, "1"), 110, 75, 128, 128);
    let views = SweepViews {
        reference: &r,
        sources: vec![view(&scene, "0"), view(&scene, "2")],
    };
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 64).unwrap();
    let within2 = |cost: &dyn PlaneCost| {
        let t = std::time::Instant::now();
        let res = PlaneSweep::new(SweepOptions::default())
            .quiet()
            .run(&views, &planes, cost)
            .unwrap();
        let s = gt_summary(&res.depth, r.gt_depth.as_ref().unwrap(), &planes);
        eprintln!(
            "{:>18}: within 2 planes {:5.1} % of {} GT pixels, {:.1} s",
            cost.name(),
            100.0 * (1.0 - s.bad2),
            s.pixels,
            t.elapsed().as_secs_f64()
        );
        1.0 - s.bad2
    };
    let descriptor = within2(&PairwiseConsensus::new(
        DescriptorCost::load(&model()).unwrap(),
        Consensus::Mean,
    ));
    let zncc = within2(&PairwiseConsensus::new(Zncc::new(9).unwrap(), Consensus::Mean));
    // Chance: 5 of 64 planes (7.8 %).
    assert!(
        descriptor > 0.35,
        "descriptor {:.1} % within 2 planes (zncc-9 {:.1} %)",
        100.0 * descriptor,
        100.0 * zncc
    );
}
