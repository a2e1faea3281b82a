//! Source-view selection, shared by `mpsim prep` and `mpsim infer`.
//!
//! View pairs shipped with the data (MVSNet `pair.txt`) take precedence. Otherwise the other
//! views are ranked by **parallax**: how far, as a fraction of the image width, a point at the
//! reference's typical depth Z moves in the source between depth Z and infinity, i.e. the
//! disparity span the sweep measures depth by. For a sideways baseline B it is f·B / (Z·W)
//! (focal length f and width W in pixels): the baseline-to-depth ratio B/Z scaled by the field of
//! view. It does not depend on the image resolution, and it is computed by projecting a 12×12
//! grid of reference pixels ([`source_geometry`]), so forward motion and rotation count right.
//!
//! Filters: a view looking away from the reference (optical axes more than `max_axis_angle_deg`
//! apart), seeing less than `min_overlap` of the reference grid, or with a parallax below
//! `min_useful_parallax` (a near-duplicate) is no candidate. Ranking: parallax inside
//! `[min_parallax, max_parallax]` first, nearest camera centre first; then the others by how far
//! (log ratio) their baseline-equivalent parallax f·B/(Z·W) lies outside the band, on either
//! side (monotone in B, so sets where every view is above the band, like DTU or the temple
//! ring, stay nearest-first). An in-band candidate whose centre is closer to an already chosen
//! source than `min_source_separation` (in the same parallax units) is deferred behind all
//! others, so the sources spread out (on both sides of the reference where the trajectory allows).
//!
//! Typical depth ([`reference_depth`]): the median of the reference's valid GT depth when it has
//! GT, else the middle (in inverse depth) of the view's or the scene's depth range. GT enters
//! only as this one scalar per reference; the video readers build the sweep's depth range from
//! the same GT. Without either, the ranking is by camera-centre distance alone, skipping views
//! closer than `min_baseline_ratio` × the median distance, as before the band existed.
//!
//! Rectified linear rigs ([`is_rectified_rig`]: the Middlebury 2003/2005/2006 sets) keep that
//! nearest-first ranking (`nearest_first_for_rigs`). For the 7-view sets it makes no difference
//! (their neighbours, 40 mm apart at 1.4–1.8 m with a narrow field of view, have 6–8 % parallax,
//! inside the band); it keeps Cones' neighbours (1.8 % parallax per step), which the band would
//! replace by views 3–5 steps away (a ZNCC sweep measured better with those, ≤ 1 plane: 24 → 41 %,
//! but the rig order is kept so the Middlebury training data stay as they were).

use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::scene::Scene;
use nalgebra::{Point3, Vector3};

