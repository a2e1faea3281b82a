//! Middlebury 2005 7-view sets (Art, Dolls, ...): rectified views `view0..view6.png`, equally
//! spaced along x, disparities `disp1.png` / `disp5.png` (uint8, view1↔view5, 0 = unknown) and
//! `dmin.txt`.
//!
//! Geometry (shared/data README, verified by warping): view k's pixel is x_k = x₁ − d·(k−1)/4,
//! and Z[mm] = f·B/(d + dmin) with f = 3740 px, B = 160 mm (view 1 → view 5). We model view k as
//! R = I, centre (40·(k−1), 0, 0) mm, principal point cx₁ + dmin·(k−1)/4 (the crop shift).
//! View names are "0".."6" (K of viewK.png); views 1 and 5 carry ground truth.
//! The depth range is the full-resolution disparity range 0–255.
//!
//! Middlebury also ships HalfSize and ThirdSize versions whose disparities and `dmin` are in
//! that resolution; the size class is recognised from the image width (> 1100 px full, > 600 px
//! half, else third) and the focal length scaled with it, so Z = f·B/(d + dmin) holds for all.

use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::gray_image::GrayImage;
use crate::readers::{parse_numbers, read_text};
use crate::scene::{DepthRange, GroundTruthFiles, Scene, View};
use nalgebra::{Matrix3, Vector3};
use std::path::Path;

pub const FOCAL_PX: f64 = 3740.0;
pub const VIEW_SPACING_MM: f64 = 40.0;
/// View 1 ↔ view 5 baseline, the pair the stored disparities refer to.
pub const GT_BASELINE_MM: f64 = 160.0;

pub fn load(dir: &Path) -> Result<Scene> {
    let dmin_path = dir.join("dmin.txt");
    let dmin = match parse_numbers(&dmin_path, &read_text(&dmin_path)?)?.as_slice() {
        [d] if *d >= 0.0 => *d,
        other => {
            return Err(Error::parse(
                &dmin_path,
                1,
                format!("expected one non-negative number, found {other:?}"),
            ));
        }
    };
    let mut views = Vec::new();
    for k in 0..7 {
        let path = dir.join(format!("view{k}.png"));
        if !path.is_file() {
            if k == 0 || k == 6 {
                continue; // some releases ship 5 views
            }
            return Err(Error::invalid(&path, "missing view image"));
        }
        let (image, rgb) = GrayImage::load(&path)?;
        let (w, h) = (image.width, image.height);
        if let Some(first) = views.first().map(|v: &View| (v.image.width, v.image.height))
            && first != (w, h)
        {
            return Err(Error::invalid(
                &path,
                format!("image is {w}×{h}, other views are {}×{}", first.0, first.1),
            ));
        }
        let size_class = size_class(w);
        let focal = FOCAL_PX * size_class;
        let shift = dmin * (k as f64 - 1.0) / 4.0;
        let cx = (w as f64 - 1.0) / 2.0 + shift;
        let cy = (h as f64 - 1.0) / 2.0;
        let kmat = Matrix3::new(focal, 0.0, cx, 0.0, focal, cy, 0.0, 0.0, 1.0);
        let t = Vector3::new(-VIEW_SPACING_MM * (k as f64 - 1.0), 0.0, 0.0);
        let camera = Camera::new(kmat, Matrix3::identity(), t, w, h);
        let gt_depth = match k {
            1 | 5 => {
                let disp_path = dir.join(format!("disp{k}.png"));
                if disp_path.is_file() {
                    Some(load_disparity_as_depth(&disp_path, dmin, size_class, w, h)?)
                } else {
                    None
                }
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
    let s = views.first().map(|v| size_class(v.image.width)).unwrap_or(1.0);
    let depth_range = DepthRange::new(
        depth_from_disparity(255.0 * s, dmin, s),
        depth_from_disparity(0.0, dmin, s),
    )
    .map_err(|m| Error::invalid(&dmin_path, m))?;
    Ok(Scene {
        name: dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        root: dir.to_path_buf(),
        format: "middlebury2005".into(),
        unit: "mm".into(),
        views,
        depth_range: Some(depth_range),
        gt_files: GroundTruthFiles::default(),
        pairs: Vec::new(),
    })
}

/// Metric depth of a stored view1↔view5 disparity `d` (with `dmin`, both in the resolution of
/// size class `s`: 1, 1/2 or 1/3).
pub fn depth_from_disparity(d: f64, dmin: f64, s: f64) -> f64 {
    FOCAL_PX * s * GT_BASELINE_MM / (d + dmin)
}

/// Resolution factor of a Middlebury 2005 release relative to full size, from the image width.
pub fn size_class(width: usize) -> f64 {
    if width > 1100 {
        1.0
    } else if width > 600 {
        0.5
    } else {
        1.0 / 3.0
    }
}

fn load_disparity_as_depth(path: &Path, dmin: f64, s: f64, w: usize, h: usize) -> Result<DepthMap> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::image(path, e))?
        .to_luma8();
    if (img.width() as usize, img.height() as usize) != (w, h) {
        return Err(Error::invalid(
            path,
            format!("disparity map is {}×{}, views are {w}×{h}", img.width(), img.height()),
        ));
    }
    let data = img
        .pixels()
        .map(|p| {
            if p[0] == 0 {
                0.0
            } else {
                depth_from_disparity(p[0] as f64, dmin, s) as f32
            }
        })
        .collect();
    Ok(DepthMap::from_vec(w, h, data))
}
