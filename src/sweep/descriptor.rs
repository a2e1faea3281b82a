//! The learned descriptor as a pairwise plane-sweep cost (`--similarity descriptor --model
//! FILE`): the paper's LIFT row (Hartmann et al. 2017, Table 1) with our own trained
//! descriptor ([`crate::learned::descriptor`]; LIFT's weights cannot be fetched here). The pair
//! cost of a pixel is the Euclidean distance, in [0, 2], between the reference's descriptor and
//! the warped source's at that pixel; [`super::consensus`] combines the pairs.
//!
//! # Patches
//!
//! As in training ([`crate::learned::data`]): each view is normalised as the network reads it
//! ([`NormalizedImage::for_net`]) and a pixel's P×P patch covers x − P/2 + i, y − P/2 + j
//! (i, j < P), read through the plane homography with [`warp_window`]'s bilinear sampling and
//! 0 (the normalised mean) outside the image, so border patches are scored exactly like the
//! partly outside training patches. A pair has no score (`INFINITY`) where the pixel itself
//! warps outside the source, as for the learned cost.
//!
//! # Dense computation
//!
//! The network is convolutional up to its linear layer, and the linear layer over the last
//! s×s map is a convolution too. A stride-2 pooling makes the per-patch net see only every
//! other position of the layer below, so run on a whole image at stride 1 the same weights
//! need dilated ("à trous") layers: conv 1 (dilation 1) → 2×2 max-pool at stride 1 → conv 2
//! with dilation 2 → 2×2 max-pool of dilation 2 → the linear layer as an s×s convolution of
//! dilation 4. Each layer runs once per pixel, and the output at every pixel equals the
//! per-patch network's (tests/sweep_descriptor.rs checks ≤ 1e-4). Per pixel that is
//! [`DescriptorNetConfig::dense_macs_per_pixel`] multiply-adds (21 k for the shipped 16×16
//! net, 84 % of them the linear layer) against ~150 k for the patch cut out and run alone.
//!
//! Each layer is im2col of one output row and a single-threaded GEMM ([`matmul`], as the
//! learned sweep's host engine), on bands of [`BAND_ROWS`] output rows (the band's input is
//! P − 1 rows taller), so memory per call is a few MB. The reference's descriptors are computed
//! once per depth map (bands in parallel) and kept, W·H·D·4 bytes (128-d: 50 MB at 348×278,
//! 200 MB at 695×555); a source's per plane band by band, each band's distances taken at once.
//! The sweep runs planes in parallel.

use crate::error::{Error, Result};
use crate::gray_image::GrayImage;
use crate::learned::data::{NormalizedImage, warp_window};
use crate::learned::descriptor::{DescriptorNet, DescriptorNetConfig, HostTensor, NORM_EPSILON, load_descriptor};
use crate::learned::host_net::{bias_tanh_dispatch, matmul};
use crate::sweep::homography::apply;
use crate::sweep::pairwise::PairwiseCost;
use crate::sweep::warp::WarpedSource;
use burn::prelude::*;
use nalgebra::Matrix3;
use rayon::prelude::*;
use std::path::Path;

/// Output rows per band of the dense forward.
pub const BAND_ROWS: usize = 32;

/// One layer as a GEMM operand: a k×k convolution of dilation `dilation`.
#[derive(Clone, Debug)]
struct Layer {
    k: usize,
    dilation: usize,
    cin: usize,
    cout: usize,
    /// `[k·k·cin, cout]`, rows in (ky, kx, c) order: the im2col row layout of a channels-last map.
    weight: Vec<f32>,
    bias: Vec<f32>, // [cout]
}

impl Layer {
    /// From burn's convolution weight `[cout, cin, k, k]`.
    fn conv(t: &HostTensor, dilation: usize) -> Result<Self> {
        let &[cout, cin, k, kw] = t.dims.as_slice() else {
            return Err(Error::config(format!("convolution weight of shape {:?}", t.dims)));
        };
        if k != kw || t.bias.len() != cout {
            return Err(Error::config(format!("convolution weight of shape {:?}", t.dims)));
        }
        let mut weight = vec![0f32; k * k * cin * cout];
        for o in 0..cout {
            for c in 0..cin {
                for ky in 0..k {
                    for kx in 0..k {
                        weight[((ky * k + kx) * cin + c) * cout + o] = t.values[((o * cin + c) * k + ky) * k + kx];
                    }
                }
            }
        }
        Ok(Layer {
            k,
            dilation,
            cin,
            cout,
            weight,
            bias: t.bias.clone(),
        })
    }

