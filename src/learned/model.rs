//! The multi-patch similarity network of Hartmann et al. (ICCV 2017, Sec. 3.1): n patches go
//! through one shared ("Siamese") branch, the branch outputs are fused (mean over the views, or
//! concatenation), and a fully convolutional head turns the fused features into two logits
//! (dissimilar, similar). The same definition scores single 32×32 tuples in training and
//! 128×128 tiles (→ 25×25 scores at stride 4) in the sweep.
//!
//! Beyond the paper, the branch may drop its two poolings (`pool = false`): the network then
//! scores every pixel (stride 1) with a small window (e.g. 11×11 for 5×5 kernels and a 3×3 head
//! kernel), the regime in which learned costs beat ZNCC on Middlebury-like scenes (small
//! windows keep depth edges sharp; stride-4 scores must be interpolated across them).
//!
//! Training runs the same parameters through a second, equal formulation
//! ([`MultiPatchNet::forward_train`]) shaped for burn-flex's autodiff on the CPU, where the
//! plain one spends most of its step outside the GEMMs:
//! - burn 0.22 takes a convolution's weight gradient as a convolution whose kernel is the whole
//!   output gradient; for the first layer (one input channel) that is several times slower
//!   than the weight gradient of one matmul on im2col rows, which the host builds from the
//!   untracked patches;
//! - burn's tanh is scalar libm (its backward evaluates tanh again) and its max-pool backward
//!   is a generic scatter, so pool + tanh run in one vectorised host pass and enter the graph
//!   exactly linearised (a gather of the argmax, times the constant 1 − tanh², plus a constant);
//! - the branch runs in chunks of patches whose buffers stay in the caches (the im2col
//!   columns of a whole batch are ~100 MB, and the VM streams those at a fraction of the cache
//!   bandwidth);
//! - the head's convolutions act on 1×1 maps in training, i.e. are plain matmuls (on
//!   transposed activations, so no weight gradient needs a strided copy).
//!
//! Values equal [`MultiPatchNet::forward`] up to float rounding (tanh as a rational
//! approximation, |error| < 4e-7) and so do the gradients (tests below).

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::prelude::*;
use burn::tensor::DType;
use burn::tensor::activation::{relu, tanh};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How the per-view branch outputs are combined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fusion {
    /// Mean over the views: any number of views at test time without retraining.
    Mean,
    /// Channel concatenation in view order: exactly `views` views.
    Concat,
    /// Beyond the paper: mean and variance over the views, concatenated ([mean C | var C]),
    /// any number of views. The variance measures the views' disagreement directly, which the
    /// mean alone only shows through cancellation (MVSNet's variance cost, with the mean kept).
    MeanVar,
}

impl Fusion {
    /// Whether the fusion takes any number of views (mean and mean_var do; concat does not).
    pub fn any_views(self) -> bool {
        matches!(self, Fusion::Mean | Fusion::MeanVar)
    }
}

impl std::fmt::Display for Fusion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Fusion::Mean => "mean",
            Fusion::Concat => "concat",
            Fusion::MeanVar => "mean_var",
        })
    }
}

/// The shared per-patch branch: conv k×k·c1, tanh, max-pool 2, conv k×k·c2, tanh, max-pool 2.
#[derive(Config, Debug)]
pub struct BranchConfig {
    /// Filters of the first convolution (paper: 32).
    #[config(default = 32)]
    pub channels1: usize,
    /// Filters of the second convolution (paper: 64).
    #[config(default = 64)]
    pub channels2: usize,
    /// Kernel side of both convolutions (paper: 5).
    #[config(default = 5)]
    pub kernel: usize,
    /// 2×2 max-pooling after each convolution (paper: yes; scores at stride 4). Without it the
    /// network scores every pixel (stride 1).
    #[config(default = true)]
    pub pool: bool,
}

/// The whole network. `MultiPatchNetConfig::new()` is the paper's model.
#[derive(Config, Debug)]
pub struct MultiPatchNetConfig {
    #[config(default = "BranchConfig::new()")]
    pub branch: BranchConfig,
    /// Width of the two hidden head layers (paper: 2048).
    #[config(default = 2048)]
    pub head_channels: usize,
    /// Kernel side of the first head convolution; with a 32×32 patch the branch leaves 5×5, so
    /// 5 makes one patch tuple give one score.
    #[config(default = 5)]
    pub head_kernel: usize,
    #[config(default = "Fusion::Mean")]
    pub fusion: Fusion,
    /// Views per tuple the network is trained with (fixed for concat, nominal for mean).
    #[config(default = 5)]
    pub views: usize,
    /// Local contrast normalisation window of the input images (0: global; see
    /// [`crate::learned::data::NormalizedImage::for_net`]).
    #[config(default = 0)]
    pub normalization_window: usize,
    /// ε of the local normalisation, grey levels (0–255).
    #[config(default = 4.0)]
    pub normalization_epsilon: f64,
}

