//! Depth-map fusion into one point cloud, as COLMAP's `stereo_fusion` and MVSNet's
//! `fusion.py` do it: a pixel's 3D point is kept when enough *other* depth maps agree with it,
//! and the agreeing points are averaged into one.
//!
//! For pixel p of view i with depth d (and confidence ≥ `min_confidence`), X = unproject_i(p, d).
//! For every other view j, X projects to pixel q = round(π_j(X)); j's depth there gives
//! X_j = unproject_j(q, d_j), which projects back into view i at p' with depth z'. View j
//! *agrees* when ‖p' − p‖ ≤ `max_reprojection` pixels and |z' − d| / d ≤ `max_depth_diff`
//! (MVSNet's geometric check, both thresholds in view i's terms). With at least `min_views`
//! agreeing views the fused point is the mean of X and the agreeing X_j, coloured by the mean of
//! their pixels' colours, with view i's depth-map normal. The agreeing pixels are then marked
//! used, so the same surface patch is not emitted again from the other views (COLMAP's rule);
//! views are visited in order, pixels within a view in parallel.

use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use data_prep::ply::PointCloud;
use nalgebra::{Matrix3, Point3, Vector3};
use rayon::prelude::*;

/// Thresholds of the consistency check (module docs). Defaults: MVSNet's (1 px, 1 %) and two
/// agreeing views besides the pixel's own.
#[derive(Clone, Debug, PartialEq)]
pub struct FusionOptions {
    /// Other depth maps that must agree with a pixel for it to be kept.
    pub min_views: usize,
    /// Largest relative depth difference |z' − d| / d of an agreeing view.
    pub max_depth_diff: f64,
    /// Largest reprojection error (pixels of the pixel's own view) of an agreeing view.
    pub max_reprojection: f64,
    /// Pixels (in any view) whose confidence is below this take no part.
    pub min_confidence: f32,
}

impl Default for FusionOptions {
    fn default() -> Self {
        FusionOptions {
            min_views: 2,
            max_depth_diff: 0.01,
            max_reprojection: 1.0,
            min_confidence: 0.0,
        }
    }
}

impl FusionOptions {
    /// Checks the thresholds; the message names the option.
    pub fn validate(&self, views: usize) -> Result<()> {
        if self.min_views == 0 || self.min_views >= views.max(1) {
            return Err(Error::config(format!(
                "--min-views {} must be in 1..={} (other depth maps that agree; {views} views are fused)",
                self.min_views,
                views.saturating_sub(1).max(1)
            )));
        }
        if !(self.max_depth_diff.is_finite() && self.max_depth_diff > 0.0 && self.max_depth_diff < 1.0) {
            return Err(Error::config(format!(
                "--max-depth-diff {} must be in (0, 1) (a fraction of the depth)",
                self.max_depth_diff
            )));
        }
        if !(self.max_reprojection.is_finite() && self.max_reprojection > 0.0) {
            return Err(Error::config(format!(
                "--max-reprojection {} must be a positive number of pixels",
                self.max_reprojection
            )));
        }
        if !self.min_confidence.is_finite() {
            return Err(Error::config(format!(
                "--min-confidence {} must be a number",
                self.min_confidence
            )));
        }
        Ok(())
    }
}

/// One view's depth map with the camera at the depth map's resolution.
pub struct DepthView<'a> {
    pub name: &'a str,
    pub camera: &'a Camera,
    pub depth: &'a DepthMap,
    /// Same size as `depth`, or none.
    pub confidence: Option<&'a DepthMap>,
    /// Colours at the depth map's resolution (another size gives grey points).
    pub rgb: &'a image::RgbImage,
}

/// What fusion did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct FusionSummary {
    /// Valid, confident pixels over all views.
    pub candidate_pixels: usize,
    /// Fused points written.
    pub points: usize,
    /// Candidate pixels kept out because fewer than `min_views` views agreed.
    pub inconsistent: usize,
    /// Candidate pixels that an earlier fused point had already used.
    pub merged: usize,
}

