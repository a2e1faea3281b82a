//! Model files and training checkpoints.
//!
//! A trained model is `model.bpk` (burnpack weights) with `model.json` (the
//! [`MultiPatchNetConfig`]) beside it, so `--model FILE` rebuilds the right architecture.
//! A checkpoint is a folder `checkpoints/step-NNNNNNNNN/` holding `model.bpk`, `optim.bpk`
//! (SGD momentum) and `state.json` (step, sample-order RNG seed, log rows). It is written into a
//! temporary folder and renamed into place, so a killed run leaves either the whole checkpoint
//! or none; `--resume` continues from the newest complete one.

use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;
use crate::learned::model::{MultiPatchNet, MultiPatchNetConfig};
use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::prelude::*;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One row of the training log (`log.csv`). NaN = no value (JSON null in `state.json`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LogRow {
    pub step: u64,
    pub learning_rate: f64,
    /// NaN in the step-0 row (validation of the untrained network only).
    #[serde(with = "nan_as_null")]
    pub train_loss: f64,
    #[serde(with = "nan_as_null")]
    pub train_accuracy: f64,
    /// NaN when this row has no validation.
    #[serde(with = "nan_as_null")]
    pub val_loss: f64,
    #[serde(with = "nan_as_null")]
    pub val_accuracy: f64,
    #[serde(with = "nan_as_null")]
    pub samples_per_second: f64,
}

/// JSON has no NaN: write null, read null back as NaN.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// Everything besides weights and optimiser state that a resumed run needs.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
    /// Iterations completed.
    pub step: u64,
    /// The sample order is a pure function of (seed, epoch) and the cursor is step · batch, so
    /// this seed is the whole RNG state of the data stream.
    pub order_seed: u64,
    pub batch_size: usize,
    pub log: Vec<LogRow>,
}

fn record_err(path: &Path, e: impl std::fmt::Debug) -> Error {
    Error::invalid(path, format!("{e:?}"))
}

/// Serialises a module's weights to burnpack bytes.
pub fn model_bytes(model: &MultiPatchNet) -> Result<Vec<u8>> {
    let bytes = model
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| Error::config(format!("serialising the model: {e:?}")))?;
    Ok(bytes.to_vec())
}

/// Writes `path` (weights) and `model.json` beside it, both atomically.
pub fn save_model(path: &Path, model: &MultiPatchNet, config: &MultiPatchNetConfig) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let json = serde_json::to_string_pretty(config).map_err(|e| Error::config(e.to_string()))?;
    write_bytes_atomic(&config_path_for(path), json.as_bytes())?;
    write_bytes_atomic(path, &model_bytes(model)?)
}

/// `model.json` beside a weights file.
pub fn config_path_for(model: &Path) -> PathBuf {
    model.with_file_name("model.json")
}

pub fn load_model_config(model: &Path) -> Result<MultiPatchNetConfig> {
    let cpath = config_path_for(model);
    let text = std::fs::read_to_string(&cpath).map_err(|e| Error::io(&cpath, e))?;
    parse_model_config(&cpath, &text)
}

/// Parses and validates a `model.json`. Files written before the branch had its `pool` switch
/// lack that field; they are the paper's pooled branch.
fn parse_model_config(cpath: &Path, text: &str) -> Result<MultiPatchNetConfig> {
    let mut value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| Error::parse(cpath, e.line(), e.to_string()))?;
    if let Some(branch) = value.get_mut("branch").and_then(|b| b.as_object_mut()) {
        branch.entry("pool").or_insert(serde_json::Value::Bool(true));
    }
    let cfg: MultiPatchNetConfig =
        serde_json::from_value(value).map_err(|e| Error::invalid(cpath, format!("not a model config: {e}")))?;
    cfg.validate().map_err(|m| Error::invalid(cpath, m))?;
    Ok(cfg)
}

