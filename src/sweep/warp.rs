//! A source view seen through a plane-induced homography, sampled on the reference pixel grid.
//! Bilinear sampling with the same rule as [`GrayImage::sample`]: a sample whose position falls
//! outside the source image (or behind the source camera) is invalid and comes out as NaN —
//! never clamped or wrapped — so every cost can tell "no data" from "dark".

use crate::gray_image::GrayImage;
use nalgebra::Matrix3;

/// One source view and the homography H (reference pixel → source pixel) of the current plane.
#[derive(Clone, Copy)]
pub struct WarpedSource<'a> {
    pub image: &'a GrayImage,
    pub homography: Matrix3<f64>,
    /// Reference image size: the grid the source is warped onto.
    pub width: usize,
    pub height: usize,
}

impl<'a> WarpedSource<'a> {
    pub fn new(image: &'a GrayImage, homography: Matrix3<f64>, width: usize, height: usize) -> Self {
        WarpedSource {
            image,
            homography,
            width,
            height,
        }
    }

    /// Warps reference row `y` into `out` (length W); NaN marks invalid samples.
    #[inline(always)]
    pub fn warp_row(&self, y: usize, out: &mut [f32]) {
        warp_row(self.image, &self.homography, y, out);
    }

    /// The whole warped image (W·H, row-major, NaN = invalid), for costs that want it at once.
    pub fn warp_all(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.width * self.height];
        for (y, row) in out.chunks_exact_mut(self.width.max(1)).enumerate() {
            self.warp_row(y, row);
        }
        out
    }
}

/// A source image whose layout has been checked: `data.len() == width·height` (no overflow)
/// and at least 2×2 — the invariant [`bilinear`]'s unchecked reads rely on. `GrayImage`'s
/// fields are public, so safe code can build one that breaks it; only [`CheckedSource::new`]
/// builds this, and it checks (O(1)) instead of assuming.
#[derive(Clone, Copy)]
struct CheckedSource<'a> {
    data: &'a [f32],
    width: usize,
    height: usize,
}

impl<'a> CheckedSource<'a> {
    /// Panics if `src.data` does not hold exactly `width·height` values; `None` for an image
    /// under 2×2 (no bilinear cell).
    #[inline(always)]
    fn new(src: &'a GrayImage) -> Option<Self> {
        assert!(
            src.width.checked_mul(src.height) == Some(src.data.len()),
            "GrayImage of {}×{} pixels holds {} values",
            src.width,
            src.height,
            src.data.len()
        );
        (src.width >= 2 && src.height >= 2).then_some(CheckedSource {
            data: &src.data,
            width: src.width,
            height: src.height,
        })
    }
}

/// Warps reference row `y` of the source `src` through `h` into `out`.
///
/// Panics if `src.data.len() != src.width · src.height` (checked once per call, before any read).
#[inline(always)]
pub fn warp_row(src: &GrayImage, h: &Matrix3<f64>, y: usize, out: &mut [f32]) {
    let checked = CheckedSource::new(src);
    let yf = y as f64;
    let (bu, bv, bw) = (
        h[(0, 1)] * yf + h[(0, 2)],
        h[(1, 1)] * yf + h[(1, 2)],
        h[(2, 1)] * yf + h[(2, 2)],
    );
    let (au, av, aw) = (h[(0, 0)], h[(1, 0)], h[(2, 0)]);
    let max_u = src.width as f64 - 1.0;
    let max_v = src.height as f64 - 1.0;
    let Some(checked) = checked else {
        for (x, o) in out.iter_mut().enumerate() {
            let xf = x as f64;
            let w = aw * xf + bw;
            *o = if w > 0.0 {
                src.sample((au * xf + bu) / w, (av * xf + bv) / w).unwrap_or(f32::NAN)
            } else {
                f32::NAN
            };
        }
        return;
    };
    if aw == 0.0 && bw > 0.0 {
        // Affine along the row (parallel image planes, e.g. rectified sets): no division.
        let inv = 1.0 / bw;
        let (u0, du, v0, dv) = (bu * inv, au * inv, bv * inv, av * inv);
        if (du - 1.0).abs() <= TRANSLATION_EPS && dv.abs() <= TRANSLATION_EPS {
            translate_row(src, u0, v0, out);
            return;
        }
        for (x, o) in out.iter_mut().enumerate() {
            let xf = x as f64;
            *o = bilinear(checked, u0 + du * xf, v0 + dv * xf, max_u, max_v);
        }
        return;
    }
    for (x, o) in out.iter_mut().enumerate() {
        let xf = x as f64;
        let w = aw * xf + bw;
        // `w > 0`: in front of the source camera.
        *o = if w > 0.0 {
            let inv = 1.0 / w;
            bilinear(checked, (au * xf + bu) * inv, (av * xf + bv) * inv, max_u, max_v)
        } else {
            f32::NAN
        };
    }
}

