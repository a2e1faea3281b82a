//! Fallback sampler for scenes with dense per-view ground-truth depth (Middlebury, HoloLens,
//! MVSNet-style depth maps): positives are GT pixels whose whole window lies in the reference
//! image, each paired with a negative at the same pixel ±`negative_offset` planes off the GT
//! plane (Sec. 3.2 of the paper). Point-cloud ground truth (DTU) goes through `mpsim prep`
//! (hidden-point removal + sampling in `data_prep`); this writes the same `train.idx`/`val.idx`
//! format ([`data_prep::index`]), so the trainer does not care which produced an index.

use crate::config::{DataConfig, SceneEntry, TrainingConfig};
use crate::error::{Error, Result};
use crate::readers::load_scene;
use crate::scene::Scene;
use crate::sweep::depth_planes::DepthPlanes;
use crate::sweep::homography::{PlaneHomography, apply};
use crate::view_selection::{ViewSelectionOptions, select_sources};
use data_prep::index::IndexWriter;
use data_prep::sample::{MAX_SOURCES, SampleSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What an index's metadata records about the scenes its samples refer to (by position).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct IndexScene {
    pub path: PathBuf,
    pub scale: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct IndexMetadata {
    pub scenes: Vec<IndexScene>,
    #[serde(default)]
    pub producer: String,
}

impl IndexMetadata {
    pub fn for_entries(entries: &[SceneEntry], producer: &str) -> Self {
        IndexMetadata {
            scenes: entries
                .iter()
                .map(|e| IndexScene {
                    path: e.path.clone(),
                    scale: e.scale,
                })
                .collect(),
            producer: producer.into(),
        }
    }
}

/// Loads a configured scene at its training resolution.
pub fn load_entry(entry: &SceneEntry) -> Result<Scene> {
    let scene = load_scene(&entry.path, entry.format.as_deref())?;
    Ok(scene.scaled(entry.scale))
}

/// Reference view indices of an entry: the named ones, or every view with GT depth.
pub fn reference_indices(scene: &Scene, entry: &SceneEntry) -> Result<Vec<usize>> {
    if entry.references.is_empty() {
        let refs: Vec<usize> = (0..scene.views.len())
            .filter(|&i| scene.views[i].gt_depth.is_some())
            .collect();
        if refs.is_empty() {
            return Err(Error::invalid(
                &entry.path,
                "no view has ground-truth depth; name references or use `mpsim prep` for point-cloud ground truth",
            ));
        }
        return Ok(refs);
    }
    entry
        .references
        .iter()
        .map(|name| {
            scene.view_index(name).ok_or_else(|| {
                Error::invalid(
                    &entry.path,
                    format!("no view named '{name}'; views are {}", scene.view_names()),
                )
            })
        })
        .collect()
}

/// Samples one scene: `samples_per_reference` (positive, negative) pairs per reference view,
/// pushed as consecutive records.
pub fn sample_scene(
    scene: &Scene,
    entry: &SceneEntry,
    scene_index: u16,
    data: &DataConfig,
    rng: &mut ChaCha8Rng,
    out: &mut IndexWriter,
) -> Result<u64> {
    let mut written = 0u64;
    let half = (data.window / 2) as i64;
    for r in reference_indices(scene, entry)? {
        let view = &scene.views[r];
        let gt = view.gt_depth.as_ref().ok_or_else(|| {
            Error::invalid(
                &view.path,
                format!("reference view '{}' has no ground-truth depth", view.name),
            )
        })?;
        let range = view
            .depth_range
            .or(scene.depth_range)
            .ok_or_else(|| Error::invalid(&scene.root, "scene has no depth range to place the sweep planes in"))?;
        let planes = DepthPlanes::new(range, data.planes).map_err(|m| Error::invalid(&scene.root, m))?;
        let sources = select_sources(scene, r, data.views - 1, &ViewSelectionOptions::default())?;
        let mut src = [0u16; MAX_SOURCES];
        for (k, &s) in sources.iter().enumerate() {
            src[k] = s as u16;
        }
        let homs: Vec<PlaneHomography> = sources
            .iter()
            .map(|&s| PlaneHomography::new(&view.camera, &scene.views[s].camera))
            .collect();
        let (w, h) = (gt.width as i64, gt.height as i64);
        if w < 2 * half || h < 2 * half {
            return Err(Error::invalid(
                &view.path,
                format!("image smaller than the {}-pixel window", data.window),
            ));
        }
        let target = data.samples_per_reference as u64;
        let mut accepted = 0u64;
        let mut attempts = 0u64;
        // Rejection sampling over the window-complete area; give up after many misses (sparse GT).
        while accepted < target && attempts < target * 200 {
            attempts += 1;
            let x = rng.random_range(half..=w - half) as usize;
            let y = rng.random_range(half..=h - half) as usize;
            if x >= gt.width || y >= gt.height {
                continue;
            }
            let d = gt.get(x, y) as f64;
            if !(d.is_finite() && d > 0.0) {
                continue;
            }
            let gi = planes.index_of(d);
            if !(0.0..=(data.planes - 1) as f64).contains(&gi) {
                continue;
            }
            // The GT point must land inside every source (else the positive shows nothing).
            let inside = sources.iter().zip(&homs).all(|(&s, hm)| {
                let (u, v) = apply(&hm.at_depth(d), x as f64, y as f64);
                let c = &scene.views[s].camera;
                u >= 0.0 && v >= 0.0 && u <= (c.width - 1) as f64 && v <= (c.height - 1) as f64
            });
            if !inside {
                continue;
            }
            let off = data.negative_offset as f64;
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let max = (data.planes - 1) as f64;
            let ni = if (0.0..=max).contains(&(gi + sign * off)) {
                gi + sign * off
            } else {
                gi - sign * off
            };
            if !(0.0..=max).contains(&ni) {
                continue;
            }
            let base = SampleSpec {
                scene: scene_index,
                reference: r as u16,
                source_count: sources.len() as u8,
                sources: src,
                x: x as f32,
                y: y as f32,
                depth: d as f32,
                label: 1,
            };
            let neg = SampleSpec {
                depth: planes.depth_at(ni) as f32,
                label: 0,
                ..base
            };
            let path = scene.root.join("<index>");
            out.push(&base).map_err(|e| Error::invalid(&path, e.to_string()))?;
            out.push(&neg).map_err(|e| Error::invalid(&path, e.to_string()))?;
            accepted += 1;
        }
        if accepted == 0 {
            return Err(Error::invalid(
                &view.path,
                "no usable ground-truth pixel (window inside the image, depth in range, visible in the sources)",
            ));
        }
        written += 2 * accepted;
    }
    Ok(written)
}

/// Writes one index over `entries` (already loaded as `scenes`).
pub fn write_index(path: &Path, entries: &[SceneEntry], scenes: &[Scene], data: &DataConfig, seed: u64) -> Result<u64> {
    let meta = IndexMetadata::for_entries(entries, "mpsim gt-depth sampler");
    let json = serde_json::to_string(&meta).map_err(|e| Error::config(e.to_string()))?;
    let mut w = IndexWriter::create(path, &json).map_err(|e| Error::invalid(path, e.to_string()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for (i, (entry, scene)) in entries.iter().zip(scenes).enumerate() {
        sample_scene(scene, entry, i as u16, data, &mut rng, &mut w)?;
    }
    w.finish().map_err(|e| Error::invalid(path, e.to_string()))
}

/// The sample indices of a config: `index_dir` (or `run_dir`)`/train.idx` and `val.idx` (None when
/// there are no validation scenes). Missing ones are sampled here from GT depth maps.
pub fn ensure_indices(cfg: &TrainingConfig, run_dir: &Path) -> Result<(PathBuf, Option<PathBuf>)> {
    let dir = cfg.data.index_dir.clone().unwrap_or_else(|| run_dir.to_path_buf());
    let train = dir.join("train.idx");
    let val = dir.join("val.idx");
    let sets: [(&PathBuf, &Vec<SceneEntry>, u64); 2] = [
        (&train, &cfg.data.scenes, cfg.data.seed),
        (&val, &cfg.data.validation, cfg.data.seed ^ 0x9e37_79b9_7f4a_7c15),
    ];
    for (path, entries, seed) in sets {
        if path.is_file() || entries.is_empty() {
            continue;
        }
        let scenes = entries.iter().map(load_entry).collect::<Result<Vec<_>>>()?;
        let n = write_index(path, entries, &scenes, &cfg.data, seed)?;
        eprintln!("sampled {n} training tuples into {}", path.display());
    }
    Ok((train, (!cfg.data.validation.is_empty()).then_some(val)))
}
