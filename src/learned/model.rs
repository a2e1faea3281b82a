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
//! ([`MultiPatchNet::forward_train`]) shaped for the CPU, where burn-flex's autodiff of the
//! plain one spends most of its step outside the GEMMs and on one core:
//! - the branch runs on the host ([`crate::learned::train_branch`]): forward and backward of
//!   each cache-sized chunk of patches as single-threaded GEMMs, the chunks on both cores. burn
//!   0.22's own backward runs one node at a time, with a convolution weight gradient taken as a
//!   convolution whose kernel is the whole output gradient, a scalar tanh, a generic max-pool
//!   scatter, and below ~256k elements every op on one thread;
//! - the branch's output enters burn's graph as a leaf; [`TrainBackward::gradients`] runs burn's
//!   backward through fusion and head, then the host backward from the leaf's gradient, and
//!   hands the optimiser all gradients together;
//! - the head's convolutions act on 1×1 maps in training, i.e. are plain matmuls (on
//!   transposed activations, so no weight gradient needs a strided copy).
//!
//! Values equal [`MultiPatchNet::forward`] up to float rounding (tanh as a rational
//! approximation, |error| < 4e-7) and so do the gradients (tests below).

use crate::learned::train_branch::{BranchTape, TrainBranch};
use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::activation::{relu, tanh};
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
    /// Take the gradients of a loss of these logits with [`TrainBackward::gradients`], not
    /// `loss.backward()` alone: the branch's part of the backward runs there.
    ///
    /// On the first training call this also sets glibc's allocator to keep freed memory (see
    /// `retain_freed_memory`), a process-wide setting.
    pub fn forward_train(&self, patches: Tensor<4>) -> (Tensor<2>, TrainBackward) {
        self.forward_train_chunked(patches, CHUNK_BYTES)
    }

    /// [`forward_train`](Self::forward_train) with the branch's chunk budget in bytes.
    fn forward_train_chunked(&self, patches: Tensor<4>, chunk_bytes: usize) -> (Tensor<2>, TrainBackward) {
        let [b, n, s, _] = patches.dims();
        // The host branch reads the patches on the CPU: only for burn-flex. A tracked input
        // (gradient w.r.t. the patches) also takes the convolutional path.
        if patches.is_tracked() || patches.device().inner() != Device::flex() {
            return (self.forward(patches).reshape([b, 2]), TrainBackward { host: None }); // [B, 2]
        }
        let tracked = self.conv1.weight.val().is_tracked();
        if tracked {
            retain_freed_memory();
        }
        let device = patches.device();
        let branch = self.train_branch(s);
        let x: Vec<f32> = patches.into_data().try_into_vec().expect("patches are f32");
        let (f, tape) = branch.forward(x, b * n, chunk_bytes); // [B·n, c2·k·k] in (c, y, x) order
        let d = branch.features();
        let mut f = Tensor::<2>::from_data(TensorData::new(f, [b * n, d]), &device);
        if tracked {
            f = f.require_grad(); // a leaf: its gradient feeds the host backward
        }
        let host = tracked.then(|| HostBackward {
            features: f.clone(),
            tape,
            branch,
        });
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
        (dense_t(&self.head3, x).transpose(), TrainBackward { host }) // [B, 2]
    }

    /// The branch's parameters in the host training layout, for patches of side `s`.
    fn train_branch(&self, s: usize) -> TrainBranch {
        let host = |t: Tensor<4>| -> Vec<f32> { t.into_data().try_into_vec().expect("weights are f32") };
        let bias = |b: &Option<Param<Tensor<1>>>, c: usize| -> Vec<f32> {
            match b {
                Some(b) => b.val().into_data().try_into_vec().expect("bias is f32"),
                None => vec![0.0; c],
            }
        };
        let [c1, _, k, _] = self.conv1.weight.dims();
        let [c2, ..] = self.conv2.weight.dims();
        TrainBranch::new(
            k,
            c1,
            c2,
            self.pool.is_some(),
            s,
            &host(self.conv1.weight.val()),
            bias(&self.conv1.bias, c1),
            &host(self.conv2.weight.val()),
            bias(&self.conv2.bias, c2),
        )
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

    /// This network with every convolution kernel mirrored: left-right with `horizontal`,
    /// up-down with `vertical` (biases kept). Convolution commutes with mirroring the input
    /// when the kernels are mirrored too, and tanh, ReLU and the view fusion act per pixel, so
    /// on a dense network (`pool = false`) the mirrored network scores a tuple exactly as this
    /// one scores the mirror images of its patches, score map mirrored back. The mean of the
    /// two is a test-time augmentation that needs no image or camera flipped
    /// (`--mirror-average`). With the paper's max-pooling the 2×2 grid shifts under a mirror
    /// for even sizes, so there it is only approximately that (still a network of its own).
    pub fn mirrored(&self, horizontal: bool, vertical: bool) -> MultiPatchNet {
        let mirror = |conv: &Conv2d| -> Conv2d {
            let mut conv = conv.clone();
            let mut w = conv.weight.val(); // [O, I, k, k]
            let device = w.device();
            if horizontal {
                w = w.flip([3]);
            }
            if vertical {
                w = w.flip([2]);
            }
            // Through the data: on an autodiff device the parameter must be a fresh leaf.
            conv.weight = Param::from_tensor(Tensor::from_data(w.into_data(), &device));
            conv
        };
        MultiPatchNet {
            conv1: mirror(&self.conv1),
            conv2: mirror(&self.conv2),
            pool: self.pool.clone(),
            head1: mirror(&self.head1),
            head2: mirror(&self.head2),
            head3: mirror(&self.head3),
            fusion: self.fusion,
            views: self.views,
        }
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

/// The backward of [`MultiPatchNet::forward_train`]: burn's backward for fusion and head, then
/// (on the host path) the branch's.
pub struct TrainBackward {
    host: Option<HostBackward>,
}

/// The branch's output leaf, what its host backward needs, and its parameters' layout.
struct HostBackward {
    features: Tensor<2>,
    tape: BranchTape,
    branch: TrainBranch,
}

impl TrainBackward {
    /// The gradients of `loss` (a function of the logits `forward_train` returned) with
    /// respect to every parameter of `model`, the network that ran the forward.
    pub fn gradients(self, loss: Tensor<1>, model: &MultiPatchNet) -> GradientsParams {
        let mut grads = loss.backward();
        let Some(HostBackward { features, tape, branch }) = self.host else {
            return GradientsParams::from_grads(grads, model);
        };
        let df = features.grad_remove(&mut grads); // [B·n, c2·k·k]
        let mut params = GradientsParams::from_grads(grads, model);
        let Some(df) = df else {
            return params; // the loss does not depend on the branch
        };
        let device = df.device();
        let g = branch.backward(&tape, &df.into_data().try_into_vec::<f32>().expect("gradients are f32"));
        for (conv, w, b) in [(&model.conv1, g.w1, g.b1), (&model.conv2, g.w2, g.b2)] {
            let dims = conv.weight.dims();
            params.register(
                conv.weight.id,
                Tensor::<4>::from_data(TensorData::new(w, dims), &device),
            );
            if let Some(bias) = &conv.bias {
                params.register(bias.id, Tensor::<1>::from_data(TensorData::new(b, [dims[0]]), &device));
            }
        }
        params
    }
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

/// Byte budget of the largest per-chunk buffer (the im2col columns) of the training branch.
/// im2col multiplies the maps by k·k, and the columns are written once and read by a GEMM
/// forward and twice backward; chunks whose columns stay in the caches run those passes several
/// times faster than whole-batch buffers of ~100 MB (measured 25–45 GB/s vs 6 GB/s on the
/// 2-core VM).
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
    fn mirrored_dense_net_scores_the_mirrored_patches() {
        let device = Device::flex();
        device.seed(4);
        let cfg = tiny()
            .with_fusion(Fusion::MeanVar)
            .with_head_kernel(3)
            .with_branch(BranchConfig::new().with_channels1(4).with_channels2(8).with_pool(false));
        let net = cfg.init(&device);
        let normal = burn::tensor::Distribution::Normal(0.0, 1.0);
        let patches = Tensor::<4>::random([2, 5, 19, 19], normal, &device); // [B, n, 19, 19]
        let values = |t: Tensor<4>| t.into_data().try_to_vec::<f32>().unwrap();
        for (h, v, axes) in [(true, false, vec![3]), (false, true, vec![2]), (true, true, vec![2, 3])] {
            let flip = |t: Tensor<4>| match axes.as_slice() {
                [a] => t.flip([*a]),
                _ => t.flip([2, 3]),
            };
            // [B, 2, 9, 9]: the mirrored net on the patches = the net on their mirror images, mirrored back.
            let mirrored = values(net.mirrored(h, v).forward(patches.clone()));
            let reference = values(flip(net.forward(flip(patches.clone()))));
            assert_eq!(mirrored.len(), 2 * 2 * 9 * 9);
            let worst = mirrored
                .iter()
                .zip(&reference)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(worst < 1e-4, "mirror ({h}, {v}): off by {worst}");
            // And it is another network: its scores of the unmirrored patches differ.
            let plain = values(net.forward(patches.clone()));
            assert!(mirrored.iter().zip(&plain).any(|(a, b)| (a - b).abs() > 1e-3));
        }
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
                let b = crate::learned::backend::to_vec(net.forward_train(x).0).unwrap();
                assert!(
                    a.iter().zip(&b).all(|(p, q)| (p - q).abs() < 1e-4),
                    "{fusion}: {a:?} vs {b:?}"
                );
            }
        }
    }

    /// Every parameter's gradient, flattened, in a fixed order.
    fn gradients(net: &MultiPatchNet, grads: &GradientsParams) -> Vec<Vec<f32>> {
        let v = |t: Option<Tensor<1>>| crate::learned::backend::to_vec(t.expect("a gradient")).unwrap();
        let mut out = Vec::new();
        for conv in [&net.conv1, &net.conv2, &net.head1, &net.head2, &net.head3] {
            out.push(v(grads.get::<4>(conv.weight.id).map(|g| g.flatten(0, 3))));
            out.push(v(conv.bias.as_ref().and_then(|b| grads.get::<1>(b.id))));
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
        // The paper's geometry (pooling, 32 → 1) and the dense one (no pooling, 11 → 1).
        for (cfg, s) in [(tiny(), 32), (dense(), 11)] {
            for fusion in [Fusion::Mean, Fusion::Concat, Fusion::MeanVar] {
                let net = cfg.clone().with_fusion(fusion).init(&device);
                let x = Tensor::<4>::random([3, 5, s, s], normal, &device);
                let w = Tensor::<2>::random([3, 2], normal, &device); // a scalar loss of the logits
                let a = net.forward(x.clone()).reshape([3, 2]);
                let va = crate::learned::backend::to_vec(a.clone()).unwrap();
                let ga = gradients(
                    &net,
                    &GradientsParams::from_grads((a * w.clone()).sum().backward(), &net),
                );
                // Whole batch in one chunk, and one patch per chunk.
                for chunk_bytes in [CHUNK_BYTES, 1] {
                    let (b, backward) = net.forward_train_chunked(x.clone(), chunk_bytes);
                    let vb = crate::learned::backend::to_vec(b.clone()).unwrap();
                    assert!(
                        va.iter().zip(&vb).all(|(p, q)| (p - q).abs() < 1e-4),
                        "{fusion}: {va:?} vs {vb:?}"
                    );
                    let gb = gradients(&net, &backward.gradients((b * w.clone()).sum(), &net));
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

    /// The host branch's chunks run on the rayon pool in any order; the step must not depend
    /// on which thread ran which chunk.
    #[test]
    fn training_gradients_are_deterministic() {
        let device = Device::flex().autodiff();
        device.seed(17);
        let net = tiny().init(&device);
        let x = Tensor::<4>::random([8, 5, 32, 32], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let run = || {
            let (b, backward) = net.forward_train_chunked(x.clone(), 1);
            gradients(&net, &backward.gradients(b.sum(), &net))
        };
        let first = run();
        for _ in 0..3 {
            assert!(run() == first, "gradients differ between runs");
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
