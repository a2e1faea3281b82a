//! Strecha et al. (CVPR 2008) dense MVS sets (fountain-P11, Herz-Jesu-P8, ...):
//! `images/NNNN.jpg|png` and `gt_dense_cameras/NNNN.jpg.camera` (the image's file name +
//! `.camera`) with, one group per line: K (3 lines), 3 radial distortion terms (must be 0: the
//! images are undistorted), R (3 lines), camera centre C, then `width height`. The projection is
//! P = K [Rᵀ | −RᵀC], i.e. the file's R is camera→world.
//!
//! View names are the image stems ("0000"). Unit: metres. The data set ships no depth range, so
//! `depth_range` is `None` and the sweep needs `--depth-range`.

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::readers::{
    check_camera, check_image_size, folder_name, list_files, load_images, parse_line, read_text, stem,
};
use crate::scene::{GroundTruthFiles, Scene, View};
use nalgebra::{Matrix3, Vector3};
use std::path::Path;

pub fn load(dir: &Path) -> Result<Scene> {
    let image_dir = dir.join("images");
    let paths = list_files(&image_dir, &["jpg", "jpeg", "png"])?;
    if paths.is_empty() {
        return Err(Error::invalid(&image_dir, "no .jpg or .png images"));
    }
    let cam_dir = dir.join("gt_dense_cameras");
    // Parse every camera before decoding any (large) image, so calibration errors come fast.
    let cameras: Vec<(std::path::PathBuf, Camera)> = paths
        .iter()
        .map(|p| {
            let name = p.file_name().unwrap_or_default().to_string_lossy();
            let cam_path = cam_dir.join(format!("{name}.camera"));
            read_camera(&cam_path).map(|c| (cam_path, c))
        })
        .collect::<Result<_>>()?;
    let images = load_images(&paths)?;
    let mut views = Vec::with_capacity(paths.len());
    for ((path, (image, rgb)), (cam_path, camera)) in paths.into_iter().zip(images).zip(cameras) {
        check_image_size(
            &path,
            &image,
            camera.width,
            camera.height,
            &cam_path.display().to_string(),
        )?;
        views.push(View {
            name: stem(&path),
            path,
            image,
            rgb,
            camera,
            gt_depth: None,
            depth_range: None,
        });
    }
    Ok(Scene {
        name: folder_name(dir),
        root: dir.to_path_buf(),
        format: "strecha".into(),
        unit: "m".into(),
        views,
        depth_range: None,
        gt_files: GroundTruthFiles::default(),
        pairs: Vec::new(),
    })
}

/// Reads one `.camera` file (see the module doc for the layout).
pub fn read_camera(path: &Path) -> Result<Camera> {
    const GROUPS: [(&str, usize); 9] = [
        ("K row 1", 3),
        ("K row 2", 3),
        ("K row 3", 3),
        ("distortion", 3),
        ("R row 1", 3),
        ("R row 2", 3),
        ("R row 3", 3),
        ("camera centre", 3),
        ("width height", 2),
    ];
    let text = read_text(path)?;
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| (i + 1, l))
        .collect();
    if lines.len() != GROUPS.len() {
        return Err(Error::invalid(
            path,
            format!(
                "expected {} non-empty lines (K, distortion, R, centre, size), found {}",
                GROUPS.len(),
                lines.len()
            ),
        ));
    }
    let mut v: Vec<Vec<f64>> = Vec::with_capacity(9);
    for (&(line, text), (what, count)) in lines.iter().zip(GROUPS) {
        let nums = parse_line(path, line, text)?;
        if nums.len() != count {
            return Err(Error::parse(
                path,
                line,
                format!("{what}: expected {count} numbers, found {}", nums.len()),
            ));
        }
        v.push(nums);
    }
    if v[3].iter().any(|d| *d != 0.0) {
        return Err(Error::parse(
            path,
            lines[3].0,
            format!("non-zero radial distortion {:?}: mpsim needs undistorted images", v[3]),
        ));
    }
    let k = Matrix3::from_row_slice(&v[0..3].concat());
    let r_c2w = Matrix3::from_row_slice(&v[4..7].concat());
    let c = Vector3::new(v[7][0], v[7][1], v[7][2]);
    let (w, h) = (v[8][0], v[8][1]);
    if !(w >= 1.0 && h >= 1.0 && w.fract() == 0.0 && h.fract() == 0.0) {
        return Err(Error::parse(
            path,
            lines[8].0,
            format!("image size must be two positive integers, found {w} {h}"),
        ));
    }
    let r = r_c2w.transpose();
    let camera = Camera::new(k, r, -(r * c), w as usize, h as usize);
    check_camera(path, &camera)?;
    Ok(camera)
}
