//! The learned 2-view descriptor (`--similarity descriptor --model FILE`): our stand-in for the
//! paper's LIFT row (Hartmann et al. 2017, Table 1; LIFT's published weights cannot be fetched
//! here). A siamese ("shared weights") conv net maps one grey patch, normalised as the
//! multi-patch network's inputs are ([`crate::learned::data::NormalizedImage::for_net`]), to a
//! `dimension`-d (128 by default) L2-normalised descriptor:
//!
//! ```text
//! patch [N, 1, P, P] → conv k1×k1·c1 → max-pool 2 → tanh → conv k2×k2·c2 → max-pool 2 → tanh
//!                    → flatten [N, c2·s·s] → linear → [N, D] → ÷ ‖·‖₂
//! ```
//!
//! (The default 16×16 patch: 16 → conv 5 → 12 → pool → 6 → conv 3 → 4 → pool → 2, so the
//! linear layer reads 32·2·2 = 128 features.) Trained by `mpsim train` with a contrastive
//! margin loss on the prep pairs (`crate::learned::descriptor_training`); the sweep compares
//! the reference's and each warped source's descriptor by Euclidean distance
//! (`crate::sweep::descriptor`, which runs this network densely, every pixel at once).
//!
//! Tanh comes after the max-pool, which is exact (tanh is increasing) and evaluates it on 4×
//! fewer values, as in [`crate::learned::model`].

use crate::error::{Error, Result};
use crate::learned::backend::to_vec;
use crate::learned::checkpoint::{self, KIND_KEY};
use crate::learned::data::InputNorm;
use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::tanh;
use std::path::Path;

/// What `model.json`'s [`KIND_KEY`] says for a descriptor (and the `--similarity` it serves).
pub const KIND: &str = "descriptor";

/// Added under the square root of the L2 norm so a zero descriptor has a finite gradient.
pub const NORM_EPSILON: f32 = 1e-12;

/// The descriptor network. `DescriptorNetConfig::new()` is the shipped architecture (16×16
/// patch, 16/32 filters, 128-d).
#[derive(Config, Debug, PartialEq)]
pub struct DescriptorNetConfig {
    /// Patch side in pixels (`[data] window`); the convolutions and poolings must tile it
    /// exactly ([`Self::validate`]).
    #[config(default = 16)]
    pub patch: usize,
    /// Filters and kernel side of the first convolution.
    #[config(default = 16)]
    pub channels1: usize,
    #[config(default = 5)]
    pub kernel1: usize,
    /// Filters and kernel side of the second convolution.
    #[config(default = 32)]
    pub channels2: usize,
    #[config(default = 3)]
    pub kernel2: usize,
    /// Descriptor length.
    #[config(default = 128)]
    pub dimension: usize,
    /// Local contrast normalisation window of the input images (0: global), as the multi-patch
    /// network's `normalization_window`.
    #[config(default = 0)]
    pub normalization_window: usize,
    /// ε of the local normalisation, grey levels (0–255).
    #[config(default = 4.0)]
    pub normalization_epsilon: f64,
}

impl DescriptorNetConfig {
    /// Checks that the layers tile the patch and the widths are sane; the error names the key.
    pub fn validate(&self) -> std::result::Result<(), String> {
        use crate::limits::{MAX_BRANCH_CHANNELS, MAX_KERNEL, MAX_PARAMETERS};
        for (key, v, max) in [
            ("channels1", self.channels1, MAX_BRANCH_CHANNELS),
            ("channels2", self.channels2, MAX_BRANCH_CHANNELS),
            ("dimension", self.dimension, MAX_BRANCH_CHANNELS),
            ("kernel1", self.kernel1, MAX_KERNEL),
            ("kernel2", self.kernel2, MAX_KERNEL),
        ] {
            if v == 0 || v > max {
                return Err(format!("{key} = {v} must be in 1..={max}"));
            }
        }
        let (p, k1, k2) = (self.patch, self.kernel1, self.kernel2);
        let fits = p >= k1 && (p + 1 - k1).is_multiple_of(2) && (p + 1 - k1) / 2 >= k2 && {
            let c2 = (p + 1 - k1) / 2 + 1 - k2;
            c2 >= 2 && c2.is_multiple_of(2)
        };
        if !fits {
            return Err(format!(
                "patch = {p} does not tile with kernel1 = {k1} and kernel2 = {k2}: P − k1 + 1 and (P − k1 + 1)/2 − k2 + 1 must be even and ≥ 2 (e.g. 16 with 5 and 3, 32 with 5 and 5)"
            ));
        }
        self.input_norm().validate()?;
        if self.parameter_count() > MAX_PARAMETERS {
            return Err(format!(
                "the descriptor would have {} parameters (limit {MAX_PARAMETERS})",
                self.parameter_count()
            ));
        }
        Ok(())
    }

