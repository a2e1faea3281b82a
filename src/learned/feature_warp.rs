//! Feature warping (`--feature-warp`, beyond the paper): each source's branch runs once per
//! depth map, on the source image in its own frame, and every plane samples those features at
//! the plane-warped position, as MVSNet does, instead of warping the source image and running
//! the branch again for every plane (the paper's way, the exact sweep).
//!
//! Why: the branch is 37 % of an exact sweep's FLOPs and about a third of a cascade's time
//! (`--prune`), all of it spent on the sources, plane after plane. With feature warping a
//! source costs one branch per depth map and 4 · C multiply-adds per pixel and plane.
//!
//! What changes: for a plane whose warp is a translation by a multiple of 1/S pixel (S =
//! `--feature-warp S`, the map's positions per pixel and axis; a rectified rig at such a
//! disparity) the scores are the exact sweep's; otherwise the branch sees the source's own
//! pixel grid, unrotated and unscaled, and its features are bilinearly interpolated, where the
//! exact sweep resamples the image and runs the branch on that. Only the dense
//! (`pool = false`) networks: the pooled ones' features lie on a stride-4 grid.
//!
//! Memory: S² maps of (W + 2r)·(H + 2r)·C₂ floats per source (r = the branch's half window;
//! 22 MB per source for the 463×370 sample with the shipped net at S = 1).

use crate::error::{Error, Result};
use crate::learned::data::NormalizedImage;
use crate::learned::host_net::{HostNet, HostScratch};
use crate::sweep::homography::apply;
use nalgebra::Matrix3;
use rayon::prelude::*;

/// Output rows of the branch per parallel task when a source's features are computed (bounds
/// the im2col buffers: ~16 · (W + 8) · 400 floats for the shipped net).
const STRIP_ROWS: usize = 16;

/// One source's branch features at every pixel, with a margin, plus the features of a window
/// that lies wholly outside the image.
pub struct SourceFeatures {
    /// Feature-map side = image side + 2 · `margin`; pixel (x, y) of the image is map position
    /// (x + margin, y + margin).
    w: usize,
    h: usize,
    margin: usize,
    /// Positions per source pixel along each axis: with 2 the map also holds the branch at the
    /// half-pixel shifts (the image bilinearly resampled there first, as the exact warp does).
    sub: usize,
    channels: usize,
    /// Channels-last  // [h · w, C]
    data: Vec<f32>,
    /// The branch of an all-zero window (the normalised mean, as windows beyond the image read). // [C]
    outside: Vec<f32>,
}

impl SourceFeatures {
    /// The branch of `net` at every pixel of `image` and `radius` pixels beyond, where
    /// `radius` = the branch's half window: farther out every window reads only zeros and the
    /// features equal [`Self::outside`].
    pub fn compute(net: &HostNet, image: &NormalizedImage, subdivision: usize) -> Result<Self> {
        let radius = net
            .branch_radius()
            .ok_or_else(|| Error::config("--feature-warp needs a dense network (pool = false)"))?;
        if subdivision == 0 {
            return Err(Error::config("--feature-warp S: S must be ≥ 1"));
        }
        let (iw, ih) = (image.image.width, image.image.height);
        let margin = radius;
        let (cw, ch) = (iw + 2 * margin, ih + 2 * margin); // one phase's map
        let c = net.feature_channels();
        let sub = subdivision;
        let (w, h) = (cw * sub, ch * sub);
        let mut data = vec![0f32; w * h * c];
        let mut phase = vec![0f32; cw * ch * c];
        for py in 0..sub {
            for px in 0..sub {
                let (dx, dy) = (px as f64 / sub as f64, py as f64 / sub as f64);
                branch_map(net, image, radius, (dx, dy), cw, &mut phase); // [ch, cw, C]
                // Phase (px, py) is every sub-th position of the fine map, from (px, py).
                data.par_chunks_mut(w * c)
                    .skip(py)
                    .step_by(sub)
                    .zip(phase.par_chunks(cw * c))
                    .for_each(|(fine, coarse)| {
                        for (x, f) in coarse.chunks(c).enumerate() {
                            let at = (x * sub + px) * c;
                            fine[at..at + c].copy_from_slice(f);
                        }
                    });
            }
        }
        let mut outside = Vec::new();
        let window = 2 * radius + 1;
        net.branch(
            &vec![0.0; window * window],
            window,
            window,
            &mut outside,
            &mut HostScratch::default(),
        ); // [1, C]
        Ok(SourceFeatures {
            w,
            h,
            margin,
            sub,
            channels: c,
            data,
            outside,
        })
    }

