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
/// and at least 2×2 — the invariant the unchecked reads of [`checked_span`] rely on. `GrayImage`'s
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
    let row = RowForm::new(h, y);
    let Some(checked) = checked else {
        tiny_row(src, &row, out);
        return;
    };
    if row.aw == 0.0 && row.bw > 0.0 {
        // Affine along the row (parallel image planes, e.g. rectified sets): no division.
        let inv = 1.0 / row.bw;
        let (u0, du, v0, dv) = (row.bu * inv, row.au * inv, row.bv * inv, row.av * inv);
        if (du - 1.0).abs() <= TRANSLATION_EPS && dv.abs() <= TRANSLATION_EPS {
            translate_row(src, u0, v0, out);
            return;
        }
        // u = u0 + du·x: the affine form with w ≡ 1 (same values as `u0 + du·x`).
        let affine = RowForm {
            au: du,
            bu: u0,
            av: dv,
            bv: v0,
            aw: 0.0,
            bw: 1.0,
        };
        span_row::<false>(checked, &affine, out);
        return;
    }
    span_row::<true>(checked, &row, out);
}

/// [`warp_row`] forced onto its general (projective) path whatever `h` is: for tests and
/// benchmarks that compare it with the translation and affine paths on the same homography.
/// Same panics as [`warp_row`].
pub fn warp_row_projective(src: &GrayImage, h: &Matrix3<f64>, y: usize, out: &mut [f32]) {
    let checked = CheckedSource::new(src);
    let row = RowForm::new(h, y);
    match checked {
        Some(checked) => span_row::<true>(checked, &row, out),
        None => tiny_row(src, &row, out),
    }
}

/// The homography restricted to one reference row y: (u′, v′, w′) = (au, av, aw)·x + (bu, bv, bw),
/// so the source position of pixel x is (u′/w′, v′/w′), in front of the source where w′ > 0.
#[derive(Clone, Copy, Debug)]
struct RowForm {
    au: f64,
    bu: f64,
    av: f64,
    bv: f64,
    aw: f64,
    bw: f64,
}

impl RowForm {
    #[inline(always)]
    fn new(h: &Matrix3<f64>, y: usize) -> Self {
        let yf = y as f64;
        RowForm {
            au: h[(0, 0)],
            bu: h[(0, 1)] * yf + h[(0, 2)],
            av: h[(1, 0)],
            bv: h[(1, 1)] * yf + h[(1, 2)],
            aw: h[(2, 0)],
            bw: h[(2, 1)] * yf + h[(2, 2)],
        }
    }

    /// The per-pixel rule every path reproduces: the source position of column `xf`, and
    /// whether it is valid (in front of the source, w′ > 0, and inside [0, W−1]×[0, H−1]).
    /// `PROJECTIVE = false` is the affine form (w′ ≡ 1, no division). [`checked_span`] is this
    /// function, vectorised; [`span_row`] uses it as it is for its sanity checks.
    #[inline(always)]
    fn position<const PROJECTIVE: bool>(&self, xf: f64, max_u: f64, max_v: f64) -> (f64, f64, bool) {
        let (u, v, front) = if PROJECTIVE {
            let w = self.aw * xf + self.bw;
            let inv = 1.0 / w;
            ((self.au * xf + self.bu) * inv, (self.av * xf + self.bv) * inv, w > 0.0)
        } else {
            (self.au * xf + self.bu, self.av * xf + self.bv, true)
        };
        (u, v, front & (u >= 0.0) & (v >= 0.0) & (u <= max_u) & (v <= max_v))
    }

    #[inline(always)]
    fn is_finite(&self) -> bool {
        [self.au, self.bu, self.av, self.bv, self.aw, self.bw]
            .iter()
            .all(|c| c.is_finite())
    }
}

/// Where the valid columns of a row can be ([`inside_interval`]).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Inside {
    /// No column is valid.
    Empty,
    /// Every valid column lies in [lo, hi] (real bounds, rounding included).
    Within(f64, f64),
    /// The bounds cannot be trusted to a pixel (non-finite coefficients, or a bound nearly
    /// parallel to the row): every column must be tested.
    Unknown,
}

/// Columns of slack the analytic interval gets on each side before the per-pixel rule takes
/// over; [`inside_interval`] trusts a bound only when its rounding error is under half of it.
const GUARD: f64 = 2.0;

