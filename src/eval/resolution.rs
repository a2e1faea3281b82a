//! Matching a depth map computed at a lower (or higher) resolution to the GT's: `mpsim infer
//! --scale s` resamples the scene to round(w·s)×round(h·s) (as `GrayImage::scaled`), so the GT
//! is resampled by the same s before comparing.

/// Output size of `Scene::scaled(s)` for a w×h view.
pub fn scaled_size(w: usize, h: usize, s: f64) -> (usize, usize) {
    (
        ((w as f64 * s).round() as usize).max(1),
        ((h as f64 * s).round() as usize).max(1),
    )
}

/// The scale taking a `gt` (w, h) view to `pred` (w, h). With `hint` (the scale the sweep
/// recorded, or `--scale`) that scale is checked; without, it is found from the widths or the
/// heights. An error (a sentence) when no scale produces the prediction's size.
pub fn scale_between(gt: (usize, usize), pred: (usize, usize), hint: Option<f64>) -> Result<f64, String> {
    if let Some(s) = hint {
        if !(s.is_finite() && s > 0.0) {
            return Err(format!("scale must be finite and > 0, got {s}"));
        }
        let expect = scaled_size(gt.0, gt.1, s);
        return if expect == pred {
            Ok(s)
        } else {
            Err(format!(
                "depth map is {}×{}, but the GT at {}×{} scaled by {s} would be {}×{}",
                pred.0, pred.1, gt.0, gt.1, expect.0, expect.1
            ))
        };
    }
    if gt == pred {
        return Ok(1.0);
    }
    let candidates = [pred.0 as f64 / gt.0 as f64, pred.1 as f64 / gt.1 as f64];
    candidates
        .into_iter()
        .find(|&s| scaled_size(gt.0, gt.1, s) == pred)
        .ok_or_else(|| {
            format!(
                "depth map is {}×{}, GT is {}×{}: no scale s gives round({}·s)×round({}·s) = {}×{} \
                 (wrong reference view, or a crop?)",
                pred.0, pred.1, gt.0, gt.1, gt.0, gt.1, pred.0, pred.1
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_and_checks_scales() {
        assert_eq!(scale_between((1390, 1110), (1390, 1110), None), Ok(1.0));
        assert_eq!(scale_between((1390, 1110), (695, 555), None), Ok(0.5));
        let s = scale_between((1390, 1110), (417, 333), None).unwrap();
        assert_eq!(scaled_size(1390, 1110, s), (417, 333));
        assert_eq!(scale_between((540, 360), (270, 180), Some(0.5)), Ok(0.5));
        let e = scale_between((1390, 1110), (700, 555), None).unwrap_err();
        assert!(e.contains("700×555") && e.contains("no scale"), "{e}");
        let e = scale_between((1390, 1110), (695, 555), Some(0.25)).unwrap_err();
        assert!(e.contains("348×278"), "{e}");
    }
}