impl MultiPatchNetConfig {
    /// Checks the widths; the error names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        use crate::limits::{MAX_BRANCH_CHANNELS, MAX_HEAD_CHANNELS, MAX_KERNEL, MAX_PARAMETERS};
        let b = &self.branch;
        for (key, v, max) in [
            ("channels1", b.channels1, MAX_BRANCH_CHANNELS),
            ("channels2", b.channels2, MAX_BRANCH_CHANNELS),
            ("head_channels", self.head_channels, MAX_HEAD_CHANNELS),
        ] {
            if v == 0 || v > max {
                return Err(format!("{key} = {v} must be in 1..={max}"));
            }
        }
        if b.kernel == 0 || b.kernel.is_multiple_of(2) || b.kernel > MAX_KERNEL {
            return Err(format!("kernel = {} must be odd and in 1..={MAX_KERNEL}", b.kernel));
        }
        if self.head_kernel == 0 || self.head_kernel > MAX_KERNEL {
            return Err(format!(
                "head_kernel = {} must be in 1..={MAX_KERNEL}",
                self.head_kernel
            ));
        }
        self.input_norm().validate()?;
        if self.views < 2 || self.views > 1 + data_prep::sample::MAX_SOURCES {
            return Err(format!("views = {} must be in 2..=9", self.views));
        }
        let params = self.parameter_count();
        if params > MAX_PARAMETERS {
            return Err(format!(
                "the network would have {params} parameters (limit {MAX_PARAMETERS}); narrow channels1/channels2/head_channels"
            ));
        }
        Ok(())
    }

    /// Weights and biases of every layer (u64 arithmetic: no overflow for widths in limits).
    pub fn parameter_count(&self) -> u64 {
        let b = &self.branch;
        let (k, hk) = (
            (b.kernel * b.kernel) as u64,
            (self.head_kernel * self.head_kernel) as u64,
        );
        let (c1, c2, h) = (b.channels1 as u64, b.channels2 as u64, self.head_channels as u64);
        let fused = match self.fusion {
            Fusion::Mean => c2,
            Fusion::Concat => c2 * self.views as u64,
            Fusion::MeanVar => 2 * c2,
        };
        (k + 1) * c1 + (k * c1 + 1) * c2 + (fused * hk + 1) * h + (h + 1) * h + (h + 1) * 2
    }

    /// The input normalisation this network reads.
    pub fn input_norm(&self) -> crate::learned::data::InputNorm {
        crate::learned::data::InputNorm::local(self.normalization_window, self.normalization_epsilon)
    }

    /// Side of the square input that yields exactly one score (32 for the paper's model).
    pub fn patch_size(&self) -> usize {
        let k = self.branch.kernel - 1;
        if self.branch.pool {
            ((self.head_kernel * 2 + k) * 2) + k
        } else {
            self.head_kernel + 2 * k
        }
    }

    /// Output side for a square input of side `input` (0 if too small).
    pub fn output_size(&self, input: usize) -> usize {
        let k = self.branch.kernel - 1;
        let pool = if self.branch.pool { 2 } else { 1 };
        let a = input.saturating_sub(k) / pool;
        let b = a.saturating_sub(k) / pool;
        (b + 1).saturating_sub(self.head_kernel)
    }

    /// Pixels between neighbouring scores of a fully convolutional output (4 with the paper's
    /// two poolings, 1 without).
    pub fn stride(&self) -> usize {
        if self.branch.pool { 4 } else { 1 }
    }

    /// Channels entering the head.
    pub fn fused_channels(&self, views: usize) -> usize {
        match self.fusion {
            Fusion::Mean => self.branch.channels2,
            Fusion::Concat => self.branch.channels2 * views,
            Fusion::MeanVar => 2 * self.branch.channels2,
        }
    }

    /// Multiply-adds ×2 of the branch for one `input`×`input` patch.
    pub fn branch_flops(&self, input: usize) -> f64 {
        let (k, c1, c2) = (self.branch.kernel, self.branch.channels1, self.branch.channels2);
        let pool = if self.branch.pool { 2 } else { 1 };
        let o1 = input + 1 - k;
        let o2 = o1 / pool + 1 - k;
        2.0 * ((o1 * o1 * c1 * k * k) + (o2 * o2 * c2 * c1 * k * k)) as f64
    }

    /// FLOPs of the head (after fusion) for an `out`×`out` score grid.
    pub fn head_flops(&self, out: usize, views: usize) -> f64 {
        let (h, hk) = (self.head_channels, self.head_kernel);
        let per = self.fused_channels(views) * hk * hk * h + h * h + h * 2;
        2.0 * (out * out * per) as f64
    }

    /// Forward FLOPs of one training tuple of `views` patches.
    pub fn tuple_flops(&self, views: usize) -> f64 {
        views as f64 * self.branch_flops(self.patch_size()) + self.head_flops(1, views)
    }

    pub fn init(&self, device: &Device) -> MultiPatchNet {
        let b = &self.branch;
        let conv = |cin, cout, k| Conv2dConfig::new([cin, cout], [k, k]).init(device);
        MultiPatchNet {
            conv1: conv(1, b.channels1, b.kernel),
            conv2: conv(b.channels1, b.channels2, b.kernel),
            pool: b.pool.then(|| MaxPool2dConfig::new([2, 2]).init()),
            head1: conv(self.fused_channels(self.views), self.head_channels, self.head_kernel),
            head2: conv(self.head_channels, self.head_channels, 1),
            head3: conv(self.head_channels, 2, 1),
            fusion: self.fusion,
            views: self.views,
        }
    }
}

#[derive(Module, Debug)]
pub struct MultiPatchNet {
    conv1: Conv2d,
    conv2: Conv2d,
    pool: Option<MaxPool2d>,
    head1: Conv2d,
    head2: Conv2d,
    head3: Conv2d,
    #[module(skip)]
    fusion: Fusion,
    #[module(skip)]
    views: usize,
}

impl MultiPatchNet {
    /// The shared branch (conv, tanh, max-pool, conv, tanh, max-pool) on single-channel patches: [N, 1, S, S] → [N, c2, S', S'].
    pub fn branch(&self, patches: Tensor<4>) -> Tensor<4> {
        let x = self.pooled_tanh(self.conv1.forward(patches)); // [N, c1, (S−4)/2, ·]
        self.pooled_tanh(self.conv2.forward(x)) // [N, c2, ((S−4)/2−4)/2, ·]
    }

