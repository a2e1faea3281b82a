//! `mpsim prep`: ground truth → the training and validation sample indices (paper §4).
//!
//! For every scene of the config's `[data]` section (loaded with its reader, resampled by its
//! `scale`): build the GT point cloud (the scene's GT PLY, else every view's GT depth map lifted
//! into the world), and for every reference view select its `views − 1` nearest sources, find
//! the visible points (frustum cull + Katz hidden-point removal from the camera centre) and
//! draw positive/negative pairs (`data_prep::sampling`). References run in parallel; results
//! are written in (scene, reference) order, so the index is byte-identical for a seed.
//!
//! Output: `train.idx` (from `data.scenes`) and `val.idx` (from `data.validation`, possibly
//! empty) in the output folder. Each index's metadata is an [`IndexMetadata`] JSON: the scenes in
//! order (a record's `scene` u16 indexes this list) and the whole data section, so a stale
//! index is detected by [`ensure_index`].

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::learned::config::{DataConfig, SceneEntry, TrainingConfig};
use crate::readers::load_scene;
use crate::scene::{DepthRange, Scene};
use crate::view_selection::{ViewSelectionOptions, candidate_sources, select_sources};
use data_prep::camera::PinholeCamera;
use data_prep::depth::DepthImage;
use data_prep::hpr::HprOptions;
use data_prep::index::{IndexReader, IndexWriter};
use data_prep::sampling::{PlaneSpacing, ReferenceInput, SamplingOptions, reference_seed, sample_reference};
use data_prep::visibility::{depth_map_check, visible_from};
use nalgebra::Point3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Version of the metadata layout below; bump when its meaning changes.
/// 2: video sources are chosen by parallax (`view_selection`), so version-1 indices of video
/// scenes hold other sources than the sweep uses.
pub const METADATA_VERSION: u32 = 2;
pub const TRAIN_INDEX: &str = "train.idx";
pub const VAL_INDEX: &str = "val.idx";

/// The JSON stored in an index's metadata.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct IndexMetadata {
    pub version: u32,
    /// "train" or "val".
    pub split: String,
    /// The scenes in record order: `SampleSpec::scene` indexes this list.
    pub scenes: Vec<IndexedScene>,
    /// The `[data]` section the index was made from (compared to detect a stale index).
    pub data: serde_json::Value,
}

/// How to reload a scene exactly as it was sampled: `load_scene(path, Some(format))?.scaled(scale)`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct IndexedScene {
    pub path: PathBuf,
    /// The reader that loaded it (detected or configured).
    pub format: String,
    pub scale: f64,
    pub name: String,
    /// View names in reader order (`SampleSpec::reference`/`sources` index this list).
    pub views: Vec<String>,
    /// The sources whose baselines `fit_source_scales` fitted: a sample of `reference` cuts
    /// `source` through [`SourceScale::camera`], not through the scene's camera.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub source_scales: Vec<SourceScale>,
}

/// One source's baseline factor for one reference (`fit_source_scales`), view indices in reader
/// order.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct SourceScale {
    pub reference: u16,
    pub source: u16,
    /// The GT depth scale that warps the source best; its baseline is divided by it.
    pub scale: f64,
}

impl SourceScale {
    /// The source's camera as training cuts it for this reference: its centre moved along the
    /// baseline by 1 / `scale`, no turn.
    pub fn camera(&self, scene: &Scene) -> Camera {
        let reference_centre = scene.views[self.reference as usize].camera.center();
        crate::scene_check::corrected_camera(
            &scene.views[self.source as usize].camera,
            &reference_centre,
            self.scale,
            &nalgebra::Vector3::zeros(),
        )
    }
}

impl IndexMetadata {
    /// Parses the metadata of an opened index, naming `path` when it is not ours.
    pub fn from_index(path: &Path, index: &IndexReader) -> Result<IndexMetadata> {
        let meta: IndexMetadata = serde_json::from_str(index.metadata())
            .map_err(|e| Error::invalid(path, format!("index metadata is not mpsim prep's JSON: {e}")))?;
        if meta.version != METADATA_VERSION {
            return Err(Error::invalid(
                path,
                format!(
                    "index metadata version {} (expected {METADATA_VERSION}); rerun `mpsim prep`",
                    meta.version
                ),
            ));
        }
        Ok(meta)
    }
}

