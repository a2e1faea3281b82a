//! Training on real data (Middlebury 2005: Art trains, Dolls validates): the tiny config must
//! learn, resume must continue exactly, divergence and bad configs must fail clearly.

mod common;

use mpsim::learned::checkpoint::{list_checkpoints, load_model};
use mpsim::learned::config::TrainingConfig;
use mpsim::learned::training::{SampleSet, TrainOptions, evaluate, train};
use std::path::Path;

fn options(dir: &Path) -> TrainOptions {
    TrainOptions {
        run_dir: dir.to_path_buf(),
        resume: false,
        progress: false,
        stop_after: None,
    }
}

#[test]
fn tiny_config_learns_on_real_data() {
    let cfg = common::tiny_config();
    let dir = tempfile::tempdir().unwrap();
    let report = train(&cfg, &options(dir.path())).unwrap();
    assert_eq!(report.steps, cfg.train.iterations);
    let vals = report.validations();
    let (first, last) = (vals[0], *vals.last().unwrap());
    eprintln!("validation: {vals:?}");
    assert_eq!(first.0, 0, "the untrained network is validated first");
    assert!(
        (first.2 - 0.5).abs() < 0.1,
        "untrained accuracy {} should be near chance",
        first.2
    );
    assert!(
        last.1 < first.1 - 0.15,
        "validation loss did not fall: {} → {}",
        first.1,
        last.1
    );
    assert!(
        last.2 > 0.75,
        "validation accuracy {} is not clearly above chance",
        last.2
    );
    for f in [
        "model.bpk",
        "model.json",
        "log.csv",
        "curves.png",
        "config.json",
        "train.idx",
        "val.idx",
    ] {
        assert!(dir.path().join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(dir.path().join("log.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + report.log.len());
    let png = image::open(dir.path().join("curves.png")).unwrap();
    assert_eq!((png.width(), png.height()), (1000, 800));
    assert!(list_checkpoints(dir.path()).unwrap().len() <= cfg.train.keep_checkpoints);

    // The saved model (rebuilt from model.json) reproduces the final validation numbers.
    let (model, net) = load_model(&dir.path().join("model.bpk"), &burn::tensor::Device::flex()).unwrap();
    let want = cfg.model.net_config(cfg.data.views, cfg.data.window).unwrap();
    assert_eq!(
        serde_json::to_string(&net).unwrap(),
        serde_json::to_string(&want).unwrap()
    );
    let set = SampleSet::open(
        &dir.path().join("val.idx"),
        &cfg.data.validation,
        mpsim::learned::data::InputNorm::GLOBAL,
    )
    .unwrap();
    let (loss, acc) = evaluate(&model, &set, cfg.train.validation_samples, 256, cfg.data.window).unwrap();
    assert!(
        (loss - last.1).abs() < 1e-4 && (acc - last.2).abs() < 1e-9,
        "{loss}/{acc} vs {last:?}"
    );
}

#[test]
fn resume_after_interruption_continues_exactly() {
    let mut cfg = common::tiny_config();
    cfg.train.iterations = 6;
    cfg.train.batch_size = 16;
    cfg.train.checkpoint_every = 3;
    cfg.train.validate_every = 3;
    cfg.train.validation_samples = 64;
    cfg.data.samples_per_reference = 200;
    let straight = tempfile::tempdir().unwrap();
    let a = train(&cfg, &options(straight.path())).unwrap();

    let killed = tempfile::tempdir().unwrap();
    let mut opts = options(killed.path());
    opts.stop_after = Some(4); // dies after iteration 4; the last checkpoint is iteration 3
    train(&cfg, &opts).unwrap();
    // Simulate the kill: drop what iteration 4 wrote after the checkpoint at 3.
    let cps = list_checkpoints(killed.path()).unwrap();
    assert_eq!(cps.iter().map(|c| c.0).collect::<Vec<_>>(), vec![3, 4]);
    std::fs::remove_dir_all(&cps[1].1).unwrap();

    let again = train(&cfg, &options(killed.path()));
    let e = again.err().unwrap().to_string();
    assert!(
        e.contains("--resume"),
        "restarting over checkpoints must ask for --resume: {e}"
    );
    let mut opts = options(killed.path());
    opts.resume = true;
    let b = train(&cfg, &opts).unwrap();
    assert_eq!(b.steps, 6);
    // Same weights: identical outputs on a fixed input (the files differ in parameter ids).
    let device = burn::tensor::Device::flex();
    let (ma, _) = load_model(&straight.path().join("model.bpk"), &device).unwrap();
    let (mb, _) = load_model(&killed.path().join("model.bpk"), &device).unwrap();
    let x: Vec<f32> = (0..5 * 32 * 32)
        .map(|i| ((i * 7919) % 255) as f32 / 64.0 - 2.0)
        .collect();
    let input =
        || burn::tensor::Tensor::<4>::from_data(burn::tensor::TensorData::new(x.clone(), [1, 5, 32, 32]), &device);
    let oa = mpsim::learned::backend::to_vec(ma.forward(input())).unwrap();
    let ob = mpsim::learned::backend::to_vec(mb.forward(input())).unwrap();
    assert_eq!(oa, ob, "resumed weights differ from the uninterrupted run");
    let va = a.validations().last().copied().unwrap();
    let vb = b.validations().last().copied().unwrap();
    assert_eq!(va, vb);
}

#[test]
fn divergence_stops_with_a_clear_message() {
    let mut cfg = common::tiny_config();
    cfg.train.optimizer = mpsim::learned::config::Optimizer::Sgd;
    cfg.train.learning_rate = 1e12;
    cfg.train.iterations = 50;
    cfg.train.batch_size = 16;
    cfg.train.validation_samples = 16;
    cfg.data.samples_per_reference = 100;
    let dir = tempfile::tempdir().unwrap();
    let e = train(&cfg, &options(dir.path()))
        .expect_err("a 1e12 learning rate must diverge")
        .to_string();
    assert!(e.contains("diverged") && e.contains("learning_rate"), "{e}");
}

#[test]
fn bad_configs_name_the_file_and_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let base = "name = \"x\"\n[data]\nscenes = [{ path = \"a\" }]\n";
    let p = write("unknown.toml", &format!("{base}[train]\nlearning_rat = 0.1\n"));
    let e = TrainingConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("unknown.toml") && e.contains("learning_rat"), "{e}");
    let p = write("lr.toml", &format!("{base}[train]\nlearning_rate = -1.0\n"));
    let e = TrainingConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("lr.toml") && e.contains("learning_rate"), "{e}");
    // 7×7 kernels do not reduce a 32×32 window to a whole score grid.
    let p = write("window.toml", &format!("{base}[model]\nkernel = 7\n"));
    let e = TrainingConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("window.toml") && e.contains("window = 32"), "{e}");
    let p = write("fusion.toml", &format!("{base}[model]\nfusion = \"max\"\n"));
    let e = TrainingConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("fusion.toml") && e.contains("max"), "{e}");

    let out = std::process::Command::new(common::mpsim_bin())
        .args(["train", dir.path().join("missing.toml").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("missing.toml"), "{err}");
}

/// `[train] init_from`: the run starts from a trained model's weights (its first validation is
/// that model's, not chance); another architecture is refused, naming the file.
#[test]
fn init_from_starts_at_the_given_model_and_refuses_another_architecture() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut cfg = common::tiny_config();
    cfg.train.init_from = Some(root.join("runs/tiny/model.bpk"));
    let dir = tempfile::tempdir().unwrap();
    let mut opts = options(dir.path());
    opts.stop_after = Some(1);
    let report = train(&cfg, &opts).unwrap();
    let first = report.validations()[0];
    assert_eq!(first.0, 0);
    assert!(
        first.2 > 0.7,
        "initialised run starts at accuracy {} (chance 0.5)",
        first.2
    );

    cfg.train.init_from = Some(root.join("runs/dense_mv1/model.bpk"));
    let dir = tempfile::tempdir().unwrap();
    let e = train(&cfg, &options(dir.path())).unwrap_err().to_string();
    assert!(e.contains("dense_mv1/model.bpk") && e.contains("init_from"), "{e}");
}
