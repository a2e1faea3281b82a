//! Model files and training checkpoints.
//!
//! A trained model is `model.bpk` (burnpack weights) with `model.json` (the
//! [`MultiPatchNetConfig`]) beside it, so `--model FILE` rebuilds the right architecture
//! (`--model DIR` means `DIR/model.bpk`). `model.json` also holds `sha256`, the SHA-256 of the
//! weights file followed by the architecture ([`model_digest`]): a corrupt `.bpk`, or a
//! `model.json` edited after training (even a field the tensor shapes do not show, such as
//! `views` of a mean-fusion model), is refused. Files written before that field existed load
//! without the check; their architecture is still checked against the weights' shapes.
//!
//! A checkpoint is a folder `checkpoints/step-NNNNNNNNN/` holding `model.bpk`, `optim.bpk`
//! (SGD momentum) and `state.json` (step, sample-order RNG seed, log rows, and the SHA-256 of
//! the two weight files). It is written into a temporary folder and renamed into place, so a
//! killed run leaves either the whole checkpoint or none; `--resume` continues from the newest
//! one that loads and verifies, warning about (and skipping) newer ones that do not.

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
pub fn model_bytes<M: Module>(model: &M) -> Result<Vec<u8>> {
    let bytes = model
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| Error::config(format!("serialising the model: {e:?}")))?;
    Ok(bytes.to_vec())
}

/// The key of `model.json` that holds [`model_digest`] (hex).
const DIGEST_KEY: &str = "sha256";

/// Lower-case hex SHA-256 of `parts`, one after the other.
pub fn sha256_hex(parts: &[&[u8]]) -> String {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    for p in parts {
        h.update(p);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// `value` with every object's keys sorted, compact: the same text for the same content
/// whatever the layout or key order of the file it came from.
fn canonical_json(value: &serde_json::Value) -> String {
    fn sorted(v: &serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Object(map) => {
                let mut keys: Vec<&String> = map.keys().collect();
                keys.sort();
                serde_json::Value::Object(keys.into_iter().map(|k| (k.clone(), sorted(&map[k]))).collect())
            }
            serde_json::Value::Array(a) => serde_json::Value::Array(a.iter().map(sorted).collect()),
            other => other.clone(),
        }
    }
    sorted(value).to_string()
}

/// The digest `model.json` records: SHA-256 of the weights file, a newline, and the canonical
/// JSON of `model.json`'s other fields (as written, so fields added to the config later do not
/// change the digest of older files).
pub fn model_digest(weights: &[u8], architecture: &serde_json::Value) -> String {
    sha256_hex(&[weights, b"\n", canonical_json(architecture).as_bytes()])
}

/// Writes `path` (weights) and `model.json` beside it (`config`, the architecture, with their
/// [`model_digest`]), both atomically; the weights first, so a crash in between leaves a pair
/// the digest refuses rather than one that loads wrongly. Any module: the multi-patch network
/// with its [`MultiPatchNetConfig`], the descriptor with its config tagged by
/// [`KIND_KEY`] (`crate::learned::descriptor`).
pub fn save_model<M: Module, C: Serialize>(path: &Path, model: &M, config: &C) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let weights = model_bytes(model)?;
    let mut value = serde_json::to_value(config).map_err(|e| Error::config(e.to_string()))?;
    let digest = model_digest(&weights, &value);
    if let Some(obj) = value.as_object_mut() {
        obj.insert(DIGEST_KEY.into(), serde_json::Value::String(digest));
    }
    let json = serde_json::to_string_pretty(&value).map_err(|e| Error::config(e.to_string()))?;
    write_bytes_atomic(path, &weights)?;
    write_bytes_atomic(&config_path_for(path), json.as_bytes())
}

/// `model.json` beside a weights file.
pub fn config_path_for(model: &Path) -> PathBuf {
    model.with_file_name("model.json")
}

/// What `--model` names: a weights file, or a run folder (its `model.bpk`).
pub fn resolve_model_path(path: &Path) -> Result<PathBuf> {
    let file = if path.is_dir() {
        path.join("model.bpk")
    } else {
        path.to_path_buf()
    };
    if !file.is_file() {
        let why = if path.is_dir() {
            format!("the folder {} holds no model.bpk (is it a run folder?)", path.display())
        } else {
            "no such model file (give a model.bpk, or the run folder that holds one)".into()
        };
        return Err(Error::invalid(&file, why));
    }
    Ok(file)
}

pub fn load_model_config(model: &Path) -> Result<MultiPatchNetConfig> {
    Ok(read_model_record(model)?.0)
}

/// `model.json` beside `model`, parsed, with its recorded digest (if any) and the architecture
/// fields the digest covers.
fn read_model_record(model: &Path) -> Result<(MultiPatchNetConfig, Option<String>, serde_json::Value)> {
    let (cpath, text) = read_model_json(model)?;
    parse_model_config(&cpath, &text)
}