    /// tanh after the optional 2×2 max-pool. tanh is increasing, so max-pool(tanh(x)) =
    /// tanh(max-pool(x)) exactly (values and gradients); pooling first evaluates the costly
    /// scalar tanh on 4× fewer elements.
    fn pooled_tanh(&self, x: Tensor<4>) -> Tensor<4> {
        match &self.pool {
            Some(pool) => tanh(pool.forward(x)), // [N, C, h/2, w/2]
            None => tanh(x),                     // [N, C, h, w]
        }
    }

    /// Fuses per-view features [B, n, C, h, w] → [B, C (mean) | n·C (concat) | 2·C (mean_var), h, w].
    pub fn fuse(&self, features: Tensor<5>) -> Tensor<4> {
        let [b, n, c, h, w] = features.dims();
        match self.fusion {
            Fusion::Mean => features.mean_dim(1).reshape([b, c, h, w]),
            Fusion::Concat => features.reshape([b, n * c, h, w]),
            Fusion::MeanVar => {
                let mean = features.clone().mean_dim(1); // [B, 1, C, h, w]
                let var = (features - mean.clone()).powi_scalar(2).mean_dim(1); // [B, 1, C, h, w]
                Tensor::cat(vec![mean, var], 2).reshape([b, 2 * c, h, w]) // [B, 2C, h, w]
            }
        }
    }

    /// Fusion when the reference features are shared by P plane hypotheses (the sweep computes
    /// them once per tile): reference [1, C, h, w] + sources [P, n−1, C, h, w] → [P, C_f, h, w],
    /// identical to [`fuse`](Self::fuse) on the stacked [P, n, C, h, w].
    pub fn fuse_with_reference(&self, reference: Tensor<4>, sources: Tensor<5>) -> Tensor<4> {
        let [p, m, c, h, w] = sources.dims();
        match self.fusion {
            Fusion::Mean => {
                let sum = sources.sum_dim(1).reshape([p, c, h, w]); // [P, C, h, w]
                (sum + reference).div_scalar((m + 1) as f64) // [P, C, h, w] (broadcast ref)
            }
            Fusion::Concat => {
                let r = reference.repeat(&[p, 1, 1, 1]); // [P, C, h, w]
                Tensor::cat(vec![r, sources.reshape([p, m * c, h, w])], 1) // [P, n·C, h, w]
            }
            Fusion::MeanVar => {
                let r = reference.reshape([1, 1, c, h, w]).repeat(&[p, 1, 1, 1, 1]); // [P, 1, C, h, w]
                self.fuse(Tensor::cat(vec![r, sources], 1)) // [P, 2C, h, w]
            }
        }
    }

    /// Head on fused features: [B, C_f, h, w] → logits [B, 2, h−k+1, w−k+1]
    /// (channel 0 = dissimilar, 1 = similar).
    pub fn head(&self, fused: Tensor<4>) -> Tensor<4> {
        let x = relu(self.head1.forward(fused)); // [B, H, h', w']
        let x = relu(self.head2.forward(x)); // [B, H, h', w']
        self.head3.forward(x) // [B, 2, h', w']
    }

    /// Training-shaped forward: tuples of exactly one window each, [B, n, S, S] → logits
    /// [B, 2], on the same parameters as [`forward`](Self::forward) and equal to
    /// `forward(..).reshape([B, 2])` up to float rounding, gradients included (see the module
    /// docs for why it is a separate path). The patches are data: no gradient flows back to
    /// them (a tracked input, or a device other than burn-flex, takes the convolutional path).
    ///
    /// On the first training call this also sets glibc's allocator to keep freed memory (see
    /// `retain_freed_memory`), a process-wide setting.
    pub fn forward_train(&self, patches: Tensor<4>) -> Tensor<2> {
        self.forward_train_chunked(patches, CHUNK_BYTES)
    }

    /// [`forward_train`](Self::forward_train) with the branch's chunk budget in bytes.
    fn forward_train_chunked(&self, patches: Tensor<4>, chunk_bytes: usize) -> Tensor<2> {
        let [b, n, s, _] = patches.dims();
        // The host passes read activations back to the CPU: only for burn-flex. A tracked input
        // (gradient w.r.t. the patches) also takes the convolutional path.
        if patches.is_tracked() || patches.device().inner() != Device::flex() {
            return self.forward(patches).reshape([b, 2]); // [B, 2]
        }
        if self.conv1.weight.val().is_tracked() {
            retain_freed_memory();
        }
        let f = self.branch_train(patches.reshape([b * n, 1, s, s]), chunk_bytes); // [B·n, c2·k·k] in (c, y, x) order
        let [_, d] = f.dims();
        let x = match self.fusion {
            Fusion::Mean => f.reshape([b, n, d]).mean_dim(1).reshape([b, d]), // [B, c2·k·k]
            Fusion::Concat => f.reshape([b, n * d]),                          // [B, n·c2·k·k]
            Fusion::MeanVar => {
                // (c, y, x) order per half: [mean | var] is the conv path's [mean C | var C].
                let f = f.reshape([b, n, d]); // [B, n, c2·k·k]
                let mean = f.clone().mean_dim(1); // [B, 1, c2·k·k]
                let var = (f - mean.clone()).powi_scalar(2).mean_dim(1); // [B, 1, c2·k·k]
                Tensor::cat(vec![mean, var], 2).reshape([b, 2 * d]) // [B, 2·c2·k·k]
            }
        };
        // The head runs on transposed activations (samples in columns): then every weight is a
        // plain left operand and its gradient comes out in the parameter's own layout, where
        // [B, C]·Wᵀ would need a strided copy of each (large) weight gradient in the backward.
        let x = relu(dense_t(&self.head1, x.transpose())); // [H, B]
        let x = relu(dense_t(&self.head2, x)); // [H, B]
        dense_t(&self.head3, x).transpose() // [B, 2]
    }

