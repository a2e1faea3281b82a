//! Costs of one (reference, warped source) pair: the building block of the classic sweep
//! (SAD, ZNCC) and of a learned 2-view "stereo" score. [`super::consensus::PairwiseConsensus`]
//! turns any of them into an n-view [`super::cost::PlaneCost`] by combining the pairs.

use crate::gray_image::GrayImage;
use crate::sweep::warp::WarpedSource;

/// The cost of a reference and one source warped by the current plane, for every reference pixel.
pub trait PairwiseCost: Sync + Send {
    /// Per-reference data computed once per depth map (e.g. the reference's window means).
    type Prepared: Send + Sync;

    /// Short name for logs and tables ("zncc-9").
    fn name(&self) -> String;

    fn prepare(&self, reference: &GrayImage) -> Self::Prepared;

    /// Writes the cost of every reference pixel into `out` (W·H, row-major): lower is better,
    /// `f32::INFINITY` where the pair has no score (invalid samples, flat window).
    fn pair_cost(&self, reference: &GrayImage, prepared: &Self::Prepared, source: &WarpedSource, out: &mut [f32]);
}

/// Validates a matching window side (≥ 1 pixel; whether it fits the image is checked where the
/// image size is known, [`check_window_fits`]).
pub fn check_window(window: usize) -> crate::Result<()> {
    if window == 0 {
        return Err(crate::Error::config("window must be at least 1 pixel, got 0"));
    }
    Ok(())
}

/// A window larger than the image compares mostly nothing: reject it.
pub fn check_window_fits(window: usize, width: usize, height: usize) -> crate::Result<()> {
    check_window(window)?;
    if window > width.min(height) {
        return Err(crate::Error::config(format!(
            "window {window}×{window} is larger than the {width}×{height} reference image"
        )));
    }
    Ok(())
}
