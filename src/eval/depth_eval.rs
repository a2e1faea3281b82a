//! Evaluating a depth-map file against a scene's GT: picks the reference view, the scale and
//! the depth planes (explicit option → `sweep.json` → default), resamples the GT and measures.

use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::eval::depth_metrics::{DepthEvalOptions, DepthMetrics, default_thresholds, evaluate_depth};
use crate::eval::resolution::scale_between;
use crate::eval::sweep_record::SweepRecord;
use crate::io::read_depth_file;
use crate::scene::{DepthRange, Scene};
use crate::sweep::depth_planes::DepthPlanes;
use std::path::{Path, PathBuf};

/// Plane count when neither `--planes` nor `sweep.json` gives one (`mpsim infer`'s default).
pub const DEFAULT_PLANES: usize = 256;

/// What to evaluate; `None` fields fall back to the sweep record, then to defaults.
#[derive(Clone, Debug, Default)]
pub struct DepthEvalRequest {
    /// The predicted depth map (PFM, or a COLMAP dense array `*.bin`).
    pub depth: PathBuf,
    pub reference: Option<String>,
    pub planes: Option<usize>,
    pub depth_range: Option<DepthRange>,
    pub scale: Option<f64>,
    /// Absolute thresholds in the scene unit; `None` = the unit's defaults.
    pub thresholds: Option<Vec<f64>>,
    /// k of "within k plane steps"; empty = 1, 2, 4.
    pub plane_steps: Vec<f64>,
    /// Relative thresholds in % of the GT depth; `None` = 5 %.
    pub relative: Option<Vec<f64>>,
    /// The record of the sweep that produced `depth` (see [`SweepRecord::beside`]).
    pub sweep: Option<SweepRecord>,
    /// Scale the prediction by the median GT / predicted depth ratio before measuring
    /// ([`median_scale`]): scale-invariant metrics, for cameras whose translation scale is not
    /// to be trusted (a drifting video track: `mpsim check-gt`).
    pub align_scale: bool,
}

/// The result with the choices that produced it, for the report.
#[derive(Clone, Debug)]
pub struct DepthEvaluation {
    pub metrics: DepthMetrics,
    pub reference: String,
    /// GT → prediction resolution scale.
    pub scale: f64,
    /// The planes plane steps were measured on, and where they came from.
    pub planes: Option<DepthPlanes>,
    pub planes_source: String,
    pub unit: String,
    /// The factor the prediction was scaled by (`align_scale`).
    pub aligned_by: Option<f64>,
    /// Remarks for the user (fallbacks taken, mismatches that are not errors).
    pub notes: Vec<String>,
}

pub fn evaluate_depth_file(scene: &Scene, req: &DepthEvalRequest) -> Result<DepthEvaluation> {
    let mut pred = read_depth_file(&req.depth)?;
    let sweep = req.sweep.as_ref();
    let mut notes = Vec::new();
    if let Some(rec) = sweep {
        if let (Some(w), Some(h)) = (rec.width, rec.height)
            && (w, h) != (pred.width, pred.height)
        {
            return Err(Error::invalid(
                &rec.path,
                format!(
                    "records a {w}×{h} depth map but {} is {}×{} (a stale sweep.json?)",
                    req.depth.display(),
                    pred.width,
                    pred.height
                ),
            ));
        }
        // infer records the scene folder as given (a path); older records and tests a name.
        if let Some(name) = &rec.scene
            && *name != scene.name
            && Path::new(name).file_name().is_none_or(|f| *f != *scene.name)
        {
            notes.push(format!(
                "{} was written for scene '{name}', evaluating against '{}'",
                rec.path.display(),
                scene.name
            ));
        }
    }

    let reference = pick_reference(scene, req.reference.as_deref(), sweep)?;
    let view = &scene.views[scene
        .view_index(&reference)
        .ok_or_else(|| Error::config(format!("no view named '{reference}'; views are {}", scene.view_names())))?];
    let gt_full = view.gt_depth.as_ref().ok_or_else(|| {
        Error::config(format!(
            "view '{reference}' of {} has no ground-truth depth; views with GT: {}",
            scene.root.display(),
            scene.views_with_gt()
        ))
    })?;

    let scale_hint = req.scale.or(sweep.and_then(|r| r.scale));
    let scale = scale_between((gt_full.width, gt_full.height), (pred.width, pred.height), scale_hint)
        .map_err(|m| Error::invalid(&req.depth, m))?;
    let gt = if scale == 1.0 {
        gt_full.clone()
    } else {
        gt_full.scaled(scale)
    };

    let aligned_by = if req.align_scale {
        let f = median_scale(&pred, &gt).ok_or_else(|| {
            Error::invalid(
                &req.depth,
                "--align-scale: no pixel has both a predicted and a GT depth",
            )
        })?;
        pred.multiply(f as f32);
        notes.push(format!(
            "depth map scaled by {f:.4} (median GT / predicted depth) before measuring: scale-invariant metrics"
        ));
        Some(f)
    } else {
        None
    };
    let (planes, planes_source) = pick_planes(scene, &reference, req, sweep)?;
    if planes.is_none() {
        notes.push("no depth range known (give --depth-range): plane-step shares left out".into());
    }
    let thresholds = req
        .thresholds
        .clone()
        .unwrap_or_else(|| default_thresholds(&scene.unit));
    let opts = DepthEvalOptions {
        planes: planes.clone(),
        plane_steps: if req.plane_steps.is_empty() {
            DepthEvalOptions::default().plane_steps
        } else {
            req.plane_steps.clone()
        },
        thresholds,
        relative: req
            .relative
            .clone()
            .unwrap_or_else(|| DepthEvalOptions::default().relative),
    };
    let metrics = evaluate_depth(&pred, &gt, &opts, &req.depth)?;
    Ok(DepthEvaluation {
        metrics,
        reference,
        scale,
        planes,
        planes_source,
        unit: scene.unit.clone(),
        aligned_by,
        notes,
    })
}

