//! Box filter of a cost slice (one plane): each pixel's cost becomes the mean of the scored
//! costs in its N×N neighbourhood (clipped to the image). This is the "box filtering to
//! account for correlations between nearby depth values" of Häne et al.'s library that the
//! paper enables; it aggregates support spatially, plane by plane, so it streams with the sweep.

use crate::error::{Error, Result};
use crate::sweep::window_sums::{RowKernel, WindowSums};
use std::str::FromStr;

/// One cost filter as the command line names it: `N` is the N×N box, `NgE` the guided filter
/// over N×N with ε = E ([`guided_filter_plane`]); `0` / `1` filter nothing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostFilter {
    pub size: usize,
    pub guided_eps: Option<f32>,
}

impl CostFilter {
    /// Filters one cost slice in place; `guide` is the reference's grey image.
    pub fn apply(&self, slice: &mut [f32], guide: &[f32], width: usize, height: usize) {
        match self.guided_eps {
            Some(eps) if self.size > 1 => guided_filter_plane(slice, guide, width, height, self.size, eps),
            _ => box_filter_plane(slice, width, height, self.size),
        }
    }

    /// How far the filter reaches ([`filter_reach`]).
    pub fn reach(&self) -> usize {
        filter_reach(self.size, self.guided_eps.is_some())
    }
}

impl FromStr for CostFilter {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let bad = || {
            Error::config(format!(
                "cost filter '{s}': expected N (an N×N box, 0 or 1: none) or NgE (the guided filter over N×N with ε = E grey levels², N ≥ 2)"
            ))
        };
        let (size, eps) = match s.split_once('g') {
            Some((n, e)) => (n, Some(e.parse::<f32>().map_err(|_| bad())?)),
            None => (s, None),
        };
        let size = size.parse::<usize>().map_err(|_| bad())?;
        if let Some(e) = eps
            && (!(e.is_finite() && e > 0.0) || size < 2)
        {
            return Err(bad());
        }
        Ok(CostFilter { size, guided_eps: eps })
    }
}

impl std::fmt::Display for CostFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.guided_eps {
            Some(e) => write!(f, "{}g{}", self.size, e),
            None => write!(f, "{}", self.size),
        }
    }
}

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

/// How far (Chebyshev, in pixels) the sweep's cost filter of side `box_filter` reaches: a box
/// averages its window, ⌊N/2⌋; the guided filter averages the fits of the windows around a
/// pixel, each fitted over its own window, 2·⌊N/2⌋ ([`guided_filter_plane`]).
pub fn filter_reach(box_filter: usize, guided: bool) -> usize {
    if guided { 2 * (box_filter / 2) } else { box_filter / 2 }
}

/// Beyond the paper: the guided filter of He, Sun and Tang (ECCV 2010) on a cost slice, with
/// the reference's grey image as the guide, as in Hosni et al.'s cost-volume filtering (TPAMI
/// 2013). In each `size`×`size` window the filtered cost is a linear function of the guide,
/// `a·I + b`, fitted to the costs by least squares with the ridge `eps` on `a`; each pixel
/// averages the fits of the windows that contain it. Where the guide is flat (variance ≪
/// `eps`, grey levels²) `a` ≈ 0 and this is a box filter of the box filter; across a grey-level
/// edge the fit follows the edge, so a large window aggregates weak texture without carrying
/// costs over depth edges, which a plain box does.
///
/// Unscored costs (INFINITY) are left out of every window's fit, as [`box_filter_plane`] leaves
/// them out of its mean; a pixel none of whose windows has a scored cost stays INFINITY. A
/// pixel's result depends on the costs within [`filter_reach`] of it.
pub fn guided_filter_plane(slice: &mut [f32], guide: &[f32], width: usize, height: usize, size: usize, eps: f32) {
    if size <= 1 || width == 0 {
        return;
    }
    debug_assert_eq!(guide.len(), slice.len());
    let pixels = slice.len();
    // Window fits: [a, b, fitted] per pixel (the window centred there).
    let mut fit = GuidedFit {
        cost: slice,
        guide,
        width,
        eps: eps as f64,
        ab: vec![[0.0; 3]; pixels],
    };
    WindowSums::<5>::new(width, height, size).run(&mut fit);
    let ab = fit.ab;
    let mut apply = GuidedApply {
        ab: &ab,
        guide,
        width,
        out: vec![f32::INFINITY; pixels],
    };
    WindowSums::<3>::new(width, height, size).run(&mut apply);
    slice.copy_from_slice(&apply.out);
}

/// First pass: per window, the least-squares fit cost ≈ a·I + b over its scored pixels.
struct GuidedFit<'a> {
    cost: &'a [f32],
    guide: &'a [f32],
    width: usize,
    eps: f64,
    ab: Vec<[f32; 3]>, // [W·H, (a, b, 1 = fitted)]
}