    /// From burn's linear weight `[cin·s·s, d]` (inputs flattened in (c, y, x) order) read as an
    /// s×s convolution.
    fn linear(t: &HostTensor, cin: usize, s: usize, dilation: usize) -> Result<Self> {
        let &[din, d] = t.dims.as_slice() else {
            return Err(Error::config(format!("linear weight of shape {:?}", t.dims)));
        };
        if din != cin * s * s || t.bias.len() != d {
            return Err(Error::config(format!(
                "linear weight of shape {:?}, expected [{}, ·]",
                t.dims,
                cin * s * s
            )));
        }
        let mut weight = vec![0f32; din * d];
        for c in 0..cin {
            for ky in 0..s {
                for kx in 0..s {
                    let src = ((c * s + ky) * s + kx) * d;
                    let dst = ((ky * s + kx) * cin + c) * d;
                    weight[dst..dst + d].copy_from_slice(&t.values[src..src + d]);
                }
            }
        }
        Ok(Layer {
            k: s,
            dilation,
            cin,
            cout: d,
            weight,
            bias: t.bias.clone(),
        })
    }

    /// Rows lost by this layer: dilation·(k − 1).
    fn span(&self) -> usize {
        self.dilation * (self.k - 1)
    }

    /// The convolution (no bias) of the channels-last map `input` `[ih, iw, cin]` → `out`
    /// `[ih − span, iw − span, cout]`, one output row per GEMM; returns (oh, ow).
    fn forward(&self, input: &[f32], ih: usize, iw: usize, out: &mut Vec<f32>, cols: &mut Vec<f32>) -> (usize, usize) {
        let (oh, ow) = (ih - self.span(), iw - self.span());
        let (k, d, cin, cout) = (self.k, self.dilation, self.cin, self.cout);
        let kk = k * k * cin;
        out.resize(oh * ow * cout, 0.0);
        cols.resize(ow * kk, 0.0);
        for (y, dst) in out.chunks_exact_mut(ow * cout).enumerate() {
            for (x, row) in cols.chunks_exact_mut(kk).enumerate() {
                for (tap, run) in row.chunks_exact_mut(cin).enumerate() {
                    let (ky, kx) = (tap / k, tap % k);
                    let at = ((y + d * ky) * iw + x + d * kx) * cin;
                    run.copy_from_slice(&input[at..at + cin]);
                }
            }
            matmul(dst, cols, &self.weight, ow, kk, cout); // [ow, cout]
        }
        (oh, ow)
    }
}

/// `tanh(max-pool(x) + bias)` of the channels-last map `[h, w, c]` with a 2×2 window of
/// dilation `d` at stride 1 → `[h − d, w − d, c]`. Max-pool before bias and tanh equals burn's
/// conv + bias → pool → tanh (both are increasing).
fn pool_tanh(
    input: &[f32],
    h: usize,
    w: usize,
    c: usize,
    d: usize,
    bias: &[f32],
    out: &mut Vec<f32>,
) -> (usize, usize) {
    let (oh, ow) = (h - d, w - d);
    out.resize(oh * ow * c, 0.0);
    for y in 0..oh {
        for x in 0..ow {
            let at = |yy: usize, xx: usize| &input[(yy * w + xx) * c..(yy * w + xx + 1) * c];
            let (a, b, p, q) = (at(y, x), at(y, x + d), at(y + d, x), at(y + d, x + d));
            let o = &mut out[(y * ow + x) * c..(y * ow + x + 1) * c];
            for i in 0..c {
                o[i] = a[i].max(b[i]).max(p[i]).max(q[i]);
            }
        }
    }
    bias_tanh_dispatch(out, bias);
    (oh, ow)
}

/// Per-thread buffers of the dense forward (grown on first use).
#[derive(Default)]
struct Scratch {
    input: Vec<f32>, // the band's patches' pixels [R + P − 1, W + P − 1]
    a: Vec<f32>,     // a layer's output
    b: Vec<f32>,     // the next one's
    cols: Vec<f32>,  // im2col rows of one output row
    desc: Vec<f32>,  // the band's descriptors [R·W, D]
}

/// A [`DescriptorNet`]'s weights laid out for the dense forward (see the module docs).
#[derive(Clone, Debug)]
pub struct DenseDescriptor {
    config: DescriptorNetConfig,
    conv1: Layer,
    conv2: Layer,
    linear: Layer,
}

