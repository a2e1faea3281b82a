//! The training configuration (`configs/*.toml`), shared by `mpsim prep` and `mpsim train`.
//! Paths are relative to the working directory `mpsim` runs in (the repository root for the
//! shipped configs). Every section validates itself; errors name the config file.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingConfig {
    /// Run name; the default run folder is `runs/<name>`.
    pub name: String,
    pub data: DataConfig,
    /// Network widths and fusion (see `learned::model`); defaults = the paper's network.
    #[serde(default)]
    pub model: ModelSection,
    /// Optimiser, schedule, validation and checkpoints (see `learned::training`); defaults =
    /// the paper's values.
    #[serde(default)]
    pub train: TrainSection,
    /// Photometric augmentation of the training patches (see `learned::augment`); default: off
    /// (the paper trains without it).
    #[serde(default)]
    pub augment: AugmentSection,
    /// Train the learned 2-view descriptor (`learned::descriptor`, `--similarity descriptor`)
    /// instead of the multi-patch network: its architecture and loss (see [`DescriptorSection`]).
    /// `[model]` must then be left out; `[data]`, `[train]` and `[augment]` mean what they mean
    /// for the multi-patch network (`[data] window` is the descriptor's patch).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub descriptor: Option<DescriptorSection>,
    /// The file this config was loaded from (for error messages); empty when built in code.
    #[serde(skip)]
    pub source: PathBuf,
}

/// `[model]`: the network of Sec. 3.1. Defaults are the paper's (32/64 branch, 2048 head, mean).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ModelSection {
    /// Filters of the branch's first convolution.
    pub channels1: usize,
    /// Filters of the branch's second convolution.
    pub channels2: usize,
    /// Kernel side of both branch convolutions.
    pub kernel: usize,
    /// Width of the two hidden head layers.
    pub head_channels: usize,
    /// `mean` (any number of views at test time) or `concat` (exactly `data.views`).
    pub fusion: crate::learned::model::Fusion,
    /// 2×2 max-pooling after each branch convolution (the paper: true, scores at stride 4).
    /// `false` scores every pixel with a small window (`window` = 2·(kernel − 1) + the head
    /// kernel, e.g. 11 for kernel 5 and a 3×3 head kernel).
    pub pool: bool,
    /// Side of the local contrast normalisation applied to every input image before patches
    /// are cut or warped (0: each image by its global mean and std, the paper's). Odd, e.g. the
    /// window: each pixel then reads (I − μ)/√(σ² + ε²) over its neighbourhood, ZNCC's
    /// invariance to local gain and offset given to the network for free.
    pub normalization_window: usize,
    /// ε of that normalisation in grey levels (default 4): smaller normalises low-contrast
    /// texture more fully (ZNCC's ε is 0), larger keeps flat regions quieter.
    pub normalization_epsilon: f64,
}

impl Default for ModelSection {
    fn default() -> Self {
        ModelSection {
            channels1: 32,
            channels2: 64,
            kernel: 5,
            head_channels: 2048,
            fusion: crate::learned::model::Fusion::Mean,
            pool: true,
            normalization_window: 0,
            normalization_epsilon: crate::learned::data::LOCAL_NORM_EPSILON,
        }
    }
}

impl ModelSection {
    /// The input normalisation of the network this section builds.
    pub fn input_norm(&self) -> crate::learned::data::InputNorm {
        crate::learned::data::InputNorm::local(self.normalization_window, self.normalization_epsilon)
    }

    /// The network for tuples of `views` patches of side `window`; errors if the widths are
    /// unusable or the window does not give exactly one score per tuple.
    pub fn net_config(
        &self,
        views: usize,
        window: usize,
    ) -> std::result::Result<crate::learned::model::MultiPatchNetConfig, String> {
        use crate::learned::model::{BranchConfig, MultiPatchNetConfig};
        let branch = BranchConfig::new()
            .with_channels1(self.channels1)
            .with_channels2(self.channels2)
            .with_kernel(self.kernel)
            .with_pool(self.pool);
        if self.kernel == 0 || self.kernel.is_multiple_of(2) || self.kernel > crate::limits::MAX_KERNEL {
            return Err(format!(
                "[model] kernel = {} must be odd and in 1..={}",
                self.kernel,
                crate::limits::MAX_KERNEL
            ));
        }
        // The head's first kernel covers whatever the branch leaves of one window.
        let k = self.kernel - 1;
        let pool = if self.pool { 2 } else { 1 };
        let left = (window.saturating_sub(k) / pool).saturating_sub(k) / pool;
        let cfg = MultiPatchNetConfig::new()
            .with_branch(branch)
            .with_head_channels(self.head_channels)
            .with_head_kernel(left)
            .with_fusion(self.fusion)
            .with_views(views)
            .with_normalization_window(self.normalization_window)
            .with_normalization_epsilon(self.normalization_epsilon);
        // The window is checked first: with a kernel too large for it nothing is left for the
        // head (head_kernel 0), and that is what the user has to change.
        if left == 0 {
            return Err(format!(
                "[model] kernel = {} does not fit the window = {window}: two {0}×{0} convolutions{} leave nothing for the head (use a smaller kernel or a larger window)",
                self.kernel,
                if self.pool { " and two 2×2 poolings" } else { "" }
            ));
        }
        if cfg.patch_size() != window {
            return Err(format!(
                "[model] window = {window} does not reduce to an integer score grid with kernel {} and pool = {} (try {})",
                self.kernel,
                self.pool,
                if self.pool { "32" } else { "11" }
            ));
        }
        cfg.validate().map_err(|m| format!("[model] {m}"))?;
        Ok(cfg)
    }
}

