//! SIFT descriptors as a pairwise plane-sweep cost (`--similarity sift`): the paper's SIFT row
//! (Hartmann et al. 2017, Sec. 4), after Lowe 2004, computed densely on the warped views.
//!
//! # The descriptor
//!
//! For a pixel, a P×P patch (P = `--window`, 64 by default, as in the paper) in the window
//! convention of [`super::window_sums`] (x − P/2 ..= x − P/2 + P − 1), clipped to the image like
//! the SAD and ZNCC windows. No orientation or scale is estimated: the plane-induced warp fixes
//! both. The descriptor has Lowe's 4×4 spatial cells × 8 orientation bins = 128 entries, entry
//! `(j·4 + i)·8 + b` for cell row j, cell column i and orientation bin b:
//!
//! - gradients by central differences, `gx = (I(x+1) − I(x−1)) / 2` (an index off the image is
//!   clamped to the border, i.e. a one-sided half difference there), likewise `gy`; magnitude
//!   `m = |g|`, orientation `θ = atan2(gy, gx)`;
//! - every patch pixel adds `m · G(dx) · G(dy)` with a Gaussian of σ = P/2 (half the descriptor
//!   width, as Lowe), `dx, dy` its offset from the patch centre (`x − 1/2` for even P),
//!   distributed trilinearly: over the two nearest orientation bins (bin k centred on k·45°) and
//!   the nearest cells along x and y (cell centres (i − 1.5)·P/4 from the patch centre, tent
//!   weights `max(0, 1 − |dx/(P/4) + 1.5 − i|)`);
//! - normalised to unit length, clipped at [`CLIP`] = 0.2, renormalised.
//!
//! The pair cost is the Euclidean distance between the reference's and the warped source's
//! descriptors at the same pixel, in [0, √2]; [`super::consensus`] combines the pairs.
//!
//! # Dense computation
//!
//! Nothing is position-dependent but the patch weights, and those are separable: the weight of
//! a sample at offset (dx, dy) for cell (i, j) is `K_i(dx) · K_j(dy)` with `K_i = G · tent_i`.
//! So per image the 8 orientation-bin images `B_b` (each pixel's magnitude split bilinearly
//! between its two bins) are built once, and entry (j, i, b) at every pixel is `B_b` filtered by
//! the column kernel `K_j` and the row kernel `K_i`: per row, a vertical pass gives 8 × 4 rows,
//! a horizontal pass 8 × 4 × 4 = 128 descriptor rows. Each 1-D kernel has at most P/2 nonzero
//! taps (the tent spans two cells; 24 + 32 + 32 + 24 for P = 64), so a descriptor costs
//! 8 · (4 + 16) kernels ≈ 4.5 k multiply-adds for P = 64 whatever the image, and no patch is
//! ever gathered. The reference's descriptors are computed once per depth map
//! ([`super::pairwise::PairwiseCost::prepare`], rows in parallel) and kept, W·H·512 bytes
//! (50 MB at 348×278, 200 MB at 695×555; use `--scale` on large images); a source's once per
//! plane from its warped image, only over the span of each row that can be scored. The sweep
//! runs planes in parallel.
//!
//! Speed (2 shared cores, Art view 1 at 348×278, 4 sources, 256 planes): 47–58 s for P = 64
//! against 1.1 s for ZNCC 9×9, ~50×; the horizontal pass takes 30 % of it, the vertical pass
//! 20 %, reading the reference descriptors for the distance 20 % (memory-bound).
//!
//! # No score
//!
//! A pixel whose patch (plus the 1-pixel gradient stencil) touches an invalid warped sample —
//! outside the source image — has no score (`f32::INFINITY`), as in [`super::sad`]: a partial
//! patch would compare different pixel sets at different depths. A flat patch (raw descriptor
//! norm below [`MIN_NORM`]) has no score either: its direction is undefined.