    /// Side of the feature map the linear layer reads (2 for the default 16×16 patch).
    pub fn final_side(&self) -> usize {
        ((self.patch + 1 - self.kernel1) / 2 + 1 - self.kernel2) / 2
    }

    /// Inputs of the linear layer: c2 · s · s.
    pub fn linear_inputs(&self) -> usize {
        self.channels2 * self.final_side() * self.final_side()
    }

    pub fn parameter_count(&self) -> u64 {
        let (k1, k2) = (
            (self.kernel1 * self.kernel1) as u64,
            (self.kernel2 * self.kernel2) as u64,
        );
        let (c1, c2, d) = (self.channels1 as u64, self.channels2 as u64, self.dimension as u64);
        let s = self.final_side() as u64;
        (k1 + 1) * c1 + (k2 * c1 + 1) * c2 + (c2 * s * s + 1) * d
    }

    /// Multiply-adds of one descriptor computed densely (every pixel of an image, see
    /// `crate::sweep::descriptor`): each layer once per pixel.
    pub fn dense_macs_per_pixel(&self) -> u64 {
        let (k1, k2) = (
            (self.kernel1 * self.kernel1) as u64,
            (self.kernel2 * self.kernel2) as u64,
        );
        let (c1, c2, d) = (self.channels1 as u64, self.channels2 as u64, self.dimension as u64);
        k1 * c1 + k2 * c1 * c2 + self.linear_inputs() as u64 * d
    }

    /// The input normalisation this network reads.
    pub fn input_norm(&self) -> InputNorm {
        InputNorm::local(self.normalization_window, self.normalization_epsilon)
    }

    pub fn init(&self, device: &Device) -> DescriptorNet {
        let conv = |cin, cout, k| Conv2dConfig::new([cin, cout], [k, k]).init(device);
        DescriptorNet {
            conv1: conv(1, self.channels1, self.kernel1),
            conv2: conv(self.channels1, self.channels2, self.kernel2),
            pool: MaxPool2dConfig::new([2, 2]).init(),
            linear: LinearConfig::new(self.linear_inputs(), self.dimension).init(device),
        }
    }

    /// A rough size of one training step of `patches` patches (bytes): activations, their
    /// gradients and the im2col copies of both convolutions; catches batch sizes that cannot fit.
    pub fn training_step_bytes(&self, patches: usize) -> f64 {
        let (p, k1, k2) = (self.patch as f64, self.kernel1 as f64, self.kernel2 as f64);
        let (c1, c2) = (self.channels1 as f64, self.channels2 as f64);
        let o1 = p - k1 + 1.0;
        let o2 = o1 / 2.0 - k2 + 1.0;
        let per = p * p + 2.0 * o1 * o1 * (k1 * k1 + 3.0 * c1) + 2.0 * o2 * o2 * (k2 * k2 * c1 + 3.0 * c2);
        4.0 * patches as f64 * (per + 4.0 * self.dimension as f64)
    }
}

#[derive(Module, Debug)]
pub struct DescriptorNet {
    conv1: Conv2d,
    conv2: Conv2d,
    pool: MaxPool2d,
    linear: Linear,
}

impl DescriptorNet {
    /// Patches [N, 1, P, P] → unit-length descriptors [N, D].
    pub fn forward(&self, patches: Tensor<4>) -> Tensor<2> {
        let n = patches.dims()[0];
        let x = tanh(self.pool.forward(self.conv1.forward(patches))); // [N, c1, (P−k1+1)/2, ·]
        let x = tanh(self.pool.forward(self.conv2.forward(x))); // [N, c2, s, s]
        let [_, c, s, _] = x.dims();
        let d = self.linear.forward(x.reshape([n, c * s * s])); // [N, D]
        let norm = d.clone().powi_scalar(2).sum_dim(1).add_scalar(NORM_EPSILON).sqrt(); // [N, 1]
        d / norm // [N, D], broadcast over D
    }

    /// The weights as host arrays (burn's layouts), for the dense sweep engine.
    pub fn weights(&self) -> Result<DescriptorWeights> {
        let conv = |c: &Conv2d| -> Result<HostTensor> {
            Ok(HostTensor {
                dims: c.weight.val().dims().to_vec(),
                values: to_vec(c.weight.val())?,
                bias: match &c.bias {
                    Some(b) => to_vec(b.val())?,
                    None => vec![0.0; c.weight.val().dims()[0]],
                },
            })
        };
        let l = &self.linear;
        Ok(DescriptorWeights {
            conv1: conv(&self.conv1)?,
            conv2: conv(&self.conv2)?,
            linear: HostTensor {
                dims: l.weight.val().dims().to_vec(),
                values: to_vec(l.weight.val())?,
                bias: match &l.bias {
                    Some(b) => to_vec(b.val())?,
                    None => vec![0.0; l.weight.val().dims()[1]],
                },
            },
        })
    }
}