/// `[descriptor]`: the learned 2-view descriptor (`learned::descriptor`): patch (`[data]
/// window`) → conv `kernel1`·`channels1` → pool → tanh → conv `kernel2`·`channels2` → pool →
/// tanh → linear → `dimension`-d, unit length. Trained with the contrastive margin loss on each
/// (reference, source) pair of a tuple: d² for a positive, max(0, `margin` − d)² for a
/// negative (d the descriptors' Euclidean distance, in [0, 2]); accuracy = d < `margin`/2 for
/// positives, ≥ for negatives.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DescriptorSection {
    pub channels1: usize,
    pub kernel1: usize,
    pub channels2: usize,
    pub kernel2: usize,
    /// Descriptor length (128, as SIFT's and LIFT's).
    pub dimension: usize,
    /// Contrastive margin on the distance (in (0, 2]: unit descriptors are at most 2 apart).
    pub margin: f64,
    /// As `[model]`'s: local contrast normalisation of the input images (0: global).
    pub normalization_window: usize,
    pub normalization_epsilon: f64,
}

impl Default for DescriptorSection {
    fn default() -> Self {
        let net = crate::learned::descriptor::DescriptorNetConfig::new();
        DescriptorSection {
            channels1: net.channels1,
            kernel1: net.kernel1,
            channels2: net.channels2,
            kernel2: net.kernel2,
            dimension: net.dimension,
            margin: 1.0,
            normalization_window: net.normalization_window,
            normalization_epsilon: net.normalization_epsilon,
        }
    }
}

impl DescriptorSection {
    /// The network for patches of side `window`; the error names the key.
    pub fn net_config(
        &self,
        window: usize,
    ) -> std::result::Result<crate::learned::descriptor::DescriptorNetConfig, String> {
        let net = crate::learned::descriptor::DescriptorNetConfig::new()
            .with_patch(window)
            .with_channels1(self.channels1)
            .with_kernel1(self.kernel1)
            .with_channels2(self.channels2)
            .with_kernel2(self.kernel2)
            .with_dimension(self.dimension)
            .with_normalization_window(self.normalization_window)
            .with_normalization_epsilon(self.normalization_epsilon);
        net.validate().map_err(|m| {
            format!(
                "[descriptor] {} ([data] window is the patch)",
                m.replace("patch =", "window =")
            )
        })?;
        if !(self.margin.is_finite() && self.margin > 0.0 && self.margin <= 2.0) {
            return Err(format!(
                "[descriptor] margin = {} must be in (0, 2] (unit descriptors are at most 2 apart)",
                self.margin
            ));
        }
        Ok(net)
    }
}

/// `[train]`: softmax cross-entropy, SGD, step learning-rate decay (paper: lr 0.001 ×0.1 every
/// 100k iterations, batch 1024, 500k iterations).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSection {
    /// `sgd` (the paper) or `adam` (converges in far fewer iterations; for short CPU runs).
    pub optimizer: Optimizer,
    pub batch_size: usize,
    pub iterations: u64,
    pub learning_rate: f64,
    /// The learning rate is multiplied by `lr_gamma` every `lr_step` iterations.
    pub lr_step: u64,
    pub lr_gamma: f64,
    /// SGD momentum (Caffe/PyTorch style, no dampening); 0 = plain SGD.
    pub momentum: f64,
    /// L2 weight decay (0 = none).
    pub weight_decay: f64,
    /// Run validation every this many iterations (and at the end).
    pub validate_every: u64,
    /// Validation uses this many held-out samples (evenly spread over the validation index).
    pub validation_samples: usize,
    /// Write a checkpoint every this many iterations (and at the end).
    pub checkpoint_every: u64,
    /// How many checkpoints to keep (oldest are deleted).
    pub keep_checkpoints: usize,
    /// Averaging window of the logged training loss/accuracy (rows of `log.csv`).
    pub log_every: u64,
    /// Seeds the weights and the sample order.
    pub seed: u64,
    /// burn backend: `flex` (CPU, default), `wgpu` (feature `wgpu`), `ndarray` (feature `ndarray`).
    pub backend: crate::learned::backend::BackendKind,
    /// Start from this model's weights (a `model.bpk` with its `model.json`, or a run folder)
    /// instead of random ones — fine-tuning a trained model on other data. The architecture
    /// must be the config's `[model]`; the optimiser and the iteration count start fresh.
    /// `--resume` from a checkpoint of this run takes precedence.
    pub init_from: Option<std::path::PathBuf>,
    /// Beyond the paper: train the plane sweep's own decision (`[train.ranking]`). Absent: the
    /// paper's loss, a softmax over {similar, not} per tuple.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ranking: Option<RankingSection>,
}