/// Which of [`warp_row`]'s three paths a plane homography takes (the same for every row).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum WarpPath {
    /// Rectified views with equal intrinsics: one set of bilinear weights per row.
    Translation,
    /// Parallel image planes: affine along the row, no division.
    Affine,
    /// The general case (posed video, DTU, COLMAP): a perspective division per pixel.
    Projective,
}

impl WarpPath {
    /// The path of homography `h` (rows y ≥ 0; `warp_row`'s tests, without its image checks).
    pub fn of(h: &Matrix3<f64>) -> Self {
        let (aw, bw) = (h[(2, 0)], h[(2, 2)]);
        if aw != 0.0 || h[(2, 1)] != 0.0 || bw <= 0.0 {
            return WarpPath::Projective;
        }
        let inv = 1.0 / bw;
        let (du, dv) = (h[(0, 0)] * inv, h[(1, 0)] * inv);
        if (du - 1.0).abs() <= TRANSLATION_EPS && dv.abs() <= TRANSLATION_EPS {
            WarpPath::Translation
        } else {
            WarpPath::Affine
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            WarpPath::Translation => "translation",
            WarpPath::Affine => "affine",
            WarpPath::Projective => "projective",
        }
    }
}

/// Below this, a row's homography counts as a pure translation (u = u0 + x, v = v0): the
/// position error over a 10⁵-pixel row stays under 10⁻⁷ px.
const TRANSLATION_EPS: f64 = 1e-12;

/// Row warp for a pure translation (rectified views with equal intrinsics — every plane of a
/// rectified multi-baseline set): the bilinear weights are the same for the whole row, so the
/// row is a weighted sum of two shifted source rows, with contiguous (vectorisable) loads.
/// Same values and validity as [`bilinear`] up to rounding.
#[inline(always)]
fn translate_row(src: &GrayImage, u0: f64, v0: f64, out: &mut [f32]) {
    let (sw, sh) = (src.width, src.height);
    let max_v = (sh - 1) as f64;
    out.fill(f32::NAN);
    if !(v0 >= 0.0 && v0 <= max_v) {
        return;
    }
    let y0 = (v0 as usize).min(sh - 2);
    let fy = (v0 - y0 as f64) as f32;
    // u = base + x + fx with integer base; a fraction within 1e-9 of an integer snaps to it
    // (the rows then agree with `bilinear` to ~1e-9 px) so the index arithmetic below is exact.
    let mut base = u0.floor();
    let mut fx = u0 - base;
    if fx < 1e-9 {
        fx = 0.0;
    } else if fx > 1.0 - 1e-9 {
        base += 1.0;
        fx = 0.0;
    }
    if !base.is_finite() || base.abs() >= 1e15 {
        return;
    }
    let base = base as i64;
    // Valid x: 0 ≤ base + x + fx ≤ W_s − 1, i.e. −base ≤ x ≤ W_s − 1 − base (W_s − 2 − base if fx > 0).
    let last_col = sw as i64 - if fx > 0.0 { 2 } else { 1 };
    let first = (-base).max(0);
    let last = (last_col - base).min(out.len() as i64 - 1);
    if first > last {
        return;
    }
    let (first, last) = (first as usize, last as usize);
    let fx = fx as f32;
    // Source column of output column `first`: base + first ∈ [0, last_col].
    let start = (base + first as i64) as usize;
    let n = last - first + 1;
    let top = &src.data[y0 * sw..(y0 + 1) * sw];
    let bottom = &src.data[(y0 + 1) * sw..(y0 + 2) * sw];
    let out = &mut out[first..=last];
    if fx == 0.0 {
        // Integer shift: no horizontal interpolation (and no read past the last column).
        let (t, b) = (&top[start..start + n], &bottom[start..start + n]);
        for ((o, &a), &c) in out.iter_mut().zip(t).zip(b) {
            *o = a + (c - a) * fy;
        }
    } else {
        // fx > 0 ⇒ start + n − 1 ≤ W_s − 2, so the `+ 1` reads stay inside the row.
        let (t0, t1) = (&top[start..start + n], &top[start + 1..start + n + 1]);
        let (b0, b1) = (&bottom[start..start + n], &bottom[start + 1..start + n + 1]);
        for (i, o) in out.iter_mut().enumerate() {
            let t = t0[i] + (t1[i] - t0[i]) * fx;
            let b = b0[i] + (b1[i] - b0[i]) * fx;
            *o = t + (b - t) * fy;
        }
    }
}

