//! Quick ground-truth check of a sweep in its own unit, planes: the share of GT pixels whose
//! winning plane is more than 1, 2 or 4 planes off (for Middlebury 2005 with 256 planes over
//! disparity 0–255, 1 plane = 1 full-resolution disparity pixel, so bad-2 is the classic
//! "more than 2 px off"). Full metric evaluation is the evaluator's job; this is what `infer`
//! prints and what the quality tests assert.

use crate::depth_map::DepthMap;
use crate::eval::depth_metrics::PLANE_STEP_TOLERANCE;
use crate::sweep::depth_planes::DepthPlanes;

/// Share of GT pixels off by more than 1, 2, 4 planes (no estimate counts as off).
#[derive(Clone, Copy, Debug)]
pub struct GtSummary {
    pub pixels: usize,
    pub bad1: f64,
    pub bad2: f64,
    pub bad4: f64,
    pub missing: f64,
}

pub fn gt_summary(depth: &DepthMap, gt: &DepthMap, planes: &DepthPlanes) -> GtSummary {
    let (mut n, mut b1, mut b2, mut b4, mut miss) = (0usize, 0usize, 0usize, 0usize, 0usize);
    for (&d, &g) in depth.data.iter().zip(&gt.data) {
        if !DepthMap::is_valid(g) {
            continue;
        }
        n += 1;
        let e = if DepthMap::is_valid(d) {
            (planes.index_of(d as f64) - planes.index_of(g as f64)).abs()
        } else {
            miss += 1;
            f64::INFINITY
        };
        // The same tolerance as `mpsim eval`'s "≤ k planes": an error of exactly k planes (an
        // unrefined winner against a GT on the plane lattice) is within k, whatever f32 rounding
        // did to it, so this summary and eval's table agree.
        let bad = |k: f64| (e > k + PLANE_STEP_TOLERANCE) as usize;
        b1 += bad(1.0);
        b2 += bad(2.0);
        b4 += bad(4.0);
    }
    let f = |k: usize| if n > 0 { k as f64 / n as f64 } else { 0.0 };
    GtSummary {
        pixels: n,
        bad1: f(b1),
        bad2: f(b2),
        bad4: f(b4),
        missing: f(miss),
    }
}