    /// The branch for training on untracked patches [N, 1, S, S] → [N, c2·s'·s'] in (c, y, x)
    /// order, in chunks of patches whose largest buffer fits a cache budget (see
    /// [`CHUNK_BYTES`]).
    fn branch_train(&self, patches: Tensor<4>, chunk_bytes: usize) -> Tensor<2> {
        let [count, _, s, _] = patches.dims();
        let device = patches.device();
        let [c1, _, k, _] = self.conv1.weight.dims();
        let o1 = s + 1 - k;
        let p1 = if self.pool.is_some() { o1 / 2 } else { o1 };
        let o2 = p1 + 1 - k;
        // Per patch: conv 1's columns and output (and conv 2's im2col inside burn's conv).
        let largest = 4 * (o1 * o1 * (k * k).max(c1)).max(o2 * o2 * k * k * c1);
        let chunk = (chunk_bytes / largest).clamp(1, count);
        let data = patches.into_data();
        let x: &[f32] = data.as_slice().expect("patches are f32");
        let parts: Vec<Tensor<2>> = (0..count)
            .step_by(chunk)
            .map(|start| {
                let n = chunk.min(count - start);
                self.branch_train_chunk(&x[start * s * s..(start + n) * s * s], n, s, &device)
            })
            .collect(); // [n, c2·s'·s'] each
        Tensor::cat(parts, 0) // [N, c2·s'·s']
    }

    /// [`branch_train`](Self::branch_train) on `count` patches S×S (flat host data) →
    /// `[count, c2·s'·s']`. Conv 1 is one matmul on host-built im2col rows (channels-last
    /// output); max-pool and tanh run on the host in one pass and enter the graph through their
    /// exact local derivatives ([`pool_tanh_train`]). Conv 2 is burn's convolution after
    /// pooling (its backward is fast on chunk-sized batches), and without pooling, where the
    /// maps are tiny (7×7 → 3×3 for 11×11 patches) and burn's per-sample GEMMs are small, one
    /// row gather + GEMM over the chunk (measured ~15 % faster there, ~2× slower after pooling).
    fn branch_train_chunk(&self, x: &[f32], count: usize, s: usize, device: &Device) -> Tensor<2> {
        let [c1, _, k, _] = self.conv1.weight.dims();
        let [c2, ..] = self.conv2.weight.dims();
        let pool = self.pool.is_some();

        // Conv 1: the im2col rows of the (untracked) data are built on the host, so the matmul's
        // backward is only the weight gradient, one GEMM over all output pixels (burn's own
        // weight gradient of a 1-channel convolution is several times slower).
        let o1 = s + 1 - k;
        let cols1 = Tensor::<2>::from_data(
            TensorData::new(im2col_single_channel(x, count, s, k), [count * o1 * o1, k * k]),
            device,
        ); // [N·o1·o1, k·k] in (n, y, x) × (ky, kx) order
        let w1 = self.conv1.weight.val().reshape([c1, k * k]).transpose(); // [k·k, c1]
        let y1 = cols1.matmul(w1); // [N·o1·o1, c1] channels-last, bias not added
        let b1 = self.conv1.bias.as_ref();
        if pool {
            let (h1, p1) = pool_tanh_train(y1, b1, [count, o1, c1], Layout::PoolNhwc); // [N, c1·p1·p1]
            let o2 = p1 + 1 - k;
            let y2 = self.conv2.forward(h1.reshape([count, c1, p1, p1])); // [N, c2, o2, o2] with bias
            pool_tanh_train(
                y2.reshape([count, c2 * o2 * o2]),
                None,
                [count, o2, c2],
                Layout::PoolNchw,
            )
            .0 // [N, c2·p2·p2]
        } else {
            let (h1, _) = pool_tanh_train(y1, b1, [count, o1, c1], Layout::Nhwc); // [N·o1·o1, c1]
            let o2 = o1 + 1 - k;
            let idx = Tensor::<1, Int>::from_data(
                TensorData::new(im2col_rows(count, o1, k), [count * o2 * o2 * k * k]),
                (device, DType::I64),
            ); // [N·o2·o2·k·k]
            let cols2 = h1.select(0, idx).reshape([count * o2 * o2, k * k * c1]); // [N·o2·o2, k·k·c1]
            let w2 = self
                .conv2
                .weight
                .val()
                .permute([0, 2, 3, 1])
                .reshape([c2, k * k * c1])
                .transpose(); // [k·k·c1, c2]
            let y2 = cols2.matmul(w2); // [N·o2·o2, c2] channels-last, bias not added
            pool_tanh_train(y2, self.conv2.bias.as_ref(), [count, o2, c2], Layout::NhwcToNchw).0 // [N, c2·o2·o2]
        }
    }

    /// Patches [B, n, S, S] → logits [B, 2, S_out, S_out].
    pub fn forward(&self, patches: Tensor<4>) -> Tensor<4> {
        let [b, n, s, _] = patches.dims();
        let f = self.branch(patches.reshape([b * n, 1, s, s])); // [B·n, c2, s', s']
        let [_, c, h, w] = f.dims();
        self.head(self.fuse(f.reshape([b, n, c, h, w]))) // [B, 2, ·, ·]
    }

