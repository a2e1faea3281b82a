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