/// `[train.ranking]`: each batch is cut as groups of one positive tuple and the same reference
/// pixel's tuples at `offsets` (pixels of parallax in the source that moves most, signed: − is
/// nearer), and the loss adds a softmax over each group's similarity margins (z₁ − z₀) with the
/// ground-truth depth as the target: the sweep picks one plane among its neighbours at the
/// same pixel, which the per-tuple loss only trains indirectly (a positive and a negative of
/// the paper's batch come from different pixels). The photometric and geometric augmentation
/// of a group is drawn once, as the sweep sees one set of images at every depth.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RankingSection {
    /// The group's other depths, in pixels of parallax from the ground truth (non-zero,
    /// distinct, |δ| ≤ 64).
    pub offsets: Vec<f64>,
    /// Weight of the per-tuple loss (positives and negatives weighted to balance) beside the
    /// ranking loss; 0 trains on the ranking alone.
    #[serde(default = "RankingSection::default_binary_weight")]
    pub binary_weight: f64,
}

impl RankingSection {
    fn default_binary_weight() -> f64 {
        1.0
    }

    /// Tuples per group: the positive and its offsets.
    pub fn group(&self) -> usize {
        1 + self.offsets.len()
    }

    pub fn validate(&self, batch_size: usize) -> std::result::Result<(), String> {
        if self.offsets.is_empty() {
            return Err("[train.ranking] offsets must name at least one offset".into());
        }
        for (i, &d) in self.offsets.iter().enumerate() {
            if !(d.is_finite() && d != 0.0 && d.abs() <= 64.0) {
                return Err(format!(
                    "[train.ranking] offsets[{i}] = {d}: each offset must be a non-zero number of pixels, |δ| ≤ 64"
                ));
            }
            if self.offsets[..i].contains(&d) {
                return Err(format!("[train.ranking] offsets lists {d} twice"));
            }
        }
        if !(self.binary_weight.is_finite() && self.binary_weight >= 0.0) {
            return Err(format!(
                "[train.ranking] binary_weight = {} must be ≥ 0",
                self.binary_weight
            ));
        }
        if batch_size < self.group() {
            return Err(format!(
                "[train.ranking] a group is {} tuples (the positive and {} offsets), more than [train] batch_size = {batch_size}",
                self.group(),
                self.offsets.len()
            ));
        }
        Ok(())
    }
}

impl Default for TrainSection {
    fn default() -> Self {
        TrainSection {
            optimizer: Optimizer::Sgd,
            batch_size: 1024,
            iterations: 500_000,
            learning_rate: 0.001,
            lr_step: 100_000,
            lr_gamma: 0.1,
            momentum: 0.9,
            weight_decay: 0.0,
            validate_every: 1000,
            validation_samples: 8192,
            checkpoint_every: 1000,
            keep_checkpoints: 2,
            log_every: 50,
            seed: 0,
            backend: crate::learned::backend::BackendKind::Flex,
            init_from: None,
            ranking: None,
        }
    }
}

/// `[augment]`: photometric augmentation of training patches, drawn independently for every
/// patch (view) of every tuple; never applied to validation or inference. All off by default.
/// Ops run in this order (see `learned::augment` for the maths): blur (optics), gamma (camera
/// response, on the raw 0–1 intensity), gain and offset (contrast and brightness in the
/// normalised patch), noise (last, so its sigma is exactly the configured one). Each op fires
/// with its `*_probability` and then draws its parameter from its `[min, max]` range.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentSection {
    /// Master switch; `false` (the default) leaves every patch exactly as cut.
    pub enabled: bool,
    /// Probability that a patch is scaled by a gain.
    pub gain_probability: f64,
    /// Gain range (normalised intensity × g, g log-uniform in the range; > 0).
    pub gain: [f64; 2],
    /// Probability that a patch gets a brightness offset.
    pub offset_probability: f64,
    /// Offset range in units of the view's grey-level standard deviation (uniform).
    pub offset: [f64; 2],
    /// Probability that a patch goes through a gamma curve.
    pub gamma_probability: f64,
    /// Gamma range (raw intensity in 0–1 raised to γ, γ log-uniform; in [0.2, 5]).
    pub gamma: [f64; 2],
    /// Probability that a patch gets additive Gaussian noise.
    pub noise_probability: f64,
    /// Noise standard deviation range, normalised units (uniform; ≥ 0).
    pub noise_sigma: [f64; 2],
    /// Probability that a patch is blurred.
    pub blur_probability: f64,
    /// Gaussian blur sigma range in pixels (uniform; in [0, 3]).
    pub blur_sigma: [f64; 2],
    /// Probability that a *source* patch is cut with its sampling grid moved across the
    /// epipolar line (geometric, not photometric: applied when the patch is cut).
    pub cross_epipolar_shift_probability: f64,
    /// Length of that move in source pixels (uniform in the range, random sign; in [0, 8]).
    /// Why: posed video drifts, so at test time a source is often misaligned by a pixel or so
    /// *across* the epipolar line, where no depth plane can undo it, while the training tuples
    /// pass a warp-error filter and are aligned. A move *along* the line is a depth change and
    /// stays the label's business, so the hard negatives keep their meaning.
    pub cross_epipolar_shift: [f64; 2],
    /// Probability that a whole tuple is mirrored left-right: every patch of it, the same way
    /// (geometric, applied after the patches are cut). A mirrored scene is another valid scene
    /// seen by mirrored cameras, so the label stands. Why: the network's scores then barely
    /// depend on which way a texture runs, and `mpsim infer --mirror-average` (the mean with
    /// the mirrored network) averages two in-distribution scores instead of one and a guess.
    pub mirror_probability: f64,
    /// Probability that a whole tuple is mirrored up-down (drawn apart from the left-right one).
    pub vertical_mirror_probability: f64,
}