/// What prep did for one reference view.
#[derive(Clone, Debug, Serialize)]
pub struct ReferenceSummary {
    pub name: String,
    pub sources: Vec<String>,
    /// Factor the GT depth was multiplied by (`fit_depth_scale`; 1 otherwise).
    pub depth_scale: f64,
    /// Per source (in `sources`' order), the factor its baseline was divided by
    /// (`fit_source_scales`; empty otherwise).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub source_scales: Vec<f64>,
    /// GT points in the reference's frustum (with margin).
    pub in_frustum: usize,
    /// Points the hull saw (after `max_hull_points`).
    pub hull_input: usize,
    /// Points HPR found visible.
    pub visible: usize,
    /// Of those, dropped by the depth-map check (`data.depth_check`).
    pub depth_rejected: usize,
    /// Visible points in range with a full window in the reference.
    pub candidates: usize,
    pub pairs: usize,
    pub seconds: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct SceneSummary {
    pub name: String,
    pub path: PathBuf,
    /// Where the GT cloud came from ("ply: FILE" or "lifted from views 1, 5").
    pub cloud_source: String,
    pub cloud_points: usize,
    pub references: Vec<ReferenceSummary>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SplitSummary {
    pub split: String,
    pub index: PathBuf,
    pub scenes: Vec<SceneSummary>,
    pub positives: u64,
    pub negatives: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct PrepSummary {
    pub splits: Vec<SplitSummary>,
    /// The `[data] synth` scans: which were rendered and which came from the cache.
    pub synth: Option<crate::synth::cache::CacheReport>,
    pub seconds: f64,
}

impl PrepSummary {
    /// One row per reference view: what was seen, what was written.
    pub fn table(&self) -> crate::table::Table {
        let mut t = crate::table::Table::new([
            "split",
            "scene",
            "ref",
            "sources",
            "depth ×",
            "cloud",
            "in frustum",
            "hull input",
            "visible",
            "depth-rejected",
            "candidates",
            "pairs",
            "s",
        ]);
        for split in &self.splits {
            for scene in &split.scenes {
                for r in &scene.references {
                    t.push([
                        split.split.clone(),
                        scene.name.clone(),
                        r.name.clone(),
                        if r.source_scales.is_empty() {
                            r.sources.join(",")
                        } else {
                            // fit_source_scales: each source with its baseline factor.
                            let named = r.sources.iter().zip(&r.source_scales);
                            named.map(|(s, f)| format!("{s}×{f:.3}")).collect::<Vec<_>>().join(",")
                        },
                        format!("{:.3}", r.depth_scale),
                        scene.cloud_points.to_string(),
                        r.in_frustum.to_string(),
                        r.hull_input.to_string(),
                        r.visible.to_string(),
                        r.depth_rejected.to_string(),
                        r.candidates.to_string(),
                        r.pairs.to_string(),
                        format!("{:.1}", r.seconds),
                    ]);
                }
            }
        }
        t
    }
}

/// The folder the indices go to when no `--out` is given: `data.index_dir`, else `runs/<name>`.
pub fn default_index_dir(config: &TrainingConfig) -> PathBuf {
    config
        .data
        .index_dir
        .clone()
        .unwrap_or_else(|| config.default_run_dir())
}

/// Whether `ensure_index` had to run prep.
#[derive(Debug)]
pub enum IndexStatus {
    /// Both indices exist and were made from this data section.
    UpToDate,
    Prepared(PrepSummary),
}

/// Runs [`prepare`] unless `out_dir` already holds a train and a val index whose metadata
/// matches `config.data` (same scenes, options and seed).
pub fn ensure_index(config: &TrainingConfig, config_path: &Path, out_dir: &Path) -> Result<IndexStatus> {
    let data = data_json(&config.data)?;
    let fresh = [TRAIN_INDEX, VAL_INDEX].iter().all(|name| {
        let path = out_dir.join(name);
        IndexReader::open(&path)
            .ok()
            .and_then(|r| IndexMetadata::from_index(&path, &r).ok())
            .is_some_and(|m| same_samples(&m.data, &data))
    }) && synth_cached(&config.data)?;
    if fresh {
        return Ok(IndexStatus::UpToDate);
    }
    prepare(config, config_path, out_dir).map(IndexStatus::Prepared)
}

/// Whether two stored `[data]` sections sample the same tuples: equal up to `index_dir`, which
/// says where an index lives, not what it holds (an index made with `--out` elsewhere serves a
/// config that points `index_dir` at it).
fn same_samples(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    let strip = |v: &serde_json::Value| {
        let mut v = v.clone();
        if let Some(o) = v.as_object_mut() {
            o.remove("index_dir");
        }
        v
    };
    strip(a) == strip(b)
}

/// Samples every scene of `config.data` and writes `train.idx` and `val.idx` into `out_dir`.
/// `config_path` names the config in errors about its contents.
pub fn prepare(config: &TrainingConfig, config_path: &Path, out_dir: &Path) -> Result<PrepSummary> {
    let start = Instant::now();
    config.data.validate().map_err(|m| Error::invalid(config_path, m))?;
    let synth = render_synth(&config.data)?;
    let train_scenes = config.data.expanded_scenes()?;
    let total_refs_hint = train_scenes.len() + config.data.validation.len();
    let progress = indicatif::ProgressBar::new(total_refs_hint as u64);
    progress.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} references {msg} ({elapsed})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    progress.set_prefix("prep");
    // Both indices are written under staging names and renamed into place only when both are
    // complete, so a failing validation scene never leaves a new train.idx beside an old val.idx.
    let mut splits = Vec::new();
    let mut staged = StagedIndices::default();
    for (split, entries) in [("train", &train_scenes), ("val", &config.data.validation)] {
        let name = if split == "train" { TRAIN_INDEX } else { VAL_INDEX };
        let path = out_dir.join(name);
        let staging = staged.add(&path);
        let mut summary = prepare_split(&config.data, split, entries, &staging, &progress)?;
        summary.index = path;
        splits.push(summary);
    }
    staged.commit()?;
    progress.finish_and_clear();
    Ok(PrepSummary {
        splits,
        synth,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Index files written under a staging name (`.NAME.staging-PID`) and renamed into place
/// together by [`commit`](Self::commit); dropped uncommitted, the staging files are removed and
/// the indices already in place are untouched.
#[derive(Default)]
struct StagedIndices {
    /// (staging, final) paths.
    files: Vec<(PathBuf, PathBuf)>,
    committed: bool,
}

impl StagedIndices {
    /// The staging path for the index `path`.
    fn add(&mut self, path: &Path) -> PathBuf {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let staging = path.with_file_name(format!(".{name}.staging-{}", std::process::id()));
        self.files.push((staging.clone(), path.to_path_buf()));
        staging
    }

    /// Renames every staging file into place. Renames cannot all happen at once; they run last,
    /// after every index is complete, and a stale pair is caught by the metadata check.
    fn commit(mut self) -> Result<()> {
        for (staging, path) in &self.files {
            std::fs::rename(staging, path).map_err(|e| Error::io(path, e))?;
        }
        self.committed = true;
        Ok(())
    }
}

impl Drop for StagedIndices {
    fn drop(&mut self) {
        if !self.committed {
            for (staging, _) in &self.files {
                let _ = std::fs::remove_file(staging);
            }
        }
    }
}

/// The `[data]` section as stored in the index metadata; a synth entry also records the
/// generator config it names (seed applied), so editing that file makes the index stale.
fn data_json(data: &DataConfig) -> Result<serde_json::Value> {
    let err = |e: serde_json::Error| Error::config(format!("cannot serialise the [data] section: {e}"));
    let mut json = serde_json::to_value(data).map_err(err)?;
    if let Some(synth) = &data.synth {
        json["synth"]["generator"] = serde_json::to_value(synth.generator()?).map_err(err)?;
    }
    Ok(json)
}

/// Whether every scan of the `[data] synth` entry (if any) is in its cache.
fn synth_cached(data: &DataConfig) -> Result<bool> {
    let Some(synth) = &data.synth else { return Ok(true) };
    let generator = synth.generator()?;
    Ok(synth
        .scan_numbers()
        .iter()
        .all(|&scan| crate::synth::cache::is_cached(&synth.cache, &generator, scan)))
}

/// Renders the `[data] synth` scans missing from the cache (in parallel, with a progress bar).
fn render_synth(data: &DataConfig) -> Result<Option<crate::synth::cache::CacheReport>> {
    let Some(synth) = &data.synth else { return Ok(None) };
    let generator = synth.generator()?;
    let progress = indicatif::ProgressBar::new(0);
    progress.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} scans rendered ({elapsed})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    progress.set_prefix("synth");
    let report = crate::synth::cache::ensure_scans(&generator, &synth.cache, &synth.scan_numbers(), &progress)?;
    progress.finish_and_clear();
    if !report.rendered.is_empty() {
        eprintln!(
            "prep: synth: rendered {} scan(s) into {} in {:.1} s ({} already cached)",
            report.rendered.len(),
            report.cache.display(),
            report.seconds,
            report.reused.len()
        );
    }
    Ok(Some(report))
}

/// `data` with `samples_per_reference` scaled by the entry's mixture weight.
fn weighted(data: &DataConfig, entry: &SceneEntry) -> DataConfig {
    DataConfig {
        samples_per_reference: entry.pairs_per_reference(data.samples_per_reference),
        ..data.clone()
    }
}

fn prepare_split(
    data: &DataConfig,
    split: &str,
    entries: &[SceneEntry],
    index_path: &Path,
    progress: &indicatif::ProgressBar,
) -> Result<SplitSummary> {
    // Load every scene first: the metadata (written first) names them, and a bad scene fails
    // before any sampling time is spent.
    let mut scenes = Vec::new();
    for (i, entry) in entries.iter().enumerate() {
        if i > u16::MAX as usize {
            return Err(Error::config(format!("more than {} scenes in one split", u16::MAX)));
        }
        let mut scene = load_scene(&entry.path, entry.format.as_deref())?.scaled(entry.scale);
        if let Some(cloud) = &entry.cloud {
            scene.gt_files.cloud = Some(cloud.clone());
        }
        let references = reference_indices(&scene, entry)?;
        scenes.push((scene, references));
    }
    // `fit_source_scales` entries fit their sources first: the metadata, written before any
    // record, carries the factors the trainer cuts with.
    let fits: Vec<Option<Vec<SourceFit>>> = scenes
        .iter()
        .zip(entries)
        .map(|((scene, references), entry)| {
            entry.fit_source_scales.then(|| {
                progress.set_message(format!("{split}: {}: fitting source baselines", scene.name));
                references
                    .par_iter()
                    .map(|&r| fitted_sources(scene, r, data.views - 1, max_warp_error(data)).map_err(|e| e.to_string()))
                    .collect()
            })
        })
        .collect();
    let metadata = IndexMetadata {
        version: METADATA_VERSION,
        split: split.into(),
        scenes: entries
            .iter()
            .zip(&scenes)
            .zip(&fits)
            .map(|((e, (s, references)), fits)| IndexedScene {
                path: e.path.clone(),
                format: s.format.clone(),
                scale: e.scale,
                name: s.name.clone(),
                views: s.views.iter().map(|v| v.name.clone()).collect(),
                source_scales: fits
                    .iter()
                    .flatten()
                    .zip(references)
                    .filter_map(|(fit, &r)| fit.as_ref().ok().map(|f| (f, r)))
                    .flat_map(|(f, r)| {
                        f.sources
                            .iter()
                            .zip(&f.scales)
                            .filter(|(_, k)| **k != 1.0)
                            .map(move |(&src, &scale)| SourceScale {
                                reference: r as u16,
                                source: src as u16,
                                scale,
                            })
                    })
                    .collect(),
            })
            .collect(),
        data: data_json(data)?,
    };
    let meta_text =
        serde_json::to_string(&metadata).map_err(|e| Error::config(format!("cannot serialise index metadata: {e}")))?;
    let index_err = |e: data_prep::index::IndexError| Error::invalid(index_path, e.to_string());
    let mut writer = IndexWriter::create(index_path, &meta_text).map_err(index_err)?;
    let added: usize = scenes.iter().map(|(_, r)| r.len()).sum();
    progress.inc_length((added as u64).saturating_sub(entries.len() as u64));

    let mut summaries = Vec::new();
    let (mut positives, mut negatives) = (0u64, 0u64);
    for (scene_index, ((scene, references), entry)) in scenes.iter().zip(entries).enumerate() {
        progress.set_message(format!("{split}: {}", scene.name));
        // The entry's mixture weight scales its pairs per reference.
        let data = &weighted(data, entry);
        let (cloud, cloud_source) = ground_truth_cloud(scene, data.lift_stride)?;
        // References in parallel, a few per thread at a time, written in order as each chunk
        // finishes: memory stays bounded for scenes with hundreds of references (video).
        let chunk = 2 * rayon::current_num_threads().max(1);
        let mut refs = Vec::new();
        for (b, batch) in references.chunks(chunk).enumerate() {
            let results: Vec<Result<(ReferenceSummary, Vec<data_prep::sample::SampleSpec>)>> = batch
                .par_iter()
                .enumerate()
                .map(|(i, &r)| {
                    let choice = match &fits[scene_index] {
                        Some(fits) => SourceChoice::Fitted(&fits[b * chunk + i]),
                        None if entry.fit_depth_scale => SourceChoice::FitDepthScale,
                        None => SourceChoice::AsSelected,
                    };
                    let out = sample_one_reference(scene, scene_index as u16, r, &cloud, data, choice);
                    progress.inc(1);
                    out
                })
                .collect();
            for result in results {
                let (summary, samples) = result?;
                for s in &samples {
                    writer.push(s).map_err(index_err)?;
                    if s.label == 1 {
                        positives += 1;
                    } else {
                        negatives += 1;
                    }
                }
                refs.push(summary);
            }
        }
        summaries.push(SceneSummary {
            name: scene.name.clone(),
            path: scene.root.clone(),
            cloud_source,
            cloud_points: cloud.len(),
            references: refs,
        });
    }
    writer.finish().map_err(index_err)?;
    Ok(SplitSummary {
        split: split.into(),
        index: index_path.to_path_buf(),
        scenes: summaries,
        positives,
        negatives,
    })
}

/// The reference views of `entry`: the named ones, else every view with ground truth (every
/// view when the GT is a point cloud). Unknown names and views without GT are errors.
fn reference_indices(scene: &Scene, entry: &SceneEntry) -> Result<Vec<usize>> {
    let has_cloud = scene.gt_files.cloud.is_some();
    let refs: Vec<usize> = if entry.references.is_empty() {
        (0..scene.views.len())
            .filter(|&i| has_cloud || scene.views[i].gt_depth.is_some())
            .collect()
    } else {
        entry
            .references
            .iter()
            .map(|name| {
                let i = scene.view_index(name).ok_or_else(|| {
                    Error::config(format!(
                        "no view named '{name}' in {}; views are {}",
                        scene.root.display(),
                        scene.view_names()
                    ))
                })?;
                // A cloud lifted from other views' depth maps has holes wherever only this view
                // sees the surface; HPR would then call occluded points visible.
                if !has_cloud && scene.views[i].gt_depth.is_none() {
                    return Err(Error::invalid(
                        &scene.root,
                        format!(
                            "reference view '{name}' has no ground-truth depth and the scene has no GT point cloud; views with GT: {}",
                            scene.views_with_gt()
                        ),
                    ));
                }
                Ok(i)
            })
            .collect::<Result<_>>()?
    };
    if refs.is_empty() {
        return Err(Error::invalid(
            &scene.root,
            "no reference view with ground truth (no GT point cloud and no GT depth map)",
        ));
    }
    Ok(refs)
}

/// The scene's GT cloud: its PLY when it has one, else all GT depth maps lifted into the world.
fn ground_truth_cloud(scene: &Scene, lift_stride: usize) -> Result<(Vec<Point3<f64>>, String)> {
    if let Some(path) = &scene.gt_files.cloud {
        let cloud = data_prep::ply::read_point_cloud(path).map_err(|e| Error::invalid(path, e.to_string()))?;
        return Ok((cloud.points, format!("ply: {}", path.display())));
    }
    let cameras: Vec<(PinholeCamera, usize)> = scene
        .views
        .iter()
        .enumerate()
        .filter(|(_, v)| v.gt_depth.is_some())
        .map(|(i, v)| (pinhole(&v.camera), i))
        .collect();
    let mut views = Vec::new();
    for (cam, i) in &cameras {
        let view = &scene.views[*i];
        let Some(d) = view.gt_depth.as_ref() else { continue };
        let depth =
            DepthImage::new(d.width, d.height, &d.data).map_err(|e| Error::invalid(&view.path, e.to_string()))?;
        views.push((cam, depth));
    }
    if views.is_empty() {
        return Err(Error::invalid(
            &scene.root,
            "scene has no ground truth: no GT point cloud and no view with a GT depth map",
        ));
    }
    let cloud = data_prep::lift::lift_depth_maps(&views, lift_stride)
        .map_err(|e| Error::invalid(&scene.root, format!("lifting GT depth maps: {e}")))?;
    let names: Vec<&str> = cameras.iter().map(|(_, i)| scene.views[*i].name.as_str()).collect();
    Ok((cloud, format!("lifted from views {}", names.join(", "))))
}

/// data_prep's camera for an mpsim camera.
pub fn pinhole(c: &Camera) -> PinholeCamera {
    PinholeCamera {
        k: c.k,
        r: c.r,
        t: c.t,
        width: c.width,
        height: c.height,
    }
}

/// The first `count` of the view selection's candidates whose GT warp onto `reference` (through
/// its GT depth map) errs by at most `max_error` grey levels on average (`max_source_warp_error`),
/// after matching the source's exposure (mean and spread) to the reference's.
pub fn gt_consistent_sources(scene: &Scene, reference: usize, count: usize, max_error: f64) -> Result<Vec<usize>> {
    let mut out = Vec::with_capacity(count);
    let mut rejected = Vec::new();
    for c in candidate_sources(scene, reference, &ViewSelectionOptions::default())? {
        if out.len() == count {
            break;
        }
        match crate::scene_check::gt_warp_agreement(scene, reference, c, None) {
            Some(a) if a.mae_warped_gain_compensated <= max_error => out.push(c),
            Some(a) => rejected.push(format!(
                "{} ({:.1})",
                scene.views[c].name, a.mae_warped_gain_compensated
            )),
            None => rejected.push(format!("{} (no overlap)", scene.views[c].name)),
        }
    }
    if out.len() < count {
        return Err(Error::invalid(
            &scene.root,
            format!(
                "reference view '{}': only {} of its candidate sources agree with its GT depth within max_source_warp_error = {max_error} grey levels, {count} needed (rejected, mean warp error: {})",
                scene.views[reference].name,
                out.len(),
                rejected.join(", ")
            ),
        ));
    }
    Ok(out)
}

/// The sources a reference trains with when its scene entry sets `fit_depth_scale`, and the
/// factor its GT depth is multiplied by so that they agree with it.
#[derive(Clone, Debug, PartialEq)]
pub struct ScaledSources {
    pub sources: Vec<usize>,
    /// One of [`crate::scene_check::depth_scales`]; 1 where the GT and the poses agree.
    pub depth_scale: f64,
}

/// [`gt_consistent_sources`] with the reference's GT depth allowed one scale factor: the
/// candidates are walked in the view selection's order, each warped at every factor of
/// [`crate::scene_check::depth_scales`], until `count` of them agree (gain-compensated warp error
/// ≤ `max_error`) at one common factor; of the factors that reach `count` with the same
/// candidate, the one with the lowest mean error of its `count` sources wins.
///
/// Why: on a video whose poses and depth sensor disagree (SUN3D) the photo-consistent depth
/// lies 10–25 % beyond the sensor's on the training frames, by a factor that changes from frame
/// to frame. `gt_consistent_sources` still lets 36 of its 38 training references through, but
/// their positives are cut 0.4–1.5 px of parallax (half resolution) from where the sources
/// match, as far off as the nearest hard negatives. At the fitted factor they match.
/// With `max_error` = 255 (no check) this is the first `count` candidates at their best factor.
pub fn scale_consistent_sources(
    scene: &Scene,
    reference: usize,
    count: usize,
    max_error: f64,
) -> Result<ScaledSources> {
    let scales: Vec<f64> = crate::scene_check::depth_scales().collect();
    // agreeing[k]: (candidate, error) of those that agree at factor k, in selection order.
    let mut agreeing: Vec<Vec<(usize, f64)>> = vec![Vec::new(); scales.len()];
    let mut best_errors = Vec::new();
    for c in candidate_sources(scene, reference, &ViewSelectionOptions::default())? {
        let Some((_, errors)) = crate::scene_check::gt_depth_scale_errors(scene, reference, c) else {
            best_errors.push(format!("{} (no overlap)", scene.views[c].name));
            continue;
        };
        for (k, &(_, e)) in errors.iter().enumerate() {
            if e <= max_error {
                agreeing[k].push((c, e));
            }
        }
        let done = agreeing
            .iter()
            .enumerate()
            .filter(|(_, a)| a.len() >= count)
            .map(|(k, a)| (k, a.iter().map(|&(_, e)| e).sum::<f64>() / count as f64))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((k, _)) = done {
            return Ok(ScaledSources {
                sources: agreeing[k].iter().take(count).map(|&(c, _)| c).collect(),
                depth_scale: scales[k],
            });
        }
        let (f, e) = crate::scene_check::lowest_error(&errors);
        best_errors.push(format!("{} ({e:.1} at ×{f:.3})", scene.views[c].name));
    }
    Err(Error::invalid(
        &scene.root,
        format!(
            "reference view '{}': no GT depth scale in 0.80–1.25 at which {count} of its candidate sources agree within max_source_warp_error = {max_error} grey levels (best error per source: {})",
            scene.views[reference].name,
            best_errors.join(", ")
        ),
    ))
}

/// A reference's sources, each with the factor its baseline is divided by so that it agrees
/// with the reference's GT depth (`fit_source_scales`).
#[derive(Clone, Debug, PartialEq)]
pub struct FittedSources {
    pub sources: Vec<usize>,
    /// In `sources`' order; 1 where the pose already agrees.
    pub scales: Vec<f64>,
}

/// [`fitted_sources`]'s answer for one reference, the error as its message (a reference that
/// fails is skipped, not fatal).
type SourceFit = std::result::Result<FittedSources, String>;

/// The first `count` of the view selection's candidates that agree with the reference's GT
/// depth (gain-compensated warp error ≤ `max_error`) at their own best GT depth scale: each
/// candidate's factor is the best of [`crate::scene_check::depth_scales`] refined by a parabola
/// through its neighbours in ln-factor, and a candidate whose best factor is an end of the
/// scan (0.80 or 1.25: the true one may lie beyond) does not count.
///
/// Why per source: on SUN3D a reference's sources disagree with each other, not only with the
/// sensor (000960's four want 1.08, 0.93, 1.25 and 0.93; docs/results.md, "Sources aligned to
/// each other"), so one factor per reference (`fit_depth_scale`) still cuts most positives
/// where some source does not match. Inference aligns its sources to each other
/// (`--align-sources`); this makes the training tuples agree the same way, with the GT.
pub fn fitted_sources(scene: &Scene, reference: usize, count: usize, max_error: f64) -> Result<FittedSources> {
    if scene.views[reference].gt_depth.is_none() {
        return Err(Error::invalid(
            &scene.root,
            format!(
                "reference view '{}': fit_source_scales needs its GT depth map",
                scene.views[reference].name
            ),
        ));
    }
    let mut out = FittedSources {
        sources: Vec::with_capacity(count),
        scales: Vec::with_capacity(count),
    };
    let mut rejected = Vec::new();
    for c in candidate_sources(scene, reference, &ViewSelectionOptions::default())? {
        if out.sources.len() == count {
            break;
        }
        let Some((_, errors)) = crate::scene_check::gt_depth_scale_errors(scene, reference, c) else {
            rejected.push(format!("{} (no overlap)", scene.views[c].name));
            continue;
        };
        let (scale, error) = crate::scene_check::lowest_error(&errors);
        let best = errors.iter().position(|&(f, _)| f == scale).unwrap_or(0);
        if error > max_error || best == 0 || best + 1 == errors.len() {
            rejected.push(format!("{} ({error:.1} at ×{scale:.3})", scene.views[c].name));
            continue;
        }
        // The factors are uniform in ln: the parabola's offset is in steps of that.
        let offset = crate::sweep::subpixel::parabola_offset_f64(errors[best - 1].1, error, errors[best + 1].1);
        let ln_step = (errors[best + 1].0 / scale).ln();
        out.sources.push(c);
        // Exactly 1 where the best factor is 1 and the parabola is centred on it (exp(0) = 1).
        out.scales.push((scale.ln() + offset * ln_step).exp());
    }
    if out.sources.len() < count {
        return Err(Error::invalid(
            &scene.root,
            format!(
                "reference view '{}': only {} of its candidate sources agree with its GT depth at their own scale within max_source_warp_error = {max_error} grey levels, {count} needed (rejected, best error at its factor: {})",
                scene.views[reference].name,
                out.sources.len(),
                rejected.join(", ")
            ),
        ));
    }
    Ok(out)
}

/// `data.max_source_warp_error`, 255 (no check) where it is 0.
fn max_warp_error(data: &DataConfig) -> f64 {
    if data.max_source_warp_error > 0.0 {
        data.max_source_warp_error
    } else {
        255.0
    }
}

/// How one reference's sources are chosen (the scene entry's options).
#[derive(Clone, Copy)]
enum SourceChoice<'a> {
    /// `fit_source_scales`: fitted beforehand ([`fitted_sources`]).
    Fitted(&'a SourceFit),
    /// `fit_depth_scale` ([`scale_consistent_sources`]).
    FitDepthScale,
    /// The view selection, checked against the GT where `max_source_warp_error` is set.
    AsSelected,
}

/// Salt of the hull-subsample RNG, so it is independent of the sampling RNG of the same seed.
const HULL_SEED_SALT: u64 = 0x4850_525F_5355_4253; // "HPR_SUBS"

fn sample_one_reference(
    scene: &Scene,
    scene_index: u16,
    reference: usize,
    cloud: &[Point3<f64>],
    data: &DataConfig,
    choice: SourceChoice<'_>,
) -> Result<(ReferenceSummary, Vec<data_prep::sample::SampleSpec>)> {
    let start = Instant::now();
    let view = &scene.views[reference];
    let ctx =
        |e: data_prep::error::PrepError| Error::invalid(&scene.root, format!("reference view '{}': {e}", view.name));
    let skipped = |e: String| {
        // Too few consistent sources: this reference gives no samples (a drifting stretch of
        // a video), the others still do.
        eprintln!("prep: skipping a reference: {e}");
        let summary = ReferenceSummary {
            name: view.name.clone(),
            sources: Vec::new(),
            depth_scale: 1.0,
            source_scales: Vec::new(),
            in_frustum: 0,
            hull_input: 0,
            visible: 0,
            depth_rejected: 0,
            candidates: 0,
            pairs: 0,
            seconds: start.elapsed().as_secs_f64(),
        };
        (summary, Vec::new())
    };
    let (sources, depth_scale, source_scales) = match (&view.gt_depth, choice) {
        (_, SourceChoice::Fitted(fit)) => match fit {
            Ok(f) => (f.sources.clone(), 1.0, f.scales.clone()),
            Err(e) => return Ok(skipped(e.clone())),
        },
        (Some(_), SourceChoice::FitDepthScale) => {
            match scale_consistent_sources(scene, reference, data.views - 1, max_warp_error(data)) {
                Ok(s) => (s.sources, s.depth_scale, Vec::new()),
                Err(e) => return Ok(skipped(e.to_string())),
            }
        }
        (Some(_), _) if data.max_source_warp_error > 0.0 => {
            match gt_consistent_sources(scene, reference, data.views - 1, data.max_source_warp_error) {
                Ok(s) => (s, 1.0, Vec::new()),
                Err(e) => return Ok(skipped(e.to_string())),
            }
        }
        _ => (
            select_sources(scene, reference, data.views - 1, &ViewSelectionOptions::default())?,
            1.0,
            Vec::new(),
        ),
    };
    let range = view.depth_range.or(scene.depth_range).ok_or_else(|| {
        Error::invalid(
            &scene.root,
            format!(
                "reference view '{}': the scene defines no depth range, so negatives cannot be placed on the sweep's planes",
                view.name
            ),
        )
    })?;
    let camera = pinhole(&view.camera);
    let hpr = HprOptions {
        gamma: data.hpr_gamma,
        max_points: data.max_hull_points,
        seed: reference_seed(data.seed ^ HULL_SEED_SALT, scene_index, reference as u16),
    };
    // Keep a window's width of points beyond the border: they shape HPR near it.
    let visibility = visible_from(&camera, cloud, &hpr, data.window as f64).map_err(ctx)?;
    let mut visible = visibility.visible.clone();
    let mut depth_rejected = 0;
    if let (Some(d), true) = (&view.gt_depth, data.depth_check > 0.0) {
        let depth = DepthImage::new(d.width, d.height, &d.data).map_err(ctx)?;
        let points: Vec<Point3<f64>> = visible.iter().map(|&i| cloud[i]).collect();
        let verdict = depth_map_check(&camera, &depth, &points, data.depth_check).map_err(ctx)?;
        let before = visible.len();
        visible = visible
            .into_iter()
            .zip(verdict)
            .filter(|(_, v)| *v == Some(true))
            .map(|(i, _)| i)
            .collect();
        depth_rejected = before - visible.len();
    }
    // A fitted source is sampled through the camera training cuts it with (its negatives' parallax too).
    let source_cams: Vec<PinholeCamera> = sources
        .iter()
        .enumerate()
        .map(|(k, &s)| match source_scales.get(k) {
            Some(&scale) if scale != 1.0 => pinhole(
                &SourceScale {
                    reference: reference as u16,
                    source: s as u16,
                    scale,
                }
                .camera(scene),
            ),
            _ => pinhole(&scene.views[s].camera),
        })
        .collect();
    let input = ReferenceInput {
        scene: scene_index,
        reference: reference as u16,
        camera: &camera,
        sources: sources.iter().map(|&s| s as u16).zip(source_cams.iter()).collect(),
        planes: plane_spacing(range, data.planes),
    };
    let opts = SamplingOptions {
        window: data.window,
        positives: data.samples_per_reference,
        negative_offsets: data.negative_offsets(),
        negative_weights: data.negative_weights.clone(),
        negative_unit: data.negative_unit,
        seed: data.seed,
    };
    let mut samples = sample_reference(&input, cloud, &visible, &opts).map_err(ctx)?;
    if depth_scale != 1.0 {
        // Positives and negatives move together: a negative stays its parallax away from
        // the (rescaled) positive to first order.
        for s in &mut samples.samples {
            s.depth *= depth_scale as f32;
        }
    }
    let summary = ReferenceSummary {
        name: view.name.clone(),
        sources: sources.iter().map(|&s| scene.views[s].name.clone()).collect(),
        depth_scale,
        source_scales,
        in_frustum: visibility.in_frustum,
        hull_input: visibility.hull_input,
        visible: visibility.visible.len(),
        depth_rejected,
        candidates: samples.candidates,
        pairs: samples.pairs(),
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((summary, samples.samples))
}

/// The sweep's planes (`DepthPlanes::new(range, planes)`) as data_prep sees them.
pub fn plane_spacing(range: DepthRange, planes: usize) -> PlaneSpacing {
    PlaneSpacing {
        min_depth: range.min,
        max_depth: range.max,
        planes,
    }
}
