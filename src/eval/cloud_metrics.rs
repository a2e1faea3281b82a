//! Point-cloud accuracy and completeness with the DTU protocol (Jensen et al., CVPR 2014;
//! official MATLAB code `BaseEvalMain_web.m`, `PointCompareMain.m`, `ComputeStat_web.m`):
//!
//! 1. reduce the reconstruction so that no two points are within `density` (0.2 mm);
//! 2. accuracy: distance of each reduced reconstructed point inside the observability mask to
//!    the nearest GT point;
//! 3. completeness: distance of each GT point above the ground plane (and inside the mask's
//!    bounding box) to the nearest reduced reconstructed point (all of them, masked or not);
//! 4. distances ≥ `max_dist` (20 mm) are outliers (and are only known to be ≥ it): the official statistics *discard* them
//!    (`Ddata(Ddata<MaxDist)`), the `clamp` variant counts them as `max_dist`, so that missing
//!    parts and stray points always cost something;
//! 5. mean and median of each, and the overall score (mean accuracy + mean completeness) / 2.
//!
//! Besides the means, the share of points closer than `max_dist` is reported for both
//! directions; under `discard` it is what shows a reconstruction that covers half the object.

use crate::error::{Error, Result};
use crate::eval::density::reduce_density;
use crate::eval::depth_metrics::median;
use crate::eval::ground_plane::GroundPlane;
use crate::eval::nearest::NearestPoints;
use crate::eval::obs_mask::ObsMask;
use nalgebra::Point3;
use std::path::Path;

/// How distances at or beyond `max_dist` enter the statistics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum Outliers {
    /// Left out of mean and median (the official DTU statistics).
    Discard,
    /// Counted as `max_dist`.
    Clamp,
}

#[derive(Clone, Debug)]
pub struct CloudEvalOptions {
    /// Minimum point spacing after reduction (scene unit; 0 = no reduction). DTU: 0.2 mm.
    pub density: f64,
    /// Outlier distance (scene unit). DTU: 20 mm.
    pub max_dist: f64,
    pub outliers: Outliers,
    /// Also reduce the GT cloud to `density` (DTU's STL clouds already are; other GT may not be).
    pub reduce_gt: bool,
    /// Seed of the random visiting order of the reduction.
    pub seed: u64,
}

impl Default for CloudEvalOptions {
    fn default() -> Self {
        CloudEvalOptions {
            density: 0.2,
            max_dist: 20.0,
            outliers: Outliers::Discard,
            reduce_gt: false,
            seed: 0,
        }
    }
}

impl CloudEvalOptions {
    pub fn validate(&self) -> Result<()> {
        if !(self.density.is_finite() && self.density >= 0.0) {
            return Err(Error::config(format!(
                "--density must be finite and ≥ 0, got {}",
                self.density
            )));
        }
        if !(self.max_dist.is_finite() && self.max_dist > 0.0) {
            return Err(Error::config(format!(
                "--max-dist must be finite and > 0, got {}",
                self.max_dist
            )));
        }
        Ok(())
    }
}

/// Statistics of one direction (accuracy or completeness).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DistanceStats {
    /// Points whose distance was measured.
    pub evaluated: usize,
    /// Of those, closer than max_dist.
    pub inliers: usize,
    /// inliers / evaluated.
    pub inlier_share: f64,
    /// Over inliers (discard) or all evaluated with clamping (clamp); NaN if none.
    pub mean: f64,
    pub median: f64,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CloudMetrics {
    pub data_points: usize,
    pub reduced_points: usize,
    /// Reduced points inside the observability mask (= reduced_points without a mask).
    pub data_in_mask: usize,
    pub gt_points: usize,
    /// GT points above the plane and inside the bounding box (= gt_points without them).
    pub gt_evaluated: usize,
    pub accuracy: DistanceStats,
    pub completeness: DistanceStats,
    /// (accuracy.mean + completeness.mean) / 2.
    pub overall: f64,
    pub max_dist: f64,
    pub outliers: Outliers,
}

/// A point set with the file it came from (named in errors).
#[derive(Clone, Copy, Debug)]
pub struct NamedCloud<'a> {
    pub path: &'a Path,
    pub points: &'a [Point3<f64>],
}