/// The path and text of `model.json` beside `model`.
fn read_model_json(model: &Path) -> Result<(PathBuf, String)> {
    let cpath = config_path_for(model);
    let text = std::fs::read_to_string(&cpath).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::invalid(
                &cpath,
                format!(
                    "missing: {} needs the model.json written beside it by `mpsim train`",
                    model.display()
                ),
            )
        } else {
            Error::io(&cpath, e)
        }
    })?;
    Ok((cpath, text))
}

/// For modules other than the multi-patch network (which [`load_model`] rebuilds itself): the
/// weights file `path` names ([`resolve_model_path`]), the architecture `model.json` records
/// (digest removed) and the weights, checked against that digest. The caller builds its module
/// from the architecture and hands it to [`load_weights`].
pub fn read_verified_model(path: &Path) -> Result<(PathBuf, serde_json::Value, Vec<u8>)> {
    let path = resolve_model_path(path)?;
    let (cpath, text) = read_model_json(&path)?;
    let (architecture, digest) = parse_model_json(&cpath, &text)?;
    let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    verify_digest(&path, &bytes, digest.as_deref(), &architecture)?;
    Ok((path, architecture, bytes))
}

/// The key of `model.json` naming a model that is not the multi-patch network (the learned
/// descriptor writes `"kind": "descriptor"`); absent = the multi-patch network.
pub const KIND_KEY: &str = "kind";

/// Parses and validates a `model.json`. Files written before the branch had its `pool` switch
/// lack that field; they are the paper's pooled branch.
fn parse_model_config(cpath: &Path, text: &str) -> Result<(MultiPatchNetConfig, Option<String>, serde_json::Value)> {
    let (architecture, digest) = parse_model_json(cpath, text)?;
    if let Some(kind) = architecture.get(KIND_KEY) {
        return Err(Error::invalid(
            cpath,
            format!(
                "this model is a {kind} (\"{KIND_KEY}\"), not the multi-patch similarity network; \
                 use it with --similarity {}",
                kind.as_str().unwrap_or("?")
            ),
        ));
    }
    let mut value = architecture.clone();
    if let Some(top) = value.as_object_mut() {
        top.entry("normalization_window").or_insert(serde_json::Value::from(0));
        top.entry("normalization_epsilon")
            .or_insert(serde_json::Value::from(crate::learned::data::LOCAL_NORM_EPSILON));
    }
    if let Some(branch) = value.get_mut("branch").and_then(|b| b.as_object_mut()) {
        branch.entry("pool").or_insert(serde_json::Value::Bool(true));
    }
    let cfg: MultiPatchNetConfig =
        serde_json::from_value(value).map_err(|e| Error::invalid(cpath, format!("not a model config: {e}")))?;
    cfg.validate().map_err(|m| Error::invalid(cpath, m))?;
    Ok((cfg, digest, architecture))
}

/// A `model.json`'s fields without the digest (the architecture, as written) and the digest.
fn parse_model_json(cpath: &Path, text: &str) -> Result<(serde_json::Value, Option<String>)> {
    let mut value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| Error::parse(cpath, e.line(), e.to_string()))?;
    let digest = match value.as_object_mut().and_then(|o| o.remove(DIGEST_KEY)) {
        None => None,
        Some(serde_json::Value::String(d)) if d.len() == 64 && d.bytes().all(|b| b.is_ascii_hexdigit()) => {
            Some(d.to_ascii_lowercase())
        }
        Some(other) => {
            return Err(Error::invalid(
                cpath,
                format!("\"{DIGEST_KEY}\" must be 64 hex digits (a SHA-256), got {other}"),
            ));
        }
    };
    Ok((value, digest))
}

/// Checks the weights against the digest `model.json` records (when it records one).
fn verify_digest(path: &Path, weights: &[u8], digest: Option<&str>, architecture: &serde_json::Value) -> Result<()> {
    let Some(want) = digest else { return Ok(()) };
    let got = model_digest(weights, architecture);
    if got != want {
        return Err(Error::invalid(
            path,
            format!(
                "checksum mismatch: model.json records sha256 {}…, the weights with this model.json give {}…; \
                 the weights file is corrupt or model.json was edited after training (restore both from the run)",
                &want[..12],
                &got[..12]
            ),
        ));
    }
    Ok(())
}

/// Rebuilds the architecture from `model.json` and loads the weights onto `device`. `path` is a
/// weights file or a run folder ([`resolve_model_path`]).
pub fn load_model(path: &Path, device: &Device) -> Result<(MultiPatchNet, MultiPatchNetConfig)> {
    let path = &resolve_model_path(path)?;
    let (cfg, digest, architecture) = read_model_record(path)?;
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    verify_digest(path, &bytes, digest.as_deref(), &architecture)?;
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
    let (cfg, digest, architecture) = parse_model_config(&config_path_for(path), config_json)?;
    verify_digest(path, weights, digest.as_deref(), &architecture)?;
    let model = load_weights(cfg.init(device), path, weights.to_vec())?;
    Ok((model, cfg))
}

