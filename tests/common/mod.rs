//! Shared helpers for the integration tests. Real data lives in `../shared/data` (override with
//! MPSIM_SHARED_DATA); CI has it too, so tests that need it fail loudly when it is missing.
#![allow(dead_code)]

use mpsim::learned::config::TrainingConfig;
use std::path::{Path, PathBuf};

pub fn shared_data() -> PathBuf {
    let dir = std::env::var_os("MPSIM_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    assert!(
        dir.join("README.md").is_file(),
        "real test data not found at {} (set MPSIM_SHARED_DATA)",
        dir.display()
    );
    dir
}

/// The sweep views of a Middlebury rig: reference `reference`, sources by name (e.g. view 1
/// with 0, 2, 3, 4, the paper's 5-view setting).
pub fn rig_views<'a>(
    scene: &'a mpsim::scene::Scene,
    reference: &str,
    sources: &[&str],
) -> mpsim::sweep::cost::SweepViews<'a> {
    let view = |n: &str| &scene.views[scene.view_index(n).unwrap()];
    mpsim::sweep::cost::SweepViews {
        reference: view(reference),
        sources: sources.iter().map(|n| view(n)).collect(),
    }
}

pub fn mpsim_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_mpsim"))
}

/// configs/tiny.toml (the CI training run) with its scene paths pointed at the shared data.
pub fn tiny_config() -> TrainingConfig {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut cfg = TrainingConfig::load(&root.join("configs/tiny.toml")).unwrap();
    let data = shared_data();
    for s in cfg.data.scenes.iter_mut().chain(cfg.data.validation.iter_mut()) {
        let name = s.path.file_name().unwrap().to_owned();
        s.path = data.join("middlebury2005").join(name);
    }
    cfg
}

/// Writes `text` as config `dir/name` and returns the error loading it gives (it must fail).
pub fn config_error(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    TrainingConfig::load(&p).unwrap_err().to_string()
}

/// Loads each `(file name, body, expected text)` as config `base + body` in `dir` and checks
/// that it fails with an error naming the file and containing the expected text.
pub fn assert_config_errors(dir: &Path, base: &str, cases: &[(&str, &str, &str)]) {
    for &(name, body, want) in cases {
        let e = config_error(dir, name, &format!("{base}{body}"));
        assert!(e.contains(name) && e.contains(want), "{name}: {e}");
    }
}
