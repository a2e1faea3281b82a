//! Depth-map metrics against a ground-truth depth map of the same size: MAE, RMSE, median
//! absolute error, and the share of GT pixels within k plane steps, within absolute
//! thresholds and within a percentage of the GT depth (|d − d_gt| ≤ p/100 · d_gt, the
//! scale-free measure for video and up-to-scale scenes).
//!
//! Two populations, stated in every report:
//! - error statistics (MAE, RMSE, median, mean plane error) are over pixels where both the GT
//!   and the prediction are valid, so they describe the depths the method did output;
//! - "within" shares are over all GT-valid pixels, and a pixel without a valid prediction counts
//!   as a miss, so a method cannot improve them by leaving hard pixels empty.

use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::sweep::depth_planes::DepthPlanes;
use std::path::Path;

/// Plane-step comparisons tolerate this much (in steps): depths stored as f32 shift the
/// fractional plane index by ~1e-5, which must not turn "exactly k steps" into a miss.
pub const PLANE_STEP_TOLERANCE: f64 = 1e-3;

/// What to measure beyond the error statistics.
#[derive(Clone, Debug)]
pub struct DepthEvalOptions {
    /// The sweep's planes; without them no plane-step shares are reported.
    pub planes: Option<DepthPlanes>,
    /// k for "within k plane steps" (|index(d) − index(d_gt)| ≤ k).
    pub plane_steps: Vec<f64>,
    /// Absolute thresholds in the scene unit (|d − d_gt| ≤ t).
    pub thresholds: Vec<f64>,
    /// Relative thresholds in % of the GT depth (|d − d_gt| ≤ p/100 · d_gt).
    pub relative: Vec<f64>,
}

/// The relative threshold every evaluation reports unless told otherwise: 5 % of the depth.
pub const DEFAULT_RELATIVE_PERCENT: f64 = 5.0;

impl Default for DepthEvalOptions {
    fn default() -> Self {
        DepthEvalOptions {
            planes: None,
            plane_steps: vec![1.0, 2.0, 4.0],
            thresholds: Vec::new(),
            relative: vec![DEFAULT_RELATIVE_PERCENT],
        }
    }
}

impl DepthEvalOptions {
    pub fn validate(&self) -> Result<()> {
        for (what, list) in [
            ("plane step", &self.plane_steps),
            ("threshold", &self.thresholds),
            ("relative threshold (%)", &self.relative),
        ] {
            if let Some(bad) = list.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(Error::config(format!("every {what} must be finite and > 0, got {bad}")));
            }
        }
        Ok(())
    }
}

/// Default absolute thresholds for a scene unit: millimetre and metre scenes get the usual
/// 1–20 mm ladder, scenes known only up to scale get none (no absolute threshold means anything).
pub fn default_thresholds(unit: &str) -> Vec<f64> {
    match unit {
        "mm" => vec![1.0, 2.0, 5.0, 10.0, 20.0],
        "m" => vec![0.01, 0.02, 0.05, 0.1],
        _ => Vec::new(),
    }
}

/// The metrics of one prediction against one GT map.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DepthMetrics {
    pub width: usize,
    pub height: usize,
    /// Pixels with valid GT: the denominator of every share.
    pub gt_pixels: usize,
    /// GT-valid pixels that also have a valid prediction.
    pub predicted_pixels: usize,
    /// predicted_pixels / gt_pixels.
    pub coverage: f64,
    /// Error statistics over predicted_pixels, in the scene unit.
    pub mae: f64,
    pub rmse: f64,
    pub median_abs: f64,
    /// Mean |Δ plane index| over predicted_pixels (when planes are known).
    pub mean_plane_error: Option<f64>,
    /// (k, share of gt_pixels within k plane steps).
    pub within_planes: Vec<(f64, f64)>,
    /// (threshold, share of gt_pixels within it).
    pub within_abs: Vec<(f64, f64)>,
    /// (percent, share of gt_pixels within that percentage of their GT depth).
    pub within_rel: Vec<(f64, f64)>,
}

