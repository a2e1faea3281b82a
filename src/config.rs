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
}

impl Default for ModelSection {
    fn default() -> Self {
        ModelSection {
            channels1: 32,
            channels2: 64,
            kernel: 5,
            head_channels: 2048,
            fusion: crate::learned::model::Fusion::Mean,
        }
    }
}

impl ModelSection {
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
            .with_kernel(self.kernel);
        // The head's first kernel covers whatever the branch leaves of one window.
        let k = self.kernel.saturating_sub(1);
        let left = (window.saturating_sub(k) / 2).saturating_sub(k) / 2;
        let cfg = MultiPatchNetConfig::new()
            .with_branch(branch)
            .with_head_channels(self.head_channels)
            .with_head_kernel(left)
            .with_fusion(self.fusion)
            .with_views(views);
        cfg.validate().map_err(|m| format!("[model] {m}"))?;
        if left == 0 || cfg.patch_size() != window {
            return Err(format!(
                "[model] window = {window} does not reduce to an integer score grid with kernel {} (try 32)",
                self.kernel
            ));
        }
        Ok(cfg)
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
        }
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
}

fn one() -> f64 {
    1.0
}

/// What `mpsim prep` samples and how patches are cut.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    pub scenes: Vec<SceneEntry>,
    /// Held-out scenes for validation (never sampled for training).
    #[serde(default)]
    pub validation: Vec<SceneEntry>,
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
        cfg.model
            .net_config(cfg.data.views, cfg.data.window)
            .map_err(|m| Error::invalid(path, m))?;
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

impl DataConfig {
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.scenes.is_empty() {
            return Err("[data] scenes is empty".into());
        }
        for s in self.scenes.iter().chain(&self.validation) {
            if !(s.scale.is_finite() && s.scale > 0.0 && s.scale <= 4.0) {
                return Err(format!(
                    "scene {}: scale {} must be in (0, 4]",
                    s.path.display(),
                    s.scale
                ));
            }
        }
        if !(2..=1 + data_prep::sample::MAX_SOURCES).contains(&self.views) {
            return Err(format!(
                "views = {} must be in 2..={}",
                self.views,
                1 + data_prep::sample::MAX_SOURCES
            ));
        }
        if self.window < 8 || !self.window.is_multiple_of(4) {
            return Err(format!("window = {} must be a multiple of 4 and ≥ 8", self.window));
        }
        if self.planes < 2 || self.negative_offset == 0 || self.negative_offset >= self.planes {
            return Err(format!(
                "need planes ≥ 2 and 0 < negative_offset < planes (got {} / {})",
                self.planes, self.negative_offset
            ));
        }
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