/// Median of GT / predicted depth over the pixels where both are valid; `None`
/// when there are none. Multiplying the prediction by it removes a global scale error, as video
/// depth benchmarks do for cameras known up to scale.
pub fn median_scale(pred: &DepthMap, gt: &DepthMap) -> Option<f64> {
    let mut ratios: Vec<f64> = pred
        .data
        .iter()
        .zip(&gt.data)
        .filter(|(p, g)| DepthMap::is_valid(**p) && DepthMap::is_valid(**g))
        .map(|(&p, &g)| g as f64 / p as f64)
        .collect();
    (!ratios.is_empty()).then(|| crate::eval::depth_metrics::median(&mut ratios))
}

fn pick_reference(scene: &Scene, explicit: Option<&str>, sweep: Option<&SweepRecord>) -> Result<String> {
    let recorded = sweep.and_then(|r| r.reference_name());
    match (explicit, recorded) {
        (Some(e), Some(r)) if e != r => Err(Error::config(format!(
            "--ref {e} disagrees with the sweep record {}, which says the depth map is of view '{r}'",
            sweep.map(|s| s.path.display().to_string()).unwrap_or_default()
        ))),
        (Some(e), _) => Ok(e.to_string()),
        (None, Some(r)) => Ok(r),
        (None, None) => {
            let with_gt: Vec<&str> = scene
                .views
                .iter()
                .filter(|v| v.gt_depth.is_some())
                .map(|v| v.name.as_str())
                .collect();
            match with_gt.as_slice() {
                [only] => Ok(only.to_string()),
                _ => Err(Error::config(format!(
                    "name the reference view with --ref (no sweep.json beside the depth map); views with GT: {}",
                    if with_gt.is_empty() {
                        "none".to_string()
                    } else {
                        with_gt.join(", ")
                    }
                ))),
            }
        }
    }
}

fn pick_planes(
    scene: &Scene,
    reference: &str,
    req: &DepthEvalRequest,
    sweep: Option<&SweepRecord>,
) -> Result<(Option<DepthPlanes>, String)> {
    let sweep_name = || sweep.map(|r| r.path.display().to_string()).unwrap_or_default();
    let (count, count_src) = match (req.planes, sweep.and_then(|r| r.planes)) {
        (Some(n), _) => (n, "--planes".to_string()),
        (None, Some(n)) => (n, sweep_name()),
        (None, None) => (DEFAULT_PLANES, "default".to_string()),
    };
    let recorded_range = match sweep {
        Some(rec) => match (rec.depth_min, rec.depth_max) {
            (Some(min), Some(max)) => Some(DepthRange::new(min, max).map_err(|m| Error::invalid(&rec.path, m))?),
            _ => None,
        },
        None => None,
    };
    let view_range = scene.view_index(reference).and_then(|i| scene.views[i].depth_range);
    let (range, range_src) = if let Some(r) = req.depth_range {
        (r, "--depth-range".to_string())
    } else if let Some(r) = recorded_range {
        (r, sweep_name())
    } else if let Some(r) = view_range.or(scene.depth_range) {
        (r, "scene".to_string())
    } else {
        return Ok((None, "none".into()));
    };
    let source = if count_src == range_src {
        format!("from {count_src}")
    } else {
        format!("count from {count_src}, range from {range_src}")
    };
    let planes = DepthPlanes::new(range, count).map_err(|m| Error::config(format!("depth planes ({source}): {m}")))?;
    Ok((Some(planes), source))
}

/// Reads the sweep record beside `depth` unless told not to.
pub fn sweep_record_for(depth: &Path, use_record: bool) -> Result<Option<SweepRecord>> {
    if use_record {
        SweepRecord::beside(depth)
    } else {
        Ok(None)
    }
}