impl NamedCloud<'_> {
    fn validate(&self, what: &str) -> Result<()> {
        if self.points.is_empty() {
            return Err(Error::invalid(self.path, format!("{what} point cloud is empty")));
        }
        if let Some(i) = self
            .points
            .iter()
            .position(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
        {
            return Err(Error::invalid(
                self.path,
                format!("{what} point {i} has a non-finite coordinate {:?}", self.points[i]),
            ));
        }
        Ok(())
    }
}

pub fn evaluate_cloud(
    data: NamedCloud,
    gt: NamedCloud,
    mask: Option<&ObsMask>,
    plane: Option<&GroundPlane>,
    opts: &CloudEvalOptions,
) -> Result<CloudMetrics> {
    opts.validate()?;
    data.validate("reconstructed")?;
    gt.validate("ground-truth")?;

    // 1. Density reduction.
    let reduced: Vec<Point3<f64>> = reduce_density(data.points, opts.density, opts.seed)
        .into_iter()
        .map(|i| data.points[i])
        .collect();
    let gt_points: Vec<Point3<f64>> = if opts.reduce_gt {
        reduce_density(gt.points, opts.density, opts.seed)
            .into_iter()
            .map(|i| gt.points[i])
            .collect()
    } else {
        gt.points.to_vec()
    };

    // 2. Accuracy over reduced points in the mask.
    let in_mask: Vec<Point3<f64>> = match mask {
        Some(m) => reduced.iter().copied().filter(|p| m.contains(p)).collect(),
        None => reduced.clone(),
    };
    if let Some(m) = mask
        && in_mask.is_empty()
    {
        return Err(Error::invalid(
            data.path,
            format!(
                "none of the {} reduced points lies in an observed voxel of {} (bounding box {:?} .. {:?}); \
                 is the cloud in the GT's world frame and unit?",
                reduced.len(),
                m.path.display(),
                m.bb_min,
                m.bb_max
            ),
        ));
    }
    let gt_tree = NearestPoints::new(&gt_points);
    let acc = gt_tree.distances(&in_mask, opts.max_dist);

    // 3. Completeness over GT points above the plane, inside the bounding box.
    let gt_eval: Vec<Point3<f64>> = gt_points
        .iter()
        .copied()
        .filter(|p| plane.is_none_or(|pl| pl.above(p)) && mask.is_none_or(|m| m.in_bounding_box(p)))
        .collect();
    if gt_eval.is_empty() {
        return Err(Error::invalid(
            gt.path,
            "no ground-truth point lies above the ground plane and inside the mask's bounding box",
        ));
    }
    let data_tree = NearestPoints::new(&reduced);
    let comp = data_tree.distances(&gt_eval, opts.max_dist);

    let accuracy = stats(acc, opts);
    let completeness = stats(comp, opts);
    Ok(CloudMetrics {
        data_points: data.points.len(),
        reduced_points: reduced.len(),
        data_in_mask: in_mask.len(),
        gt_points: gt_points.len(),
        gt_evaluated: gt_eval.len(),
        overall: 0.5 * (accuracy.mean + completeness.mean),
        accuracy,
        completeness,
        max_dist: opts.max_dist,
        outliers: opts.outliers,
    })
}

/// Steps 4–5: outlier handling, mean and median.
fn stats(distances: Vec<f64>, opts: &CloudEvalOptions) -> DistanceStats {
    let evaluated = distances.len();
    let inliers = distances.iter().filter(|&&d| d < opts.max_dist).count();
    let mut used: Vec<f64> = match opts.outliers {
        Outliers::Discard => distances.into_iter().filter(|&d| d < opts.max_dist).collect(),
        Outliers::Clamp => distances.into_iter().map(|d| d.min(opts.max_dist)).collect(),
    };
    let mean = if used.is_empty() {
        f64::NAN
    } else {
        used.iter().sum::<f64>() / used.len() as f64
    };
    DistanceStats {
        evaluated,
        inliers,
        inlier_share: if evaluated == 0 {
            f64::NAN
        } else {
            inliers as f64 / evaluated as f64
        },
        mean,
        median: median(&mut used),
    }
}

/// Reads a PLY cloud's vertices, with mpsim's error type.
pub fn load_cloud(path: &Path) -> Result<Vec<Point3<f64>>> {
    use data_prep::ply::{PlyError, read_point_cloud};
    match read_point_cloud(path) {
        Ok(c) => Ok(c.points),
        Err(PlyError::Io { path, source }) => Err(Error::io(path, source)),
        Err(PlyError::Format { path, msg }) => Err(Error::invalid(path, msg)),
    }
}
