//! A COLMAP dense workspace: the folder COLMAP's stereo fusion reads (`colmap stereo_fusion
//! --workspace_path DIR --workspace_format COLMAP --input_type photometric`, or
//! `pycolmap.stereo_fusion(output, DIR, input_type="photometric", output_type="PLY")`), made from
//! mpsim's depth maps so COLMAP fuses them directly (`mpsim reconstruct` writes one as
//! `OUT/colmap/`):
//!
//! - `images/NAME`: each view's colour image at its depth map's size (PNG, or JPEG when NAME
//!   ends in `.jpg`/`.jpeg`; [`workspace_image_name`] appends `.png` to other names);
//! - `sparse/{cameras,images,points3D}.txt`: one PINHOLE camera per view (the depth map's size;
//!   COLMAP's pixel convention, principal point + 0.5, as [`crate::readers::colmap`] undoes) and
//!   its world→camera pose, plus sparse 3D points sampled from the depth maps. COLMAP's fusion
//!   only visits, from a pixel, the images that share 3D points with its image
//!   (`Model::GetMaxOverlappingImages`), so the points matter: every `step`-th pixel's point in
//!   each view (at most [`POINTS_PER_SIDE`]² per view) gets a track of the views whose depth
//!   map agrees with it (relative depth difference ≤ `max_depth_diff`); points seen by one view
//!   only are dropped. No `rigs.txt`/`frames.txt`: COLMAP makes trivial ones.
//! - `stereo/depth_maps/NAME.photometric.bin`: the depth ([`super::colmap_array`], 0 = none);
//! - `stereo/normal_maps/NAME.photometric.bin`: the normals ([`normal_map`]), 3 channels;
//! - `stereo/fusion.cfg`: the image names, one a line, written last (COLMAP fuses the images it
//!   lists).
//!
//! COLMAP's dense code back-projects pixel (col, row) with the model's K as is, i.e. with the
//! centre of the top-left pixel at (0, 0) *and* the SfM model's principal point, which puts it at
//! (0.5, 0.5): its fused points sit half a pixel's ray off mpsim's (0.5·depth/f laterally, the same
//! for COLMAP's own depth maps). The model written here keeps COLMAP's SfM convention, so it reads
//! back to the same cameras in mpsim and in COLMAP.
//!
//! Every file is written to a temporary file and renamed ([`super::atomic`]).

use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;
use crate::io::colmap_array::{ColmapArray, write_colmap_array, write_colmap_depth};
use nalgebra::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use std::fmt::Write as _;
use std::path::Path;

/// Sparse points per view: at most this many grid columns and rows.
pub const POINTS_PER_SIDE: usize = 40;

/// One view of the workspace: its COLMAP image name, camera, depth map and colours, all at the
/// depth map's size.
pub struct WorkspaceView<'a> {
    pub image_name: String,
    pub camera: &'a Camera,
    pub depth: &'a DepthMap,
    pub rgb: &'a image::RgbImage,
}

/// What [`write_workspace`] wrote.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct WorkspaceSummary {
    pub images: usize,
    pub points3d: usize,
    pub observations: usize,
}

/// The workspace name of an image: `name` when it ends in `.png`, `.jpg` or `.jpeg` (any case),
/// else `name.png` (the image is written as PNG).
pub fn workspace_image_name(name: &str) -> String {
    let lower = name.to_ascii_lowercase();
    if [".png", ".jpg", ".jpeg"].iter().any(|e| lower.ends_with(e)) {
        name.to_string()
    } else {
        format!("{name}.png")
    }
}