use crate::gray_image::GrayImage;
use crate::sweep::pairwise::PairwiseCost;
use crate::sweep::simd::multiversion;
use crate::sweep::warp::WarpedSource;
use rayon::prelude::*;

/// Spatial cells per side.
pub const CELLS: usize = 4;
/// Orientation bins.
pub const BINS: usize = 8;
/// Descriptor length, 4·4·8.
pub const DESCRIPTOR_LEN: usize = CELLS * CELLS * BINS;
/// Lowe's clip after the first normalisation.
pub const CLIP: f32 = 0.2;
/// Raw descriptor norm (Gaussian-weighted sums of grey-level gradients) below which a patch is
/// flat and has no score: one pixel with a 0.01-grey-level gradient gives about 0.01.
pub const MIN_NORM: f32 = 1e-3;
/// Smallest patch: one pixel per cell.
pub const MIN_PATCH: usize = CELLS;

/// How far [`dense_descriptors`] goes through Lowe's normalisation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The weighted histogram itself.
    Raw,
    /// Normalised to unit length and clipped at [`CLIP`], before the renormalisation.
    Clipped,
    /// The descriptor: clipped and renormalised to unit length.
    Final,
}

/// The SIFT pair cost over P×P patches.
#[derive(Clone, Debug)]
pub struct Sift {
    kernels: Kernels,
}

impl Sift {
    /// `patch`: side in pixels (the paper's 64), at least [`MIN_PATCH`].
    pub fn new(patch: usize) -> crate::Result<Self> {
        Ok(Sift {
            kernels: Kernels::new(patch)?,
        })
    }

    pub fn patch(&self) -> usize {
        self.kernels.patch
    }
}

impl PairwiseCost for Sift {
    type Prepared = SiftDescriptors;

    fn name(&self) -> String {
        format!("sift-{}", self.kernels.patch)
    }

    fn prepare(&self, reference: &GrayImage) -> SiftDescriptors {
        descriptors_with(
            &self.kernels,
            &reference.data,
            reference.width,
            reference.height,
            Stage::Final,
        )
    }

    fn pair_cost(&self, reference: &GrayImage, prepared: &SiftDescriptors, source: &WarpedSource, out: &mut [f32]) {
        let (w, h) = (reference.width, reference.height);
        assert_eq!(out.len(), w * h, "SIFT pair cost buffer");
        assert_eq!((prepared.width, prepared.height), (w, h), "SIFT reference descriptors");
        let warped = source.warp_all();
        let grads = Gradients::new(&warped, w, h);
        let mut scratch = RowScratch::new(&self.kernels, w);
        let mut row = vec![0.0f32; DESCRIPTOR_LEN * w];
        let mut valid = vec![false; w];
        for (y, o) in out.chunks_exact_mut(w.max(1)).enumerate() {
            // Only pixels the reference can score are worth a descriptor.
            for (v, &r) in valid.iter_mut().zip(&prepared.valid[y * w..(y + 1) * w]) {
                *v = r;
            }
            descriptor_row(
                &self.kernels,
                &grads,
                y,
                Stage::Final,
                &mut scratch,
                &mut row,
                &mut valid,
            );
            let reference_row = &prepared.data[y * DESCRIPTOR_LEN * w..(y + 1) * DESCRIPTOR_LEN * w];
            distance_row(&row, reference_row, &valid, &mut scratch.acc, o);
        }
    }
}

/// Dense descriptors of a whole image: `data[(y·128 + e)·W + x]` (entry-major per row, so the
/// per-pixel arithmetic runs along x) and whether each pixel has one.
#[derive(Clone, Debug)]
pub struct SiftDescriptors {
    pub width: usize,
    pub height: usize,
    pub stage: Stage,
    /// [H, 128, W]
    pub data: Vec<f32>,
    /// [H·W]: the patch holds only valid samples (and, past [`Stage::Raw`], is not flat).
    pub valid: Vec<bool>,
}

