//! Source-view selection: the views nearest the reference by camera-centre distance, skipping
//! near-duplicates (too small a baseline or viewing-angle change to constrain depth) and views
//! that look away from the reference.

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

/// Indices of the `count` selected source views for `reference`, nearest first.
pub fn select_sources(
    scene: &Scene,
    reference: usize,
    count: usize,
    opts: &ViewSelectionOptions,
) -> Result<Vec<usize>> {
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
    if dists.is_empty() {
        return Err(Error::invalid(
            &scene.root,
            "scene has a single view; the sweep needs at least one source",
        ));
    }
    let mut sorted: Vec<f64> = dists.iter().map(|d| d.1).collect();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let min_dist = opts.min_baseline_ratio * median;
    dists.retain(|&(_, d, angle)| d > min_dist && angle <= opts.max_axis_angle_deg);
    dists.sort_by(|a, b| a.1.total_cmp(&b.1));
    if dists.len() < count {
        return Err(Error::invalid(
            &scene.root,
            format!(
                "reference '{}' has only {} usable source views, {count} requested",
                scene.views[reference].name,
                dists.len()
            ),
        ));
    }
    Ok(dists.into_iter().take(count).map(|d| d.0).collect())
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
