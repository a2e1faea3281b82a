//! Middlebury 2003 9-view sets (Cones, Teddy): rectified views `im0..im8.ppm`, equally spaced
//! along x, ground truth `disp2.pgm` / `disp6.pgm` (value v = 4 × the view2↔view6 disparity,
//! 0 = unknown).
//!
//! Geometry (shared/data README, verified by warping): view 2's pixel lands at
//! x_k = x − (v/4)·(k−2)/4 in view k; from view 6, x_k = x + (v/4)·(6−k)/4. The dataset gives no
//! focal length or baseline, so depth is known only up to scale and the unit is "arbitrary". We
//! fix a nominal focal length [`FOCAL_PX`] = 450 px (the image width of the quarter-size
//! release, a ~53° field of view) and a per-step baseline [`STEP_BASELINE`] = 0.25, so that
//! the view2↔view6 baseline is 1 and Z = f·4b/(v/4) = 450/(v/4). View k is modelled as R = I,
//! centre (b·(k−2), 0, 0), one shared principal point at the image centre.
//!
//! View names are "0".."8" (k of imK.ppm); views 2 and 6 carry ground truth when the disparity
//! files are present. The depth range is that of view2↔view6 disparities 1..64 px
//! ([`MIN_DISPARITY`], [`MAX_DISPARITY`]: the quarter-size sets' stored values v reach
//! 4·64 = 255), i.e. Z from 450/64 ≈ 7.0 to 450.

use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::readers::{check_image_size, folder_name, load_images};
use crate::scene::{DepthRange, GroundTruthFiles, Scene, View};
use nalgebra::{Matrix3, Vector3};
use std::path::Path;

/// Nominal focal length in pixels (the data set gives none).
pub const FOCAL_PX: f64 = 450.0;
/// Nominal distance between neighbouring views (scene unit "arbitrary").
pub const STEP_BASELINE: f64 = 0.25;
/// Number of steps between view 2 and view 6, the pair the stored disparities refer to.
pub const GT_STEPS: f64 = 4.0;
/// Stored value = this × disparity.
pub const DISPARITY_SCALE: f64 = 4.0;
pub const MIN_DISPARITY: f64 = 1.0;
pub const MAX_DISPARITY: f64 = 64.0;
/// Number of views of a complete set.
pub const VIEW_COUNT: usize = 9;

/// Depth of a view2↔view6 disparity (in pixels).
pub fn depth_from_disparity(d: f64) -> f64 {
    FOCAL_PX * GT_STEPS * STEP_BASELINE / d
}

pub fn load(dir: &Path) -> Result<Scene> {
    let paths: Vec<_> = (0..VIEW_COUNT).map(|k| dir.join(format!("im{k}.ppm"))).collect();
    // Every view must be there: the view index is the position on the baseline.
    if let Some(missing) = paths.iter().find(|p| !p.is_file()) {
        return Err(Error::invalid(
            missing,
            "missing view image (Middlebury 2003 has im0..im8.ppm)",
        ));
    }
    let images = load_images(&paths)?;
    let (w, h) = (images[2].0.width, images[2].0.height);
    let mut views = Vec::with_capacity(VIEW_COUNT);
    for (k, ((image, rgb), path)) in images.into_iter().zip(paths).enumerate() {
        check_image_size(&path, &image, w, h, "im2.ppm")?;
        let cx = (w as f64 - 1.0) / 2.0;
        let cy = (h as f64 - 1.0) / 2.0;
        let kmat = Matrix3::new(FOCAL_PX, 0.0, cx, 0.0, FOCAL_PX, cy, 0.0, 0.0, 1.0);
        let t = Vector3::new(-STEP_BASELINE * (k as f64 - 2.0), 0.0, 0.0);
        let camera = Camera::new(kmat, Matrix3::identity(), t, w, h);
        let gt_depth = match k {
            2 | 6 => {
                let disp = dir.join(format!("disp{k}.pgm"));
                disp.is_file()
                    .then(|| load_disparity_as_depth(&disp, w, h))
                    .transpose()?
            }
            _ => None,
        };
        views.push(View {
            name: k.to_string(),
            path,
            image,
            rgb,
            camera,
            gt_depth,
            depth_range: None,
        });
    }
    let depth_range = DepthRange::new(depth_from_disparity(MAX_DISPARITY), depth_from_disparity(MIN_DISPARITY))
        .map_err(|m| Error::invalid(dir, m))?;
    Ok(Scene {
        name: folder_name(dir),
        root: dir.to_path_buf(),
        format: "middlebury2003".into(),
        unit: "arbitrary".into(),
        views,
        depth_range: Some(depth_range),
        gt_files: GroundTruthFiles::default(),
        pairs: Vec::new(),
    })
}

/// Reads a `dispK.pgm` (8-bit, value = 4 × disparity, 0 = unknown) as depth.
fn load_disparity_as_depth(path: &Path, w: usize, h: usize) -> Result<DepthMap> {
    let img = crate::gray_image::open_image(path)?;
    if img.color().channel_count() != 1 {
        return Err(Error::invalid(
            path,
            "disparity map must be a single-channel (grey) image",
        ));
    }
    let img = img.to_luma8();
    if (img.width() as usize, img.height() as usize) != (w, h) {
        return Err(Error::invalid(
            path,
            format!("disparity map is {}×{}, views are {w}×{h}", img.width(), img.height()),
        ));
    }
    let data = img
        .pixels()
        .map(|p| match p[0] {
            0 => 0.0,
            v => depth_from_disparity(v as f64 / DISPARITY_SCALE) as f32,
        })
        .collect();
    Ok(DepthMap::from_vec(w, h, data))
}
