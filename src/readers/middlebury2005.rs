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
//! Middlebury also ships HalfSize and ThirdSize versions. The size class is recognised from the
//! image width (> 1100 px full, > 600 px half, else third) and the focal length scaled with it.
//! Releases differ in the unit of the stored disparities and `dmin` ([`DisparityUnits`]): the
//! official 2005 reduced-size releases store them in the images' pixels, the 2006 ThirdSize
//! copies ([`super::middlebury2006`]) in full-size pixels. Either way every quantity is converted
//! to the images' pixels first, so Z = f·B/(d + dmin) holds with f, d and dmin all at image size.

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
/// Largest storable (uint8) disparity, in full-size pixels: the depth range's near end.
pub const MAX_FULL_SIZE_DISPARITY: f64 = 255.0;

/// The pixel unit of a release's `disp*.png` and `dmin.txt`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DisparityUnits {
    /// Pixels of the images as shipped (official 2005 releases at every size, e.g. the bundled
    /// `data/sample/Art-third` with dmin 67; any full-size set).
    ImagePixels,
    /// Full-size pixels whatever the image size (the shared Middlebury 2006 ThirdSize copies:
    /// image disparity = stored / 3, dmin likewise).
    FullSizePixels,
}

impl DisparityUnits {
    /// Factor from a stored value to pixels of images of size class `s` (1, 1/2, 1/3).
    pub fn to_image_pixels(self, s: f64) -> f64 {
        match self {
            DisparityUnits::ImagePixels => 1.0,
            DisparityUnits::FullSizePixels => s,
        }
    }
}

/// Loads a 2005-style set whose disparities are in the images' pixels (`--format middlebury2005`).
pub fn load(dir: &Path) -> Result<Scene> {
    load_with(dir, DisparityUnits::ImagePixels, "middlebury2005")
}

/// Largest `dmin` accepted: a disparity offset beyond the widest Middlebury image (and more) is
/// a typo; taken as is it squeezes the depth range to nothing.
pub const MAX_DMIN: f64 = 100_000.0;

/// `dmin.txt`: one non-negative number, in the release's [`DisparityUnits`].
pub fn read_dmin(dir: &Path) -> Result<f64> {
    let dmin_path = dir.join("dmin.txt");
    match parse_numbers(&dmin_path, &read_text(&dmin_path)?)?.as_slice() {
        [d] if (0.0..=MAX_DMIN).contains(d) => Ok(*d),
        [d] => Err(Error::parse(
            &dmin_path,
            1,
            format!(
                "dmin = {} must be in [0, {MAX_DMIN}] pixels (the disparity offset of the set)",
                crate::limits::format_number(*d)
            ),
        )),
        other => Err(Error::parse(
            &dmin_path,
            1,
            format!("expected one non-negative number, found {} numbers", other.len()),
        )),
    }
}

/// Loads a 7-view set whose stored disparities and `dmin` are in `units`; `format` is recorded
/// as the scene's format (the name that reloads it).
pub fn load_with(dir: &Path, units: DisparityUnits, format: &str) -> Result<Scene> {
    let dmin_path = dir.join("dmin.txt");
    let dmin_stored = read_dmin(dir)?;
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
        let s = size_class(w);
        let c = units.to_image_pixels(s);
        let dmin = dmin_stored * c;
        let focal = FOCAL_PX * s;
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
                    let stored = read_disparity(&disp_path, w, h)?;
                    Some(disparity_to_depth(&stored, w, h, c, dmin, s))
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
    let dmin = dmin_stored * units.to_image_pixels(s);
    let depth_range = DepthRange::new(
        depth_from_disparity(MAX_FULL_SIZE_DISPARITY * s, dmin, s),
        depth_from_disparity(0.0, dmin, s),
    )
    .map_err(|m| Error::invalid(&dmin_path, m))?;
    Ok(Scene {
        name: dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        root: dir.to_path_buf(),
        format: format.into(),
        unit: "mm".into(),
        views,
        depth_range: Some(depth_range),
        gt_files: GroundTruthFiles::default(),
        pairs: Vec::new(),
    })
}

/// Metric depth of a view1↔view5 disparity `d` (with `dmin`, both in the pixels of images of
/// size class `s`: 1, 1/2 or 1/3).
pub fn depth_from_disparity(d: f64, dmin: f64, s: f64) -> f64 {
    FOCAL_PX * s * GT_BASELINE_MM / (d + dmin)
}

/// Resolution factor of a Middlebury release relative to full size, from the image width.
pub fn size_class(width: usize) -> f64 {
    if width > 1100 {
        1.0
    } else if width > 600 {
        0.5
    } else {
        1.0 / 3.0
    }
}

/// The stored uint8 values of a `disp*.png` (0 = unknown), checked to be `w`×`h`.
pub fn read_disparity(path: &Path, w: usize, h: usize) -> Result<Vec<u8>> {
    let img = crate::gray_image::open_image(path)?.to_luma8();
    if (img.width() as usize, img.height() as usize) != (w, h) {
        return Err(Error::invalid(
            path,
            format!("disparity map is {}×{}, views are {w}×{h}", img.width(), img.height()),
        ));
    }
    Ok(img.into_raw())
}

/// Depth map of stored disparities: image disparity = stored · `c`, `dmin` in image pixels.
fn disparity_to_depth(stored: &[u8], w: usize, h: usize, c: f64, dmin: f64, s: f64) -> DepthMap {
    let data = stored
        .iter()
        .map(|&v| {
            if v == 0 {
                0.0
            } else {
                depth_from_disparity(v as f64 * c, dmin, s) as f32
            }
        })
        .collect();
    DepthMap::from_vec(w, h, data)
}
