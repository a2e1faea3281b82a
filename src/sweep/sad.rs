//! Sum (here: mean) of absolute differences over a window, from running box sums.
//!
//! Windows are clipped to the reference image (border pixels use the part of the window that
//! lies inside it). If any source sample in the window is invalid (outside the source image),
//! the pair has no score for that pixel: a partial window would compare different pixel sets
//! at different depths and bias the winner.

use crate::gray_image::GrayImage;
use crate::sweep::pairwise::{PairwiseCost, check_window};
use crate::sweep::simd::multiversion;
use crate::sweep::warp::WarpedSource;
use crate::sweep::window_sums::{RowKernel, WindowSums};

/// SAD cost = mean |I_r − I_s| over the window (grey levels, 0..255).
#[derive(Clone, Debug)]
pub struct Sad {
    window: usize,
}

impl Sad {
    /// `window`: side length in pixels (see [`crate::sweep::window_sums`] for even sizes).
    pub fn new(window: usize) -> crate::Result<Self> {
        check_window(window)?;
        Ok(Sad { window })
    }

    pub fn window(&self) -> usize {
        self.window
    }
}

impl PairwiseCost for Sad {
    type Prepared = ();

    fn name(&self) -> String {
        format!("sad-{}", self.window)
    }

    fn prepare(&self, _reference: &GrayImage) {}

    fn pair_cost(&self, reference: &GrayImage, _: &(), source: &WarpedSource, out: &mut [f32]) {
        sad_pair(self.window, reference, source, out);
    }
}

struct PairKernel<'a> {
    reference: &'a GrayImage,
    source: &'a WarpedSource<'a>,
    cols: Vec<f64>,
    warped: Vec<f32>,
    out: &'a mut [f32],
}

impl RowKernel<2> for PairKernel<'_> {
    #[inline(always)]
    fn fill(&mut self, y: usize, row: &mut [[f32; 2]]) {
        let w = self.reference.width;
        self.source.warp_row(y, &mut self.warped);
        let r = &self.reference.data[y * w..(y + 1) * w];
        for ((c, &s), &rv) in row.iter_mut().zip(&self.warped).zip(r) {
            // [|r − s|, invalid]
            *c = if s.is_nan() { [0.0, 1.0] } else { [(rv - s).abs(), 0.0] };
        }
    }

    #[inline(always)]
    fn emit(&mut self, y: usize, s: &[[f64; 2]], rows: usize) {
        let w = self.reference.width;
        let o = &mut self.out[y * w..(y + 1) * w];
        let rows = rows as f64;
        for x in 0..w {
            let [sum, invalid] = s[x];
            o[x] = if invalid > 0.5 {
                f32::INFINITY
            } else {
                (sum / (rows * self.cols[x])) as f32
            };
        }
    }
}

multiversion!(fn sad_pair / sad_pair_avx2 = sad_pair_generic(
    window: usize,
    reference: &GrayImage,
    source: &WarpedSource,
    out: &mut [f32],
));

#[inline(always)]
fn sad_pair_generic(window: usize, reference: &GrayImage, source: &WarpedSource, out: &mut [f32]) {
    let w = reference.width;
    let mut sums = WindowSums::<2>::new(w, reference.height, window);
    let mut kernel = PairKernel {
        reference,
        source,
        cols: (0..w).map(|x| sums.window_cols(x) as f64).collect(),
        warped: vec![0.0; w],
        out,
    };
    sums.run(&mut kernel);
}
