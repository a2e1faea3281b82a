//! The scene model every reader produces and every stage consumes: calibrated grey views,
//! optional per-view ground-truth depth, the depth range, and where ground-truth clouds live.

use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::gray_image::{GrayImage, scale_rgb};
use std::path::PathBuf;

/// One calibrated image.
#[derive(Clone, Debug)]
pub struct View {
    /// The name `--ref` matches (e.g. "1" for Middlebury view1, a frame's file stem for video).
    pub name: String,
    /// The image file it was read from (for error messages and provenance).
    pub path: PathBuf,
    pub image: GrayImage,
    /// Colour, kept for coloured point clouds.
    pub rgb: image::RgbImage,
    pub camera: Camera,
    /// Ground-truth depth (camera z, scene unit) at this view's resolution, 0 = unknown.
    pub gt_depth: Option<DepthMap>,
    /// This view's own depth range when the format gives one per view (MVSNet cam files);
    /// it takes precedence over the scene's range when the view is the reference.
    pub depth_range: Option<DepthRange>,
}

impl View {
    /// The view resampled by `s` (image, colour, camera and GT depth together).
    pub fn scaled(&self, s: f64) -> View {
        let image = self.image.scaled(s);
        View {
            name: self.name.clone(),
            path: self.path.clone(),
            rgb: scale_rgb(&self.rgb, s),
            camera: self.camera.scaled(s, image.width, image.height),
            gt_depth: self.gt_depth.as_ref().map(|d| d.scaled(s)),
            depth_range: self.depth_range,
            image,
        }
    }
}

#[cfg(test)]
impl View {
    /// A black w×h view with an identity camera at the origin and no GT: for unit tests of
    /// costs that only read the reference's size.
    pub(crate) fn blank(w: usize, h: usize) -> Self {
        View {
            name: "r".into(),
            path: "r".into(),
            image: GrayImage::new(w, h),
            rgb: image::RgbImage::new(w as u32, h as u32),
            camera: Camera::new(
                nalgebra::Matrix3::identity(),
                nalgebra::Matrix3::identity(),
                nalgebra::Vector3::zeros(),
                w,
                h,
            ),
            gt_depth: None,
            depth_range: None,
        }
    }
}

/// Inclusive depth interval (camera z) that the sweep explores.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthRange {
    pub min: f64,
    pub max: f64,
}

impl DepthRange {
    pub fn new(min: f64, max: f64) -> Result<Self, String> {
        if !(min.is_finite() && max.is_finite() && min > 0.0 && max > min) {
            return Err(format!(
                "depth range must satisfy 0 < min < max, got {} .. {}",
                crate::limits::format_number(min),
                crate::limits::format_number(max)
            ));
        }
        Ok(DepthRange { min, max })
    }
}

/// Files of a point-cloud ground truth (DTU layout), loaded only by the stages that need them.
#[derive(Clone, Debug, Default)]
pub struct GroundTruthFiles {
    /// Reference point cloud (DTU `Points/stl/stlNNN_total.ply`).
    pub cloud: Option<PathBuf>,
    /// DTU observability mask (`ObsMask/ObsMaskNNN_10.mat`).
    pub obs_mask: Option<PathBuf>,
    /// DTU ground plane (`ObsMask/PlaneNNN.mat`).
    pub plane: Option<PathBuf>,
}

#[derive(Clone, Debug)]
pub struct Scene {
    pub name: String,
    /// The folder it was read from.
    pub root: PathBuf,
    /// The reader that produced it (`middlebury2005`, `dtu`, ...).
    pub format: String,
    /// Unit of depth and camera translation ("mm", "m", or "arbitrary" when only known up to scale).
    pub unit: String,
    pub views: Vec<View>,
    /// The range the data defines (e.g. Middlebury's disparity 0–255); `--depth-range` overrides.
    pub depth_range: Option<DepthRange>,
    pub gt_files: GroundTruthFiles,
    /// Per-view ordered source candidates when the format ships them (MVSNet `pair.txt`);
    /// empty otherwise. View selection prefers them over camera-centre distance.
    pub pairs: Vec<Vec<usize>>,
}

impl Scene {
    /// Bytes the loaded views hold (grey image, colour image, GT depth): what stays resident
    /// while a reconstruction sweeps one view after another.
    pub fn resident_bytes(&self) -> f64 {
        self.views
            .iter()
            .map(|v| {
                (v.image.data.len() * 4 + v.rgb.as_raw().len() + v.gt_depth.as_ref().map_or(0, |d| d.data.len() * 4))
                    as f64
            })
            .sum()
    }

    /// Index of the view whose name is `name`.
    pub fn view_index(&self, name: &str) -> Option<usize> {
        self.views.iter().position(|v| v.name == name)
    }

    /// Human-readable list of view names, for "no view named X; views are ..." errors.
    pub fn view_names(&self) -> String {
        let names: Vec<&str> = self.views.iter().map(|v| v.name.as_str()).collect();
        if names.len() > 12 {
            format!(
                "{} … {} ({} views)",
                names[..6].join(", "),
                names[names.len() - 3..].join(", "),
                names.len()
            )
        } else {
            names.join(", ")
        }
    }

    /// Names of the views that carry GT depth ("none" if none), for "views with GT: ..." errors.
    pub fn views_with_gt(&self) -> String {
        let names: Vec<&str> = self
            .views
            .iter()
            .filter(|v| v.gt_depth.is_some())
            .map(|v| v.name.as_str())
            .collect();
        if names.is_empty() {
            "none".into()
        } else {
            names.join(", ")
        }
    }

    /// The scene resampled by `s` (images, cameras and GT depth together).
    pub fn scaled(&self, s: f64) -> Scene {
        if (s - 1.0).abs() < 1e-12 {
            return self.clone();
        }
        let views = self.views.iter().map(|v| v.scaled(s)).collect();
        Scene { views, ..self.clone() }
    }

    /// [`Scene::scaled`] of an owned scene: at `s` = 1 the scene itself, without a copy.
    pub fn into_scaled(self, s: f64) -> Scene {
        if (s - 1.0).abs() < 1e-12 { self } else { self.scaled(s) }
    }
}