/// The depth map's normals in the camera frame, as COLMAP's normal maps hold them: 3 channels
/// (x, y, z), unit length, facing the camera (n · X_cam < 0). The normal of pixel (x, y) is the
/// cross product of the central differences of its unprojected neighbours (the rule of
/// [`crate::fusion`]'s PLY normals); where a neighbour has no depth, or at the border, it is the
/// direction back along the pixel's ray; 0 where the pixel has no depth.
pub fn normal_map(depth: &DepthMap, camera: &Camera) -> ColmapArray {
    let (w, h) = (depth.width, depth.height);
    let k_inv = camera.k.try_inverse().unwrap_or_else(Matrix3::identity);
    let point = |x: usize, y: usize| -> Option<Vector3<f64>> {
        let d = depth.get(x, y);
        DepthMap::is_valid(d).then(|| {
            let ray = k_inv * Vector3::new(x as f64, y as f64, 1.0);
            ray * (d as f64 / ray.z)
        })
    };
    let mut data = vec![0.0f32; 3 * w * h];
    for y in 0..h {
        for x in 0..w {
            let Some(p) = point(x, y) else { continue };
            let inner = x > 0 && y > 0 && x + 1 < w && y + 1 < h;
            let cross = inner
                .then(|| {
                    let (l, r) = (point(x - 1, y)?, point(x + 1, y)?);
                    let (u, b) = (point(x, y - 1)?, point(x, y + 1)?);
                    let n = (r - l).cross(&(b - u));
                    let len = n.norm();
                    (len > 0.0 && len.is_finite()).then(|| n / len)
                })
                .flatten();
            let mut n = cross.unwrap_or_else(|| -p.normalize());
            if n.dot(&p) > 0.0 {
                n = -n;
            }
            for c in 0..3 {
                data[c * w * h + y * w + x] = n[c] as f32;
            }
        }
    }
    ColmapArray {
        width: w,
        height: h,
        channels: 3,
        data,
    }
}

/// PINHOLE parameters fx fy cx cy in COLMAP's pixel convention; refuses a skew that moves a
/// pixel by more than 0.01 px (PINHOLE has none).
fn pinhole(camera: &Camera, image: &str) -> Result<[f64; 4]> {
    let k = &camera.k;
    let shift = k[(0, 1)].abs() * camera.height as f64 / k[(1, 1)];
    if shift > 0.01 {
        return Err(Error::config(format!(
            "image {image}: COLMAP's PINHOLE camera has no skew, and this camera's K[0][1] = {} moves pixels by up to {shift:.3} px",
            k[(0, 1)]
        )));
    }
    Ok([k[(0, 0)], k[(1, 1)], k[(0, 2)] + 0.5, k[(1, 2)] + 0.5])
}

/// Sparse points: per view, the observations (x, y, point id) in COLMAP's convention; and the
/// points (xyz, colour, track of (view, observation index)).
type Observations = Vec<Vec<(f64, f64, usize)>>;
type Points = Vec<(Point3<f64>, [u8; 3], Vec<(usize, usize)>)>;

fn sparse_points(views: &[WorkspaceView], max_depth_diff: f64) -> (Observations, Points) {
    let mut observations: Observations = vec![Vec::new(); views.len()];
    let mut points: Points = Vec::new();
    for (i, v) in views.iter().enumerate() {
        let (w, h) = (v.depth.width, v.depth.height);
        let step = w.max(h).div_ceil(POINTS_PER_SIDE).max(1);
        for y in (step / 2..h).step_by(step) {
            for x in (step / 2..w).step_by(step) {
                let d = v.depth.get(x, y);
                if !DepthMap::is_valid(d) {
                    continue;
                }
                let p = v.camera.unproject(x as f64, y as f64, d as f64);
                let mut seen = vec![(i, x as f64, y as f64)];
                for (j, o) in views.iter().enumerate() {
                    if j == i {
                        continue;
                    }
                    let (q, z) = o.camera.project(&p);
                    let (qx, qy) = (q.x.round(), q.y.round());
                    if !(z > 0.0 && qx >= 0.0 && qy >= 0.0) || qx >= o.depth.width as f64 || qy >= o.depth.height as f64
                    {
                        continue;
                    }
                    let dj = o.depth.get(qx as usize, qy as usize);
                    if DepthMap::is_valid(dj) && (z - dj as f64).abs() <= max_depth_diff * dj as f64 {
                        seen.push((j, q.x, q.y));
                    }
                }
                if seen.len() < 2 {
                    continue;
                }
                let id = points.len();
                let track = seen
                    .into_iter()
                    .map(|(j, px, py)| {
                        observations[j].push((px + 0.5, py + 0.5, id));
                        (j, observations[j].len() - 1)
                    })
                    .collect();
                let colour = if v.rgb.width() as usize == w && v.rgb.height() as usize == h {
                    v.rgb.get_pixel(x as u32, y as u32).0
                } else {
                    [128, 128, 128]
                };
                points.push((p, colour, track));
            }
        }
    }
    (observations, points)
}