/// Bilinear sample with [`GrayImage::sample`]'s rule (NaN outside), for images ≥ 2×2.
#[inline(always)]
fn bilinear(src: CheckedSource, u: f64, v: f64, max_u: f64, max_v: f64) -> f32 {
    if !(u >= 0.0 && v >= 0.0 && u <= max_u && v <= max_v) {
        return f32::NAN;
    }
    let sw = src.width;
    let x0 = (u as usize).min(sw - 2);
    let y0 = (v as usize).min(src.height - 2);
    let fx = (u - x0 as f64) as f32;
    let fy = (v - y0 as f64) as f32;
    let i = y0 * sw + x0;
    debug_assert!(i + sw + 1 < src.data.len());
    // SAFETY: `CheckedSource::new` asserted data.len() = W·H with W, H ≥ 2. x0 ≤ W − 2 and
    // y0 ≤ H − 2 (the `min`s above; `as usize` saturates, and u, v ≥ 0 were checked), so the
    // largest index, i + W + 1 ≤ (H − 2)·W + (W − 2) + W + 1 = W·H − 1, is in bounds.
    let (a, b, c, d) = unsafe {
        (
            *src.data.get_unchecked(i),
            *src.data.get_unchecked(i + 1),
            *src.data.get_unchecked(i + sw),
            *src.data.get_unchecked(i + sw + 1),
        )
    };
    let top = a + (b - a) * fx;
    let bottom = c + (d - c) * fx;
    top + (bottom - top) * fy
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn warp_matches_image_sampling_and_marks_outside_invalid() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let src = GrayImage::from_vec(13, 9, (0..13 * 9).map(|_| rng.random_range(0.0..255.0)).collect());
        // A shift by (+3.3, −1.6) with a slight projective term.
        let h = Matrix3::new(1.01, 0.02, 3.3, -0.01, 0.99, -1.6, 0.001, -0.002, 1.0);
        let ws = WarpedSource::new(&src, h, 15, 10);
        let all = ws.warp_all();
        let (mut inside, mut outside) = (0, 0);
        for y in 0..10 {
            for x in 0..15 {
                let (u, v) = crate::sweep::homography::apply(&h, x as f64, y as f64);
                let got = all[y * 15 + x];
                match src.sample(u, v) {
                    Some(want) => {
                        inside += 1;
                        assert!((got - want).abs() < 1e-3, "({x},{y}) {got} vs {want}");
                    }
                    None => {
                        outside += 1;
                        assert!(got.is_nan(), "({x},{y}) → ({u},{v}) must be invalid, got {got}");
                    }
                }
            }
        }
        assert!(inside > 50 && outside > 10, "{inside} {outside}");
    }

    #[test]
    fn translation_rows_match_the_general_warp() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let src = GrayImage::from_vec(11, 7, (0..77).map(|_| rng.random_range(0.0..255.0)).collect());
        let cases = [
            (2.25, 0.0),
            (-3.0, 1.5),
            (0.0, 0.0),
            (4.0, -0.5),
            (-12.0, 0.0),
            (7.75, 5.999),
            // Fractions a rounding error away from an integer (the full-resolution Art case).
            (5.0 + 1e-14, 0.0),
            (-3.0 - 1e-14, 0.0),
            (1.0 - 1e-13, 0.0),
            (-0.5, 0.0),
        ];
        for &(tx, ty) in &cases {
            let h = Matrix3::new(1.0, 0.0, tx, 0.0, 1.0, ty, 0.0, 0.0, 1.0);
            for y in 0..7 {
                let mut fast = vec![0.0; 13];
                translate_row(&src, tx, y as f64 + ty, &mut fast);
                for (x, &got) in fast.iter().enumerate() {
                    let u = x as f64 + tx;
                    if u.abs() < 1e-6 || (u - 10.0).abs() < 1e-6 {
                        continue; // within the snapping tolerance of the image edge
                    }
                    match src.sample(u, y as f64 + ty) {
                        Some(want) => assert!(
                            (got - want).abs() < 1e-3,
                            "({x},{y}) shift ({tx},{ty}): {got} vs {want}"
                        ),
                        None => assert!(got.is_nan(), "({x},{y}) shift ({tx},{ty}) must be invalid, got {got}"),
                    }
                }
                // And warp_row picks this path for a translation homography.
                let mut general = vec![0.0; 13];
                warp_row(&src, &h, y, &mut general);
                for (a, b) in fast.iter().zip(&general) {
                    assert!((a.is_nan() && b.is_nan()) || (a - b).abs() < 1e-4);
                }
            }
        }
    }

    #[test]
    fn points_behind_the_source_are_invalid() {
        let src = GrayImage::from_vec(4, 4, vec![1.0; 16]);
        // w = −1 everywhere: (u, v) = (−x−…)/−1 would land inside, but the point is behind.
        let h = Matrix3::new(-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        let mut row = vec![0.0; 4];
        warp_row(&src, &h, 1, &mut row);
        assert!(row.iter().all(|v| v.is_nan()), "{row:?}");
    }
}