impl Default for AugmentSection {
    fn default() -> Self {
        AugmentSection {
            enabled: false,
            gain_probability: 0.0,
            gain: [0.8, 1.25],
            offset_probability: 0.0,
            offset: [-0.2, 0.2],
            gamma_probability: 0.0,
            gamma: [0.8, 1.25],
            noise_probability: 0.0,
            noise_sigma: [0.0, 0.05],
            blur_probability: 0.0,
            blur_sigma: [0.3, 1.0],
            cross_epipolar_shift_probability: 0.0,
            cross_epipolar_shift: [0.25, 1.0],
            mirror_probability: 0.0,
            vertical_mirror_probability: 0.0,
        }
    }
}

impl AugmentSection {
    /// Whether any patch can change (enabled and some probability > 0).
    pub fn is_active(&self) -> bool {
        self.enabled
            && [
                self.gain_probability,
                self.offset_probability,
                self.gamma_probability,
                self.noise_probability,
                self.blur_probability,
                self.cross_epipolar_shift_probability,
                self.mirror_probability,
                self.vertical_mirror_probability,
            ]
            .iter()
            .any(|p| *p > 0.0)
    }

    /// Whether some tuple can be mirrored.
    pub fn mirrors_tuples(&self) -> bool {
        self.enabled && (self.mirror_probability > 0.0 || self.vertical_mirror_probability > 0.0)
    }

    /// Whether some source patch can be cut off its epipolar line.
    pub fn shifts_sources(&self) -> bool {
        self.enabled && self.cross_epipolar_shift_probability > 0.0
    }

    pub fn validate(&self) -> std::result::Result<(), String> {
        let checks: [(&str, f64, [f64; 2], f64, f64); 6] = [
            ("gain", self.gain_probability, self.gain, 1e-3, 1e3),
            ("offset", self.offset_probability, self.offset, -1e3, 1e3),
            ("gamma", self.gamma_probability, self.gamma, 0.2, 5.0),
            ("noise_sigma", self.noise_probability, self.noise_sigma, 0.0, 1e3),
            ("blur_sigma", self.blur_probability, self.blur_sigma, 0.0, 3.0),
            (
                "cross_epipolar_shift",
                self.cross_epipolar_shift_probability,
                self.cross_epipolar_shift,
                0.0,
                8.0,
            ),
        ];
        let probability = |key: &str, p: f64| {
            if (0.0..=1.0).contains(&p) {
                Ok(())
            } else {
                Err(format!("[augment] {key} = {p} must be in [0, 1]"))
            }
        };
        probability("mirror_probability", self.mirror_probability)?;
        probability("vertical_mirror_probability", self.vertical_mirror_probability)?;
        for (name, p, [lo, hi], min, max) in checks {
            probability(&format!("{}_probability", name.trim_end_matches("_sigma")), p)?;
            if !(lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max) {
                return Err(format!(
                    "[augment] {name} = [{lo}, {hi}] must be a range [min, max] within [{min}, {max}]"
                ));
            }
        }
        Ok(())
    }
}

/// The optimiser of `[train]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Optimizer {
    /// SGD with `momentum` (Caffe/PyTorch style, no dampening).
    Sgd,
    /// Adam (β = 0.9, 0.999); `momentum` is ignored.
    Adam,
}

impl TrainSection {
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.batch_size == 0 || self.iterations == 0 {
            return Err("[train] batch_size and iterations must be > 0".into());
        }
        if self.batch_size > crate::limits::MAX_BATCH {
            return Err(format!(
                "[train] batch_size = {} exceeds the limit of {} tuples per batch",
                self.batch_size,
                crate::limits::MAX_BATCH
            ));
        }
        if self.validation_samples == 0 {
            return Err(
                "[train] validation_samples must be ≥ 1 (with 0 the validation accuracy would be meaningless)".into(),
            );
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(format!("[train] learning_rate = {} must be > 0", self.learning_rate));
        }
        if self.lr_step == 0 || !(self.lr_gamma > 0.0 && self.lr_gamma <= 1.0) {
            return Err("[train] need lr_step > 0 and 0 < lr_gamma ≤ 1".into());
        }
        if !((0.0..1.0).contains(&self.momentum) && self.weight_decay >= 0.0 && self.weight_decay.is_finite()) {
            return Err("[train] need 0 ≤ momentum < 1 and weight_decay ≥ 0".into());
        }
        if self.validate_every == 0 || self.checkpoint_every == 0 || self.log_every == 0 {
            return Err("[train] validate_every, checkpoint_every and log_every must be > 0".into());
        }
        if self.keep_checkpoints == 0 {
            return Err("[train] keep_checkpoints must be ≥ 1".into());
        }
        if let Some(r) = &self.ranking {
            r.validate(self.batch_size)?;
        }
        Ok(())
    }

    /// The step schedule: lr · γ^⌊step / lr_step⌋.
    pub fn learning_rate_at(&self, step: u64) -> f64 {
        self.learning_rate * self.lr_gamma.powi((step / self.lr_step) as i32)
    }
}

