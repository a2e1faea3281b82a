//! Atomic writes (temp file + rename, see `data_prep::atomic`) with mpsim's error type.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Writes the bytes produced by `write` to `path` atomically.
pub fn write_atomic<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut dyn Write) -> std::io::Result<()>,
{
    data_prep::atomic::write_atomic(path, write).map_err(|e| Error::io(path, e))
}

/// Writes a whole byte buffer atomically.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}
