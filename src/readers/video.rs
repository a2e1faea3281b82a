//! Posed video (DeepVideoMVS / ScanNet-style export, e.g. the HoloLens sample):
//! `images/*.png|jpg`, `K.txt` (3×3 intrinsics shared by all frames), `poses.txt` (one
//! row-major 4×4 camera→world matrix per line, in sorted image-file-name order) and optional
//! `depth/<same name>.png` (uint16 millimetres, 0 = invalid).
//!
//! Poses are inverted to world→camera. The unit is metres: the poses are metric, and the GT
//! depth is converted from millimetres (the GT warp test confirms the two agree). View names are
//! the image file stems ("00003"). The depth range is the robust range
//! ([`crate::readers::depth_stats`]: 1st–99th percentile, widened 10 %) of the GT depth over
//! all frames (every [`DEPTH_RANGE_STRIDE`]-th pixel); `None` without GT depth.

use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::readers::depth_stats::gt_depth_range;
use crate::readers::{
    check_camera, check_image_size, folder_name, list_files, load_images, parse_numbers, read_number_rows, read_text,
    stem,
};
use crate::scene::{GroundTruthFiles, Scene, View};
use nalgebra::{Matrix3, Matrix4, Vector3};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Depth PNGs store millimetres; the scene unit is metres.
pub const DEPTH_PNG_SCALE: f64 = 0.001;
/// Pixel stride of the depth samples the scene range is computed from (speed only).
pub const DEPTH_RANGE_STRIDE: usize = 5;

pub fn load(dir: &Path) -> Result<Scene> {
    let image_dir = dir.join("images");
    let paths = list_files(&image_dir, &["png", "jpg", "jpeg"])?;
    if paths.is_empty() {
        return Err(Error::invalid(&image_dir, "no .png or .jpg frames"));
    }
    let k = read_intrinsics(&dir.join("K.txt"))?;
    let poses_path = dir.join("poses.txt");
    let poses = read_poses(&poses_path)?;
    if poses.len() != paths.len() {
        return Err(Error::invalid(
            &poses_path,
            format!(
                "{} poses for {} frames in {} (one pose per frame, in sorted file-name order)",
                poses.len(),
                paths.len(),
                image_dir.display()
            ),
        ));
    }
    let images = load_images(&paths)?;
    let depth_dir = dir.join("depth");
    let depths: Vec<Option<DepthMap>> = paths
        .par_iter()
        .zip(&images)
        .map(|(p, (img, _))| {
            let name = p.with_extension("png");
            let d = depth_dir.join(name.file_name().unwrap_or_default());
            d.is_file()
                .then(|| read_depth_png(&d, img.width, img.height))
                .transpose()
        })
        .collect::<Result<_>>()?;
    let mut views = Vec::with_capacity(paths.len());
    for (((path, (image, rgb)), (line, c2w)), gt_depth) in paths.into_iter().zip(images).zip(poses).zip(depths) {
        let (w, h) = (image.width, image.height);
        if let Some(first) = views.first().map(|v: &View| (&v.path, v.image.width, v.image.height)) {
            check_image_size(&path, &image, first.1, first.2, &format!("frame {}", first.0.display()))?;
        }
        let r_c2w: Matrix3<f64> = c2w.fixed_view::<3, 3>(0, 0).into_owned();
        let t_c2w: Vector3<f64> = c2w.fixed_view::<3, 1>(0, 3).into_owned();
        let r = r_c2w.transpose();
        let camera = Camera::new(k, r, -(r * t_c2w), w, h);
        camera
            .validate()
            .map_err(|m| Error::parse(&poses_path, line, format!("pose of {}: {m}", path.display())))?;
        views.push(View {
            name: stem(&path),
            path,
            image,
            rgb,
            camera,
            gt_depth,
            depth_range: None,
        });
    }
    let depth_range = gt_depth_range(&views, DEPTH_RANGE_STRIDE);
    Ok(Scene {
        name: folder_name(dir),
        root: dir.to_path_buf(),
        format: "video".into(),
        unit: "m".into(),
        views,
        depth_range,
        gt_files: GroundTruthFiles::default(),
        pairs: Vec::new(),
    })
}

/// `K.txt`: nine numbers, the row-major 3×3 intrinsic matrix.
pub fn read_intrinsics(path: &Path) -> Result<Matrix3<f64>> {
    let v = parse_numbers(path, &read_text(path)?)?;
    if v.len() != 9 {
        return Err(Error::invalid(
            path,
            format!("expected 9 numbers (3×3 intrinsic matrix), found {}", v.len()),
        ));
    }
    let k = Matrix3::from_row_slice(&v);
    let probe = Camera::new(k, Matrix3::identity(), Vector3::zeros(), 1, 1);
    check_camera(path, &probe)?;
    Ok(k)
}

/// `poses.txt`: one row-major 4×4 camera→world matrix per non-empty line, with its line number.
pub fn read_poses(path: &Path) -> Result<Vec<(usize, Matrix4<f64>)>> {
    let mut out = Vec::new();
    for (line, v) in read_number_rows(path, 16, "row-major 4×4 pose")? {
        let m = Matrix4::from_row_slice(&v);
        let bottom = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        if bottom != [0.0, 0.0, 0.0, 1.0] {
            return Err(Error::parse(
                path,
                line,
                format!("pose bottom row must be 0 0 0 1, found {bottom:?}"),
            ));
        }
        out.push((line, m));
    }
    Ok(out)
}

/// A uint16 depth PNG in millimetres (0 = invalid) as depth in metres; must be `w`×`h`.
pub fn read_depth_png(path: &PathBuf, w: usize, h: usize) -> Result<DepthMap> {
    let img = crate::gray_image::open_image(path)?;
    let Some(img) = img.as_luma16() else {
        return Err(Error::invalid(
            path,
            format!("depth PNG must be 16-bit grey (millimetres), found {:?}", img.color()),
        ));
    };
    if (img.width() as usize, img.height() as usize) != (w, h) {
        return Err(Error::invalid(
            path,
            format!("depth map is {}×{}, its frame is {w}×{h}", img.width(), img.height()),
        ));
    }
    let data = img.pixels().map(|p| (p[0] as f64 * DEPTH_PNG_SCALE) as f32).collect();
    Ok(DepthMap::from_vec(w, h, data))
}