/// One scene folder (any supported layout) and the reference views to sample from it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneEntry {
    pub path: PathBuf,
    /// Reader name (`--format`); detected when absent.
    #[serde(default)]
    pub format: Option<String>,
    /// Reference view names; empty = every view that has ground truth (or every view when the
    /// ground truth is a point cloud).
    #[serde(default)]
    pub references: Vec<String>,
    /// Resolution factor applied when loading (0.5 = half resolution).
    #[serde(default = "one")]
    pub scale: f64,
    /// A ground-truth point cloud (PLY, world coordinates of the scene's cameras) to use instead
    /// of the reader's (DTU `Points/stl`) or the lifted GT depth maps. With a cloud, every view
    /// may be a reference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cloud: Option<PathBuf>,
    /// Mixture weight: each reference gets `round(samples_per_reference × weight)` pairs, so
    /// the weights set the share of each source in the index.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub weight: f64,
    /// Rescale each reference's GT depth to the factor (0.80–1.25) at which its sources agree
    /// with it (`prep::scale_consistent_sources`), for a video whose poses and depth sensor
    /// disagree (SUN3D). Off by default: calibrated GT (Middlebury, DTU) is used as it is.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub fit_depth_scale: bool,
    /// Fit each source's baseline to the reference's GT depth on its own
    /// (`prep::fitted_sources`): prep records one factor per (reference, source) in the index,
    /// and training cuts that source through its camera moved along the baseline by 1 / factor
    /// (`scene_check::corrected_camera`), so every source of a positive matches at the GT depth.
    /// For a video whose sources disagree with each other as well as with the depth sensor
    /// (SUN3D). Off by default; not with `fit_depth_scale`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub fit_source_scales: bool,
}

impl SceneEntry {
    /// Positive samples (= pairs) drawn per reference view of this scene.
    pub fn pairs_per_reference(&self, samples_per_reference: usize) -> usize {
        (samples_per_reference as f64 * self.weight).round() as usize
    }
}

fn one() -> f64 {
    1.0
}

fn is_one(x: &f64) -> bool {
    *x == 1.0
}

fn first_scan() -> u32 {
    1
}

/// `[data] synth`: synthetic scans in the training data, rendered on demand into `cache`
/// (see `synth::cache`) and then sampled like `scenes` (appended after them, in scan order).
/// Scan N is `cache/scanN`, the same files as `mpsim synth --config CONFIG --seed SEED
/// --first-scan N --scenes 1`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SynthEntry {
    /// Generator config (`configs/synth.toml`'s keys).
    pub config: PathBuf,
    /// How many scans: numbers `first_scan ..= first_scan + scans − 1`.
    pub scans: u32,
    #[serde(default = "first_scan")]
    pub first_scan: u32,
    /// Overrides the generator config's seed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Cache folder of the rendered scans (one generator config per folder).
    pub cache: PathBuf,
    /// Reference views per scan, evenly spread over the views from an offset drawn from the
    /// scan's seed; absent = every view.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub references_per_scan: Option<usize>,
    /// Resolution factor applied when loading the scans.
    #[serde(default = "one")]
    pub scale: f64,
    /// Mixture weight of every synthetic scan (as a scene's `weight`).
    #[serde(default = "one")]
    pub weight: f64,
}

impl SynthEntry {
    /// The generator config, with `seed` applied.
    pub fn generator(&self) -> Result<crate::synth::SynthConfig> {
        let mut config = crate::synth::SynthConfig::load(&self.config)?;
        if let Some(seed) = self.seed {
            config.seed = seed;
        }
        Ok(config)
    }

    /// The scan numbers, in order (empty if the range is invalid; see `validate`).
    pub fn scan_numbers(&self) -> Vec<u32> {
        match self.first_scan.checked_add(self.scans.saturating_sub(1)) {
            Some(last) if self.scans > 0 => (self.first_scan..=last).collect(),
            _ => Vec::new(),
        }
    }

    /// One scene entry per scan: its cache folder, read as "dtu", with its reference views.
    pub fn scene_entries(&self, generator: &crate::synth::SynthConfig) -> Vec<SceneEntry> {
        use crate::synth::cache::{reference_names, scan_dir};
        self.scan_numbers()
            .into_iter()
            .map(|scan| SceneEntry {
                path: scan_dir(&self.cache, scan),
                format: Some("dtu".into()),
                references: reference_names(generator, scan, self.references_per_scan),
                scale: self.scale,
                cloud: None,
                weight: self.weight,
                fit_depth_scale: false,
                fit_source_scales: false,
            })
            .collect()
    }

    /// Checks the keys (and that the generator config loads); messages name `[data] synth.KEY`.
    pub fn validate(&self, samples_per_reference: usize) -> std::result::Result<(), String> {
        if self.scans == 0 {
            return Err("[data] synth.scans must be ≥ 1".into());
        }
        if self.first_scan.checked_add(self.scans - 1).is_none() {
            return Err(format!(
                "[data] synth.first_scan = {} + synth.scans = {} overflows the scan number",
                self.first_scan, self.scans
            ));
        }
        if self.cache.as_os_str().is_empty() {
            return Err("[data] synth.cache must name a folder".into());
        }
        if !(self.scale.is_finite() && self.scale > 0.0 && self.scale <= 4.0) {
            return Err(format!("[data] synth.scale = {} must be in (0, 4]", self.scale));
        }
        if !(self.weight.is_finite() && self.weight > 0.0) {
            return Err(format!("[data] synth.weight = {} must be > 0", self.weight));
        }
        if (samples_per_reference as f64 * self.weight).round() < 1.0 {
            return Err(format!(
                "[data] synth.weight = {} × samples_per_reference = {samples_per_reference} rounds to 0 pairs",
                self.weight
            ));
        }
        let generator = self.generator().map_err(|e| format!("[data] synth.config: {e}"))?;
        match self.references_per_scan {
            Some(0) => {
                return Err("[data] synth.references_per_scan must be ≥ 1 (leave it out for every view)".into());
            }
            Some(n) if n > generator.cameras.views => {
                return Err(format!(
                    "[data] synth.references_per_scan = {n} exceeds the {} views of {}",
                    generator.cameras.views,
                    self.config.display()
                ));
            }
            _ => {}
        }
        Ok(())
    }
}

