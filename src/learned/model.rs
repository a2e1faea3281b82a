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
//! Training runs the same parameters through matmuls ([`MultiPatchNet::forward_train`]):
//! burn 0.22 takes a convolution's weight gradient as a convolution whose kernel is the whole
//! output gradient (a skinny GEMM), while im2col + one matmul has a backward of two large GEMMs,
//! and the head's convolutions act on 1×1 maps in training, i.e. are plain matmuls.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, tanh};
use serde::{Deserialize, Serialize};

/// How the per-view branch outputs are combined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fusion {
    /// Mean over the views: any number of views at test time without retraining.
    Mean,
    /// Channel concatenation in view order: exactly `views` views.
    Concat,
}

impl std::fmt::Display for Fusion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Fusion::Mean => "mean",
            Fusion::Concat => "concat",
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
}

impl MultiPatchNetConfig {
    /// Checks the widths; the error names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        let b = &self.branch;
        if b.channels1 == 0 || b.channels2 == 0 || self.head_channels == 0 {
            return Err("model widths must be > 0".into());
        }
        if b.kernel == 0 || b.kernel.is_multiple_of(2) || self.head_kernel == 0 {
            return Err(format!(
                "kernel = {} must be odd and head_kernel = {} > 0",
                b.kernel, self.head_kernel
            ));
        }
        if self.views < 2 || self.views > 1 + data_prep::sample::MAX_SOURCES {
            return Err(format!("views = {} must be in 2..=9", self.views));
        }
        Ok(())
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

    /// The branch with its convolutions as im2col matmuls (training; same values).
    fn branch_matmul(&self, patches: Tensor<4>) -> Tensor<4> {
        let x = self.pooled_tanh(conv_as_matmul(&self.conv1, patches)); // [N, c1, (S−4)/2, ·]
        self.pooled_tanh(conv_as_matmul(&self.conv2, x)) // [N, c2, ((S−4)/2−4)/2, ·]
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

    /// Fuses per-view features [B, n, C, h, w] → [B, C (mean) | n·C (concat), h, w].
    pub fn fuse(&self, features: Tensor<5>) -> Tensor<4> {
        let [b, n, c, h, w] = features.dims();
        match self.fusion {
            Fusion::Mean => features.mean_dim(1).reshape([b, c, h, w]),
            Fusion::Concat => features.reshape([b, n * c, h, w]),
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
    /// [B, 2], with every convolution as a matmul on the same parameters (see the module
    /// docs); equal to `forward(..).reshape([B, 2])` up to float rounding.
    pub fn forward_train(&self, patches: Tensor<4>) -> Tensor<2> {
        let [b, n, s, _] = patches.dims();
        let f = if std::env::var("MPSIM_BRANCH_MATMUL").is_ok() { self.branch_matmul(patches.reshape([b * n, 1, s, s])) } else { self.branch(patches.reshape([b * n, 1, s, s])) }; // [B·n, c2, k, k]
        let [_, c, h, w] = f.dims();
        let fused = self.fuse(f.reshape([b, n, c, h, w])); // [B, C_f, k, k]
        let [_, cf, fh, fw] = fused.dims();
        let x = fused.reshape([b, cf * fh * fw]); // [B, C_f·k·k] in (c, y, x) order
        let x = relu(dense(&self.head1, x)); // [B, H]
        let x = relu(dense(&self.head2, x)); // [B, H]
        dense(&self.head3, x) // [B, 2]
    }

    /// Patches [B, n, S, S] → logits [B, 2, S_out, S_out].
    pub fn forward(&self, patches: Tensor<4>) -> Tensor<4> {
        let [b, n, s, _] = patches.dims();
        let f = self.branch(patches.reshape([b * n, 1, s, s])); // [B·n, c2, s', s']
        let [_, c, h, w] = f.dims();
        self.head(self.fuse(f.reshape([b, n, c, h, w]))) // [B, 2, ·, ·]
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
        n >= 2 && (self.fusion == Fusion::Mean || n == self.views)
    }
}

/// A convolution whose kernel covers its whole input ([B, C·k·k] in (c, y, x) order) as one
/// matmul with the same parameters: [B, C·k·k] → [B, O].
fn dense(conv: &Conv2d, x: Tensor<2>) -> Tensor<2> {
    let [o, c, kh, kw] = conv.weight.dims();
    let w = conv.weight.val().reshape([o, c * kh * kw]).transpose(); // [C·k·k, O]
    let y = x.matmul(w); // [B, O]
    match &conv.bias {
        Some(bias) => y + bias.val().reshape([1, o]), // [B, O]
        None => y,
    }
}

/// A valid, stride-1 convolution as im2col + one matmul on the same parameters:
/// [N, C, H, W] → [N, O, H−k+1, W−k+1]. The columns are gathered channels-last so each kernel
/// offset is one strided slice.
fn conv_as_matmul(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let [o, _, k, _] = conv.weight.dims();
    let (ho, wo) = (h + 1 - k, w + 1 - k);
    let x = x.permute([0, 2, 3, 1]); // [N, H, W, C]
    let mut cols = Vec::with_capacity(k * k);
    for dy in 0..k {
        for dx in 0..k {
            cols.push(x.clone().slice([0..n, dy..dy + ho, dx..dx + wo, 0..c])); // [N, ho, wo, C]
        }
    }
    let cols = Tensor::cat(cols, 3).reshape([n * ho * wo, k * k * c]); // [N·ho·wo, k·k·C] in (y, x, c) order
    let wm = conv.weight.val().permute([2, 3, 1, 0]).reshape([k * k * c, o]); // [k·k·C, O]
    let mut y = cols.matmul(wm); // [N·ho·wo, O]
    if let Some(bias) = &conv.bias {
        y = y + bias.val().reshape([1, o]); // [N·ho·wo, O]
    }
    y.reshape([n, ho, wo, o]).permute([0, 3, 1, 2]) // [N, O, ho, wo]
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
    fn shared_reference_fusion_equals_stacked_forward() {
        let device = Device::flex();
        device.seed(5);
        for fusion in [Fusion::Mean, Fusion::Concat] {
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

    #[test]
    fn matmul_training_forward_equals_the_convolutional_one() {
        let device = Device::flex();
        device.seed(11);
        let dense_cfg = MultiPatchNetConfig::new()
            .with_branch(BranchConfig::new().with_channels1(4).with_channels2(8).with_pool(false))
            .with_head_channels(16)
            .with_head_kernel(3);
        assert_eq!(dense_cfg.patch_size(), 11);
        assert_eq!(dense_cfg.output_size(11), 1);
        assert_eq!(dense_cfg.output_size(40), 30);
        assert_eq!(dense_cfg.stride(), 1);
        for (cfg, s) in [(tiny(), 32), (dense_cfg, 11)] {
            for fusion in [Fusion::Mean, Fusion::Concat] {
                let net = cfg.clone().with_fusion(fusion).init(&device);
                let x = Tensor::<4>::random([3, 5, s, s], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
                let a = crate::learned::backend::to_vec(net.forward(x.clone()).reshape([3, 2])).unwrap();
                let b = crate::learned::backend::to_vec(net.forward_train(x)).unwrap();
                assert!(a.iter().zip(&b).all(|(p, q)| (p - q).abs() < 1e-4), "{fusion}: {a:?} vs {b:?}");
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