/// Loads burnpack `bytes` (read from `path`, named in errors) into `model`, whose architecture
/// must match them.
pub fn load_weights<M: Module>(model: M, path: &Path, bytes: Vec<u8>) -> Result<M> {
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
pub fn save_checkpoint<M: Module>(
    run_dir: &Path,
    model: &M,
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
    let weights = model_bytes(model)?;
    write_bytes_atomic(&tmp.join("model.bpk"), &weights)?;
    let optim_bytes = optim
        .into_bytes()
        .map_err(|e| Error::config(format!("serialising the optimiser: {e:?}")))?;
    write_bytes_atomic(&tmp.join("optim.bpk"), &optim_bytes)?;
    let mut value = serde_json::to_value(state).map_err(|e| Error::config(e.to_string()))?;
    if let Some(obj) = value.as_object_mut() {
        obj.insert("model_sha256".into(), sha256_hex(&[&weights]).into());
        obj.insert("optim_sha256".into(), sha256_hex(&[&optim_bytes]).into());
    }
    let json = serde_json::to_string(&value).map_err(|e| Error::config(e.to_string()))?;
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

/// Loads a checkpoint folder into a freshly built `model` and `optim`, checking the weight
/// files against the SHA-256 in `state.json` (checkpoints written before it had them load
/// unchecked).
pub fn load_checkpoint<M: Module>(
    dir: &Path,
    model: M,
    optim: ModuleOptimizer,
) -> Result<(M, ModuleOptimizer, TrainState)> {
    let spath = dir.join("state.json");
    let text = std::fs::read_to_string(&spath).map_err(|e| Error::io(&spath, e))?;
    let mut value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::parse(&spath, e.line(), e.to_string()))?;
    let mut digest = |key: &str| -> Option<String> {
        value
            .as_object_mut()
            .and_then(|o| o.remove(key))
            .and_then(|v| v.as_str().map(str::to_owned))
    };
    let (model_digest, optim_digest) = (digest("model_sha256"), digest("optim_sha256"));
    let state: TrainState =
        serde_json::from_value(value).map_err(|e| Error::invalid(&spath, format!("not a checkpoint state: {e}")))?;
    let read_verified = |name: &str, want: Option<&String>| -> Result<Vec<u8>> {
        let path = dir.join(name);
        let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
        if let Some(want) = want
            && sha256_hex(&[&bytes]) != *want
        {
            return Err(Error::invalid(
                &path,
                format!(
                    "checksum mismatch with state.json ({} bytes): the file is corrupt",
                    bytes.len()
                ),
            ));
        }
        Ok(bytes)
    };
    let mpath = dir.join("model.bpk");
    let model = load_weights(model, &mpath, read_verified("model.bpk", model_digest.as_ref())?)?;
    let opath = dir.join("optim.bpk");
    let optim = optim
        .from_bytes(Bytes::from_bytes_vec(read_verified(
            "optim.bpk",
            optim_digest.as_ref(),
        )?))
        .map_err(|e| record_err(&opath, e))?;
    Ok((model, optim, state))
}

/// A checkpoint [`load_newest_valid`] could load.
pub struct Resumed<M> {
    pub dir: PathBuf,
    pub model: M,
    pub optim: ModuleOptimizer,
    pub state: TrainState,
}

/// The newest of `checkpoints` (oldest first, as [`list_checkpoints`] gives them) that loads
/// and verifies, into a model and optimiser from `fresh`. Each unusable newer one is named in a
/// warning on stderr and skipped; `None` when there are no checkpoints, an error naming every
/// one when none is usable (a fresh start would silently throw the run away).
pub fn load_newest_valid<M: Module>(
    checkpoints: &[(u64, PathBuf)],
    mut fresh: impl FnMut() -> (M, ModuleOptimizer),
) -> Result<Option<Resumed<M>>> {
    let mut bad = Vec::new();
    for (_, dir) in checkpoints.iter().rev() {
        let (model, optim) = fresh();
        match load_checkpoint(dir, model, optim) {
            Ok((model, optim, state)) => {
                return Ok(Some(Resumed {
                    dir: dir.clone(),
                    model,
                    optim,
                    state,
                }));
            }
            Err(e) => {
                eprintln!(
                    "warning: checkpoint {} is unusable ({e}); falling back to the previous one",
                    dir.display()
                );
                bad.push(format!("{}: {e}", dir.display()));
            }
        }
    }
    match checkpoints.last() {
        None => Ok(None),
        Some((_, dir)) => Err(Error::invalid(
            dir.parent().unwrap_or(dir),
            format!("no usable checkpoint to resume from: {}", bad.join("; ")),
        )),
    }
}