/// What `mpsim prep` samples and how patches are cut.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    #[serde(default)]
    pub scenes: Vec<SceneEntry>,
    /// Held-out scenes for validation (never sampled for training).
    #[serde(default)]
    pub validation: Vec<SceneEntry>,
    /// Synthetic training scans rendered on demand (see [`SynthEntry`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub synth: Option<SynthEntry>,
    /// Views per tuple (reference + nearest n−1 sources); the paper uses 5.
    #[serde(default = "default_views")]
    pub views: usize,
    /// Patch side in pixels (the paper: 32).
    #[serde(default = "default_window")]
    pub window: usize,
    /// Planes of the sweep the negatives are measured in (the paper: 256).
    #[serde(default = "default_planes")]
    pub planes: usize,
    /// Negatives sit this many planes before or after the GT plane (the paper: 15).
    #[serde(default = "default_negative_offset")]
    pub negative_offset: usize,
    /// Instead of one offset, a list (planes, e.g. `[1, 2, 3, 5, 8, 15]`): each negative draws
    /// one of them, uniformly or by `negative_weights`, then a random side as with one offset.
    /// Empty (the default) = `[negative_offset]`. Left out of the index metadata when empty,
    /// so indices made before this key existed stay valid.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub negative_offsets: Vec<usize>,
    /// Relative probabilities of `negative_offsets` (same length, all > 0); empty = uniform.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub negative_weights: Vec<f64>,
    /// What `negative_offset(s)` count: `"planes"` (the default, the paper) or `"pixels"` of
    /// parallax in the source that moves most, which makes a negative equally hard on every
    /// data set (a plane is 0.1–0.4 px on the posed videos but 0.7 px on ThirdSize Middlebury).
    #[serde(default, skip_serializing_if = "is_planes")]
    pub negative_unit: data_prep::sampling::OffsetUnit,
    /// Positive samples per reference view (each gets one negative).
    #[serde(default = "default_samples_per_reference")]
    pub samples_per_reference: usize,
    /// Katz hidden-point-removal exponent: R = max‖p‖·10^γ. Larger γ marks more points visible;
    /// the right value depends on the point density the hull sees (γ = 4 measured on
    /// ~200 k-point Middlebury clouds; a 2000-point sphere needs γ = 3).
    #[serde(default = "default_hpr_gamma")]
    pub hpr_gamma: f64,
    /// Hidden-point removal sees at most this many of the points in a reference's frustum (a
    /// deterministic random subset; only those can become samples). 0 = no limit. The hull
    /// dominates prep time; see `data_prep::hpr` for measured times.
    #[serde(default = "default_max_hull_points")]
    pub max_hull_points: usize,
    /// Where the reference view has a GT depth map, also drop HPR-visible points whose depth
    /// differs from the map's at their pixel by more than this fraction (or whose pixel has no
    /// GT depth): HPR lets a few occluded points through (precision 0.99 on Art); the map is
    /// exact. 0 disables the check (the paper's HPR-only behaviour).
    #[serde(default = "default_depth_check")]
    pub depth_check: f64,
    /// Where the reference view has a GT depth map: a source is used only if warping it onto
    /// the reference through that depth leaves a mean error ≤ this many grey levels (0–255),
    /// after matching the source's exposure (mean, spread) to the reference's, so a video's
    /// drifting poses never pair a patch with a wrong one (SUN3D fragment-1: 6 grey levels at 5
    /// frames apart, 16 at 17, 24–32 at 25–36; Middlebury 1–10; HoloLens mostly 4–9).
    /// Candidates are tried in the view selection's order; a reference with too few consistent
    /// sources gives no samples (prep says which). 0 (the default) disables the check.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub max_source_warp_error: f64,
    /// When the GT cloud is lifted from depth maps, take every `lift_stride`-th pixel in x and y.
    #[serde(default = "default_lift_stride")]
    pub lift_stride: usize,
    /// Seed of the sampler (prep is deterministic for a seed).
    #[serde(default)]
    pub seed: u64,
    /// Where the sample indices go; default: the run folder.
    #[serde(default)]
    pub index_dir: Option<PathBuf>,
}

fn default_views() -> usize {
    5
}
fn default_window() -> usize {
    32
}
fn default_planes() -> usize {
    256
}
fn default_negative_offset() -> usize {
    15
}
fn default_samples_per_reference() -> usize {
    20_000
}
fn default_hpr_gamma() -> f64 {
    // Measured on Art (tests/prep_visibility.rs): γ = 4 keeps precision > 0.99 both at full
    // density and with a 27 % hull subsample; γ ≥ 6 lets occluded points through.
    4.0
}
fn default_max_hull_points() -> usize {
    200_000
}
fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn default_depth_check() -> f64 {
    0.02
}
fn default_lift_stride() -> usize {
    1
}