/// A camera with the inverses the per-pixel loops need.
struct Projector<'a> {
    camera: &'a Camera,
    k_inv: Matrix3<f64>,
    r_t: Matrix3<f64>,
}

impl<'a> Projector<'a> {
    fn new(camera: &'a Camera) -> Result<Self> {
        let k_inv = camera
            .k
            .try_inverse()
            .ok_or_else(|| Error::config("a camera's intrinsic matrix is singular"))?;
        Ok(Projector {
            camera,
            k_inv,
            r_t: camera.r.transpose(),
        })
    }

    fn unproject(&self, x: f64, y: f64, depth: f64) -> Point3<f64> {
        let ray = self.k_inv * Vector3::new(x, y, 1.0);
        Point3::from(self.r_t * (ray * (depth / ray.z) - self.camera.t))
    }

    /// (x, y, z) with z the camera depth; None behind the camera.
    fn project(&self, p: &Point3<f64>) -> Option<(f64, f64, f64)> {
        let c = self.camera.r * p.coords + self.camera.t;
        if c.z <= 0.0 {
            return None;
        }
        let h = self.camera.k * c;
        Some((h.x / h.z, h.y / h.z, c.z))
    }
}

/// Fuses `views` into one cloud (module docs). Depth maps of different sizes are fine; each
/// camera must match its depth map's resolution.
pub fn fuse(views: &[DepthView], opts: &FusionOptions) -> Result<(PointCloud, FusionSummary)> {
    opts.validate(views.len())?;
    for v in views {
        if v.camera.width != v.depth.width || v.camera.height != v.depth.height {
            return Err(Error::config(format!(
                "view '{}': depth map is {}×{} but its camera is {}×{}",
                v.name, v.depth.width, v.depth.height, v.camera.width, v.camera.height
            )));
        }
        if let Some(c) = v.confidence
            && (c.width != v.depth.width || c.height != v.depth.height)
        {
            return Err(Error::config(format!(
                "view '{}': confidence map is {}×{}, depth map {}×{}",
                v.name, c.width, c.height, v.depth.width, v.depth.height
            )));
        }
    }
    let projectors: Vec<Projector> = views.iter().map(|v| Projector::new(v.camera)).collect::<Result<_>>()?;
    let usable = |v: &DepthView, x: usize, y: usize| -> Option<f64> {
        let d = v.depth.get(x, y);
        (DepthMap::is_valid(d) && v.confidence.is_none_or(|c| c.get(x, y) >= opts.min_confidence)).then_some(d as f64)
    };
    let mut used: Vec<Vec<bool>> = views
        .iter()
        .map(|v| vec![false; v.depth.width * v.depth.height])
        .collect();
    let mut cloud = PointCloud::default();
    let mut summary = FusionSummary::default();
    for (i, view) in views.iter().enumerate() {
        let (w, h) = (view.depth.width, view.depth.height);
        let pi = &projectors[i];
        let used_i = &used[i];
        // Per row: fused points and the pixels of other views they used.
        type Row = (
            Vec<(Point3<f64>, [f32; 3], [u8; 3])>,
            Vec<(usize, usize)>,
            usize,
            usize,
            usize,
        );
        let rows: Vec<Row> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut points = Vec::new();
                let mut marks = Vec::new();
                let (mut candidates, mut inconsistent, mut merged) = (0, 0, 0);
                for x in 0..w {
                    let Some(d) = usable(view, x, y) else { continue };
                    candidates += 1;
                    if used_i[y * w + x] {
                        merged += 1;
                        continue;
                    }
                    let p = pi.unproject(x as f64, y as f64, d);
                    let mut sum = p.coords;
                    let mut colour = colour_at(view.rgb, x, y, w, h).map(f64::from);
                    let mut agreeing = Vec::new();
                    for (j, other) in views.iter().enumerate() {
                        if j == i {
                            continue;
                        }
                        let pj = &projectors[j];
                        let Some((u, v, _)) = pj.project(&p) else { continue };
                        let (qx, qy) = (u.round(), v.round());
                        if !(qx >= 0.0 && qy >= 0.0 && qx < other.depth.width as f64 && qy < other.depth.height as f64)
                        {
                            continue;
                        }
                        let (qx, qy) = (qx as usize, qy as usize);
                        let Some(dj) = usable(other, qx, qy) else { continue };
                        let pj_world = pj.unproject(qx as f64, qy as f64, dj);
                        let Some((bx, by, bz)) = pi.project(&pj_world) else {
                            continue;
                        };
                        let reprojection = ((bx - x as f64).powi(2) + (by - y as f64).powi(2)).sqrt();
                        if reprojection <= opts.max_reprojection && (bz - d).abs() / d <= opts.max_depth_diff {
                            sum += pj_world.coords;
                            let c = colour_at(other.rgb, qx, qy, other.depth.width, other.depth.height);
                            for k in 0..3 {
                                colour[k] += c[k] as f64;
                            }
                            agreeing.push((j, qy * other.depth.width + qx));
                        }
                    }
                    if agreeing.len() < opts.min_views {
                        inconsistent += 1;
                        continue;
                    }
                    let n = (agreeing.len() + 1) as f64;
                    let normal = normal_at(view, pi, x, y).unwrap_or_else(|| {
                        // No neighbours: face the camera.
                        let to_camera = pi.camera.center() - p;
                        let t = to_camera.normalize();
                        [t.x as f32, t.y as f32, t.z as f32]
                    });
                    points.push((
                        Point3::from(sum / n),
                        normal,
                        colour.map(|c| (c / n).round().clamp(0.0, 255.0) as u8),
                    ));
                    marks.extend(agreeing);
                }
                (points, marks, candidates, inconsistent, merged)
            })
            .collect();
        for (points, marks, candidates, inconsistent, merged) in rows {
            for (p, n, c) in points {
                cloud.points.push(p);
                cloud.normals.push(n);
                cloud.colors.push(c);
            }
            for (j, k) in marks {
                used[j][k] = true;
            }
            summary.candidate_pixels += candidates;
            summary.inconsistent += inconsistent;
            summary.merged += merged;
        }
    }
    summary.points = cloud.points.len();
    Ok((cloud, summary))
}

