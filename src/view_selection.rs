//! Source-view selection, shared by `mpsim prep` and `mpsim infer`.
//!
//! View pairs shipped with the data (MVSNet `pair.txt`) take precedence. Otherwise every other
//! view is a candidate unless it is a near-duplicate of the reference (camera centres closer than
//! `min_baseline_ratio` × the median distance) or looks away from it (optical axes more than
//! `max_axis_angle_deg` apart). The candidates are then ranked by **parallax**: how far, as a
//! fraction of the image width, a point at the reference's typical depth Z moves in the source
//! between depth Z and infinity, i.e. the disparity span the sweep measures depth by. For a
//! sideways baseline B this is f·B / (Z·W) (focal length f and width W in pixels), the
//! baseline-to-depth ratio B/Z scaled by the field of view; it is independent of the image
//! resolution, and it is computed by projecting a grid of reference pixels, so forward motion
//! and rotation are handled too.
//!
//! Candidates with parallax inside `[min_parallax, max_parallax]` come first, nearest first; then
//! the others, by how far (log ratio) their parallax lies outside the band. A candidate that
//! duplicates an already chosen source (centres closer than `min_source_separation` in the same
//! parallax units) is deferred behind all the others, and candidates that see less than
//! `min_overlap` of the reference image at its typical depth are dropped.
//!
//! Typical depth: the median of the reference's valid GT depth when it has GT, else the middle
//! (in inverse depth) of the view's or the scene's depth range. GT thus only enters as one scalar
//! per reference, the same data the video readers build the sweep's depth range from. Without
//! either the ranking is by camera-centre distance alone.
//!
//! Rectified 7-view Middlebury sets keep their nearest-neighbour order: their neighbours are
//! 40 mm apart at 1–2.5 m with a narrow field of view, a parallax of 5–13 % of the width, inside
//! the band. Posed videos (SUN3D frames 1–2 cm apart, ≈ 0.6 % per frame) skip the adjacent frames.
//! See [`ViewSelectionOptions::default`] for the measurements behind the defaults.

use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::scene::Scene;
use nalgebra::{Point3, Vector3};

#[derive(Clone, Debug)]
pub struct ViewSelectionOptions {
    /// Minimum camera-centre distance, as a fraction of the median distance to the other views.
    pub min_baseline_ratio: f64,
    /// Maximum angle (degrees) between the optical axes of reference and source.
    pub max_axis_angle_deg: f64,
    /// Lower end of the preferred parallax band (fraction of the image width at the reference's
    /// typical depth; see the module doc).
    pub min_parallax: f64,
    /// Upper end of the preferred parallax band.
    pub max_parallax: f64,
    /// Fewest of the reference's pixels (a grid, at its typical depth) a source must see.
    pub min_overlap: f64,
    /// Sources whose centres are closer to each other than this (converted to parallax with
    /// the reference's f / (Z·W)) are near-duplicates: the second one is deferred.
    pub min_source_separation: f64,
    /// Rank a rectified linear rig (every camera with the same rotation, centres on one line:
    /// the Middlebury 2003/2005/2006 sets) nearest-first, ignoring the parallax band, as before
    /// the band existed.
    pub nearest_first_for_rigs: bool,
}