impl SiftDescriptors {
    /// The descriptor of pixel (x, y) in Lowe's order `(j·4 + i)·8 + b`, None without one.
    pub fn get(&self, x: usize, y: usize) -> Option<[f32; DESCRIPTOR_LEN]> {
        if !self.valid[y * self.width + x] {
            return None;
        }
        let base = y * DESCRIPTOR_LEN * self.width + x;
        Some(std::array::from_fn(|e| self.data[base + e * self.width]))
    }
}

/// SIFT descriptors of every pixel of a W×H image (row-major grey values, NaN = invalid
/// sample, as [`WarpedSource::warp_all`] gives), over `patch`×`patch` patches; rows in parallel.
pub fn dense_descriptors(
    image: &[f32],
    width: usize,
    height: usize,
    patch: usize,
    stage: Stage,
) -> crate::Result<SiftDescriptors> {
    assert_eq!(image.len(), width * height, "SIFT image size");
    Ok(descriptors_with(&Kernels::new(patch)?, image, width, height, stage))
}

fn descriptors_with(kernels: &Kernels, image: &[f32], w: usize, h: usize, stage: Stage) -> SiftDescriptors {
    let grads = Gradients::new(image, w, h);
    let mut data = vec![0.0f32; DESCRIPTOR_LEN * w * h];
    let mut valid = vec![true; w * h];
    if w > 0 {
        data.par_chunks_mut(DESCRIPTOR_LEN * w)
            .zip(valid.par_chunks_mut(w))
            .enumerate()
            .for_each_init(
                || RowScratch::new(kernels, w),
                |scratch, (y, (row, valid))| descriptor_row(kernels, &grads, y, stage, scratch, row, valid),
            );
    }
    SiftDescriptors {
        width: w,
        height: h,
        stage,
        data,
        valid,
    }
}

/// The separable patch weights: for cell c along one axis, `weights[c][t]` is the weight of
/// patch offset `lo[c] + t` (0 ≤ offset < P), Gaussian × tent, with only the nonzero taps kept.
#[derive(Clone, Debug)]
struct Kernels {
    patch: usize,
    /// Patch pixels before the centre pixel (P/2).
    before: usize,
    lo: [usize; CELLS],
    weights: [Vec<f32>; CELLS],
}

impl Kernels {
    fn new(patch: usize) -> crate::Result<Self> {
        if patch < MIN_PATCH {
            return Err(crate::Error::config(format!(
                "SIFT patch must be at least {MIN_PATCH} pixels (one per cell), got {patch}"
            )));
        }
        let p = patch as f64;
        let (cell, sigma) = (p / CELLS as f64, p / 2.0);
        let mut lo = [0; CELLS];
        let weights = std::array::from_fn(|c| {
            let taps: Vec<(usize, f32)> = (0..patch)
                .filter_map(|k| {
                    let d = k as f64 - (p - 1.0) / 2.0;
                    let tent = 1.0 - (d / cell + 1.5 - c as f64).abs();
                    (tent > 0.0).then(|| (k, ((-d * d / (2.0 * sigma * sigma)).exp() * tent) as f32))
                })
                .collect();
            lo[c] = taps.first().map_or(0, |t| t.0);
            taps.into_iter().map(|t| t.1).collect()
        });
        Ok(Kernels {
            patch,
            before: patch / 2,
            lo,
            weights,
        })
    }
}

/// Per-image gradient data: the 8 orientation-bin images and an integral image of the pixels
/// whose gradient is undefined (a NaN in the stencil).
struct Gradients {
    width: usize,
    height: usize,
    /// [8, H, W]
    bins: Vec<f32>,
    /// [(H+1)·(W+1)]: invalid pixels above-left of each corner.
    invalid: Vec<u32>,
}