/// The columns x ∈ [0, n) whose position can be inside the source. In front of the source
/// (w′ > 0) each bound of the per-pixel rule is linear in x: u ≥ 0 ⇔ u′ ≥ 0, u ≤ U ⇔
/// U·w′ − u′ ≥ 0, likewise for v, and w′ > 0 itself; so the valid columns are those in the
/// intersection of five half-lines p·x + q ≥ 0, an interval. Each bound −q/p is kept only when
/// the rounding of the per-pixel rule and of p, q (a few ulp of the terms, `ERR` of their
/// magnitudes: generous) moves it by under GUARD/2 columns; otherwise the row is `Unknown`.
#[inline(always)]
fn inside_interval(r: &RowForm, max_u: f64, max_v: f64, n: usize) -> Inside {
    const ERR: f64 = 1e-14;
    if !r.is_finite() {
        return Inside::Unknown;
    }
    let x_max = n as f64 + GUARD;
    // (p, q, |terms of p|, |terms of q|) of each half-line p·x + q ≥ 0.
    let half_lines = [
        (r.aw, r.bw, r.aw.abs(), r.bw.abs()),
        (r.au, r.bu, r.au.abs(), r.bu.abs()),
        (
            max_u * r.aw - r.au,
            max_u * r.bw - r.bu,
            (max_u * r.aw).abs() + r.au.abs(),
            (max_u * r.bw).abs() + r.bu.abs(),
        ),
        (r.av, r.bv, r.av.abs(), r.bv.abs()),
        (
            max_v * r.aw - r.av,
            max_v * r.bw - r.bv,
            (max_v * r.aw).abs() + r.av.abs(),
            (max_v * r.bw).abs() + r.bv.abs(),
        ),
    ];
    let (mut lo, mut hi) = (-GUARD, x_max);
    for (p, q, tp, tq) in half_lines {
        // |rounding of p·x + q| over the row (|x| ≤ x_max), as a shift of the bound in columns.
        let err = ERR * (tp * x_max + tq);
        if err >= p.abs() * (GUARD / 2.0) {
            // The bound is uncertain by GUARD/2 or more: unless the sign of p·x + q is
            // certain over the whole row (then the half-line holds or fails everywhere), test
            // every column.
            let (at0, at1) = (q, p * x_max + q);
            if at0.min(at1) > err {
                continue;
            }
            if at0.max(at1) < -err {
                return Inside::Empty;
            }
            return Inside::Unknown;
        }
        let root = -q / p;
        if p > 0.0 {
            lo = lo.max(root);
        } else {
            hi = hi.min(root);
        }
    }
    // Each bound is good to GUARD/2: only a gap wider than that is certainly empty.
    if lo > hi + GUARD {
        Inside::Empty
    } else {
        Inside::Within(lo, hi)
    }
}

/// Columns per block of [`checked_span`]: positions, validity and cell weights of a block in
/// one vectorised pass into stack arrays, then the reads, then the interpolation.
const BLOCK: usize = 64;

/// 0, 1, …, BLOCK − 1 as f64: x = block start + OFFSETS[k] is exact (integers < 2⁵³), so the
/// vectorised pass needs no integer → f64 conversion.
const OFFSETS: [f64; BLOCK] = {
    let mut o = [0.0; BLOCK];
    let mut k = 0;
    while k < BLOCK {
        o[k] = k as f64;
        k += 1;
    }
    o
};