    /// The features at source position (u, v) (pixel coordinates), bilinear between the four
    /// neighbouring pixels' features; a neighbour beyond the margin contributes [`Self::outside`].
    #[inline]
    pub fn sample_into(&self, u: f64, v: f64, out: &mut [f32]) {
        let Some(([a, b, d, e], [wa, wb, wd, we])) = self.taps(u, v) else {
            out.copy_from_slice(&self.outside);
            return;
        };
        // Zipped, not indexed: no bounds checks, so the loop vectorises.
        for ((((o, &a), &b), &d), &e) in out[..self.channels].iter_mut().zip(a).zip(b).zip(d).zip(e) {
            *o = wa * a + wb * b + wd * d + we * e;
        }
    }

    /// For each position q of `positions` in a `fw`-wide fused map whose position (i, j) is
    /// reference pixel `origin` + (i, j): the features where `hom` takes that pixel, f added to
    /// the first half of `fused`'s row q `[·, 2·C]` and f² to its second (the mean-variance
    /// fusion's sums), with no round trip through a feature row.
    pub fn accumulate_warped(
        &self,
        hom: &Matrix3<f64>,
        positions: &[u32],
        fw: usize,
        origin: (f64, f64),
        fused: &mut [f32],
    ) {
        accumulate_dispatch(self, hom, positions, fw, origin, fused);
    }

    /// [`Self::sample_into`]'s features f added to `sum` and f² to `squares`.
    #[inline(always)]
    fn accumulate_into(&self, u: f64, v: f64, sum: &mut [f32], squares: &mut [f32]) {
        let Some(([a, b, d, e], [wa, wb, wd, we])) = self.taps(u, v) else {
            for ((s, s2), &f) in sum.iter_mut().zip(squares.iter_mut()).zip(&self.outside) {
                *s += f;
                *s2 += f * f;
            }
            return;
        };
        let c = self.channels;
        for (((((s, s2), &a), &b), &d), &e) in sum[..c].iter_mut().zip(&mut squares[..c]).zip(a).zip(b).zip(d).zip(e) {
            let f = wa * a + wb * b + wd * d + we * e;
            *s += f;
            *s2 += f * f;
        }
    }

    /// The four neighbours' feature rows of source position (u, v) and their bilinear weights;
    /// None at a non-finite position (every feature then [`Self::outside`]).
    #[inline(always)]
    fn taps(&self, u: f64, v: f64) -> Option<([&[f32]; 4], [f32; 4])> {
        let c = self.channels;
        let sub = self.sub as f64;
        let (x, y) = ((u + self.margin as f64) * sub, (v + self.margin as f64) * sub);
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        let weights = [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy];
        if x0 >= 0.0 && y0 >= 0.0 && x0 + 1.0 < self.w as f64 && y0 + 1.0 < self.h as f64 {
            // All four inside the map (nearly every sample): one index, no per-tap checks.
            let i = (y0 as usize * self.w + x0 as usize) * c;
            let below = i + self.w * c;
            let [a, b] = [&self.data[i..i + c], &self.data[i + c..i + 2 * c]];
            let [d, e] = [&self.data[below..below + c], &self.data[below + c..below + 2 * c]];
            return Some(([a, b, d, e], weights));
        }
        let row = |xi: f64, yi: f64| -> &[f32] {
            if xi >= 0.0 && yi >= 0.0 && xi < self.w as f64 && yi < self.h as f64 {
                let i = yi as usize * self.w + xi as usize;
                &self.data[i * c..(i + 1) * c]
            } else {
                &self.outside
            }
        };
        Some((
            [
                row(x0, y0),
                row(x0 + 1.0, y0),
                row(x0, y0 + 1.0),
                row(x0 + 1.0, y0 + 1.0),
            ],
            weights,
        ))
    }
}

crate::sweep::simd::multiversion!(fn accumulate_dispatch / accumulate_avx2 = accumulate_warped(features: &SourceFeatures, hom: &Matrix3<f64>, positions: &[u32], fw: usize, origin: (f64, f64), fused: &mut [f32]));