impl Gradients {
    fn new(image: &[f32], w: usize, h: usize) -> Self {
        let mut bins = vec![0.0f32; BINS * w * h];
        let mut invalid = vec![0u32; (w + 1) * (h + 1)];
        let plane = w * h;
        let tau = std::f32::consts::TAU;
        for y in 0..h {
            let (up, down) = (y.saturating_sub(1), (y + 1).min(h - 1));
            let mut run = 0u32;
            for x in 0..w {
                let (left, right) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let at = |xx: usize, yy: usize| image[yy * w + xx];
                let (c, l, r, u, d) = (at(x, y), at(left, y), at(right, y), at(x, up), at(x, down));
                let bad = c.is_nan() || l.is_nan() || r.is_nan() || u.is_nan() || d.is_nan();
                run += bad as u32;
                invalid[(y + 1) * (w + 1) + x + 1] = invalid[y * (w + 1) + x + 1] + run;
                if bad {
                    continue;
                }
                let (gx, gy) = (0.5 * (r - l), 0.5 * (d - u));
                let m = (gx * gx + gy * gy).sqrt();
                if m == 0.0 {
                    continue;
                }
                let mut o = gy.atan2(gx) * (BINS as f32 / tau);
                if o < 0.0 {
                    o += BINS as f32;
                }
                let b0 = o.floor();
                let f = o - b0;
                let b0 = (b0 as usize) % BINS;
                let i = y * w + x;
                bins[b0 * plane + i] += m * (1.0 - f);
                bins[((b0 + 1) % BINS) * plane + i] += m * f;
            }
        }
        Gradients {
            width: w,
            height: h,
            bins,
            invalid,
        }
    }

    /// Invalid pixels in columns x0..x1 and rows y0..y1.
    #[inline]
    fn invalid_in(&self, x0: usize, x1: usize, y0: usize, y1: usize) -> u32 {
        let s = self.width + 1;
        self.invalid[y1 * s + x1] + self.invalid[y0 * s + x0] - self.invalid[y0 * s + x1] - self.invalid[y1 * s + x0]
    }
}

/// Block of output pixels the horizontal pass keeps in registers.
const BLOCK: usize = 64;

struct RowScratch {
    /// Vertical-pass rows, zero-padded for the horizontal pass: `[8·4, W_blocks + P + BLOCK]`, the value
    /// of column x at index x + P/2.
    vertical: Vec<f32>,
    stride: usize,
    /// Horizontal-pass output of one kernel, `[W_blocks]`.
    out: Vec<f32>,
    /// Per-pixel accumulator, `[W]`.
    acc: Vec<f32>,
}

impl RowScratch {
    fn new(k: &Kernels, w: usize) -> Self {
        let wb = w.div_ceil(BLOCK) * BLOCK;
        let stride = wb + k.patch + BLOCK;
        RowScratch {
            vertical: vec![0.0; BINS * CELLS * stride],
            stride,
            out: vec![0.0; wb],
            acc: vec![0.0; w],
        }
    }
}

/// Descriptors of row y into `out` ([128, W]) at the given stage. `valid` comes in as the
/// pixels wanted (all true for a whole image) and leaves as the pixels that have a descriptor;
/// entries of the others are unspecified.
fn descriptor_row(
    k: &Kernels,
    g: &Gradients,
    y: usize,
    stage: Stage,
    s: &mut RowScratch,
    out: &mut [f32],
    valid: &mut [bool],
) {
    let (w, h, p, before) = (g.width, g.height, k.patch, k.before);
    // Patch extent clipped to the image: rows y0..y1, columns x0(x)..x1(x).
    let y0 = y.saturating_sub(before);
    let y1 = (y + p - before).min(h);
    let cols = |x: usize| (x.saturating_sub(before), (x + p - before).min(w));
    let mut first = w;
    let mut last = 0;
    for (x, v) in valid.iter_mut().enumerate() {
        if *v {
            let (x0, x1) = cols(x);
            *v = g.invalid_in(x0, x1, y0, y1) == 0;
        }
        if *v {
            first = first.min(x);
            last = x;
        }
    }
    if first > last {
        return;
    }
    // Output columns first..=last read input columns in0..in1.
    let (in0, in1) = (cols(first).0, cols(last).1);
    let stride = s.stride;
    s.vertical.fill(0.0);
    vertical_pass(k, g, y, in0, in1, &mut s.vertical, stride);
    let n = (last + 1 - first).div_ceil(BLOCK) * BLOCK;
    for b in 0..BINS {
        for j in 0..CELLS {
            let v = &s.vertical[(b * CELLS + j) * stride..(b * CELLS + j + 1) * stride];
            for i in 0..CELLS {
                // Output x = first + t reads padded index x − P/2 + offset + P/2 = first + offset + t.
                let src = &v[first + k.lo[i]..];
                horizontal(src, &k.weights[i], &mut s.out[..n]);
                let e = (j * CELLS + i) * BINS + b;
                out[e * w + first..=e * w + last].copy_from_slice(&s.out[..last + 1 - first]);
            }
        }
    }
    if stage != Stage::Raw {
        normalise_row(out, w, first, last, stage, valid, &mut s.acc);
    }
}

