//! `mpsim train` on a `[descriptor]` config (configs/descriptor.toml, cut down): the learned
//! descriptor trains through the shared loop (log, curves, model files tagged as a descriptor),
//! resumes exactly, and the config section is validated.

mod common;

use burn::prelude::*;
use mpsim::learned::checkpoint::list_checkpoints;
use mpsim::learned::config::TrainingConfig;
use mpsim::learned::descriptor::load_descriptor;
use mpsim::learned::training::{TrainOptions, train};
use std::path::Path;

/// configs/descriptor.toml on two scenes with few samples, its paths pointed at the shared
/// data folder, the index in `index_dir`.
fn small_config(index_dir: &Path) -> TrainingConfig {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut cfg = TrainingConfig::load(&root.join("configs/descriptor.toml")).unwrap();
    let data = common::shared_data();
    cfg.data.scenes.truncate(2);
    for s in cfg.data.scenes.iter_mut().chain(cfg.data.validation.iter_mut()) {
        let rel = s.path.strip_prefix("../shared/data").unwrap().to_path_buf();
        s.path = data.join(rel);
    }
    cfg.data.samples_per_reference = 300;
    cfg.data.index_dir = Some(index_dir.to_path_buf());
    cfg.train.iterations = 6;
    cfg.train.batch_size = 32;
    cfg.train.checkpoint_every = 3;
    cfg.train.validate_every = 3;
    cfg.train.validation_samples = 128;
    cfg.train.log_every = 3;
    cfg
}

fn options(dir: &Path, resume: bool, stop_after: Option<u64>) -> TrainOptions {
    TrainOptions {
        run_dir: dir.to_path_buf(),
        resume,
        progress: false,
        stop_after,
    }
}

#[test]
fn descriptor_trains_and_resumes_exactly() {
    let index = tempfile::tempdir().unwrap();
    let cfg = small_config(index.path());
    let straight = tempfile::tempdir().unwrap();
    let a = train(&cfg, &options(straight.path(), false, None)).unwrap();
    assert_eq!(a.steps, 6);
    for f in ["model.bpk", "model.json", "log.csv", "curves.png", "config.json"] {
        assert!(straight.path().join(f).is_file(), "{f} missing");
    }
    let json = std::fs::read_to_string(straight.path().join("model.json")).unwrap();
    assert!(json.contains("\"kind\": \"descriptor\""), "{json}");
    let vals = a.validations();
    assert_eq!(vals.iter().map(|v| v.0).collect::<Vec<_>>(), vec![0, 3, 6]);
    assert!(
        vals.iter().all(|v| v.1.is_finite() && (0.0..=1.0).contains(&v.2)),
        "{vals:?}"
    );

    let killed = tempfile::tempdir().unwrap();
    train(&cfg, &options(killed.path(), false, Some(4))).unwrap();
    let cps = list_checkpoints(killed.path()).unwrap();
    assert_eq!(
        cps.iter().map(|c| c.0).collect::<Vec<_>>(),
        vec![4],
        "keep_checkpoints = 1"
    );
    // Kill after the checkpoint at 3 was written: resume from a copy of the run at 3.
    let again = tempfile::tempdir().unwrap();
    train(&cfg, &options(again.path(), false, Some(3))).unwrap();
    let b = train(&cfg, &options(again.path(), true, None)).unwrap();
    assert_eq!(b.steps, 6);
    let device = Device::flex();
    let (ma, _) = load_descriptor(straight.path(), &device).unwrap();
    let (mb, _) = load_descriptor(again.path(), &device).unwrap();
    let x: Vec<f32> = (0..2 * 16 * 16)
        .map(|i| ((i * 7919) % 255) as f32 / 64.0 - 2.0)
        .collect();
    let input = || Tensor::<4>::from_data(TensorData::new(x.clone(), [2, 1, 16, 16]), &device);
    let (oa, ob) = (
        mpsim::learned::backend::to_vec(ma.forward(input())).unwrap(),
        mpsim::learned::backend::to_vec(mb.forward(input())).unwrap(),
    );
    assert_eq!(oa, ob, "resumed weights differ from the uninterrupted run");
    assert_eq!(a.validations().last(), b.validations().last());
}

#[test]
fn descriptor_sections_are_validated() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let base = "name = \"x\"\n[data]\nwindow = 16\nscenes = [{ path = \"a\" }]\n";
    let p = write("ok.toml", &format!("{base}[descriptor]\n"));
    let cfg = TrainingConfig::load(&p).unwrap();
    assert_eq!(cfg.descriptor.unwrap().net_config(16).unwrap().linear_inputs(), 128);
    let p = write("model.toml", &format!("{base}[descriptor]\n[model]\nchannels1 = 8\n"));
    let e = TrainingConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("model.toml") && e.contains("remove [model]"), "{e}");
    let p = write(
        "window.toml",
        &(base.replace("window = 16", "window = 17") + "[descriptor]\n"),
    );
    let e = TrainingConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("window.toml") && e.contains("window = 17"), "{e}");
    let p = write("margin.toml", &format!("{base}[descriptor]\nmargin = 3.0\n"));
    let e = TrainingConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("margin = 3"), "{e}");
    let p = write("key.toml", &format!("{base}[descriptor]\nchanels1 = 8\n"));
    let e = TrainingConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("key.toml") && e.contains("chanels1"), "{e}");
}
