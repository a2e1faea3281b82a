//! Box filter of a cost slice (one plane): each pixel's cost becomes the mean of the scored
//! costs in its N×N neighbourhood (clipped to the image). This is the "box filtering to
//! account for correlations between nearby depth values" of Häne et al.'s library that the
//! paper enables; it aggregates support spatially, plane by plane, so it streams with the sweep.

use crate::sweep::window_sums::{RowKernel, WindowSums};

/// Filters `slice` (W·H) in place with a `size`×`size` box (window convention of
/// [`crate::sweep::window_sums`]); pixels without any scored neighbour stay INFINITY.
pub fn box_filter_plane(slice: &mut [f32], width: usize, height: usize, size: usize) {
    if size <= 1 || width == 0 {
        return;
    }
    let mut sums = WindowSums::<2>::new(width, height, size);
    let mut k = BoxKernel {
        input: slice,
        width,
        out: vec![0.0; slice.len()],
    };
    sums.run(&mut k);
    slice.copy_from_slice(&k.out);
}

/// Beyond the paper: a smaller box where the reference is textured. A large box carries weakly
/// textured pixels but costs localisation where the texture alone would do (the shipped model's
/// held-out Middlebury maps lose to ZNCC 5×5 + box 5 on textured, visible pixels away from depth
/// edges: Rocks1 3.78 vs 3.13 % bad-2, Art 2.95 vs 2.62, Wood2 3.87 vs 3.57; they win on weak
/// texture and occlusions; `scripts/error_classes.py`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TexturedBox {
    /// Box side on textured pixels (1: none), smaller than the sweep's box.
    pub size: usize,
    /// A pixel is textured when the reference's grey-level standard deviation over the sweep's
    /// box window reaches this (grey levels, 0–255).
    pub min_std: f32,
}

/// Per pixel: whether the grey-level standard deviation of `image` over the `window`×`window`
/// box (clipped to the image, as [`box_filter_plane`]) reaches `min_std`.  // [W·H]
pub fn texture_mask(image: &crate::gray_image::GrayImage, window: usize, min_std: f32) -> Vec<bool> {
    let (w, h) = (image.width, image.height);
    let mut mean = image.data.clone();
    let mut square: Vec<f32> = image.data.iter().map(|v| v * v).collect();
    box_filter_plane(&mut mean, w, h, window);
    box_filter_plane(&mut square, w, h, window);
    let min_var = min_std * min_std;
    mean.iter().zip(&square).map(|(&m, &q)| q - m * m >= min_var).collect()
}

/// The box filter of side `size` on `slice`, and of side `textured.size` at the pixels `mask`
/// marks (each pixel's whole cost curve gets one box, so its winner is the one of that box's
/// sweep).
pub fn adaptive_box_filter_plane(
    slice: &mut [f32],
    width: usize,
    height: usize,
    size: usize,
    textured: TexturedBox,
    mask: &[bool],
) {
    let mut small = slice.to_vec();
    box_filter_plane(&mut small, width, height, textured.size);
    box_filter_plane(slice, width, height, size);
    for ((c, &s), &t) in slice.iter_mut().zip(&small).zip(mask) {
        if t {
            *c = s;
        }
    }
}

struct BoxKernel<'a> {
    input: &'a [f32],
    width: usize,
    out: Vec<f32>,
}

impl RowKernel<2> for BoxKernel<'_> {
    fn fill(&mut self, y: usize, row: &mut [[f32; 2]]) {
        let w = self.width;
        for (c, &v) in row.iter_mut().zip(&self.input[y * w..(y + 1) * w]) {
            // [cost, scored]
            *c = if v.is_finite() { [v, 1.0] } else { [0.0, 0.0] };
        }
    }

    fn emit(&mut self, y: usize, s: &[[f64; 2]], _rows: usize) {
        let w = self.width;
        for (o, &[sum, n]) in self.out[y * w..(y + 1) * w].iter_mut().zip(s) {
            *o = if n > 0.5 { (sum / n) as f32 } else { f32::INFINITY };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_filter_averages_scored_neighbours() {
        let inf = f32::INFINITY;
        let mut s = vec![1.0, 2.0, 3.0, inf, 5.0, 6.0, inf, inf, inf];
        box_filter_plane(&mut s, 3, 3, 3);
        assert!((s[0] - (1.0 + 2.0 + 5.0) / 3.0).abs() < 1e-6);
        assert!((s[4] - (1.0 + 2.0 + 3.0 + 5.0 + 6.0) / 5.0).abs() < 1e-6);
        let mut all_inf = vec![inf; 4];
        box_filter_plane(&mut all_inf, 2, 2, 3);
        assert!(all_inf.iter().all(|v| v.is_infinite()));
    }
}