multiversion!(fn vertical_pass / vertical_pass_avx2 = vertical_pass_generic(
    k: &Kernels,
    g: &Gradients,
    y: usize,
    in0: usize,
    in1: usize,
    vertical: &mut [f32],
    stride: usize,
));

/// `vertical[(b·4 + j)·stride + x + P/2] = Σ_t K_j(t) · B_b(x, y − P/2 + t)` for x in in0..in1.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn vertical_pass_generic(
    k: &Kernels,
    g: &Gradients,
    y: usize,
    in0: usize,
    in1: usize,
    vertical: &mut [f32],
    stride: usize,
) {
    let (w, h) = (g.width, g.height);
    let plane = w * h;
    for b in 0..BINS {
        for j in 0..CELLS {
            let dst =
                &mut vertical[(b * CELLS + j) * stride + k.before + in0..(b * CELLS + j) * stride + k.before + in1];
            for (t, &wt) in k.weights[j].iter().enumerate() {
                let Some(yy) = (y + k.lo[j] + t).checked_sub(k.before) else {
                    continue;
                };
                if yy >= h {
                    break;
                }
                let src = &g.bins[b * plane + yy * w + in0..b * plane + yy * w + in1];
                for (d, &v) in dst.iter_mut().zip(src) {
                    *d += wt * v;
                }
            }
        }
    }
}

multiversion!(fn horizontal / horizontal_avx2 = horizontal_generic(src: &[f32], weights: &[f32], out: &mut [f32]));

/// `out[t] = Σ_k weights[k] · src[t + k]`, out a multiple of [`BLOCK`] long.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // l indexes the accumulator and the slice alike
fn horizontal_generic(src: &[f32], weights: &[f32], out: &mut [f32]) {
    for (blk, o) in out.chunks_exact_mut(BLOCK).enumerate() {
        let base = blk * BLOCK;
        let mut acc = [0.0f32; BLOCK];
        for (kk, &wt) in weights.iter().enumerate() {
            let s: &[f32; BLOCK] = src[base + kk..base + kk + BLOCK].try_into().unwrap();
            for l in 0..BLOCK {
                acc[l] += wt * s[l];
            }
        }
        o.copy_from_slice(&acc);
    }
}