impl TrainingConfig {
    pub fn load(path: &Path) -> Result<TrainingConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let cfg: TrainingConfig = toml::from_str(&text).map_err(|e| {
            let line = e.span().map(|s| text[..s.start].lines().count().max(1)).unwrap_or(0);
            Error::parse(path, line, e.message().to_string())
        })?;
        let mut cfg = cfg;
        cfg.source = path.to_path_buf();
        cfg.data.validate().map_err(|m| Error::invalid(path, m))?;
        cfg.train.validate().map_err(|m| Error::invalid(path, m))?;
        cfg.augment.validate().map_err(|m| Error::invalid(path, m))?;
        let normalization_window = match &cfg.descriptor {
            Some(d) => {
                if cfg.train.ranking.is_some() {
                    return Err(Error::invalid(
                        path,
                        "[train.ranking] ranks the multi-patch network's depths; a [descriptor] run does not take it (remove it)",
                    ));
                }
                if cfg.model != ModelSection::default() {
                    return Err(Error::invalid(
                        path,
                        "[model] configures the multi-patch network; a [descriptor] run takes its architecture from [descriptor] (remove [model])",
                    ));
                }
                let net = d.net_config(cfg.data.window).map_err(|m| Error::invalid(path, m))?;
                let need = net.training_step_bytes(cfg.train.batch_size * cfg.data.views);
                check_bytes(need, cfg.train.batch_size, crate::limits::total_memory_bytes())
                    .map_err(|m| Error::invalid(path, m))?;
                net.normalization_window
            }
            None => {
                let net = cfg
                    .model
                    .net_config(cfg.data.views, cfg.data.window)
                    .map_err(|m| Error::invalid(path, m))?;
                check_step_memory(&net, cfg.train.batch_size, crate::limits::total_memory_bytes())
                    .map_err(|m| Error::invalid(path, m))?;
                net.normalization_window
            }
        };
        if normalization_window > 0 && cfg.augment.enabled && cfg.augment.gamma_probability > 0.0 {
            // The gamma op maps patches back to raw grey through the view's global levels,
            // which locally normalised values are not.
            return Err(Error::invalid(
                path,
                "[augment] gamma_probability must be 0 with normalization_window > 0 (gamma needs globally normalised patches)",
            ));
        }
        if cfg.name.is_empty() || cfg.name.contains(['/', '\\']) {
            return Err(Error::invalid(
                path,
                format!("name '{}' must be a non-empty file name", cfg.name),
            ));
        }
        Ok(cfg)
    }

    /// `runs/<name>` unless overridden.
    pub fn default_run_dir(&self) -> PathBuf {
        PathBuf::from("runs").join(&self.name)
    }
}

/// A rough estimate of the memory one training step of `batch` tuples takes (bytes): the
/// patches, the im2col columns and activations of both branch layers (with their gradients and
/// the pool/tanh by-products the trainer keeps), and the head's activations. It undercounts
/// allocator overhead and the optimiser state; it is meant to catch sizes that cannot fit.
pub fn training_step_bytes(net: &crate::learned::model::MultiPatchNetConfig, batch: usize) -> f64 {
    let (s, k) = (net.patch_size() as f64, net.branch.kernel as f64);
    let (c1, c2) = (net.branch.channels1 as f64, net.branch.channels2 as f64);
    let pool = if net.branch.pool { 2.0 } else { 1.0 };
    let o1 = s - k + 1.0;
    let p1 = (o1 / pool).floor();
    let o2 = p1 - k + 1.0;
    let p2 = (o2 / pool).floor();
    let per_view = s * s // patch
        + o1 * o1 * k * k // conv1 im2col
        + 2.0 * o1 * o1 * c1 // conv1 output and its gradient
        + 6.0 * p1 * p1 * c1 // pool/tanh: argmax, value, slope, offset
        + 2.0 * o2 * o2 * k * k * c1 // conv2 im2col and its gradient
        + 2.0 * o2 * o2 * c2
        + 6.0 * p2 * p2 * c2;
    let views = net.views as f64;
    let per_tuple = views * per_view + net.fused_channels(net.views) as f64 * 2.0 + 6.0 * net.head_channels as f64;
    4.0 * batch as f64 * per_tuple
}

/// Refuses a `[train] batch_size` whose step cannot fit in `memory` bytes (when known).
fn check_step_memory(
    net: &crate::learned::model::MultiPatchNetConfig,
    batch: usize,
    memory: Option<u64>,
) -> std::result::Result<(), String> {
    check_bytes(training_step_bytes(net, batch), batch, memory)
}

/// Refuses a step of `need` bytes for `batch` tuples beyond `memory` bytes (when known).
fn check_bytes(need: f64, batch: usize, memory: Option<u64>) -> std::result::Result<(), String> {
    if let Some(have) = memory
        && need > have as f64
    {
        return Err(format!(
            "[train] batch_size = {batch}: one training step needs about {} (estimate for this model and window), more than the {} of memory here; lower batch_size",
            crate::limits::format_bytes(need),
            crate::limits::format_bytes(have as f64)
        ));
    }
    Ok(())
}

fn is_planes(unit: &data_prep::sampling::OffsetUnit) -> bool {
    *unit == data_prep::sampling::OffsetUnit::Planes
}

impl DataConfig {
    /// The plane offsets negatives draw from: `negative_offsets`, or `[negative_offset]`.
    pub fn negative_offsets(&self) -> Vec<usize> {
        if self.negative_offsets.is_empty() {
            vec![self.negative_offset]
        } else {
            self.negative_offsets.clone()
        }
    }

