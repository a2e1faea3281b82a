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
    /// Network widths and fusion (owned by `learned::model`).
    #[serde(default)]
    pub model: toml::Table,
    /// Optimiser and schedule (owned by `learned::training`).
    #[serde(default)]
    pub train: toml::Table,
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
        cfg.data.validate().map_err(|m| Error::invalid(path, m))?;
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
