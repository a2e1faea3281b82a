//! Shared helpers for the integration tests. Real data lives in `../shared/data` (override with
//! MPSIM_SHARED_DATA); CI has it too, so tests that need it fail loudly when it is missing.
#![allow(dead_code)]

use std::path::PathBuf;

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

pub fn mpsim_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_mpsim"))
}