/// One layer's weights on the host: `values` in burn's layout (`[cout, cin, k, k]` for a
/// convolution, `[d_input, d_output]` for the linear layer), `bias` `[cout]`.
#[derive(Clone, Debug)]
pub struct HostTensor {
    pub dims: Vec<usize>,
    pub values: Vec<f32>,
    pub bias: Vec<f32>,
}

/// Every weight of a [`DescriptorNet`] on the host.
#[derive(Clone, Debug)]
pub struct DescriptorWeights {
    pub conv1: HostTensor,
    pub conv2: HostTensor,
    pub linear: HostTensor,
}

/// Writes `path` (weights) and `model.json` (the config, tagged `"kind": "descriptor"`).
pub fn save_descriptor(path: &Path, model: &DescriptorNet, config: &DescriptorNetConfig) -> Result<()> {
    let mut value = serde_json::to_value(config).map_err(|e| Error::config(e.to_string()))?;
    if let Some(obj) = value.as_object_mut() {
        obj.insert(KIND_KEY.into(), KIND.into());
    }
    checkpoint::save_model(path, model, &value)
}

/// Loads a descriptor written by [`save_descriptor`] (a `model.bpk` or its run folder), its
/// weights checked against `model.json`'s digest.
pub fn load_descriptor(path: &Path, device: &Device) -> Result<(DescriptorNet, DescriptorNetConfig)> {
    let (weights, mut architecture, bytes) = checkpoint::read_verified_model(path)?;
    let cpath = checkpoint::config_path_for(&weights);
    let kind = architecture.as_object_mut().and_then(|o| o.remove(KIND_KEY));
    if kind.as_ref().and_then(|k| k.as_str()) != Some(KIND) {
        return Err(Error::invalid(
            &cpath,
            format!(
                "not a learned descriptor (model.json has \"{KIND_KEY}\": {}); --similarity descriptor needs a model trained from a config with a [descriptor] section",
                kind.map_or(
                    "none, i.e. a multi-patch network — use --similarity learned".to_string(),
                    |k| k.to_string()
                )
            ),
        ));
    }
    let cfg: DescriptorNetConfig = serde_json::from_value(architecture)
        .map_err(|e| Error::invalid(&cpath, format!("not a descriptor config: {e}")))?;
    cfg.validate().map_err(|m| Error::invalid(&cpath, m))?;
    let model = checkpoint::load_weights(cfg.init(device), &weights, bytes)?;
    Ok((model, cfg))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_geometry_and_unit_descriptors() {
        let cfg = DescriptorNetConfig::new();
        cfg.validate().unwrap();
        assert_eq!((cfg.final_side(), cfg.linear_inputs()), (2, 128));
        assert_eq!(cfg.dense_macs_per_pixel(), 25 * 16 + 9 * 16 * 32 + 128 * 128);
        let device = Device::flex();
        device.seed(1);
        let net = cfg.init(&device);
        assert_eq!(net.num_params() as u64, cfg.parameter_count());
        let x = Tensor::<4>::random([3, 1, 16, 16], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let d = net.forward(x);
        assert_eq!(d.dims(), [3, 128]);
        let v = to_vec(d).unwrap();
        for row in v.chunks(128) {
            let n: f32 = row.iter().map(|a| a * a).sum();
            assert!((n - 1.0).abs() < 1e-5, "{n}");
        }
    }

    #[test]
    fn validation_names_the_misfit() {
        assert!(
            DescriptorNetConfig::new()
                .with_patch(32)
                .with_kernel2(5)
                .validate()
                .is_ok()
        );
        let e = DescriptorNetConfig::new().with_patch(17).validate().unwrap_err();
        assert!(e.contains("patch = 17"), "{e}");
        let e = DescriptorNetConfig::new().with_channels1(0).validate().unwrap_err();
        assert!(e.contains("channels1"), "{e}");
    }

    #[test]
    fn save_and_load_round_trip_and_refuse_the_other_kind() {
        let dir = tempfile::tempdir().unwrap();
        let device = Device::flex();
        let cfg = DescriptorNetConfig::new()
            .with_channels1(4)
            .with_channels2(8)
            .with_dimension(16);
        let net = cfg.init(&device);
        let path = dir.path().join("model.bpk");
        save_descriptor(&path, &net, &cfg).unwrap();
        let (back, cfg2) = load_descriptor(dir.path(), &device).unwrap();
        assert_eq!(cfg2, cfg);
        let x = Tensor::<4>::random([2, 1, 16, 16], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let (a, b) = (
            to_vec(net.forward(x.clone())).unwrap(),
            to_vec(back.forward(x)).unwrap(),
        );
        assert_eq!(a, b);
        // The multi-patch loader refuses a descriptor, naming the similarity to use.
        let e = checkpoint::load_model(&path, &device).unwrap_err().to_string();
        assert!(e.contains("--similarity descriptor"), "{e}");
    }
}