#[derive(Clone, Debug)]
pub struct ViewSelectionOptions {
    /// Without a typical depth for the reference: minimum camera-centre distance, as a fraction
    /// of the median distance to the other views (with a depth, `min_useful_parallax` applies).
    pub min_baseline_ratio: f64,
    /// Maximum angle (degrees) between the optical axes of reference and source.
    pub max_axis_angle_deg: f64,
    /// Lower end of the preferred parallax band (fraction of the image width at the reference's
    /// typical depth; see the module doc).
    pub min_parallax: f64,
    /// Upper end of the preferred parallax band.
    pub max_parallax: f64,
    /// With a typical depth: candidates with less parallax than this are near-duplicates of the
    /// reference and never become sources (below the band they only fill up otherwise).
    pub min_useful_parallax: f64,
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
    /// Measured with ZNCC sweeps (`mpsim infer --similarity zncc`: 256 planes, 32×32 window,
    /// 4 sources, full resolution; then `mpsim eval`) on SUN3D fragment-1 (000945, 000960,
    /// 000975) and HoloLens 000 (00050, 00123, 00180), with sources picked near target
    /// parallaxes of 0.3–13 %:
    /// - SUN3D (frames 1–2 cm apart, 0.2–0.6 % parallax each, little rotation) improves with
    ///   parallax up to the 6–7 % its 50 frames offer: MAE 0.8–1.1 m at 0.3 %, 0.47–0.62 m at
    ///   4.5–6.5 %.
    /// - HoloLens (hand-held, 1–8 % between neighbours, strong rotation) is best at 2–4 %
    ///   (MAE 0.20–0.28 m) and degrades beyond 6 % as overlap falls to ~50 % (0.31–0.83 m at
    ///   9–13 %).
    ///
    /// [3 %, 10 %] serves both; chosen sources then have B/Z ≈ 4–13 % of the median depth.
    /// `min_overlap` 0.4 drops views that see little of the reference (HoloLens 00123: the old
    /// picks 00114/00115 saw ~10 % and the depth map covered 65 % of the GT; at 0.3 the 31 %
    /// view 00117 got in, MAE 0.45 against 0.40 m). `min_useful_parallax` 0.5 % (~3 px at
    /// 640 px) only removes true near-duplicates; `min_source_separation` 1.5 % (5 cm on SUN3D
    /// at 3.3 m) keeps consecutive frames from being chosen together.
    fn default() -> Self {
        ViewSelectionOptions {
            min_baseline_ratio: 0.05,
            max_axis_angle_deg: 80.0,
            min_parallax: 0.03,
            max_parallax: 0.10,
            min_useful_parallax: 0.005,
            min_overlap: 0.4,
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
        if !(self.min_useful_parallax.is_finite() && self.min_useful_parallax >= 0.0) {
            return Err(Error::config(format!(
                "view selection: min_useful_parallax must be finite and ≥ 0, got {}",
                self.min_useful_parallax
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
            if at_z.x >= -0.5 && at_z.y >= -0.5 && at_z.x <= src.width as f64 - 0.5 && at_z.y <= src.height as f64 - 0.5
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
                 ({usable} pass the geometric filters: parallax ≥ {} of the width, or without a depth \
                 baseline > {} × median; axis angle ≤ {}°; overlap ≥ {})",
                scene.views[reference].name,
                out.len(),
                opts.min_useful_parallax,
                opts.min_baseline_ratio,
                opts.max_axis_angle_deg,
                opts.min_overlap
            ),
        ));
    }
    Ok(out)
}

/// Every candidate source of `reference` in [`select_sources`]'s order (the scene's listed
/// pairs, then the geometric ranking), for callers that filter further.
pub fn candidate_sources(scene: &Scene, reference: usize, opts: &ViewSelectionOptions) -> Result<Vec<usize>> {
    opts.validate()?;
    if reference >= scene.views.len() {
        return Err(Error::config(format!(
            "reference index {reference} is out of range ({} views)",
            scene.views.len()
        )));
    }
    let mut out: Vec<usize> = Vec::new();
    let listed = scene.pairs.get(reference).map(Vec::as_slice).unwrap_or(&[]);
    for &i in listed.iter().chain(&ranked(scene, reference, opts)) {
        if i != reference && i < scene.views.len() && !out.contains(&i) {
            out.push(i);
        }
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
        let far_enough = match g.parallax {
            Some(p) if !rig => p >= opts.min_useful_parallax && p > 0.0,
            _ => g.baseline > min_dist,
        };
        far_enough
            && g.axis_angle_deg <= opts.max_axis_angle_deg
            && (rig || g.overlap.is_none_or(|o| o >= opts.min_overlap))
    });
    if rig {
        geo.sort_by(|a, b| a.baseline.total_cmp(&b.baseline));
        return geo.into_iter().map(|g| g.index).collect();
    }
    // In the band first, nearest first; then the others by how far (log ratio) their
    // baseline-equivalent parallax B·f/(Z·W) lies outside the band, either side (monotone in the
    // baseline, so wide-baseline sets where every view is above the band stay nearest-first).
    let r = &scene.views[reference].camera;
    let to_parallax = reference_depth(scene, reference).map(|z| r.k[(0, 0)] / (z * r.width as f64));
    let off_band = |g: &SourceGeometry| {
        let (Some(p), Some(k)) = (g.parallax, to_parallax) else {
            return 0.0;
        };
        let equivalent = (g.baseline * k).max(1e-12);
        if p < opts.min_parallax {
            (opts.min_parallax / equivalent).ln().max(0.0)
        } else if p > opts.max_parallax {
            (equivalent / opts.max_parallax).ln().max(0.0)
        } else {
            0.0
        }
    };
    let in_band = |g: &SourceGeometry| {
        g.parallax
            .is_none_or(|p| (opts.min_parallax..=opts.max_parallax).contains(&p))
    };
    geo.sort_by(|a, b| {
        (!in_band(a))
            .cmp(&!in_band(b))
            .then(off_band(a).total_cmp(&off_band(b)))
            .then(a.baseline.total_cmp(&b.baseline))
    });
    // Spread the in-band sources: one too close to an earlier one is deferred. `to_parallax`
    // (f / (Z·W)) converts centre distances between sources to parallax. Off the band the
    // order stays as ranked (wide-baseline sets keep their nearest-first order).
    let (mut chosen, mut deferred): (Vec<usize>, Vec<usize>) = (Vec::new(), Vec::new());
    for g in &geo {
        let c = scene.views[g.index].camera.center();
        let duplicate = in_band(g)
            && to_parallax.is_some_and(|k| {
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
    if scene.views.len() < 3
        || scene
            .views
            .iter()
            .any(|v| (v.camera.r - first.camera.r).abs().max() > 1e-9)
    {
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