impl DenseDescriptor {
    pub fn new(model: &DescriptorNet, config: &DescriptorNetConfig) -> Result<Self> {
        let w = model.weights()?;
        let conv1 = Layer::conv(&w.conv1, 1)?;
        let conv2 = Layer::conv(&w.conv2, 2)?;
        let linear = Layer::linear(&w.linear, conv2.cout, config.final_side(), 4)?;
        let fits = conv1.cin == 1
            && conv1.k == config.kernel1
            && conv2.cin == conv1.cout
            && conv2.k == config.kernel2
            && linear.cout == config.dimension;
        if !fits {
            return Err(Error::config(format!(
                "the descriptor's layers do not have the shapes model.json describes ({config:?})"
            )));
        }
        Ok(DenseDescriptor {
            config: config.clone(),
            conv1,
            conv2,
            linear,
        })
    }

    pub fn config(&self) -> &DescriptorNetConfig {
        &self.config
    }

    /// Descriptors of reference rows `y0 .. y0 + rows` of a `width`-wide grid, of `image` seen
    /// through `h` (None: the image itself) → `s.desc` `[rows·width, D]`, unit length.
    fn band(
        &self,
        image: &NormalizedImage,
        h: Option<&Matrix3<f64>>,
        y0: usize,
        rows: usize,
        width: usize,
        s: &mut Scratch,
    ) {
        let p = self.config.patch;
        let half = (p / 2) as f64;
        let (ih, iw) = (rows + p - 1, width + p - 1);
        s.input.resize(ih * iw, 0.0);
        warp_window(image, h, -half, y0 as f64 - half, iw, ih, &mut s.input); // [ih, iw]
        let (h1, w1) = self.conv1.forward(&s.input, ih, iw, &mut s.a, &mut s.cols); // [ih−k1+1, ·, c1]
        let (h1, w1) = pool_tanh(&s.a, h1, w1, self.conv1.cout, 1, &self.conv1.bias, &mut s.b); // [· − 1, ·, c1]
        let (h2, w2) = self.conv2.forward(&s.b, h1, w1, &mut s.a, &mut s.cols); // [· − 2(k2−1), ·, c2]
        let (h2, w2) = pool_tanh(&s.a, h2, w2, self.conv2.cout, 2, &self.conv2.bias, &mut s.b); // [· − 2, ·, c2]
        let (h3, w3) = self.linear.forward(&s.b, h2, w2, &mut s.desc, &mut s.cols); // [rows, width, D]
        debug_assert_eq!((h3, w3), (rows, width));
        normalize_rows(&mut s.desc, &self.linear.bias);
    }

    /// Descriptors of every pixel of a `width`×`height` reference grid, of `image` seen through
    /// `h` (None: the image itself): `[H·W, D]`, bands in parallel.
    pub fn descriptors(
        &self,
        image: &NormalizedImage,
        h: Option<&Matrix3<f64>>,
        width: usize,
        height: usize,
    ) -> Vec<f32> {
        let dim = self.config.dimension;
        let mut out = vec![0f32; width * height * dim];
        if width == 0 {
            return out;
        }
        out.par_chunks_mut(BAND_ROWS * width * dim)
            .enumerate()
            .for_each_init(Scratch::default, |s, (b, chunk)| {
                let rows = chunk.len() / (width * dim);
                self.band(image, h, b * BAND_ROWS, rows, width, s);
                chunk.copy_from_slice(&s.desc[..chunk.len()]);
            });
        out
    }
}

/// `d ← (d + bias) / ‖d + bias‖` on rows `[·, D]` (the norm as the network's, with ε).
fn normalize_rows(x: &mut [f32], bias: &[f32]) {
    for row in x.chunks_exact_mut(bias.len()) {
        let mut n = 0f32;
        for (v, &b) in row.iter_mut().zip(bias) {
            *v += b;
            n += *v * *v;
        }
        let inv = 1.0 / (n + NORM_EPSILON).sqrt();
        row.iter_mut().for_each(|v| *v *= inv);
    }
}

/// The reference's descriptors, `[H·W, D]`.
pub struct ReferenceDescriptors {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// The learned descriptor's pair cost (see the module docs).
#[derive(Clone, Debug)]
pub struct DescriptorCost {
    net: DenseDescriptor,
}

impl DescriptorCost {
    /// A model written by `mpsim train` on a `[descriptor]` config (`model.bpk` or its run folder).
    pub fn load(path: &Path) -> Result<Self> {
        let (model, config) = load_descriptor(path, &Device::flex())?;
        Self::new(&model, &config)
    }