impl RowKernel<5> for GuidedFit<'_> {
    fn fill(&mut self, y: usize, row: &mut [[f32; 5]]) {
        let w = self.width;
        let (cost, guide) = (&self.cost[y * w..(y + 1) * w], &self.guide[y * w..(y + 1) * w]);
        for ((c, &p), &i) in row.iter_mut().zip(cost).zip(guide) {
            // [scored, I, I², p, I·p] over the scored pixels
            *c = if p.is_finite() {
                [1.0, i, i * i, p, i * p]
            } else {
                [0.0; 5]
            };
        }
    }

    fn emit(&mut self, y: usize, s: &[[f64; 5]], _rows: usize) {
        let w = self.width;
        for (o, &[n, si, sii, sp, sip]) in self.ab[y * w..(y + 1) * w].iter_mut().zip(s) {
            *o = if n > 0.5 {
                let (mi, mp) = (si / n, sp / n);
                // Variance and covariance from window sums; max(0) against rounding.
                let var = (sii / n - mi * mi).max(0.0);
                let a = (sip / n - mi * mp) / (var + self.eps);
                [a as f32, (mp - a * mi) as f32, 1.0]
            } else {
                [0.0; 3]
            };
        }
    }
}

/// Second pass: each pixel averages the fits of the windows containing it, at its own guide value.
struct GuidedApply<'a> {
    ab: &'a [[f32; 3]],
    guide: &'a [f32],
    width: usize,
    out: Vec<f32>,
}

impl RowKernel<3> for GuidedApply<'_> {
    fn fill(&mut self, y: usize, row: &mut [[f32; 3]]) {
        let w = self.width;
        row.copy_from_slice(&self.ab[y * w..(y + 1) * w]);
    }

    fn emit(&mut self, y: usize, s: &[[f64; 3]], _rows: usize) {
        let w = self.width;
        let guide = &self.guide[y * w..(y + 1) * w];
        for ((o, &[sa, sb, n]), &i) in self.out[y * w..(y + 1) * w].iter_mut().zip(s).zip(guide) {
            if n > 0.5 {
                *o = ((sa / n) * i as f64 + sb / n) as f32;
            }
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
    fn cost_filter_specs_parse_and_print_back() {
        let box5: CostFilter = "5".parse().unwrap();
        assert_eq!(
            box5,
            CostFilter {
                size: 5,
                guided_eps: None
            }
        );
        assert_eq!(box5.reach(), 2);
        let guided: CostFilter = "15g16".parse().unwrap();
        assert_eq!(
            guided,
            CostFilter {
                size: 15,
                guided_eps: Some(16.0)
            }
        );
        assert_eq!(guided.to_string(), "15g16");
        assert_eq!(guided.reach(), 14);
        for bad in ["", "x", "5g", "5g0", "1g16", "5g-1", "-3"] {
            assert!(bad.parse::<CostFilter>().is_err(), "{bad}");
        }
    }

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

    #[test]
    fn guided_filter_on_a_flat_guide_is_a_box_of_the_box() {
        let (w, h) = (9, 7);
        let cost: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 11) as f32 * 0.1).collect();
        let guide = vec![1.0f32; w * h];
        let mut guided = cost.clone();
        guided_filter_plane(&mut guided, &guide, w, h, 3, 16.0);
        let mut twice = cost;
        box_filter_plane(&mut twice, w, h, 3);
        box_filter_plane(&mut twice, w, h, 3);
        for (g, b) in guided.iter().zip(&twice) {
            assert!((g - b).abs() < 1e-5, "{g} vs {b}");
        }
    }

    #[test]
    fn guided_filter_keeps_a_cost_step_that_follows_the_guide() {
        // Left half dark and cheap, right half bright and dear: a box blurs the step, the
        // guided filter keeps it (the cost is a linear function of the guide in every window).
        let (w, h) = (12, 6);
        let guide: Vec<f32> = (0..w * h).map(|i| if i % w < 6 { 20.0 } else { 200.0 }).collect();
        let cost: Vec<f32> = guide.iter().map(|&g| if g < 100.0 { 0.1 } else { 0.9 }).collect();
        let mut guided = cost.clone();
        guided_filter_plane(&mut guided, &guide, w, h, 5, 1.0);
        let mut boxed = cost.clone();
        box_filter_plane(&mut boxed, w, h, 5);
        let row = 3 * w;
        assert!((guided[row + 5] - 0.1).abs() < 1e-3 && (guided[row + 6] - 0.9).abs() < 1e-3);
        assert!((boxed[row + 5] - 0.1).abs() > 0.1);
    }

    #[test]
    fn filter_reach_is_the_box_half_width_and_twice_it_guided() {
        assert_eq!(
            [filter_reach(9, false), filter_reach(8, false), filter_reach(1, false)],
            [4, 4, 0]
        );
        assert_eq!([filter_reach(9, true), filter_reach(15, true)], [8, 14]);
    }

    #[test]
    fn guided_filter_leaves_unscored_costs_out() {
        let inf = f32::INFINITY;
        let guide = vec![50.0, 60.0, 70.0, 80.0];
        let mut all_inf = vec![inf; 4];
        guided_filter_plane(&mut all_inf, &guide, 2, 2, 3, 4.0);
        assert!(all_inf.iter().all(|v| v.is_infinite()));
        // One scored pixel: every window that sees it fits the constant.
        let mut one = vec![inf, 0.5, inf, inf];
        guided_filter_plane(&mut one, &guide, 2, 2, 3, 4.0);
        assert!(one.iter().all(|v| (v - 0.5).abs() < 1e-6), "{one:?}");
    }
}