/// Row warp for the affine (`PROJECTIVE = false`) and the general case. Columns outside the
/// analytic interval of [`inside_interval`], widened by [`GUARD`], are NaN without further
/// work; the rest go through [`checked_span`], the per-pixel rule vectorised, so every value
/// and every NaN is the per-pixel rule's. The columns just beyond the widened interval are
/// tested with the per-pixel rule: should one be valid (never seen; it would take a rounding
/// error far beyond the bound [`inside_interval`] allows), the whole row is tested.
#[inline(always)]
fn span_row<const PROJECTIVE: bool>(src: CheckedSource, r: &RowForm, out: &mut [f32]) {
    let n = out.len();
    let max_u = src.width as f64 - 1.0;
    let max_v = src.height as f64 - 1.0;
    if n == 0 {
        return;
    }
    // `checked_span` indexes cells in i32 (vectorised conversions): a source of 2³¹ pixels or
    // more (or a row of 2⁵² columns) takes the per-pixel rule one pixel at a time.
    if src.data.len() >= 1 << 31 || n >= 1 << 52 {
        per_pixel_span::<PROJECTIVE>(src, r, out);
        return;
    }
    let (lo, hi) = match inside_interval(r, max_u, max_v, n) {
        Inside::Empty => {
            out.fill(f32::NAN);
            return;
        }
        Inside::Unknown => {
            checked_span::<PROJECTIVE, true>(src, r, 0, out);
            return;
        }
        Inside::Within(lo, hi) => (lo, hi),
    };
    // lo ≥ −GUARD and hi ≤ n + GUARD, finite or ±∞; the casts saturate (an interval beyond
    // either end of the row leaves first > last).
    let first = (lo - GUARD).floor().max(0.0) as usize;
    let last = ((hi + GUARD).ceil() as usize).min(n - 1);
    if first > last {
        out.fill(f32::NAN);
        return;
    }
    let valid = |x: usize| r.position::<PROJECTIVE>(x as f64, max_u, max_v).2;
    if (first > 0 && valid(first - 1)) || (last + 1 < n && valid(last + 1)) {
        checked_span::<PROJECTIVE, true>(src, r, 0, out);
        return;
    }
    out[..first].fill(f32::NAN);
    out[last + 1..].fill(f32::NAN);
    // Columns at least GUARD inside both bounds are valid (the bounds are good to GUARD/2);
    // the first and last of them are tested all the same (u and v are monotone along the row
    // and w′ linear, so a segment whose ends are inside lies inside), and they skip the test.
    let inner = (
        (lo + GUARD).ceil().max(first as f64),
        (hi - GUARD).floor().min(last as f64),
    );
    if inner.0 > inner.1 || !valid(inner.0 as usize) || !valid(inner.1 as usize) {
        checked_span::<PROJECTIVE, true>(src, r, first, &mut out[first..=last]);
        return;
    }
    let (i0, i1) = (inner.0 as usize, inner.1 as usize);
    checked_span::<PROJECTIVE, true>(src, r, first, &mut out[first..i0]);
    checked_span::<PROJECTIVE, false>(src, r, i0, &mut out[i0..=i1]);
    checked_span::<PROJECTIVE, true>(src, r, i1 + 1, &mut out[i1 + 1..=last]);
}

/// The per-pixel rule for columns `first ..` (`out.len()` of them): [`RowForm::position`], then
/// the bilinear sample of the cell (x0, y0) = (min(⌊u⌋, W−2), min(⌊v⌋, H−2)) with weights
/// (u − x0, v − y0) in f32, NaN where invalid — the rule of [`GrayImage::sample`] up to the
/// order of the f32 operations. In blocks of [`BLOCK`]: positions, validity, cell indices and
/// weights in a vectorised pass, the four reads of each cell, then the interpolation,
/// vectorised; the same values as one pixel at a time, bit for bit. Invalid columns read a
/// clamped cell and are then overwritten with NaN: no branch per pixel, and memory safety does
/// not depend on which columns are valid.
#[inline(always)]
fn checked_span<const PROJECTIVE: bool, const CHECK: bool>(
    src: CheckedSource,
    r: &RowForm,
    first: usize,
    out: &mut [f32],
) {
    let sw = src.width;
    let max_u = src.width as f64 - 1.0;
    let max_v = src.height as f64 - 1.0;
    // `CheckedSource` guarantees W, H ≥ 2; `span_row` that W·H < 2³¹ (a cell index fits i32).
    let (max_x0, max_y0) = ((src.width - 2) as f64, (src.height - 2) as f64);
    let swf = sw as f64;
    let mut cell = [0i32; BLOCK];
    let mut ok = [false; BLOCK];
    let mut fx = [0.0f32; BLOCK];
    let mut fy = [0.0f32; BLOCK];
    let mut top = [[0.0f32; 2]; BLOCK];
    let mut bottom = [[0.0f32; 2]; BLOCK];
    for (b, chunk) in out.chunks_mut(BLOCK).enumerate() {
        let base = (first + b * BLOCK) as f64;
        let m = chunk.len();
        for k in 0..m {
            let (u, v, valid) = r.position::<PROJECTIVE>(base + OFFSETS[k], max_u, max_v);
            if CHECK {
                ok[k] = valid;
            }
            // The cell's corner, clamped to the image whatever u, v are (`max` maps NaN to 0).
            let x0 = u.floor().max(0.0).min(max_x0);
            let y0 = v.floor().max(0.0).min(max_y0);
            fx[k] = (u - x0) as f32;
            fy[k] = (v - y0) as f32;
            // SAFETY (of the conversion): y0·W + x0 is an integer in [0, W·H − W − 2] ⊂
            // [0, 2³¹) (finite and clamped just above; `span_row` asserted W·H < 2³¹), exact in f64.
            cell[k] = unsafe { (y0 * swf + x0).to_int_unchecked::<i32>() };
        }
        // The four corners of each cell, as two pairs of neighbours (two 8-byte reads).
        for ((t, bo), &i) in top[..m].iter_mut().zip(&mut bottom[..m]).zip(&cell) {
            let i = i as usize;
            debug_assert!(i + sw + 1 < src.data.len());
            // SAFETY: `CheckedSource::new` asserted data.len() = W·H with W, H ≥ 2, and
            // i = y0·W + x0 with x0 ≤ W − 2, y0 ≤ H − 2 (the clamps above), so the largest
            // index, i + W + 1 ≤ (H − 2)·W + (W − 2) + W + 1 = W·H − 1, is in bounds.
            unsafe {
                *t = [*src.data.get_unchecked(i), *src.data.get_unchecked(i + 1)];
                *bo = [*src.data.get_unchecked(i + sw), *src.data.get_unchecked(i + sw + 1)];
            }
        }
        for (k, o) in chunk.iter_mut().enumerate() {
            let ([a, b], [c, d]) = (top[k], bottom[k]);
            let t = a + (b - a) * fx[k];
            let bo = c + (d - c) * fx[k];
            let value = t + (bo - t) * fy[k];
            *o = if !CHECK || ok[k] { value } else { f32::NAN };
        }
    }
}

