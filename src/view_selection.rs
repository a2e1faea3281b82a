//! Source-view selection: the views nearest the reference by camera-centre distance, skipping
//! near-duplicates (too small a baseline or viewing-angle change to constrain depth) and views
//! that look away from the reference; view pairs shipped with the data (MVSNet `pair.txt`) take
//! precedence.

use crate::error::{Error, Result};
use crate::scene::Scene;

#[derive(Clone, Debug)]
pub struct ViewSelectionOptions {
    /// Minimum camera-centre distance, as a fraction of the median distance to the other views.
    pub min_baseline_ratio: f64,
    /// Maximum angle (degrees) between the optical axes of reference and source.
    pub max_axis_angle_deg: f64,
}

impl Default for ViewSelectionOptions {
    fn default() -> Self {
        ViewSelectionOptions {
            min_baseline_ratio: 0.05,
            max_axis_angle_deg: 80.0,
        }
    }
}

impl ViewSelectionOptions {
    pub fn validate(&self) -> Result<()> {
        if !(self.min_baseline_ratio.is_finite() && self.min_baseline_ratio >= 0.0) {
            return Err(Error::config(format!(
                "view selection: min_baseline_ratio must be finite and ≥ 0, got {}",
                self.min_baseline_ratio
            )));
        }
        if !(self.max_axis_angle_deg > 0.0 && self.max_axis_angle_deg <= 180.0) {
            return Err(Error::config(format!(
                "view selection: max_axis_angle_deg must be in (0, 180], got {}",
                self.max_axis_angle_deg
            )));
        }
        Ok(())
    }
}

/// Indices of the `count` selected source views for `reference`, best first.
///
/// When the scene ships view pairs (`scene.pairs`, e.g. MVSNet's `pair.txt`), the listed
/// views come first, in the file's order and without the geometric filters (the data set chose
/// them); should the list be shorter than `count`, the geometric ranking fills it up.
pub fn select_sources(
    scene: &Scene,
    reference: usize,
    count: usize,
    opts: &ViewSelectionOptions,
) -> Result<Vec<usize>> {
    opts.validate()?;
    if reference >= scene.views.len() {
        return Err(Error::config(format!(
            "reference index {reference} is out of range ({} views)",
            scene.views.len()
        )));
    }
    if scene.views.len() < 2 {
        return Err(Error::invalid(
            &scene.root,
            "scene has a single view; the sweep needs at least one source",
        ));
    }
    let mut out: Vec<usize> = Vec::with_capacity(count);
    let listed = scene.pairs.get(reference).map(Vec::as_slice).unwrap_or(&[]);
    for &i in listed {
        if out.len() == count {
            return Ok(out);
        }
        if i != reference && i < scene.views.len() && !out.contains(&i) {
            out.push(i);
        }
    }
    let geometric = ranked_by_distance(scene, reference, opts);
    let usable = geometric.len();
    for i in geometric {
        if out.len() == count {
            break;
        }
        if !out.contains(&i) {
            out.push(i);
        }
    }
    if out.len() < count {
        let from_pairs = if listed.is_empty() {
            String::new()
        } else {
            format!(" ({} listed in the scene's view pairs)", listed.len())
        };
        return Err(Error::invalid(
            &scene.root,
            format!(
                "reference '{}' has only {} usable source views{from_pairs}, {count} requested \
                 ({usable} pass the geometric filters: baseline > {} × median, axis angle ≤ {}°)",
                scene.views[reference].name,
                out.len(),
                opts.min_baseline_ratio,
                opts.max_axis_angle_deg
            ),
        ));
    }
    Ok(out)
}

/// The other views nearest-first by camera-centre distance, without near-duplicates (closer
/// than `min_baseline_ratio` × the median distance) and views turned away from the reference.
fn ranked_by_distance(scene: &Scene, reference: usize, opts: &ViewSelectionOptions) -> Vec<usize> {
    let r = &scene.views[reference].camera;
    let c0 = r.center();
    let mut dists: Vec<(usize, f64, f64)> = scene
        .views
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != reference)
        .map(|(i, v)| {
            let angle = r.axis().dot(&v.camera.axis()).clamp(-1.0, 1.0).acos().to_degrees();
            (i, (v.camera.center() - c0).norm(), angle)
        })
        .collect();
    let mut sorted: Vec<f64> = dists.iter().map(|d| d.1).collect();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let min_dist = opts.min_baseline_ratio * median;
    dists.retain(|&(_, d, angle)| d > min_dist && angle <= opts.max_axis_angle_deg);
    dists.sort_by(|a, b| a.1.total_cmp(&b.1));
    dists.into_iter().map(|d| d.0).collect()
}

/// Resolves `--sources a,b,c` view names to indices, rejecting unknown names and the reference.
pub fn sources_by_name(scene: &Scene, reference: usize, names: &[String]) -> Result<Vec<usize>> {
    names
        .iter()
        .map(|n| match scene.view_index(n) {
            Some(i) if i == reference => Err(Error::config(format!("source view '{n}' is the reference"))),
            Some(i) => Ok(i),
            None => Err(Error::config(format!(
                "no view named '{n}' in {}; views are {}",
                scene.root.display(),
                scene.view_names()
            ))),
        })
        .collect()
}