fn colour_at(rgb: &image::RgbImage, x: usize, y: usize, w: usize, h: usize) -> [u8; 3] {
    if rgb.width() as usize == w && rgb.height() as usize == h {
        rgb.get_pixel(x as u32, y as u32).0
    } else {
        [200, 200, 200]
    }
}

/// The depth map's surface normal at (x, y): the cross product of the central differences of
/// the unprojected neighbours, turned towards the camera; None where a neighbour is invalid.
fn normal_at(view: &DepthView, pi: &Projector, x: usize, y: usize) -> Option<[f32; 3]> {
    let (w, h) = (view.depth.width, view.depth.height);
    if x == 0 || y == 0 || x + 1 >= w || y + 1 >= h {
        return None;
    }
    let at = |xx: usize, yy: usize| {
        let d = view.depth.get(xx, yy);
        DepthMap::is_valid(d).then(|| pi.unproject(xx as f64, yy as f64, d as f64))
    };
    let (l, r, u, b) = (at(x - 1, y)?, at(x + 1, y)?, at(x, y - 1)?, at(x, y + 1)?);
    let n = (r - l).cross(&(b - u));
    let len = n.norm();
    if !(len > 0.0 && len.is_finite()) {
        return None;
    }
    let mut n = n / len;
    let centre = at(x, y)?;
    if n.dot(&(pi.camera.center() - centre)) < 0.0 {
        n = -n;
    }
    Some([n.x as f32, n.y as f32, n.z as f32])
}