/// [`SourceFeatures::accumulate_warped`], compiled twice (AVX2 + FMA and baseline): the
/// bilinear taps and sums vectorise 8 wide, and `floor` is an instruction, not a libm call.
#[inline(always)]
fn accumulate_warped(
    features: &SourceFeatures,
    hom: &Matrix3<f64>,
    positions: &[u32],
    fw: usize,
    origin: (f64, f64),
    fused: &mut [f32],
) {
    let c = features.channels;
    for &q in positions {
        let (x, y) = (origin.0 + (q as usize % fw) as f64, origin.1 + (q as usize / fw) as f64);
        let (u, v) = apply(hom, x, y);
        let (sum, squares) = fused[q as usize * 2 * c..(q as usize + 1) * 2 * c].split_at_mut(c);
        features.accumulate_into(u, v, sum, squares);
    }
}

/// The branch at image positions (x + dx, y + dy) for x = −margin .. width + margin (and y
/// alike, `margin` = `radius`), the image bilinearly sampled as the exact sweep's warp does
/// (`dx = dy = 0`: its pixels) → `out` `[h, cw, C]`, computed in parallel strips of rows.
fn branch_map(net: &HostNet, image: &NormalizedImage, radius: usize, (dx, dy): (f64, f64), cw: usize, out: &mut [f32]) {
    let c = net.feature_channels();
    let pad = 2 * radius; // input pixels left of / above the map's first position
    let input_w = cw + 2 * radius;
    out.par_chunks_mut(STRIP_ROWS * cw * c).enumerate().for_each_init(
        || (HostScratch::default(), Vec::new(), Vec::new()),
        |(scratch, input, features), (strip, dst)| {
            let rows = dst.len() / (cw * c); // [rows, cw, C]
            let input_h = rows + 2 * radius;
            input.clear();
            input.extend((0..input_h).flat_map(|j| {
                let y = (strip * STRIP_ROWS + j) as isize - pad as isize;
                // At integer positions the bilinear sample is the pixel itself (0 outside).
                (0..input_w).map(move |i| image.sample((i as isize - pad as isize) as f64 + dx, y as f64 + dy))
            })); // [input_h, input_w]
            let (fw, fh) = net.branch(input, input_w, input_h, features, scratch); // [rows·cw, C]
            debug_assert_eq!((fw, fh), (cw, rows));
            dst.copy_from_slice(&features[..rows * cw * c]);
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gray_image::GrayImage;
    use crate::learned::model::{BranchConfig, MultiPatchNetConfig};
    use burn::prelude::*;

    /// A small dense net with random weights and a textured image.
    fn fixture() -> (HostNet, NormalizedImage) {
        let device = Device::flex();
        device.seed(3);
        let config = MultiPatchNetConfig::new()
            .with_branch(BranchConfig::new().with_channels1(4).with_channels2(8).with_pool(false))
            .with_head_channels(8)
            .with_head_kernel(3)
            .with_views(3);
        let model = config.init(&device);
        let net = HostNet::new(&model, &config).expect("host net");
        let (w, h) = (37, 29);
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                (x * 0.7).sin() * 40.0 + (y * 1.3).cos() * 30.0 + ((x * y) * 0.05).sin() * 20.0 + 128.0
            })
            .collect();
        (net, NormalizedImage::new(&GrayImage::from_vec(w, h, data)))
    }

    #[test]
    fn features_at_pixels_are_the_branch_of_their_window() {
        let (net, image) = fixture();
        let f = SourceFeatures::compute(&net, &image, 1).expect("features");
        let r = net.branch_radius().expect("dense") as isize;
        let window = (2 * r + 1) as usize;
        let c = net.feature_channels();
        let mut scratch = HostScratch::default();
        let (mut got, mut want) = (vec![0f32; c], Vec::new());
        // Inside, at the border, in the margin and beyond it (outside features).
        for &(x, y) in &[
            (10isize, 7isize),
            (0, 0),
            (36, 28),
            (-3, 5),
            (40, 30),
            (-9, -9),
            (50, 3),
        ] {
            let input: Vec<f32> = (-r..=r)
                .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
                .map(|(dx, dy)| image.sample((x + dx) as f64, (y + dy) as f64))
                .collect();
            net.branch(&input, window, window, &mut want, &mut scratch);
            f.sample_into(x as f64, y as f64, &mut got);
            for (a, b) in got.iter().zip(&want) {
                assert!((a - b).abs() <= 1e-5, "({x}, {y}): {a} vs {b}");
            }
        }
        // Half way between two pixels: their mean.
        let (mut a, mut b) = (vec![0f32; c], vec![0f32; c]);
        f.sample_into(12.0, 9.0, &mut a);
        f.sample_into(13.0, 9.0, &mut b);
        f.sample_into(12.5, 9.0, &mut got);
        for i in 0..c {
            assert!((got[i] - (a[i] + b[i]) / 2.0).abs() <= 1e-6);
        }
    }
}
