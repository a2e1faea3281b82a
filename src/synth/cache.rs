//! The scan cache behind `[data] synth` (see [`crate::learned::config::SynthEntry`]): synthetic scans
//! rendered on demand for training and kept for the next prep.
//!
//! Scan N lives in `CACHE/scanN`, a DTU root holding just that scan — byte for byte what
//! `mpsim synth --config C --seed S --first-scan N --scenes 1 --out CACHE/scanN` writes. A scan
//! is rendered into a hidden `CACHE/.scanN.partial-PID` folder and renamed into place only when
//! complete, so a `CACHE/scanN` folder is always a whole scan. It is reused when its
//! `Synth/scanN.json` records the same generator config (seed included) and scan seed, and
//! re-rendered otherwise. One cache folder serves one generator config: two configs sharing
//! it would re-render each other's scans.

use super::config::SynthConfig;
use super::dtu_layout::DtuLayout;
use super::generate::{scene_seed, write_scan};
use super::seed::derive;
use crate::error::{Error, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Stream of the reference-view offset under a scan's seed (distinct from the layout's streams).
const REFERENCE_STREAM: u64 = 0x5245_4653; // "REFS"

/// The folder of scan `scan` in `cache`: a DTU root with that one scan.
pub fn scan_dir(cache: &Path, scan: u32) -> PathBuf {
    cache.join(format!("scan{scan}"))
}

/// Whether `CACHE/scanN` holds scan `scan` of `config`: its manifest records this config (seed
/// included) and the scan's seed. Any read or parse problem counts as "not cached".
pub fn is_cached(cache: &Path, config: &SynthConfig, scan: u32) -> bool {
    let manifest = DtuLayout::new(&scan_dir(cache, scan)).manifest(scan);
    let Ok(text) = std::fs::read_to_string(&manifest) else {
        return false;
    };
    let (Ok(found), Ok(expected)) = (
        serde_json::from_str::<serde_json::Value>(&text),
        serde_json::to_value(config),
    ) else {
        return false;
    };
    found["config"] == expected && found["scan"] == scan && found["scene_seed"] == scene_seed(config.seed, scan)
}

/// `count` reference views of scan `scan` out of `views` (names "1".."views", as the DTU reader
/// names positions), evenly spread over the positions from an offset drawn from the scan's
/// seed, in increasing order. `None` (or `count ≥ views`) = every view.
pub fn reference_names(config: &SynthConfig, scan: u32, count: Option<usize>) -> Vec<String> {
    let views = config.cameras.views;
    let count = count.unwrap_or(views).min(views);
    if count == views {
        return (1..=views).map(|p| p.to_string()).collect();
    }
    let offset = (derive(scene_seed(config.seed, scan), REFERENCE_STREAM) % views as u64) as usize;
    let mut positions: Vec<usize> = (0..count).map(|i| (offset + i * views / count) % views + 1).collect();
    positions.sort_unstable();
    positions.iter().map(|p| p.to_string()).collect()
}

/// What [`ensure_scans`] did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CacheReport {
    pub cache: PathBuf,
    /// Scans rendered by this call (missing or made with another config/seed).
    pub rendered: Vec<u32>,
    /// Scans found complete and matching in the cache.
    pub reused: Vec<u32>,
    /// Wall time of the whole call.
    pub seconds: f64,
}

/// Makes sure every scan of `scans` is in `cache` for `config`, rendering the missing or
/// mismatching ones in parallel (one `progress` step per rendered scan; its length is set
/// here).
pub fn ensure_scans(
    config: &SynthConfig,
    cache: &Path,
    scans: &[u32],
    progress: &indicatif::ProgressBar,
) -> Result<CacheReport> {
    let start = Instant::now();
    let (reused, missing): (Vec<u32>, Vec<u32>) = scans.iter().partition(|&&s| is_cached(cache, config, s));
    progress.set_length(missing.len() as u64);
    if !missing.is_empty() {
        std::fs::create_dir_all(cache).map_err(|e| Error::io(cache, e))?;
    }
    let results: Vec<Result<()>> = missing
        .par_iter()
        .map(|&scan| {
            let r = render_into_cache(config, cache, scan);
            progress.inc(1);
            r
        })
        .collect();
    results.into_iter().collect::<Result<Vec<()>>>()?;
    Ok(CacheReport {
        cache: cache.to_path_buf(),
        rendered: missing,
        reused,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Renders scan `scan` into a temporary folder and renames it to `CACHE/scanN`, replacing an
/// outdated scan there.
fn render_into_cache(config: &SynthConfig, cache: &Path, scan: u32) -> Result<()> {
    let pid = std::process::id();
    let target = scan_dir(cache, scan);
    let partial = cache.join(format!(".scan{scan}.partial-{pid}"));
    remove_dir_if_present(&partial)?;
    if let Err(e) = write_scan(config, &partial, scan) {
        let _ = std::fs::remove_dir_all(&partial);
        return Err(e);
    }
    if target.exists() {
        // Move the outdated scan aside first: `rename` does not replace a non-empty folder.
        let stale = cache.join(format!(".scan{scan}.stale-{pid}"));
        remove_dir_if_present(&stale)?;
        std::fs::rename(&target, &stale).map_err(|e| Error::io(&target, e))?;
        remove_dir_if_present(&stale)?;
    }
    if let Err(e) = std::fs::rename(&partial, &target) {
        // Another prep may have put the same scan there meanwhile; that one is as good.
        let _ = std::fs::remove_dir_all(&partial);
        if !is_cached(cache, config, scan) {
            return Err(Error::io(&target, e));
        }
    }
    Ok(())
}

fn remove_dir_if_present(dir: &Path) -> Result<()> {
    match std::fs::remove_dir_all(dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(dir, e)),
        _ => Ok(()),
    }
}
