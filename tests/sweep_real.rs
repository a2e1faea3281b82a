//! The classic sweep on real data: Middlebury 2005 Art, view 1, half resolution, views 0, 2, 3, 4,
//! 256 planes over the full-resolution disparity range 0–255 (1 plane = 1 full-res disparity
//! pixel). The bar is a plain numpy/OpenCV implementation of the same settings.
mod common;

use mpsim::eval::gt_check::gt_summary;
use mpsim::readers::load_scene;
use mpsim::scene::Scene;
use mpsim::sweep::consensus::{Consensus, PairwiseConsensus};
use mpsim::sweep::cost::PlaneCost;
use mpsim::sweep::depth_planes::DepthPlanes;
use mpsim::sweep::plane_sweep::{PlaneSweep, SweepOptions};
use mpsim::sweep::sad::Sad;
use mpsim::sweep::zncc::Zncc;

fn art_half() -> Scene {
    load_scene(&common::shared_data().join("middlebury2005/Art"), None)
        .unwrap()
        .scaled(0.5)
}

/// Fraction of GT pixels whose plane index is more than 2 planes off (no estimate = bad).
/// Times are printed for information only (the benchmark is `mpsim bench`).
fn bad2(scene: &Scene, cost: &dyn PlaneCost) -> f64 {
    let r = scene.view_index("1").unwrap();
    let views = common::rig_views(scene, "1", &["0", "2", "3", "4"]);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let t = std::time::Instant::now();
    let res = PlaneSweep::new(SweepOptions::default())
        .run(&views, &planes, cost)
        .unwrap();
    let secs = t.elapsed().as_secs_f64();
    let gt = scene.views[r].gt_depth.as_ref().unwrap();
    let summary = gt_summary(&res.depth, gt, &planes);
    let evals = (gt.width * gt.height * 256 * 4) as f64;
    eprintln!(
        "{}: bad-2 {:.2} % over {} GT pixels, {secs:.2} s, {:.1} M pixel·plane·view/s",
        cost.name(),
        100.0 * summary.bad2,
        summary.pixels,
        evals / secs / 1e6
    );
    assert!(summary.pixels > 300_000, "{summary:?}");
    summary.bad2
}

#[test]
fn art_half_resolution_beats_the_bar() {
    let scene = art_half();
    let zncc = bad2(&scene, &PairwiseConsensus::new(Zncc::new(9).unwrap(), Consensus::Mean));
    let best2 = bad2(
        &scene,
        &PairwiseConsensus::new(Zncc::new(9).unwrap(), Consensus::BestK(2)),
    );
    let sad = bad2(&scene, &PairwiseConsensus::new(Sad::new(9).unwrap(), Consensus::Mean));
    assert!(zncc <= 0.242, "ZNCC 9×9 mean: bad-2 {:.2} % > 24.2 %", zncc * 100.0);
    assert!(best2 <= 0.223, "ZNCC 9×9 best-2: bad-2 {:.2} % > 22.3 %", best2 * 100.0);
    assert!(sad <= 0.311, "SAD 9×9 mean: bad-2 {:.2} % > 31.1 %", sad * 100.0);
}
