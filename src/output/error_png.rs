//! Depth error against ground truth as in the paper's figures: |d − d_gt| colour-coded on a
//! log scale with jet, dark blue = 0 and dark red ≥ the threshold (the paper: 20 mm on DTU).
//! Only pixels with ground truth are coloured; a GT pixel without an estimate counts as
//! ≥ threshold (it is a failure too); pixels without GT are white.

use crate::depth_map::DepthMap;
use crate::output::colormap::jet;

/// The colour parameter t ∈ [0, 1] of an absolute error: ln(1 + e/e₀) / ln(1 + thr/e₀) with
/// e₀ = thr/10, so the colours span a decade of error below the threshold.
pub fn log_error_scale(error: f64, threshold: f64) -> f32 {
    if !(error.is_finite()) {
        return 1.0;
    }
    let e0 = threshold / 10.0;
    ((1.0 + error.max(0.0) / e0).ln() / (1.0 + threshold / e0).ln()).min(1.0) as f32
}

/// `threshold` in the scene's depth unit (> 0).
pub fn error_image(depth: &DepthMap, gt: &DepthMap, threshold: f64) -> image::RgbImage {
    image::RgbImage::from_fn(gt.width as u32, gt.height as u32, |x, y| {
        let g = gt.get(x as usize, y as usize);
        if !DepthMap::is_valid(g) {
            return image::Rgb([255, 255, 255]);
        }
        let in_map = (x as usize) < depth.width && (y as usize) < depth.height;
        let d = if in_map { depth.get(x as usize, y as usize) } else { 0.0 };
        let err = if DepthMap::is_valid(d) {
            (d as f64 - g as f64).abs()
        } else {
            f64::INFINITY
        };
        image::Rgb(jet(log_error_scale(err, threshold)))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_is_dark_blue_threshold_dark_red_no_gt_white() {
        let gt = DepthMap::from_vec(4, 1, vec![100.0, 100.0, 0.0, 100.0]);
        let d = DepthMap::from_vec(4, 1, vec![100.0, 130.0, 50.0, 0.0]);
        let img = error_image(&d, &gt, 20.0);
        assert_eq!(img.get_pixel(0, 0).0, [0, 0, 128]);
        assert_eq!(img.get_pixel(1, 0).0, [128, 0, 0]);
        assert_eq!(img.get_pixel(2, 0).0, [255, 255, 255]);
        assert_eq!(img.get_pixel(3, 0).0, [128, 0, 0]);
        // Log scale: a tenth of the threshold is at ln 2 / ln 11 ≈ 0.29, not 0.1.
        let t = log_error_scale(2.0, 20.0);
        assert!((t - 2f32.ln() / 11f32.ln()).abs() < 1e-6, "{t}");
    }
}
