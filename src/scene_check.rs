//! Consistency check of a calibrated scene with ground truth: warp a source view onto the
//! reference through the GT depth and compare grey values. A correct calibration gives a much
//! lower error than no warp at all (the shared data README quotes 3–12 vs 25–50 grey levels).

use crate::depth_map::DepthMap;
use crate::scene::Scene;

#[derive(Clone, Copy, Debug)]
pub struct WarpAgreement {
    /// Mean |I_ref(x) − I_src(π_src(X(x)))| over GT pixels that land inside the source.
    pub mae_warped: f64,
    /// Mean |I_ref(x) − I_src(x)| over the same pixels (the "no warp" baseline).
    pub mae_identity: f64,
    /// Pixels that entered both means.
    pub pixels: usize,
}

/// Warps view `src` onto view `reference` using `reference`'s GT depth (or `depth` if given).
/// Returns `None` when there is no GT depth or no pixel lands inside the source.
pub fn gt_warp_agreement(
    scene: &Scene,
    reference: usize,
    src: usize,
    depth: Option<&DepthMap>,
) -> Option<WarpAgreement> {
    let r = &scene.views[reference];
    let s = &scene.views[src];
    let gt = depth.or(r.gt_depth.as_ref())?;
    let (mut warped, mut ident, mut n) = (0.0f64, 0.0f64, 0usize);
    for y in 0..gt.height {
        for x in 0..gt.width {
            let z = gt.get(x, y);
            if !DepthMap::is_valid(z) {
                continue;
            }
            let p = r.camera.unproject(x as f64, y as f64, z as f64);
            let (px, zs) = s.camera.project(&p);
            if zs <= 0.0 || x >= s.image.width || y >= s.image.height {
                continue;
            }
            if let Some(v) = s.image.sample(px.x, px.y) {
                let i = r.image.get(x, y);
                warped += (i - v).abs() as f64;
                ident += (i - s.image.get(x, y)).abs() as f64;
                n += 1;
            }
        }
    }
    (n > 0).then(|| WarpAgreement {
        mae_warped: warped / n as f64,
        mae_identity: ident / n as f64,
        pixels: n,
    })
}