/// Encodes a view's image for `images/NAME` (JPEG for `.jpg`/`.jpeg`, PNG otherwise).
fn encode_image(path: &Path, name: &str, rgb: &image::RgbImage) -> Result<Vec<u8>> {
    let lower = name.to_ascii_lowercase();
    let mut bytes = Vec::new();
    let result = if lower.ends_with(".jpg") || lower.ends_with(".jpeg") {
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 95).encode_image(rgb)
    } else {
        rgb.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
    };
    result.map_err(|e| Error::invalid(path, format!("cannot encode the image: {e}")))?;
    Ok(bytes)
}

/// Creates the folder that will hold `path`.
fn parent_dir(path: &Path) -> Result<()> {
    match path.parent() {
        Some(p) => std::fs::create_dir_all(p).map_err(|e| Error::io(p, e)),
        None => Ok(()),
    }
}

/// Writes the workspace (module docs) into `dir`. `max_depth_diff` is the relative depth
/// difference under which a view's depth map agrees with a sparse point.
pub fn write_workspace(dir: &Path, views: &[WorkspaceView], max_depth_diff: f64) -> Result<WorkspaceSummary> {
    let mut names = std::collections::HashSet::new();
    let mut cameras = String::from(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n",
    );
    let _ = writeln!(cameras, "# Number of cameras: {}", views.len());
    for (i, v) in views.iter().enumerate() {
        let n = &v.image_name;
        if n.is_empty() || n.chars().any(char::is_whitespace) || !names.insert(n.as_str()) {
            return Err(Error::config(format!(
                "COLMAP workspace {}: image name '{n}' is empty, holds whitespace or is repeated (COLMAP's text model splits names at spaces)",
                dir.display()
            )));
        }
        if (v.camera.width, v.camera.height) != (v.depth.width, v.depth.height) {
            return Err(Error::config(format!(
                "COLMAP workspace: image {n}: camera {}×{} but depth map {}×{}",
                v.camera.width, v.camera.height, v.depth.width, v.depth.height
            )));
        }
        let [fx, fy, cx, cy] = pinhole(v.camera, n)?;
        let _ = writeln!(
            cameras,
            "{} PINHOLE {} {} {fx} {fy} {cx} {cy}",
            i + 1,
            v.camera.width,
            v.camera.height
        );
    }
    let (observations, points) = sparse_points(views, max_depth_diff);
    let mut images = String::from(
        "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n",
    );
    let _ = writeln!(images, "# Number of images: {}", views.len());
    for (i, v) in views.iter().enumerate() {
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(v.camera.r));
        let q = if q.w < 0.0 { -q.into_inner() } else { q.into_inner() };
        let t = v.camera.t;
        let _ = writeln!(
            images,
            "{id} {} {} {} {} {} {} {} {id} {}",
            q.w,
            q.i,
            q.j,
            q.k,
            t.x,
            t.y,
            t.z,
            v.image_name,
            id = i + 1
        );
        let line: Vec<String> = observations[i]
            .iter()
            .map(|(x, y, p)| format!("{x} {y} {}", p + 1))
            .collect();
        let _ = writeln!(images, "{}", line.join(" "));
    }
    let mut points3d = String::from(
        "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
    );
    let _ = writeln!(points3d, "# Number of points: {}", points.len());
    for (id, (p, c, track)) in points.iter().enumerate() {
        let _ = write!(
            points3d,
            "{} {} {} {} {} {} {} 0",
            id + 1,
            p.x,
            p.y,
            p.z,
            c[0],
            c[1],
            c[2]
        );
        for (j, k) in track {
            let _ = write!(points3d, " {} {k}", j + 1);
        }
        points3d.push('\n');
    }
    let sparse = dir.join("sparse");
    std::fs::create_dir_all(&sparse).map_err(|e| Error::io(&sparse, e))?;
    write_bytes_atomic(&sparse.join("cameras.txt"), cameras.as_bytes())?;
    write_bytes_atomic(&sparse.join("images.txt"), images.as_bytes())?;
    write_bytes_atomic(&sparse.join("points3D.txt"), points3d.as_bytes())?;
    for v in views {
        let n = &v.image_name;
        let image = dir.join("images").join(n);
        parent_dir(&image)?;
        write_bytes_atomic(&image, &encode_image(&image, n, v.rgb)?)?;
        let depth = dir.join("stereo/depth_maps").join(format!("{n}.photometric.bin"));
        parent_dir(&depth)?;
        write_colmap_depth(&depth, v.depth)?;
        let normals = dir.join("stereo/normal_maps").join(format!("{n}.photometric.bin"));
        parent_dir(&normals)?;
        write_colmap_array(&normals, &normal_map(v.depth, v.camera))?;
    }
    let cfg: String = views.iter().map(|v| format!("{}\n", v.image_name)).collect();
    write_bytes_atomic(&dir.join("stereo/fusion.cfg"), cfg.as_bytes())?;
    Ok(WorkspaceSummary {
        images: views.len(),
        points3d: points.len(),
        observations: observations.iter().map(Vec::len).sum(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(w: usize, h: usize) -> Camera {
        Camera::new(
            Matrix3::new(100.0, 0.0, 31.5, 0.0, 110.0, 23.5, 0.0, 0.0, 1.0),
            Matrix3::identity(),
            Vector3::zeros(),
            w,
            h,
        )
    }

    #[test]
    fn normal_map_of_a_plane_is_its_normal_facing_the_camera() {
        let (w, h) = (64, 48);
        let cam = camera(w, h);
        // The plane n·X = c with n = (0.3, -0.2, -1)/|…|, c < 0 (in front of the camera).
        let n = Vector3::new(0.3, -0.2, -1.0).normalize();
        let c = -2.0;
        let k_inv = cam.k.try_inverse().unwrap();
        let mut depth = DepthMap::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let ray = k_inv * Vector3::new(x as f64, y as f64, 1.0);
                depth.data[y * w + x] = (c / n.dot(&ray)) as f32;
            }
        }
        depth.data[10 * w + 10] = 0.0;
        let a = normal_map(&depth, &cam);
        assert_eq!((a.width, a.height, a.channels), (w, h, 3));
        let at = |x: usize, y: usize| Vector3::from_fn(|c, _| a.data[c * w * h + y * w + x] as f64);
        for (x, y) in [(1, 1), (30, 20), (62, 46), (5, 40)] {
            assert!((at(x, y) - n).norm() < 1e-4, "({x}, {y}): {} vs {n}", at(x, y));
        }
        // No depth: 0; a neighbour without depth or the border: back along the ray.
        assert_eq!(at(10, 10), Vector3::zeros());
        for (x, y) in [(11, 10), (0, 5)] {
            let ray = k_inv * Vector3::new(x as f64, y as f64, 1.0);
            assert!((at(x, y) + ray.normalize()).norm() < 1e-6);
        }
    }

    #[test]
    fn image_names_keep_png_and_jpeg() {
        assert_eq!(workspace_image_name("a/view1.png"), "a/view1.png");
        assert_eq!(workspace_image_name("0000.JPG"), "0000.JPG");
        assert_eq!(workspace_image_name("im2.ppm"), "im2.ppm.png");
    }

    #[test]
    fn skewed_cameras_are_refused() {
        let mut cam = camera(64, 48);
        cam.k[(0, 1)] = 0.5;
        let e = pinhole(&cam, "x.png").unwrap_err().to_string();
        assert!(e.contains("x.png") && e.contains("skew"), "{e}");
        cam.k[(0, 1)] = 1e-4;
        assert_eq!(pinhole(&cam, "x.png").unwrap(), [100.0, 110.0, 32.0, 24.0]);
    }
}