    /// This network grown to `to`'s larger branch kernel, every other setting equal: both
    /// branch kernels are zero-padded (centred) and the head is kept. On a window larger by
    /// 2·(k′ − k) the grown network scores exactly what this one scores on the central window,
    /// so training it from here starts at this network's accuracy with a receptive field of
    /// `to.patch_size()` pixels to learn into. Dense networks only (`pool = false`): with the
    /// paper's poolings the shift of the pooling grid breaks the equality.
    pub fn grown_to_kernel(
        self,
        from: &MultiPatchNetConfig,
        to: &MultiPatchNetConfig,
        device: &Device,
    ) -> Result<MultiPatchNet, String> {
        let (k, k2) = (from.branch.kernel, to.branch.kernel);
        let mut same = from.clone();
        same.branch.kernel = k2;
        let json = |c: &MultiPatchNetConfig| serde_json::to_value(c).ok();
        if json(&same) != json(to) {
            return Err("only the branch kernel may differ".into());
        }
        if from.branch.pool || to.branch.pool {
            return Err("growing the kernel keeps the scores only for dense networks (pool = false)".into());
        }
        if k2 <= k {
            return Err(format!("kernel {k2} is not larger than {k}"));
        }
        let mut net = to.init(device);
        net.conv1.weight = Param::from_tensor(pad_kernel(self.conv1.weight.val(), k2)); // [c1, 1, k′, k′]
        net.conv1.bias = self.conv1.bias;
        net.conv2.weight = Param::from_tensor(pad_kernel(self.conv2.weight.val(), k2)); // [c2, c1, k′, k′]
        net.conv2.bias = self.conv2.bias;
        net.head1 = self.head1;
        net.head2 = self.head2;
        net.head3 = self.head3;
        Ok(net)
    }

    pub fn fusion(&self) -> Fusion {
        self.fusion
    }

    /// Views the network was built for (what concat requires).
    pub fn views(&self) -> usize {
        self.views
    }

    /// Whether `n` views can be scored (any n ≥ 2 for mean, exactly `views` for concat).
    pub fn accepts_views(&self, n: usize) -> bool {
        n >= 2 && (self.fusion.any_views() || n == self.views)
    }
}

/// `w` [O, I, k, k] centred in zeros of side `side` (odd, ≥ k): [O, I, side, side].
fn pad_kernel(w: Tensor<4>, side: usize) -> Tensor<4> {
    let [o, i, kh, kw] = w.dims();
    let m = (side - kh) / 2;
    let device = w.device();
    let padded = Tensor::zeros([o, i, side, side], &device).slice_assign([0..o, 0..i, m..m + kh, m..m + kw], w);
    // Through the data: on an autodiff device the parameter must be a fresh leaf.
    Tensor::from_data(padded.into_data(), &device)
}

/// A convolution whose kernel covers its whole input as one matmul with the same parameters,
/// on transposed activations: [C·k·k, B] (rows in (c, y, x) order) → [O, B].
fn dense_t(conv: &Conv2d, x: Tensor<2>) -> Tensor<2> {
    let [o, c, kh, kw] = conv.weight.dims();
    let y = conv.weight.val().reshape([o, c * kh * kw]).matmul(x); // [O, B]
    match &conv.bias {
        Some(bias) => y + bias.val().reshape([o, 1]), // [O, B]
        None => y,
    }
}

/// Byte budget of the largest per-chunk buffer of the training branch. The branch is memory
/// bound (im2col multiplies the maps by k·k, and every buffer is written once and read two or
/// three times forward and backward); chunks whose buffers stay in the caches run those passes
/// several times faster than whole-batch buffers of ~100 MB (measured 25–45 GB/s vs 6 GB/s on
/// the 2-core VM), for a few more graph nodes.
const CHUNK_BYTES: usize = 4 << 20;

/// Makes glibc keep freed memory for reuse instead of returning it to the system (once per
/// process, on the first training forward). A training step allocates and frees the same
/// buffers every step; by default glibc serves large ones with fresh `mmap`s and trims the heap
/// after each step, so every step pays one page fault per 4 KiB it touches again (with the
/// chunked branch ~8k faults and ~10 % of the dense net's step on the 2-core VM; before
/// chunking, with ~100 MB buffers, a third of the step). With mmap and trimming off,
/// allocations stay in the heap. The trainer runs the step on its own thread, whose arena is the
/// main one (worker arenas unmap whole free heaps regardless of the trim threshold); one arena
/// for all threads keeps threads started later there too.
fn retain_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            unsafe extern "C" {
                fn mallopt(param: i32, value: i32) -> i32;
            }
            const M_TRIM_THRESHOLD: i32 = -1;
            const M_MMAP_MAX: i32 = -4;
            const M_ARENA_MAX: i32 = -8;
            // SAFETY: mallopt only changes allocator parameters (glibc serialises it with the
            // allocator's own lock); it has no memory-safety preconditions.
            unsafe {
                mallopt(M_MMAP_MAX, 0);
                mallopt(M_TRIM_THRESHOLD, i32::MAX);
                mallopt(M_ARENA_MAX, 1);
            }
        });
    }
}

/// Host im2col of untracked single-channel patches [N, S, S] (flat) for a valid k×k
/// convolution: `[N·o·o, k·k]`, one row per output pixel in (n, y, x) order with the window in
/// (ky, kx) order, o = S − k + 1.
fn im2col_single_channel(x: &[f32], count: usize, s: usize, k: usize) -> Vec<f32> {
    let o = s + 1 - k;
    let mut cols = vec![0f32; count * o * o * k * k];
    cols.par_chunks_mut(o * o * k * k).enumerate().for_each(|(n, rows)| {
        let patch = &x[n * s * s..(n + 1) * s * s];
        for (j, row) in rows.chunks_exact_mut(k * k).enumerate() {
            let (y, x0) = (j / o, j % o);
            for (ky, r) in row.chunks_exact_mut(k).enumerate() {
                let src = (y + ky) * s + x0;
                r.copy_from_slice(&patch[src..src + k]);
            }
        }
    });
    cols
}