/// Compares `pred` with `gt` (same size). `pred_path` names the prediction in errors.
pub fn evaluate_depth(
    pred: &DepthMap,
    gt: &DepthMap,
    opts: &DepthEvalOptions,
    pred_path: &Path,
) -> Result<DepthMetrics> {
    opts.validate()?;
    if (pred.width, pred.height) != (gt.width, gt.height) {
        return Err(Error::invalid(
            pred_path,
            format!(
                "depth map is {}×{}, ground truth is {}×{}",
                pred.width, pred.height, gt.width, gt.height
            ),
        ));
    }
    if pred.valid_count() == 0 {
        return Err(Error::invalid(
            pred_path,
            "depth map has no valid pixel (every value is NaN, infinite or ≤ 0)",
        ));
    }
    let mut gt_pixels = 0usize;
    let mut abs_errors: Vec<f64> = Vec::new();
    // |d − d_gt| / d_gt of each predicted pixel (GT depths are > 0 where valid).
    let mut rel_errors: Vec<f64> = Vec::new();
    let mut plane_errors: Vec<f64> = Vec::new();
    for (&p, &g) in pred.data.iter().zip(&gt.data) {
        if !DepthMap::is_valid(g) {
            continue;
        }
        gt_pixels += 1;
        if !DepthMap::is_valid(p) {
            continue;
        }
        let (p, g) = (p as f64, g as f64);
        abs_errors.push((p - g).abs());
        rel_errors.push((p - g).abs() / g);
        if let Some(planes) = &opts.planes {
            plane_errors.push((planes.index_of(p) - planes.index_of(g)).abs());
        }
    }
    if gt_pixels == 0 {
        return Err(Error::invalid(
            pred_path,
            "the ground truth has no valid pixel to compare with",
        ));
    }
    let predicted = abs_errors.len();
    let n = predicted.max(1) as f64;
    let share = |count: usize| count as f64 / gt_pixels as f64;
    let (mae, rmse, median_abs) = if predicted == 0 {
        (f64::NAN, f64::NAN, f64::NAN)
    } else {
        (
            abs_errors.iter().sum::<f64>() / n,
            (abs_errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
            median(&mut abs_errors.clone()),
        )
    };
    let within_abs = opts
        .thresholds
        .iter()
        .map(|&t| (t, share(abs_errors.iter().filter(|&&e| e <= t).count())))
        .collect();
    let within_rel = opts
        .relative
        .iter()
        .map(|&pc| (pc, share(rel_errors.iter().filter(|&&e| e <= pc / 100.0).count())))
        .collect();
    let (mean_plane_error, within_planes) = match &opts.planes {
        Some(_) => (
            (predicted > 0).then(|| plane_errors.iter().sum::<f64>() / n),
            opts.plane_steps
                .iter()
                .map(|&k| {
                    let hits = plane_errors.iter().filter(|&&e| e <= k + PLANE_STEP_TOLERANCE).count();
                    (k, share(hits))
                })
                .collect(),
        ),
        None => (None, Vec::new()),
    };
    Ok(DepthMetrics {
        width: pred.width,
        height: pred.height,
        gt_pixels,
        predicted_pixels: predicted,
        coverage: share(predicted),
        mae,
        rmse,
        median_abs,
        mean_plane_error,
        within_planes,
        within_abs,
        within_rel,
    })
}

/// Median as MATLAB computes it (mean of the two middle values for an even count); NaN if empty.
pub fn median(values: &mut [f64]) -> f64 {
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    values.sort_unstable_by(f64::total_cmp);
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::DepthRange;

    fn p() -> &'static Path {
        Path::new("pred.pfm")
    }

    #[test]
    fn known_errors_give_exact_statistics() {
        // GT: 6 valid pixels at 100, 2 unknown. Prediction errors 0, 1, -2, 3, 4 and one miss.
        let gt = DepthMap::from_vec(4, 2, vec![100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 0.0, f32::NAN]);
        let pred = DepthMap::from_vec(4, 2, vec![100.0, 101.0, 98.0, 103.0, 104.0, f32::NAN, 5.0, 7.0]);
        let opts = DepthEvalOptions {
            thresholds: vec![1.0, 2.0, 3.5],
            ..Default::default()
        };
        let m = evaluate_depth(&pred, &gt, &opts, p()).unwrap();
        assert_eq!((m.gt_pixels, m.predicted_pixels), (6, 5));
        assert!((m.coverage - 5.0 / 6.0).abs() < 1e-15);
        assert!((m.mae - 10.0 / 5.0).abs() < 1e-12);
        assert!((m.rmse - (30.0f64 / 5.0).sqrt()).abs() < 1e-12);
        assert_eq!(m.median_abs, 2.0);
        // The missing prediction counts as a miss: shares over 6 GT pixels.
        assert_eq!(m.within_abs, vec![(1.0, 2.0 / 6.0), (2.0, 3.0 / 6.0), (3.5, 4.0 / 6.0)]);
        // GT 100: within 5 % are the errors 0..4 (five pixels), the default threshold.
        assert_eq!(m.within_rel, vec![(5.0, 5.0 / 6.0)]);
        assert!(m.within_planes.is_empty() && m.mean_plane_error.is_none());
    }

    #[test]
    fn plane_steps_follow_inverse_depth() {
        let planes = DepthPlanes::new(DepthRange::new(1.0, 10.0).unwrap(), 11).unwrap();
        let gt_depth = planes.depth(5) as f32;
        // Predictions exactly 0, 1, 2, 3, 5 planes away (both directions), as f32.
        let offsets = [0.0, 1.0, -2.0, 3.0, -5.0, 2.0];
        let pred: Vec<f32> = offsets.iter().map(|o| planes.depth_at(5.0 + o) as f32).collect();
        let gt = DepthMap::from_vec(6, 1, vec![gt_depth; 6]);
        let opts = DepthEvalOptions {
            planes: Some(planes),
            ..Default::default()
        };
        let m = evaluate_depth(&DepthMap::from_vec(6, 1, pred), &gt, &opts, p()).unwrap();
        assert_eq!(
            m.within_planes,
            vec![(1.0, 2.0 / 6.0), (2.0, 4.0 / 6.0), (4.0, 5.0 / 6.0)]
        );
        assert!((m.mean_plane_error.unwrap() - 13.0 / 6.0).abs() < 1e-4);
    }

    #[test]
    fn relative_thresholds_scale_with_the_gt_depth() {
        // The same 0.3 m error is 3 % of 10 m but 30 % of 1 m; a 2 % error at 50 m.
        let gt = DepthMap::from_vec(4, 1, vec![10.0, 1.0, 50.0, 2.0]);
        let pred = DepthMap::from_vec(4, 1, vec![10.3, 1.3, 49.0, f32::NAN]);
        let opts = DepthEvalOptions {
            relative: vec![1.0, 5.0, 50.0],
            ..Default::default()
        };
        let m = evaluate_depth(&pred, &gt, &opts, p()).unwrap();
        // Over the 4 GT pixels; the missing prediction is a miss at every threshold.
        assert_eq!(m.within_rel, vec![(1.0, 0.0), (5.0, 2.0 / 4.0), (50.0, 3.0 / 4.0)]);
        let none = DepthEvalOptions {
            relative: Vec::new(),
            ..Default::default()
        };
        assert!(evaluate_depth(&pred, &gt, &none, p()).unwrap().within_rel.is_empty());
        let bad = DepthEvalOptions {
            relative: vec![0.0],
            ..Default::default()
        };
        let e = evaluate_depth(&pred, &gt, &bad, p()).unwrap_err().to_string();
        assert!(e.contains("relative threshold"), "{e}");
    }

    #[test]
    fn thresholds_follow_the_scene_unit() {
        assert_eq!(default_thresholds("mm"), vec![1.0, 2.0, 5.0, 10.0, 20.0]);
        assert_eq!(default_thresholds("m"), vec![0.01, 0.02, 0.05, 0.1]);
        assert!(default_thresholds("arbitrary").is_empty());
    }

    #[test]
    fn median_matches_matlab() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&mut []).is_nan());
    }

    #[test]
    fn bad_maps_are_refused_with_reasons() {
        let gt = DepthMap::from_vec(2, 1, vec![1.0, 1.0]);
        let nan = DepthMap::from_vec(2, 1, vec![f32::NAN, -1.0]);
        let e = evaluate_depth(&nan, &gt, &DepthEvalOptions::default(), p())
            .unwrap_err()
            .to_string();
        assert!(e.contains("pred.pfm") && e.contains("no valid pixel"), "{e}");
        let small = DepthMap::from_vec(1, 1, vec![1.0]);
        let e = evaluate_depth(&small, &gt, &DepthEvalOptions::default(), p())
            .unwrap_err()
            .to_string();
        assert!(e.contains("1×1") && e.contains("2×1"), "{e}");
        let bad = DepthEvalOptions {
            thresholds: vec![1.0, -2.0],
            ..Default::default()
        };
        let e = evaluate_depth(&gt, &gt, &bad, p()).unwrap_err().to_string();
        assert!(e.contains("threshold") && e.contains("-2"), "{e}");
        let empty_gt = DepthMap::new(2, 1);
        let e = evaluate_depth(&gt, &empty_gt, &DepthEvalOptions::default(), p())
            .unwrap_err()
            .to_string();
        assert!(e.contains("ground truth has no valid pixel"), "{e}");
    }
}
