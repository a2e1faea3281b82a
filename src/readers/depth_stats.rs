//! Depth ranges derived from depth samples (GT depth maps, sparse points), shared by the readers
//! whose data has no explicit range.
//!
//! Rule: the 1st and 99th percentiles of the valid samples, widened by 10 % on each side
//! (min·0.9, max·1.1). Percentiles drop the stray far/near pixels every real depth source has
//! (sensor noise, mismatched SfM points); the margin keeps surfaces at the percentile edges
//! inside the sweep rather than on its last plane.

use crate::scene::{DepthRange, View};

pub const LOW_PERCENTILE: f64 = 0.01;
pub const HIGH_PERCENTILE: f64 = 0.99;
/// Fraction by which the percentile range is widened on each side.
pub const WIDEN: f64 = 0.1;
/// Fewer valid samples than this give no range (too few to trust percentiles).
pub const MIN_SAMPLES: usize = 10;

/// The robust range of `samples` (invalid ones, i.e. non-finite or ≤ 0, are ignored).
/// `None` when fewer than [`MIN_SAMPLES`] are valid or they do not span a positive interval.
pub fn robust_depth_range(samples: impl IntoIterator<Item = f64>) -> Option<DepthRange> {
    let mut v: Vec<f64> = samples.into_iter().filter(|d| d.is_finite() && *d > 0.0).collect();
    if v.len() < MIN_SAMPLES {
        return None;
    }
    let lo = percentile(&mut v, LOW_PERCENTILE);
    let hi = percentile(&mut v, HIGH_PERCENTILE);
    DepthRange::new(lo * (1.0 - WIDEN), hi * (1.0 + WIDEN)).ok()
}

/// The smallest range containing both.
/// [`robust_depth_range`] of every `stride`-th GT depth pixel of all views that have GT depth.
pub fn gt_depth_range(views: &[View], stride: usize) -> Option<DepthRange> {
    robust_depth_range(
        views
            .iter()
            .filter_map(|v| v.gt_depth.as_ref())
            .flat_map(|d| d.data.iter().step_by(stride.max(1)).map(|&z| z as f64)),
    )
}

pub fn union(a: Option<DepthRange>, b: Option<DepthRange>) -> Option<DepthRange> {
    match (a, b) {
        (Some(a), Some(b)) => Some(DepthRange {
            min: a.min.min(b.min),
            max: a.max.max(b.max),
        }),
        (a, None) => a,
        (None, b) => b,
    }
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    *v.select_nth_unstable_by(i, f64::total_cmp).1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outliers_are_dropped_and_the_range_widened() {
        // 1000 samples in [2, 4] plus two wild outliers and invalid values.
        let mut s: Vec<f64> = (0..1000).map(|i| 2.0 + 2.0 * i as f64 / 999.0).collect();
        s.extend([1e-6, 1e6, 0.0, f64::NAN, -3.0]);
        let r = robust_depth_range(s).unwrap();
        assert!((r.min - 0.9 * 2.02).abs() < 0.01, "{r:?}");
        assert!((r.max - 1.1 * 3.98).abs() < 0.01, "{r:?}");
    }

    #[test]
    fn too_few_or_degenerate_samples_give_none() {
        assert!(robust_depth_range([1.0, 2.0, 3.0]).is_none());
        assert!(robust_depth_range(vec![0.0; 100]).is_none());
    }
}