/// Row indices of im2col for a valid k×k convolution of N channels-last maps p×p stored as
/// `[N·p·p, C]`: `[N·o·o · k·k]` in (n, y, x) × (ky, kx) order, o = p − k + 1.
fn im2col_rows(count: usize, p: usize, k: usize) -> Vec<i64> {
    let o = p + 1 - k;
    let mut idx = vec![0i64; count * o * o * k * k];
    idx.par_chunks_mut(o * o * k * k).enumerate().for_each(|(n, rows)| {
        for (j, row) in rows.chunks_exact_mut(k * k).enumerate() {
            let (y, x) = (j / o, j % o);
            for (kk, v) in row.iter_mut().enumerate() {
                *v = ((n * p + y + kk / k) * p + x + kk % k) as i64;
            }
        }
    });
    idx
}

/// Input and output layouts of [`pool_tanh_train`]: maps flat per sample, channels-last
/// (`[N·h·w, C]`, a GEMM's output rows) or channel-major (`[N, C·h·w]`, burn's NCHW).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Layout {
    /// 2×2 max-pool of channels-last maps → channel-major maps.
    PoolNhwc,
    /// 2×2 max-pool of channel-major maps → channel-major maps.
    PoolNchw,
    /// No pooling, channels-last in and out.
    Nhwc,
    /// No pooling, channels-last → channel-major.
    NhwcToNchw,
}

/// `tanh(max-pool(y + bias))` of a convolution output y of `count` maps h×h×C (bias not yet
/// added), for training, in the [`Layout`] given: → (the maps p×p, p), p = h/2 with pooling
/// (floor, as max-pool), else h.
///
/// burn 0.22's tanh is scalar libm and its backward evaluates tanh again, and its max-pool
/// backward is a slow generic path, so both run here in one vectorised host pass that also
/// yields their local derivatives. They enter the graph exactly linearised:
/// `out = z·s + c` with z = gather(y, argmax) + bias (tracked), s = 1 − tanh²(z) and
/// c = tanh(z) − z·s (constants), so `out` = tanh(z) (to one rounding) and ∂out/∂z = s;
/// gather's backward routes the gradient to the argmax like max-pool's. (Adding the bias after
/// the max is exact: the max commutes with adding a per-channel constant.)
fn pool_tanh_train(
    y: Tensor<2>,
    bias: Option<&Param<Tensor<1>>>,
    [count, h, c]: [usize; 3],
    layout: Layout,
) -> (Tensor<2>, usize) {
    let pool = matches!(layout, Layout::PoolNhwc | Layout::PoolNchw);
    let p = if pool { h / 2 } else { h };
    let plane = p * p;
    let total = count * c * plane;
    let device = y.device();
    let bias_host: Vec<f32> = match bias {
        Some(b) => b.val().into_data().try_into_vec().expect("bias is f32"),
        None => vec![0.0; c],
    };
    let data = y.clone().into_data();
    let yv: &[f32] = data.as_slice().expect("activations are f32");
    let mut idx = vec![0i64; if pool { total } else { 0 }];
    let mut z = vec![0f32; total];
    match layout {
        Layout::PoolNhwc | Layout::PoolNchw => {
            // Input element (n, ch, y, x) sits at n·h·h·c + ch·cs + (y·h + x)·ps; one output row
            // (n, ch, py) of p values at a time.
            let (cs, ps) = if layout == Layout::PoolNhwc { (1, c) } else { (h * h, 1) };
            z.par_chunks_mut(p)
                .zip(idx.par_chunks_mut(p))
                .enumerate()
                .with_min_len(64)
                .for_each(|(r, (zr, ir))| {
                    let (n, ch, py) = (r / (c * p), r / p % c, r % p);
                    let base = n * h * h * c + ch * cs + 2 * py * h * ps;
                    for (px, (zv, iv)) in zr.iter_mut().zip(ir.iter_mut()).enumerate() {
                        // The first maximum of the 2×2 window, as max-pool takes it.
                        let a = base + 2 * px * ps;
                        let (mut best, mut v) = (a, yv[a]);
                        for cand in [a + ps, a + h * ps, a + (h + 1) * ps] {
                            if yv[cand] > v {
                                (best, v) = (cand, yv[cand]);
                            }
                        }
                        *iv = best as i64;
                        *zv = v + bias_host[ch];
                    }
                });
        }
        Layout::Nhwc => z
            .par_chunks_mut(c)
            .zip(yv.par_chunks(c))
            .with_min_len(256)
            .for_each(|(zr, yr)| {
                for ((zv, &v), &b) in zr.iter_mut().zip(yr).zip(&bias_host) {
                    *zv = v + b;
                }
            }),
        Layout::NhwcToNchw => z
            .par_chunks_mut(plane)
            .enumerate()
            .with_min_len(16)
            .for_each(|(r, zr)| {
                let (n, ch) = (r / c, r % c);
                for (i, zv) in zr.iter_mut().enumerate() {
                    *zv = yv[(n * plane + i) * c + ch] + bias_host[ch];
                }
            }),
    }
    drop(data);
    let (mut t, mut s, mut cst) = (vec![0f32; total], vec![0f32; total], vec![0f32; total]);
    tanh_parts(&z, &mut t, &mut s, &mut cst);
    // Output: channels-last rows, or per sample (c, y, x); as 3-d for the bias broadcast.
    let (shape, shape3, bias_shape) = match layout {
        Layout::Nhwc => ([count * plane, c], [count * plane, 1, c], [1, 1, c]),
        _ => ([count, c * plane], [count, c, plane], [1, c, 1]),
    };
    if !y.is_tracked() {
        return (Tensor::from_data(TensorData::new(t, shape), &device), p); // values only
    }
    let g: Tensor<3> = match layout {
        Layout::PoolNhwc | Layout::PoolNchw => {
            let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [total]), (&device, DType::I64)); // [total]
            y.reshape([count * h * h * c]).select(0, idx).reshape(shape3) // the argmax values
        }
        Layout::Nhwc => y.reshape(shape3), // [N·h·h, 1, C]
        Layout::NhwcToNchw => y.reshape([count, plane, c]).swap_dims(1, 2), // [N, C, h·h] (a view)
    };
    let z = match bias {
        Some(b) => g + b.val().reshape(bias_shape),
        None => g,
    };
    let s = Tensor::<3>::from_data(TensorData::new(s, shape3), &device);
    let cst = Tensor::<3>::from_data(TensorData::new(cst, shape3), &device);
    ((z * s + cst).reshape(shape), p) // tanh(z), ∂/∂z = 1 − tanh²(z)
}