    fn validate_negative_offsets(&self) -> std::result::Result<(), String> {
        let list = &self.negative_offsets;
        if list.is_empty() {
            if !self.negative_weights.is_empty() {
                return Err("negative_weights needs a negative_offsets list of the same length".into());
            }
            return Ok(());
        }
        if self.negative_offset != default_negative_offset() {
            return Err(format!(
                "set either negative_offset ({}) or negative_offsets ({list:?}), not both",
                self.negative_offset
            ));
        }
        let bound = match self.negative_unit {
            data_prep::sampling::OffsetUnit::Planes => self.planes,
            data_prep::sampling::OffsetUnit::Pixels => 257,
        };
        if let Some(o) = list.iter().find(|&&o| o == 0 || o >= bound) {
            return Err(format!(
                "negative_offsets {list:?}: {o} is not in 1..{bound} (0 < offset < {})",
                if bound == self.planes { "planes" } else { "256 pixels" }
            ));
        }
        if let Some((_, o)) = list.iter().enumerate().find(|(i, o)| list[..*i].contains(o)) {
            return Err(format!("negative_offsets {list:?}: {o} is listed twice"));
        }
        let weights = &self.negative_weights;
        if !weights.is_empty() && weights.len() != list.len() {
            return Err(format!(
                "negative_weights has {} entries, negative_offsets has {}",
                weights.len(),
                list.len()
            ));
        }
        if let Some(w) = weights.iter().find(|w| !(w.is_finite() && **w > 0.0)) {
            return Err(format!("negative_weights {weights:?}: {w} is not a positive number"));
        }
        Ok(())
    }

    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.scenes.is_empty() && self.synth.is_none() {
            return Err("[data] scenes is empty (and there is no synth entry)".into());
        }
        for s in self.scenes.iter().chain(&self.validation) {
            if !(s.scale.is_finite() && s.scale > 0.0 && s.scale <= 4.0) {
                return Err(format!(
                    "scene {}: scale {} must be in (0, 4]",
                    s.path.display(),
                    s.scale
                ));
            }
            if !(s.weight.is_finite() && s.weight > 0.0)
                || s.pairs_per_reference(self.samples_per_reference.max(1)) == 0
            {
                return Err(format!(
                    "scene {}: weight {} must be > 0 and give ≥ 1 pair per reference (× samples_per_reference)",
                    s.path.display(),
                    s.weight
                ));
            }
            if s.fit_depth_scale && s.fit_source_scales {
                return Err(format!(
                    "scene {}: fit_depth_scale and fit_source_scales exclude each other (one fits a factor per reference, the other one per source)",
                    s.path.display()
                ));
            }
        }
        if let Some(synth) = &self.synth {
            synth.validate(self.samples_per_reference.max(1))?;
        }
        if !(2..=1 + data_prep::sample::MAX_SOURCES).contains(&self.views) {
            return Err(format!(
                "views = {} must be in 2..={}",
                self.views,
                1 + data_prep::sample::MAX_SOURCES
            ));
        }
        if !(self.max_source_warp_error.is_finite() && (0.0..=255.0).contains(&self.max_source_warp_error)) {
            return Err(format!(
                "max_source_warp_error = {} must be in 0..=255 grey levels (0 disables the check)",
                self.max_source_warp_error
            ));
        }
        // Whether the window suits the network ([model] kernel, pool) is checked with the model.
        if !(5..=256).contains(&self.window) {
            return Err(format!("window = {} must be in 5..=256 pixels", self.window));
        }
        if self.planes > crate::limits::MAX_PLANES {
            return Err(format!(
                "planes = {} exceeds the limit of {} (negatives a few planes from the GT plane would sit at the positive's depth)",
                self.planes,
                crate::limits::MAX_PLANES
            ));
        }
        if self.planes < 2 || self.negative_offset == 0 || self.negative_offset >= self.planes {
            return Err(format!(
                "need planes ≥ 2 and 0 < negative_offset < planes (got {} / {})",
                self.planes, self.negative_offset
            ));
        }
        self.validate_negative_offsets()?;
        if self.samples_per_reference == 0 {
            return Err("samples_per_reference must be > 0".into());
        }
        if !(self.hpr_gamma.is_finite() && (-1.0..=8.0).contains(&self.hpr_gamma)) {
            return Err(format!("hpr_gamma = {} must be in [-1, 8]", self.hpr_gamma));
        }
        if self.max_hull_points != 0 && self.max_hull_points < 4 {
            return Err(format!(
                "max_hull_points = {} must be 0 (no limit) or ≥ 4",
                self.max_hull_points
            ));
        }
        if !(self.depth_check.is_finite() && (0.0..1.0).contains(&self.depth_check)) {
            return Err(format!("depth_check = {} must be in [0, 1)", self.depth_check));
        }
        if self.lift_stride == 0 {
            return Err("lift_stride must be ≥ 1".into());
        }
        Ok(())
    }
}

impl DataConfig {
    /// The training scenes: `scenes`, then one entry per `synth` scan (its cache folder). prep
    /// samples these and the trainer reloads them, in this order.
    pub fn expanded_scenes(&self) -> Result<Vec<SceneEntry>> {
        let mut scenes = self.scenes.clone();
        if let Some(synth) = &self.synth {
            scenes.extend(synth.scene_entries(&synth.generator()?));
        }
        Ok(scenes)
    }
}
