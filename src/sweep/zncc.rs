//! Zero-mean normalised cross-correlation over a window, from running box sums; the cost is
//! 1 − ZNCC ∈ [0, 2].
//!
//! Windows are clipped to the reference image; a window with any invalid source sample has no
//! score (see [`super::sad`] for why). A flat window (variance below [`MIN_VARIANCE`] in the
//! reference or the source) has no score either: ZNCC is 0/0 there, and a NaN would poison the
//! consensus.

use crate::gray_image::GrayImage;
use crate::sweep::pairwise::{PairwiseCost, check_window};
use crate::sweep::simd::multiversion;
use crate::sweep::warp::WarpedSource;
use crate::sweep::window_sums::{RowKernel, WindowSums};

/// Grey-level² variance below which a window counts as flat: std 0.1 grey levels, below the
/// 8-bit quantisation noise (0.29) and well above the rounding of the f32 channels (~1e-3).
pub const MIN_VARIANCE: f64 = 1e-2;

/// Grey values are centred on this before squaring, so the f32 channel products stay small.
const CENTRE: f32 = 128.0;

#[derive(Clone, Debug)]
pub struct Zncc {
    window: usize,
}

/// The reference's per-pixel window mean and 1/σ (0 for a flat window).
pub struct ZnccReference {
    mean: Vec<f64>,
    inv_std: Vec<f32>,
}

impl Zncc {
    /// `window`: side length in pixels (see [`crate::sweep::window_sums`] for even sizes).
    pub fn new(window: usize) -> crate::Result<Self> {
        check_window(window)?;
        Ok(Zncc { window })
    }

    pub fn window(&self) -> usize {
        self.window
    }
}

impl PairwiseCost for Zncc {
    type Prepared = ZnccReference;

    fn name(&self) -> String {
        format!("zncc-{}", self.window)
    }

    fn prepare(&self, reference: &GrayImage) -> ZnccReference {
        let (w, h) = (reference.width, reference.height);
        let mut sums = WindowSums::<2>::new(w, h, self.window);
        let mut k = ReferenceKernel {
            reference,
            cols: (0..w).map(|x| sums.window_cols(x) as f64).collect(),
            mean: vec![0.0; w * h],
            inv_std: vec![0.0; w * h],
        };
        sums.run(&mut k);
        ZnccReference {
            mean: k.mean,
            inv_std: k.inv_std,
        }
    }

    fn pair_cost(&self, reference: &GrayImage, prepared: &ZnccReference, source: &WarpedSource, out: &mut [f32]) {
        zncc_pair(self.window, reference, prepared, source, out);
    }
}

struct ReferenceKernel<'a> {
    reference: &'a GrayImage,
    cols: Vec<f64>,
    mean: Vec<f64>,
    inv_std: Vec<f32>,
}

impl RowKernel<2> for ReferenceKernel<'_> {
    #[inline(always)]
    fn fill(&mut self, y: usize, row: &mut [[f32; 2]]) {
        let w = self.reference.width;
        for (c, &r) in row.iter_mut().zip(&self.reference.data[y * w..(y + 1) * w]) {
            let r = r - CENTRE;
            *c = [r, r * r]; // [r, r²]
        }
    }

    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // x indexes parallel rows
    fn emit(&mut self, y: usize, s: &[[f64; 2]], rows: usize) {
        let w = self.reference.width;
        for x in 0..w {
            let n = rows as f64 * self.cols[x];
            let m = s[x][0] / n;
            let var = s[x][1] / n - m * m;
            self.mean[y * w + x] = m;
            self.inv_std[y * w + x] = if var > MIN_VARIANCE {
                (1.0 / var.sqrt()) as f32
            } else {
                0.0
            };
        }
    }
}

struct PairKernel<'a> {
    reference: &'a GrayImage,
    prepared: &'a ZnccReference,
    source: &'a WarpedSource<'a>,
    cols: Vec<f64>,
    warped: Vec<f32>,
    out: &'a mut [f32],
}

impl RowKernel<4> for PairKernel<'_> {
    #[inline(always)]
    fn fill(&mut self, y: usize, row: &mut [[f32; 4]]) {
        let w = self.reference.width;
        self.source.warp_row(y, &mut self.warped);
        let r = &self.reference.data[y * w..(y + 1) * w];
        for ((c, &s), &rv) in row.iter_mut().zip(&self.warped).zip(r) {
            // [s, s², s·r, invalid], grey values centred on CENTRE
            *c = if s.is_nan() {
                [0.0, 0.0, 0.0, 1.0]
            } else {
                let (s, rv) = (s - CENTRE, rv - CENTRE);
                [s, s * s, s * rv, 0.0]
            };
        }
    }

    #[inline(always)]
    fn emit(&mut self, y: usize, s: &[[f64; 4]], rows: usize) {
        let w = self.reference.width;
        let base = y * w;
        let o = &mut self.out[base..base + w];
        let mean_r = &self.prepared.mean[base..base + w];
        let inv_std_r = &self.prepared.inv_std[base..base + w];
        let rows = rows as f64;
        for x in 0..w {
            let [ss, sss, ssr, invalid] = s[x];
            let inv_n = 1.0 / (rows * self.cols[x]);
            let m = ss * inv_n;
            let var = sss * inv_n - m * m;
            o[x] = if invalid > 0.5 || var <= MIN_VARIANCE || inv_std_r[x] == 0.0 {
                f32::INFINITY
            } else {
                // The cancellation happens in f64; the ratio needs only f32.
                let cov = (ssr * inv_n - m * mean_r[x]) as f32;
                let zncc = (cov * inv_std_r[x] / (var as f32).sqrt()).clamp(-1.0, 1.0);
                1.0 - zncc
            };
        }
    }
}

multiversion!(fn zncc_pair / zncc_pair_avx2 = zncc_pair_generic(
    window: usize,
    reference: &GrayImage,
    prepared: &ZnccReference,
    source: &WarpedSource,
    out: &mut [f32],
));

#[inline(always)]
fn zncc_pair_generic(
    window: usize,
    reference: &GrayImage,
    prepared: &ZnccReference,
    source: &WarpedSource,
    out: &mut [f32],
) {
    let w = reference.width;
    let mut sums = WindowSums::<4>::new(w, reference.height, window);
    let mut kernel = PairKernel {
        reference,
        prepared,
        source,
        cols: (0..w).map(|x| sums.window_cols(x) as f64).collect(),
        warped: vec![0.0; w],
        out,
    };
    sums.run(&mut kernel);
}