/// t = tanh(z), s = 1 − t², c = t − z·s elementwise, on the rayon pool.
fn tanh_parts(z: &[f32], t: &mut [f32], s: &mut [f32], c: &mut [f32]) {
    const CHUNK: usize = 1 << 14;
    z.par_chunks(CHUNK)
        .zip(t.par_chunks_mut(CHUNK))
        .zip(s.par_chunks_mut(CHUNK))
        .zip(c.par_chunks_mut(CHUNK))
        .for_each(|(((z, t), s), c)| tanh_parts_dispatch(z, t, s, c));
}

// The AVX2 copy runs 8 lanes where the baseline build has SSE2's 4.
crate::sweep::simd::multiversion!(fn tanh_parts_dispatch / tanh_parts_avx2 = tanh_parts_block(z: &[f32], t: &mut [f32], s: &mut [f32], c: &mut [f32]));

#[inline(always)]
fn tanh_parts_block(z: &[f32], t: &mut [f32], s: &mut [f32], c: &mut [f32]) {
    for (((&z, t), s), c) in z.iter().zip(t).zip(s).zip(c) {
        let v = fast_tanh(z);
        let d = 1.0 - v * v;
        *t = v;
        *s = d;
        *c = v - z * d;
    }
}

/// tanh as a branch-free [13/6] rational function on [−7.905, 7.905] (Eigen's float
/// coefficients), saturating outside: absolute error < 4e-7 everywhere; NaN stays NaN. Shared
/// by the training path and the sweep's host engine, so both compute the same activations.
#[inline(always)]
pub(crate) fn fast_tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    const A: [f32; 7] = [
        4.893_524_6e-3,
        6.372_619_3e-4,
        1.485_722_4e-5,
        5.122_297e-8,
        -8.604_672e-11,
        2.000_188e-13,
        -2.760_768_5e-16,
    ];
    const B: [f32; 4] = [4.893_525e-3, 2.268_434_6e-3, 1.185_347_1e-4, 1.198_258_4e-6];
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = A[6];
    for &a in A[..6].iter().rev() {
        p = p * x2 + a;
    }
    let mut q = B[3];
    for &b in B[..3].iter().rev() {
        q = q * x2 + b;
    }
    x * p / q
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> MultiPatchNetConfig {
        MultiPatchNetConfig::new()
            .with_branch(BranchConfig::new().with_channels1(4).with_channels2(8))
            .with_head_channels(16)
    }

    #[test]
    fn paper_geometry_32_to_1_and_128_to_25() {
        let cfg = MultiPatchNetConfig::new();
        assert_eq!(cfg.patch_size(), 32);
        assert_eq!(cfg.output_size(32), 1);
        assert_eq!(cfg.output_size(128), 25);
        let device = Device::flex();
        let net = tiny().init(&device);
        let out = net.forward(Tensor::zeros([2, 5, 32, 32], &device));
        assert_eq!(out.dims(), [2, 2, 1, 1]);
        let out = net.forward(Tensor::zeros([1, 3, 128, 128], &device));
        assert_eq!(out.dims(), [1, 2, 25, 25]);
    }

    #[test]
    fn grown_kernel_scores_the_central_window_as_before() {
        let device = Device::flex();
        device.seed(9);
        let small = tiny()
            .with_fusion(Fusion::MeanVar)
            .with_head_kernel(3)
            .with_branch(BranchConfig::new().with_channels1(4).with_channels2(8).with_pool(false));
        let mut big = small.clone();
        big.branch.kernel = 7;
        let net = small.init(&device);
        let normal = burn::tensor::Distribution::Normal(0.0, 1.0);
        let patches = Tensor::<4>::random([3, 5, 15, 15], normal, &device); // [B, n, 15, 15]
        let central = patches.clone().slice([0..3, 0..5, 2..13, 2..13]); // [B, n, 11, 11]
        let before = net.forward(central).into_data().try_to_vec::<f32>().unwrap();
        let grown = net.grown_to_kernel(&small, &big, &device).unwrap();
        let after = grown.forward(patches).into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(before.len(), after.len());
        for (a, b) in before.iter().zip(&after) {
            assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "{a} vs {b}");
        }
        let pooled = tiny();
        let mut pooled_big = pooled.clone();
        pooled_big.branch.kernel = 7;
        assert!(
            pooled
                .init(&device)
                .grown_to_kernel(&pooled, &pooled_big, &device)
                .is_err()
        );
        // On the training device the grown weights are fresh leaves that take gradients.
        let train = Device::flex().autodiff();
        let grown = small.init(&train).grown_to_kernel(&small, &big, &train).unwrap();
        let patches = Tensor::<4>::random([2, 5, 15, 15], normal, &train);
        let grads = grown.forward(patches).sum().backward();
        assert_eq!(grown.conv1.weight.grad(&grads).map(|g| g.dims()), Some([4, 1, 7, 7]));
    }

    #[test]
    fn shared_reference_fusion_equals_stacked_forward() {
        let device = Device::flex();
        device.seed(5);
        for fusion in [Fusion::Mean, Fusion::Concat, Fusion::MeanVar] {
            let net = tiny().with_fusion(fusion).with_views(3).init(&device);
            let normal = burn::tensor::Distribution::Normal(0.0, 1.0);
            let r = Tensor::<4>::random([1, 1, 40, 40], normal, &device);
            let s = Tensor::<4>::random([2, 2, 40, 40], normal, &device); // 2 planes × 2 sources
            let stacked = Tensor::cat(vec![r.clone().repeat(&[2, 1, 1, 1]), s.clone()], 1); // [2, 3, 40, 40]
            let a = crate::learned::backend::to_vec(net.forward(stacked)).unwrap();
            let fr = net.branch(r);
            let fs = net.branch(s.reshape([4, 1, 40, 40]));
            let [_, c, h, w] = fs.dims();
            let b = net.head(net.fuse_with_reference(fr, fs.reshape([2, 2, c, h, w])));
            assert_eq!(b.dims(), [2, 2, 3, 3]);
            let b = crate::learned::backend::to_vec(b).unwrap();
            assert!(
                a.iter().zip(&b).all(|(p, q)| (p - q).abs() < 1e-4),
                "{fusion}: {a:?} vs {b:?}"
            );
        }
    }

    fn dense() -> MultiPatchNetConfig {
        MultiPatchNetConfig::new()
            .with_branch(BranchConfig::new().with_channels1(4).with_channels2(8).with_pool(false))
            .with_head_channels(16)
            .with_head_kernel(3)
    }

    #[test]
    fn matmul_training_forward_equals_the_convolutional_one() {
        let device = Device::flex();
        device.seed(11);
        let dense_cfg = dense();
        assert_eq!(dense_cfg.patch_size(), 11);
        assert_eq!(dense_cfg.output_size(11), 1);
        assert_eq!(dense_cfg.output_size(40), 30);
        assert_eq!(dense_cfg.stride(), 1);
        for (cfg, s) in [(tiny(), 32), (dense_cfg, 11)] {
            for fusion in [Fusion::Mean, Fusion::Concat, Fusion::MeanVar] {
                let net = cfg.clone().with_fusion(fusion).init(&device);
                let x = Tensor::<4>::random([3, 5, s, s], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
                let a = crate::learned::backend::to_vec(net.forward(x.clone()).reshape([3, 2])).unwrap();
                let b = crate::learned::backend::to_vec(net.forward_train(x)).unwrap();
                assert!(
                    a.iter().zip(&b).all(|(p, q)| (p - q).abs() < 1e-4),
                    "{fusion}: {a:?} vs {b:?}"
                );
            }
        }
    }

    /// Every parameter's gradient, flattened, in a fixed order.
    fn gradients(net: &MultiPatchNet, grads: &burn::tensor::Gradients) -> Vec<Vec<f32>> {
        let v = |t: Option<Tensor<1>>| crate::learned::backend::to_vec(t.expect("a gradient")).unwrap();
        let mut out = Vec::new();
        for conv in [&net.conv1, &net.conv2, &net.head1, &net.head2, &net.head3] {
            out.push(v(conv.weight.grad(grads).map(|g| g.flatten(0, 3))));
            out.push(v(conv.bias.as_ref().and_then(|b| b.grad(grads))));
        }
        out
    }

    #[test]
    fn training_forward_has_the_convolutional_values_and_gradients() {
        let device = Device::flex().autodiff();
        assert!(
            device.clone().inner() == Device::flex(),
            "forward_train must take its host path here"
        );
        device.seed(13);
        let normal = burn::tensor::Distribution::Normal(0.0, 1.0);
        for (cfg, s) in [(tiny(), 32), (dense(), 11)] {
            for fusion in [Fusion::Mean, Fusion::Concat, Fusion::MeanVar] {
                let net = cfg.clone().with_fusion(fusion).init(&device);
                let x = Tensor::<4>::random([3, 5, s, s], normal, &device);
                let w = Tensor::<2>::random([3, 2], normal, &device); // a scalar loss of the logits
                // Whole batch in one chunk, and one patch per chunk.
                for chunk_bytes in [CHUNK_BYTES, 1] {
                    let a = net.forward(x.clone()).reshape([3, 2]);
                    let b = net.forward_train_chunked(x.clone(), chunk_bytes);
                    let (va, vb) = (
                        crate::learned::backend::to_vec(a.clone()).unwrap(),
                        crate::learned::backend::to_vec(b.clone()).unwrap(),
                    );
                    assert!(
                        va.iter().zip(&vb).all(|(p, q)| (p - q).abs() < 1e-4),
                        "{fusion}: {va:?} vs {vb:?}"
                    );
                    let ga = gradients(&net, &(a * w.clone()).sum().backward());
                    let gb = gradients(&net, &(b * w.clone()).sum().backward());
                    for (i, (ga, gb)) in ga.iter().zip(&gb).enumerate() {
                        let worst = ga
                            .iter()
                            .zip(gb)
                            .map(|(p, q)| (p - q).abs() / (1.0 + p.abs()))
                            .fold(0f32, f32::max);
                        assert!(
                            worst < 1e-4,
                            "{fusion}, chunk {chunk_bytes}: parameter {i} differs by {worst}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn mean_fusion_is_invariant_to_view_order() {
        let device = Device::flex();
        device.seed(3);
        let net = tiny().init(&device);
        let x = Tensor::<4>::random([1, 3, 32, 32], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let perm = Tensor::cat(vec![x.clone().narrow(1, 2, 1), x.clone().narrow(1, 0, 2)], 1);
        let a = crate::learned::backend::to_vec(net.forward(x)).unwrap();
        let b = crate::learned::backend::to_vec(net.forward(perm)).unwrap();
        assert!(a.iter().zip(&b).all(|(p, q)| (p - q).abs() < 1e-5), "{a:?} vs {b:?}");
    }
}