/// The per-pixel rule of [`checked_span`] one pixel at a time, with checked reads: for sources
/// too large for its i32 cell indices.
#[cold]
fn per_pixel_span<const PROJECTIVE: bool>(src: CheckedSource, r: &RowForm, out: &mut [f32]) {
    let (max_u, max_v) = (src.width as f64 - 1.0, src.height as f64 - 1.0);
    let sw = src.width;
    for (x, o) in out.iter_mut().enumerate() {
        let (u, v, valid) = r.position::<PROJECTIVE>(x as f64, max_u, max_v);
        *o = if valid {
            let x0 = (u.floor() as usize).min(sw - 2);
            let y0 = (v.floor() as usize).min(src.height - 2);
            let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
            let i = y0 * sw + x0;
            let (a, b, c, d) = (src.data[i], src.data[i + 1], src.data[i + sw], src.data[i + sw + 1]);
            let t = a + (b - a) * fx;
            let bo = c + (d - c) * fx;
            t + (bo - t) * fy
        } else {
            f32::NAN
        };
    }
}

/// Row warp for a source under 2×2 (no bilinear cell): [`GrayImage::sample`] per pixel.
fn tiny_row(src: &GrayImage, r: &RowForm, out: &mut [f32]) {
    for (x, o) in out.iter_mut().enumerate() {
        let xf = x as f64;
        let w = r.aw * xf + r.bw;
        *o = if w > 0.0 {
            src.sample((r.au * xf + r.bu) / w, (r.av * xf + r.bv) / w)
                .unwrap_or(f32::NAN)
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
/// Same values and validity as the per-pixel rule ([`checked_span`]) up to rounding.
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
    // (the rows then agree with the per-pixel rule to ~1e-9 px) so the index arithmetic below is exact.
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

    /// The per-pixel rule as the warp computed it before the span paths (one pixel at a time,
    /// every bound tested): the new paths must give the same bits.
    fn per_pixel_row(src: &GrayImage, h: &Matrix3<f64>, y: usize, affine: bool, out: &mut [f32]) {
        let r = RowForm::new(h, y);
        let (max_u, max_v) = (src.width as f64 - 1.0, src.height as f64 - 1.0);
        for (x, o) in out.iter_mut().enumerate() {
            let xf = x as f64;
            let (u, v) = if affine {
                let inv = 1.0 / r.bw;
                (r.bu * inv + r.au * inv * xf, r.bv * inv + r.av * inv * xf)
            } else {
                let w = r.aw * xf + r.bw;
                if w.is_nan() || w <= 0.0 {
                    *o = f32::NAN;
                    continue;
                }
                let inv = 1.0 / w;
                ((r.au * xf + r.bu) * inv, (r.av * xf + r.bv) * inv)
            };
            *o = if u >= 0.0 && v >= 0.0 && u <= max_u && v <= max_v {
                let x0 = (u as usize).min(src.width - 2);
                let y0 = (v as usize).min(src.height - 2);
                let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
                let g = |x: usize, y: usize| src.data[y * src.width + x];
                let top = g(x0, y0) + (g(x0 + 1, y0) - g(x0, y0)) * fx;
                let bottom = g(x0, y0 + 1) + (g(x0 + 1, y0 + 1) - g(x0, y0 + 1)) * fx;
                top + (bottom - top) * fy
            } else {
                f32::NAN
            };
        }
    }

    fn same_bits(a: &[f32], b: &[f32]) -> bool {
        a.iter()
            .zip(b)
            .all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()))
    }

    #[test]
    fn projective_rows_equal_the_per_pixel_rule_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let (sw, sh) = (37, 23);
        let src = GrayImage::from_vec(sw, sh, (0..sw * sh).map(|_| rng.random_range(0.0..255.0)).collect());
        let (w, h) = (150, 40);
        let mut cases = vec![
            // The horizon w′ = 0 crosses the row (x ≈ 100): in front on one side only.
            Matrix3::new(0.3, 0.02, 2.0, 0.01, 0.25, 1.0, -0.01, 0.0005, 1.0),
            // Entirely behind the source.
            Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0),
            // Entirely outside the source (in front).
            Matrix3::new(1.0, 0.0, 500.0, 0.0, 1.0, 0.0, 1e-5, 0.0, 1.0),
            // A row along the source's top edge: v = 0 exactly for y = 0 (no perspective in v).
            Matrix3::new(0.2, 0.0, 1.5, 0.0, 1.0, 0.0, 1e-4, 0.0, 1.0),
            // Nearly affine (a perspective term at rounding level) and strongly projective.
            Matrix3::new(0.25, 0.0, 0.5, 0.0, 0.5, 0.25, 1e-17, 0.0, 1.0),
            Matrix3::new(0.5, -0.1, 3.0, 0.05, 0.4, -2.0, 0.004, 0.003, 0.8),
            // Non-finite coefficients: nothing valid, no panic.
            Matrix3::new(f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0, 1e-4, 0.0, 1.0),
            Matrix3::new(f64::INFINITY, 0.0, 0.0, 0.0, 1.0, 0.0, 1e-4, 0.0, 1.0),
        ];
        for _ in 0..200 {
            let mut m = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            m[(0, 0)] = rng.random_range(0.05..0.6);
            m[(1, 1)] = rng.random_range(0.05..0.6);
            m[(0, 2)] = rng.random_range(-20.0..40.0);
            m[(1, 2)] = rng.random_range(-10.0..30.0);
            m[(2, 0)] *= 0.01;
            m[(2, 1)] *= 0.01;
            m[(2, 2)] = rng.random_range(0.5..1.5);
            cases.push(m);
        }
        let (mut valid, mut invalid) = (0usize, 0usize);
        let (mut got, mut want) = (vec![0.0f32; w], vec![0.0f32; w]);
        for (i, hom) in cases.iter().enumerate() {
            for y in 0..h {
                warp_row_projective(&src, hom, y, &mut got);
                per_pixel_row(&src, hom, y, false, &mut want);
                assert!(same_bits(&got, &want), "case {i} row {y}:\n{got:?}\n{want:?}");
                // The fallback for huge sources is the same rule.
                per_pixel_span::<true>(CheckedSource::new(&src).unwrap(), &RowForm::new(hom, y), &mut got);
                assert!(same_bits(&got, &want), "case {i} row {y} (per_pixel_span)");
                valid += want.iter().filter(|v| !v.is_nan()).count();
                invalid += want.iter().filter(|v| v.is_nan()).count();
                if WarpPath::of(hom) == WarpPath::Projective {
                    warp_row(&src, hom, y, &mut got);
                    assert!(same_bits(&got, &want), "case {i} row {y} (warp_row)");
                }
            }
        }
        assert!(valid > 100_000 && invalid > 100_000, "{valid} {invalid}");
    }

    #[test]
    fn affine_rows_equal_the_per_pixel_rule_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        let src = GrayImage::from_vec(29, 17, (0..29 * 17).map(|_| rng.random_range(0.0..255.0)).collect());
        let (mut got, mut want) = (vec![0.0f32; 90], vec![0.0f32; 90]);
        for i in 0..200 {
            let hom = Matrix3::new(
                rng.random_range(0.1..0.5),
                rng.random_range(-0.1..0.1),
                rng.random_range(-10.0..20.0),
                rng.random_range(-0.1..0.1),
                rng.random_range(0.1..0.9),
                rng.random_range(-5.0..10.0),
                0.0,
                0.0,
                rng.random_range(0.5..2.0),
            );
            assert_eq!(WarpPath::of(&hom), WarpPath::Affine);
            for y in 0..30 {
                warp_row(&src, &hom, y, &mut got);
                per_pixel_row(&src, &hom, y, true, &mut want);
                assert!(same_bits(&got, &want), "case {i} row {y}:\n{got:?}\n{want:?}");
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