    pub fn new(model: &DescriptorNet, config: &DescriptorNetConfig) -> Result<Self> {
        Ok(DescriptorCost {
            net: DenseDescriptor::new(model, config)?,
        })
    }

    pub fn config(&self) -> &DescriptorNetConfig {
        self.net.config()
    }

    /// The dense forward itself.
    pub fn dense(&self) -> &DenseDescriptor {
        &self.net
    }

    fn normalized(&self, image: &GrayImage) -> NormalizedImage {
        NormalizedImage::for_net(image, self.config().input_norm())
    }
}

impl PairwiseCost for DescriptorCost {
    type Prepared = ReferenceDescriptors;

    fn name(&self) -> String {
        format!("descriptor-{}", self.config().patch)
    }

    fn prepare(&self, reference: &GrayImage) -> ReferenceDescriptors {
        let (w, h) = (reference.width, reference.height);
        ReferenceDescriptors {
            width: w,
            height: h,
            data: self.net.descriptors(&self.normalized(reference), None, w, h),
        }
    }

    fn pair_cost(
        &self,
        reference: &GrayImage,
        prepared: &ReferenceDescriptors,
        source: &WarpedSource,
        out: &mut [f32],
    ) {
        let (w, h) = (reference.width, reference.height);
        assert_eq!(out.len(), w * h, "descriptor pair cost buffer");
        assert_eq!((prepared.width, prepared.height), (w, h), "descriptor reference");
        // The source normalised as in training (before warping): O(its pixels), against the
        // network's ~21 k multiply-adds per reference pixel.
        let image = self.normalized(source.image);
        let (sw, sh) = ((source.image.width - 1) as f64, (source.image.height - 1) as f64);
        let hom = &source.homography;
        let dim = self.config().dimension;
        let mut s = Scratch::default();
        for y0 in (0..h).step_by(BAND_ROWS) {
            let rows = BAND_ROWS.min(h - y0);
            self.net.band(&image, Some(hom), y0, rows, w, &mut s);
            let reference = &prepared.data[y0 * w * dim..(y0 + rows) * w * dim];
            for (i, o) in out[y0 * w..(y0 + rows) * w].iter_mut().enumerate() {
                let (x, y) = (i % w, y0 + i / w);
                let (u, v) = apply(hom, x as f64, y as f64);
                *o = if u >= 0.0 && v >= 0.0 && u <= sw && v <= sh {
                    distance(&reference[i * dim..(i + 1) * dim], &s.desc[i * dim..(i + 1) * dim])
                } else {
                    f32::INFINITY
                };
            }
        }
    }
}

/// Euclidean distance of two descriptors.
#[inline]
fn distance(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f32>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learned::backend::to_vec;

    /// On a random image (no real data needed), dense descriptors equal the burn network run on
    /// each patch cut by `warp_window`, for every pixel including the borders, with and without
    /// a homography; tests/sweep_descriptor.rs repeats this on Art.
    #[test]
    fn dense_equals_per_patch_on_a_random_image() {
        let device = Device::flex();
        device.seed(7);
        let cfg = DescriptorNetConfig::new()
            .with_channels1(4)
            .with_channels2(8)
            .with_dimension(16);
        let net = cfg.init(&device);
        let dense = DenseDescriptor::new(&net, &cfg).unwrap();
        let (w, h) = (23, 37); // > BAND_ROWS rows: two bands
        let mut seed = 1u32;
        let data = (0..w * h)
            .map(|_| {
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (seed >> 24) as f32
            })
            .collect();
        let image = NormalizedImage::new(&GrayImage::from_vec(w, h, data));
        let hom = Matrix3::new(1.02, 0.01, 1.3, -0.02, 0.98, 0.7, 1e-4, 0.0, 1.0);
        for hm in [None, Some(&hom)] {
            let got = dense.descriptors(&image, hm, w, h);
            let p = cfg.patch;
            let mut patches = vec![0f32; w * h * p * p];
            for (i, patch) in patches.chunks_exact_mut(p * p).enumerate() {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let half = (p / 2) as f64;
                warp_window(&image, hm, x - half, y - half, p, p, patch);
            }
            let x = Tensor::<4>::from_data(TensorData::new(patches, [w * h, 1, p, p]), &device);
            let want = to_vec(net.forward(x)).unwrap();
            let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
            assert!(worst < 1e-4, "homography {}: {worst}", hm.is_some());
        }
    }
}