/// Lowe's normalise → clip → renormalise on the pixels first..=last of a [128, W] row.
fn normalise_row(
    row: &mut [f32],
    w: usize,
    first: usize,
    last: usize,
    stage: Stage,
    valid: &mut [bool],
    acc: &mut [f32],
) {
    let span = first..last + 1;
    let sum_squares = |row: &[f32], acc: &mut [f32]| {
        acc[span.clone()].fill(0.0);
        for e in 0..DESCRIPTOR_LEN {
            for (a, &v) in acc[span.clone()].iter_mut().zip(&row[e * w + first..=e * w + last]) {
                *a += v * v;
            }
        }
    };
    sum_squares(row, acc);
    for x in span.clone() {
        let norm = acc[x].sqrt();
        if norm < MIN_NORM {
            valid[x] = false;
        }
        acc[x] = if valid[x] { 1.0 / norm } else { 0.0 };
    }
    for e in 0..DESCRIPTOR_LEN {
        for (v, &a) in row[e * w + first..=e * w + last].iter_mut().zip(&acc[span.clone()]) {
            *v = (*v * a).min(CLIP);
        }
    }
    if stage == Stage::Clipped {
        return;
    }
    sum_squares(row, acc);
    for x in span.clone() {
        acc[x] = if valid[x] && acc[x] > 0.0 {
            1.0 / acc[x].sqrt()
        } else {
            0.0
        };
    }
    for e in 0..DESCRIPTOR_LEN {
        for (v, &a) in row[e * w + first..=e * w + last].iter_mut().zip(&acc[span.clone()]) {
            *v *= a;
        }
    }
}

/// `out[x] = |d(x) − r(x)|` where both rows ([128, W]) have a descriptor, INFINITY elsewhere.
fn distance_row(row: &[f32], reference: &[f32], valid: &[bool], acc: &mut [f32], out: &mut [f32]) {
    let w = out.len();
    acc.fill(0.0);
    if valid.iter().any(|&v| v) {
        for e in 0..DESCRIPTOR_LEN {
            let (d, r) = (&row[e * w..(e + 1) * w], &reference[e * w..(e + 1) * w]);
            for ((a, &dv), &rv) in acc.iter_mut().zip(d).zip(r) {
                let diff = dv - rv;
                *a += diff * diff;
            }
        }
    }
    for ((o, &a), &v) in out.iter_mut().zip(acc.iter()).zip(valid) {
        *o = if v { a.sqrt() } else { f32::INFINITY };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels_are_gaussian_times_tent_and_cover_the_patch() {
        let k = Kernels::new(64).unwrap();
        // Cell 0: offsets d = −31.5 ..< −8 (tent zero at d = −8), i.e. taps 0..=23.
        assert_eq!((k.lo[0], k.weights[0].len()), (0, 24));
        assert_eq!((k.lo[1], k.weights[1].len()), (8, 32));
        // Within the inner cells the tents sum to 1: Σ_c K_c = G.
        for t in 0..64 {
            let sum: f32 = (0..CELLS)
                .filter(|&c| t >= k.lo[c] && t < k.lo[c] + k.weights[c].len())
                .map(|c| k.weights[c][t - k.lo[c]])
                .sum();
            let d = t as f64 - 31.5;
            let g = (-d * d / (2.0 * 32.0 * 32.0)).exp() as f32;
            if (8..56).contains(&t) {
                assert!((sum - g).abs() < 1e-6, "{t}: {sum} vs {g}");
            }
        }
        assert!(Kernels::new(3).is_err());
    }

    #[test]
    fn flat_and_invalid_patches_have_no_descriptor() {
        let (w, h) = (20, 16);
        let mut img = vec![100.0f32; w * h];
        let flat = dense_descriptors(&img, w, h, 8, Stage::Final).unwrap();
        assert!(flat.valid.iter().all(|&v| !v));
        for (i, v) in img.iter_mut().enumerate() {
            *v = (i % 7) as f32 * 10.0;
        }
        img[5 * w + 10] = f32::NAN;
        let d = dense_descriptors(&img, w, h, 8, Stage::Final).unwrap();
        // Patch of (x, y) spans x−4..=x+3; the NaN's stencil spans 9..=11 × 4..=6.
        assert!(d.get(10, 5).is_none() && d.get(6, 5).is_none() && d.get(14, 1).is_none());
        assert!(d.get(15, 5).is_none() && d.get(10, 10).is_none());
        assert!(d.get(5, 5).is_some() && d.get(16, 5).is_some() && d.get(10, 11).is_some());
    }
}