/// Rebuilds the architecture from `model.json` and loads the weights onto `device`.
pub fn load_model(path: &Path, device: &Device) -> Result<(MultiPatchNet, MultiPatchNetConfig)> {
    let cfg = load_model_config(path)?;
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let model = load_weights(cfg.init(device), path, bytes)?;
    Ok((model, cfg))
}

/// [`load_model`] from the two files' contents (the model compiled into the binary);
/// `path` names the weights in errors.
pub fn load_model_from_bytes(
    path: &Path,
    config_json: &str,
    weights: &[u8],
    device: &Device,
) -> Result<(MultiPatchNet, MultiPatchNetConfig)> {
    let cfg = parse_model_config(&config_path_for(path), config_json)?;
    let model = load_weights(cfg.init(device), path, weights.to_vec())?;
    Ok((model, cfg))
}

fn load_weights(model: MultiPatchNet, path: &Path, bytes: Vec<u8>) -> Result<MultiPatchNet> {
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| record_err(path, e))?;
    model.try_load_record(record).map_err(|e| {
        Error::invalid(
            path,
            format!("weights do not fit the architecture in model.json: {e:?}"),
        )
    })
}

fn checkpoints_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints")
}

/// Complete checkpoints of a run, oldest first.
pub fn list_checkpoints(run_dir: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let dir = checkpoints_dir(run_dir);
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for entry in std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))? {
        let entry = entry.map_err(|e| Error::io(&dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(step) = name.strip_prefix("step-").and_then(|s| s.parse::<u64>().ok())
            && entry.path().join("state.json").is_file()
        {
            out.push((step, entry.path()));
        }
    }
    out.sort();
    Ok(out)
}

/// Writes a checkpoint folder atomically and deletes all but the newest `keep`.
pub fn save_checkpoint(
    run_dir: &Path,
    model: &MultiPatchNet,
    optim: &ModuleOptimizer,
    state: &TrainState,
    keep: usize,
) -> Result<PathBuf> {
    let dir = checkpoints_dir(run_dir);
    let final_dir = dir.join(format!("step-{:09}", state.step));
    let tmp = dir.join(format!(".tmp-step-{:09}", state.step));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    write_bytes_atomic(&tmp.join("model.bpk"), &model_bytes(model)?)?;
    let optim_bytes = optim
        .into_bytes()
        .map_err(|e| Error::config(format!("serialising the optimiser: {e:?}")))?;
    write_bytes_atomic(&tmp.join("optim.bpk"), &optim_bytes)?;
    let json = serde_json::to_string(state).map_err(|e| Error::config(e.to_string()))?;
    write_bytes_atomic(&tmp.join("state.json"), json.as_bytes())?;
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir).map_err(|e| Error::io(&final_dir, e))?;
    }
    std::fs::rename(&tmp, &final_dir).map_err(|e| Error::io(&final_dir, e))?;
    let all = list_checkpoints(run_dir)?;
    for (_, old) in all.iter().take(all.len().saturating_sub(keep)) {
        std::fs::remove_dir_all(old).map_err(|e| Error::io(old, e))?;
    }
    Ok(final_dir)
}

/// Loads a checkpoint folder into a freshly built `model` and `optim`.
pub fn load_checkpoint(
    dir: &Path,
    model: MultiPatchNet,
    optim: ModuleOptimizer,
) -> Result<(MultiPatchNet, ModuleOptimizer, TrainState)> {
    let mpath = dir.join("model.bpk");
    let bytes = std::fs::read(&mpath).map_err(|e| Error::io(&mpath, e))?;
    let model = load_weights(model, &mpath, bytes)?;
    let opath = dir.join("optim.bpk");
    let bytes = std::fs::read(&opath).map_err(|e| Error::io(&opath, e))?;
    let optim = optim
        .from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| record_err(&opath, e))?;
    let spath = dir.join("state.json");
    let text = std::fs::read_to_string(&spath).map_err(|e| Error::io(&spath, e))?;
    let state: TrainState = serde_json::from_str(&text).map_err(|e| Error::parse(&spath, e.line(), e.to_string()))?;
    Ok((model, optim, state))
}