impl Default for ViewSelectionOptions {
    /// Measured with ZNCC sweeps on SUN3D fragment-1 (`mpsim infer` + `mpsim eval`, see the
    /// project notes): with the ±1…±3 neighbour frames (parallax 0.5–2 %) the depth error was
    /// metres; sources at 4–12 % gave the lowest error; beyond ≈ 20 % occlusion and appearance
    /// change grow while overlap shrinks. Middlebury's nearest views (5–13 %) sit inside the band,
    /// so their order is unchanged.
    fn default() -> Self {
        ViewSelectionOptions {
            min_baseline_ratio: 0.05,
            max_axis_angle_deg: 80.0,
            min_parallax: 0.03,
            max_parallax: 0.15,
            min_overlap: 0.3,
            min_source_separation: 0.015,
            nearest_first_for_rigs: true,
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
        if !(self.min_parallax.is_finite()
            && self.min_parallax >= 0.0
            && self.max_parallax.is_finite()
            && self.max_parallax >= self.min_parallax
            && self.max_parallax > 0.0)
        {
            return Err(Error::config(format!(
                "view selection: the parallax band must satisfy 0 ≤ min_parallax ≤ max_parallax, max_parallax > 0, \
                 got {} .. {}",
                self.min_parallax, self.max_parallax
            )));
        }
        if !(0.0..=1.0).contains(&self.min_overlap) {
            return Err(Error::config(format!(
                "view selection: min_overlap must be in [0, 1], got {}",
                self.min_overlap
            )));
        }
        if !(self.min_source_separation.is_finite() && self.min_source_separation >= 0.0) {
            return Err(Error::config(format!(
                "view selection: min_source_separation must be finite and ≥ 0, got {}",
                self.min_source_separation
            )));
        }
        Ok(())
    }
}

/// How a candidate source relates to the reference (for ranking, reports and tests).
#[derive(Clone, Copy, Debug)]
pub struct SourceGeometry {
    pub index: usize,
    /// Camera-centre distance to the reference (scene unit).
    pub baseline: f64,
    /// Angle between the optical axes (degrees).
    pub axis_angle_deg: f64,
    /// `baseline` / the reference's typical depth (`None` without a depth).
    pub baseline_to_depth: Option<f64>,
    /// Median parallax over the reference grid, as a fraction of the source image width.
    pub parallax: Option<f64>,
    /// Fraction of the reference grid that projects into the source (at the typical depth).
    pub overlap: Option<f64>,
}

/// Grid points per image axis for parallax and overlap (12×12 = 144 projections per pair).
const GRID: usize = 12;

/// The reference's typical depth: its median valid GT depth, else the inverse-depth middle of
/// its own or the scene's depth range; `None` without either.
pub fn reference_depth(scene: &Scene, reference: usize) -> Option<f64> {
    let v = &scene.views[reference];
    if let Some(gt) = &v.gt_depth {
        let mut z: Vec<f64> = gt
            .data
            .iter()
            .filter(|&&z| DepthMap::is_valid(z))
            .map(|&z| z as f64)
            .collect();
        if z.len() >= 100 {
            let mid = z.len() / 2;
            let (_, m, _) = z.select_nth_unstable_by(mid, f64::total_cmp);
            return Some(*m);
        }
    }
    v.depth_range
        .or(scene.depth_range)
        .map(|r| 2.0 * r.min * r.max / (r.min + r.max))
}

/// Parallax and overlap of `src` for reference `r` at depth `z` (module doc).
fn parallax_and_overlap(r: &Camera, src: &Camera, z: f64) -> (Option<f64>, f64) {
    let k_inv = r.k.try_inverse().unwrap_or_else(nalgebra::Matrix3::identity);
    let (mut shifts, mut inside, mut total) = (Vec::with_capacity(GRID * GRID), 0usize, 0usize);
    for gy in 0..GRID {
        for gx in 0..GRID {
            let px = (gx as f64 + 0.5) / GRID as f64 * r.width as f64 - 0.5;
            let py = (gy as f64 + 0.5) / GRID as f64 * r.height as f64 - 0.5;
            total += 1;
            let p: Point3<f64> = r.unproject(px, py, z);
            let (at_z, zs) = src.project(&p);
            // The same ray's point at infinity: its direction seen by the source's rotation.
            let dir: Vector3<f64> = r.r.transpose() * (k_inv * Vector3::new(px, py, 1.0));
            let h = src.k * (src.r * dir);
            if zs <= 0.0 || h.z <= 0.0 {
                continue;
            }
            shifts.push(((at_z.x - h.x / h.z).powi(2) + (at_z.y - h.y / h.z).powi(2)).sqrt());
            if at_z.x >= -0.5
                && at_z.y >= -0.5
                && at_z.x <= src.width as f64 - 0.5
                && at_z.y <= src.height as f64 - 0.5
            {
                inside += 1;
            }
        }
    }
    let parallax = (!shifts.is_empty()).then(|| {
        let mid = shifts.len() / 2;
        let (_, m, _) = shifts.select_nth_unstable_by(mid, f64::total_cmp);
        *m / src.width as f64
    });
    (parallax, inside as f64 / total as f64)
}

/// Geometry of every other view relative to `reference` (scene order, the reference left out).
pub fn source_geometry(scene: &Scene, reference: usize) -> Vec<SourceGeometry> {
    let r = &scene.views[reference].camera;
    let c0 = r.center();
    let z = reference_depth(scene, reference);
    scene
        .views
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != reference)
        .map(|(i, v)| {
            let baseline = (v.camera.center() - c0).norm();
            let axis_angle_deg = r.axis().dot(&v.camera.axis()).clamp(-1.0, 1.0).acos().to_degrees();
            let (parallax, overlap) = match z {
                Some(z) => {
                    let (p, o) = parallax_and_overlap(r, &v.camera, z);
                    (p, Some(o))
                }
                None => (None, None),
            };
            SourceGeometry {
                index: i,
                baseline,
                axis_angle_deg,
                baseline_to_depth: z.map(|z| baseline / z),
                parallax,
                overlap,
            }
        })
        .collect()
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
    if out.len() == count {
        return Ok(out);
    }
    let geometric = ranked(scene, reference, opts);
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
                 ({usable} pass the geometric filters: baseline > {} × median, axis angle ≤ {}°, \
                 overlap ≥ {})",
                scene.views[reference].name,
                out.len(),
                opts.min_baseline_ratio,
                opts.max_axis_angle_deg,
                opts.min_overlap
            ),
        ));
    }
    Ok(out)
}

