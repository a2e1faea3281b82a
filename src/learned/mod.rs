//! The learned multi-patch similarity (Hartmann et al., ICCV 2017).
//!
//! - [`config`]: the training config (`configs/*.toml`: `[data]`, `[model]`, `[augment]`,
//!   `[train]`), validated before any work starts.
//! - [`model`]: the network (shared tanh branch, mean/concat fusion, fully convolutional head).
//! - [`data`]: per-view normalisation and patch cutting through the sweep's plane homography;
//!   [`augment`]: photometric augmentation of training patches (`[augment]`, off by default).
//! - [`training`]: the training loop ([`train_branch`]: the branch's forward and backward on the host,
//!   one chunk of patches per core); [`checkpoint`]: model files and resumable checkpoints;
//!   [`curves`]: `log.csv` and `curves.png`.
//! - [`inference`]: [`inference::LearnedCost`], the network as a [`crate::sweep::cost::PlaneCost`]
//!   (128×128 tiles → 25×25 scores at stride 4, reference features once per depth map, the
//!   `--prune` cascade), plus the 2-view pair scorer for the pairwise consensus;
//!   [`host_net`]: the same forward as single-threaded host GEMMs, the sweep's CPU engine
//!   ([`winograd`]: the head's first convolution by Winograd's F(4×4, 3×3) / F(2×2, 5×5));
//!   [`feature_warp`]: each source's branch once per depth map, sampled per plane
//!   (`--feature-warp S`, beyond the paper).
//! - [`bench`](mod@bench): training and sweep throughput against a measured matmul peak.
//! - [`backend`]: which burn device runs it (Flex CPU by default).
//! - [`shipped`]: the default model, compiled into the binary.
//! - [`descriptor`]: the learned 2-view descriptor (`--similarity descriptor`, a LIFT stand-in),
//!   trained by the same loop ([`descriptor_training`], a `[descriptor]` config section).
//!
//! ```text
//! mpsim train configs/middlebury.toml            # → runs/middlebury/model.bpk + model.json
//! mpsim train configs/middlebury.toml --resume   # continue a killed run exactly
//! ```

pub mod augment;
pub mod backend;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod curves;
pub mod data;
pub mod descriptor;
pub mod descriptor_training;
pub mod feature_warp;
pub mod host_net;
pub mod inference;
pub mod model;
pub mod shipped;
pub mod stereo;
pub mod train_branch;
pub mod training;
pub mod view_groups;
pub mod winograd;