/// Every usable candidate, best first (module doc).
fn ranked(scene: &Scene, reference: usize, opts: &ViewSelectionOptions) -> Vec<usize> {
    let mut geo = source_geometry(scene, reference);
    let mut sorted: Vec<f64> = geo.iter().map(|g| g.baseline).collect();
    sorted.sort_by(f64::total_cmp);
    let min_dist = opts.min_baseline_ratio * sorted[sorted.len() / 2];
    let rig = opts.nearest_first_for_rigs && is_rectified_rig(scene);
    geo.retain(|g| {
        g.baseline > min_dist
            && g.axis_angle_deg <= opts.max_axis_angle_deg
            && (rig || g.overlap.is_none_or(|o| o >= opts.min_overlap))
    });
    if rig {
        geo.sort_by(|a, b| a.baseline.total_cmp(&b.baseline));
        return geo.into_iter().map(|g| g.index).collect();
    }
    // Outside-band distance in log units (0 inside the band; no parallax known: 0 for all).
    let off_band = |g: &SourceGeometry| match g.parallax {
        None => 0.0,
        Some(p) if p < opts.min_parallax => (opts.min_parallax / p.max(1e-12)).ln(),
        Some(p) if p > opts.max_parallax => (p / opts.max_parallax).ln(),
        Some(_) => 0.0,
    };
    geo.sort_by(|a, b| off_band(a).total_cmp(&off_band(b)).then(a.baseline.total_cmp(&b.baseline)));
    // f / (Z·W) of the reference: converts centre distances between sources to parallax.
    let r = &scene.views[reference].camera;
    let to_parallax = reference_depth(scene, reference).map(|z| r.k[(0, 0)] / (z * r.width as f64));
    let (mut chosen, mut deferred): (Vec<usize>, Vec<usize>) = (Vec::new(), Vec::new());
    for g in &geo {
        let c = scene.views[g.index].camera.center();
        let duplicate = to_parallax.is_some_and(|k| {
            chosen
                .iter()
                .any(|&j| (scene.views[j].camera.center() - c).norm() * k < opts.min_source_separation)
        });
        if duplicate {
            deferred.push(g.index);
        } else {
            chosen.push(g.index);
        }
    }
    chosen.extend(deferred);
    chosen
}

/// Whether every camera has the same rotation and the centres lie on one line (a rectified
/// multi-baseline rig such as the Middlebury sets; at least three views).
pub fn is_rectified_rig(scene: &Scene) -> bool {
    let Some(first) = scene.views.first() else {
        return false;
    };
    if scene.views.len() < 3 || scene.views.iter().any(|v| (v.camera.r - first.camera.r).abs().max() > 1e-9) {
        return false;
    }
    let c0 = first.camera.center();
    let Some(far) = scene
        .views
        .iter()
        .map(|v| v.camera.center() - c0)
        .max_by(|a, b| a.norm().total_cmp(&b.norm()))
    else {
        return false;
    };
    let len = far.norm();
    len > 0.0
        && scene
            .views
            .iter()
            .all(|v| (v.camera.center() - c0).cross(&far).norm() / len <= 1e-6 * len)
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
