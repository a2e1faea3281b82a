//! COLMAP sparse model of an undistorted workspace (the output of `colmap image_undistorter`):
//! `sparse/{cameras,images,points3D}.{bin,txt}` (or `sparse/0/`, or the three files directly in
//! the folder) with the images in `images/`. When all three `.bin` files are there the binary
//! model is read ([`super::colmap_bin`]), otherwise the three `.txt` files, as COLMAP's own
//! `Reconstruction::Read` does; both give the same scene (same rules, same conventions below).
//! `rigs.*` and `frames.*` of COLMAP ≥ 3.12 are not needed (each image's pose is in `images.*`).
//!
//! - cameras.txt: `CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`. PINHOLE and SIMPLE_PINHOLE are
//!   read as they are; SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV and FOV only when all their
//!   distortion parameters are 0 (else: "undistort first: colmap image_undistorter"); fisheye
//!   models are refused.
//! - images.txt: two lines per image, `IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME` (quaternion
//!   and translation of world→camera) and its 2D points (not needed here).
//! - points3D.txt: `POINT3D_ID X Y Z R G B ERROR TRACK...` with the track as (IMAGE_ID,
//!   POINT2D_IDX) pairs.
//!
//! Errors name the file and the line (text) or the record and byte offset (binary).
//!
//! COLMAP puts the centre of the top-left pixel at (0.5, 0.5); mpsim at (0, 0), so cx and cy
//! are shifted by −0.5. View names are NAME without its extension ("img_0001", or "sub/img"
//! for nested names). The unit is the model's ("arbitrary" unless it was scaled). Depth range:
//! the robust range ([`crate::readers::depth_stats`]) of the depths of the 3D points each image
//! observes is its `depth_range`; the robust range over all views' samples is the scene's.

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::readers::depth_stats::robust_depth_range;
use crate::readers::{check_image_size, folder_name, load_images, parse_number, read_text};
use crate::scene::{GroundTruthFiles, Scene, View};
use nalgebra::{Matrix3, Point3, Quaternion, UnitQuaternion, Vector3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

const MODEL_FILES: [&str; 3] = ["cameras", "images", "points3D"];

/// The folder holding the model files (`.txt` or `.bin`), if any.
fn model_dir(dir: &Path) -> Option<PathBuf> {
    [dir.join("sparse"), dir.join("sparse").join("0"), dir.to_path_buf()]
        .into_iter()
        .find(|d| ["txt", "bin"].iter().any(|e| d.join(format!("cameras.{e}")).is_file()))
}

/// Whether `dir` holds a COLMAP model (text or binary).
pub fn looks_like(dir: &Path) -> bool {
    model_dir(dir).is_some()
}

/// Where a record of the model is: a line of a text file, or a record of a binary one (its
/// 0-based index and the byte offset of the field at fault).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Loc {
    Line(usize),
    Record { index: usize, offset: usize },
}

impl Loc {
    /// An error at this place of `path`.
    pub(crate) fn error(self, path: &Path, msg: impl Into<String>) -> Error {
        match self {
            Loc::Line(line) => Error::parse(path, line, msg),
            Loc::Record { .. } => Error::parse(path, 0, format!("{}: {}", self.describe(), msg.into())),
        }
    }

    /// "line 5" or "record 2 at byte 40".
    pub(crate) fn describe(self) -> String {
        match self {
            Loc::Line(line) => format!("line {line}"),
            Loc::Record { index, offset } => format!("record {index} at byte {offset}"),
        }
    }
}

/// A pinhole camera of the model, in COLMAP's pixel convention.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Intrinsics {
    pub(crate) at: Loc,
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) fx: f64,
    pub(crate) fy: f64,
    pub(crate) cx: f64,
    pub(crate) cy: f64,
}

/// One image of the model.
pub(crate) struct ImageEntry {
    pub(crate) at: Loc,
    pub(crate) id: u64,
    pub(crate) r: Matrix3<f64>,
    pub(crate) t: Vector3<f64>,
    pub(crate) camera_id: u64,
    pub(crate) name: String,
}

/// A model as read from its three files, text or binary.
pub(crate) struct Model {
    pub(crate) cameras_path: PathBuf,
    pub(crate) images_path: PathBuf,
    pub(crate) cameras: HashMap<u64, Intrinsics>,
    pub(crate) images: Vec<ImageEntry>,
    /// The 3D points each image observes, in the order of `images`.
    pub(crate) samples: Vec<Vec<Point3<f64>>>,
}

/// Which files of `model` to read: the binary model when its three files exist (COLMAP's own
/// preference), else the text model, which must then be complete.
fn pick_files(model: &Path) -> Result<&'static str> {
    if MODEL_FILES.iter().all(|f| model.join(format!("{f}.bin")).is_file()) {
        return Ok("bin");
    }
    for f in MODEL_FILES {
        let txt = model.join(format!("{f}.txt"));
        if !txt.is_file() {
            let missing_bin: Vec<String> = MODEL_FILES
                .iter()
                .map(|f| format!("{f}.bin"))
                .filter(|b| !model.join(b).is_file())
                .collect();
            return Err(Error::invalid(
                &txt,
                format!(
                    "missing COLMAP model file (and the binary model is incomplete: no {})",
                    missing_bin.join(", ")
                ),
            ));
        }
    }
    Ok("txt")
}

pub fn load(dir: &Path) -> Result<Scene> {
    let model_path = model_dir(dir)
        .ok_or_else(|| Error::invalid(dir, "no sparse/cameras.bin or sparse/cameras.txt (COLMAP model)"))?;
    let model = match pick_files(&model_path)? {
        "bin" => read_model(&model_path, &super::colmap_bin::BINARY)?,
        _ => read_model(&model_path, &TEXT)?,
    };
    build_scene(dir, model)
}

/// Appends each 3D point of a points3D file to the samples of every image observing it.
pub(crate) type PointsReader = fn(&Path, &HashMap<u64, usize>, &mut [Vec<Point3<f64>>]) -> Result<()>;

/// The three files' readers of one encoding (text here, binary in `colmap_bin`).
pub(crate) struct ModelReaders {
    pub ext: &'static str,
    pub cameras: fn(&Path) -> Result<HashMap<u64, Intrinsics>>,
    pub images: fn(&Path) -> Result<Vec<ImageEntry>>,
    pub points: PointsReader,
}

const TEXT: ModelReaders = ModelReaders {
    ext: "txt",
    cameras: read_cameras,
    images: read_images,
    points: read_points,
};

/// Reads `cameras`, `images` and `points3D` of the model folder with `readers`, and hands each
/// image the 3D points it observes.
fn read_model(model: &Path, readers: &ModelReaders) -> Result<Model> {
    let cameras_path = model.join(format!("cameras.{}", readers.ext));
    let images_path = model.join(format!("images.{}", readers.ext));
    let cameras = (readers.cameras)(&cameras_path)?;
    let images = (readers.images)(&images_path)?;
    if images.is_empty() {
        return Err(Error::invalid(&images_path, "no images in the model"));
    }
    let index_of: HashMap<u64, usize> = images.iter().enumerate().map(|(i, e)| (e.id, i)).collect();
    let mut samples = vec![Vec::new(); images.len()];
    (readers.points)(
        &model.join(format!("points3D.{}", readers.ext)),
        &index_of,
        &mut samples,
    )?;
    Ok(Model {
        cameras_path,
        images_path,
        cameras,
        images,
        samples,
    })
}

/// The scene of a model read from either format.
fn build_scene(dir: &Path, model: Model) -> Result<Scene> {
    let Model {
        cameras_path,
        images_path,
        cameras,
        images: entries,
        samples,
    } = model;
    let image_dir = dir.join("images");
    let mut cams = Vec::with_capacity(entries.len());
    for e in &entries {
        let intr = cameras.get(&e.camera_id).ok_or_else(|| {
            e.at.error(
                &images_path,
                format!("camera {} is not in {}", e.camera_id, cameras_path.display()),
            )
        })?;
        let k = Matrix3::new(intr.fx, 0.0, intr.cx - 0.5, 0.0, intr.fy, intr.cy - 0.5, 0.0, 0.0, 1.0);
        let camera = Camera::new(k, e.r, e.t, intr.width, intr.height);
        camera
            .validate()
            .map_err(|m| e.at.error(&images_path, format!("{m} (camera {})", intr.at.describe())))?;
        cams.push(camera);
    }
    let paths: Vec<PathBuf> = entries.iter().map(|e| image_dir.join(&e.name)).collect();
    for (p, e) in paths.iter().zip(&entries) {
        if !p.is_file() {
            return Err(e
                .at
                .error(&images_path, format!("image {} does not exist", p.display())));
        }
    }
    let images = load_images(&paths)?;
    let mut views = Vec::with_capacity(entries.len());
    for (((e, path), (image, rgb)), (camera, pts)) in entries
        .iter()
        .zip(paths)
        .zip(images)
        .zip(cams.into_iter().zip(&samples))
    {
        check_image_size(
            &path,
            &image,
            camera.width,
            camera.height,
            &cameras_path.display().to_string(),
        )?;
        let depths = pts.iter().map(|p| camera.to_camera(p).z);
        views.push(View {
            name: strip_extension(&e.name),
            path,
            image,
            rgb,
            depth_range: robust_depth_range(depths),
            camera,
            gt_depth: None,
        });
    }
    let all = views
        .iter()
        .zip(&samples)
        .flat_map(|(v, pts)| pts.iter().map(|p| v.camera.to_camera(p).z));
    let depth_range = robust_depth_range(all);
    Ok(Scene {
        name: folder_name(dir),
        root: dir.to_path_buf(),
        format: "colmap".into(),
        unit: "arbitrary".into(),
        views,
        depth_range,
        gt_files: GroundTruthFiles::default(),
        pairs: Vec::new(),
    })
}

/// How a supported camera model lays out its parameters: (count, index of fx, fy, cx, cy,
/// first distortion parameter); an error message for the others.
pub(crate) fn param_layout(model: &str) -> std::result::Result<(usize, usize, usize, usize, usize, usize), String> {
    Ok(match model {
        "SIMPLE_PINHOLE" => (3, 0, 0, 1, 2, 3),
        "PINHOLE" => (4, 0, 1, 2, 3, 4),
        "SIMPLE_RADIAL" => (4, 0, 0, 1, 2, 3),
        "RADIAL" => (5, 0, 0, 1, 2, 3),
        "OPENCV" => (8, 0, 1, 2, 3, 4),
        "FULL_OPENCV" => (12, 0, 1, 2, 3, 4),
        "FOV" => (5, 0, 1, 2, 3, 4),
        m if m.contains("FISHEYE") => {
            return Err(format!(
                "fisheye camera model {m}: undistort first: colmap image_undistorter"
            ));
        }
        m => {
            return Err(format!(
                "unsupported camera model '{m}' (PINHOLE, SIMPLE_PINHOLE, or a distortion model with zero distortion)"
            ));
        }
    })
}

/// The pinhole intrinsics of one camera (`p` has the model's parameter count), refusing
/// non-zero distortion.
pub(crate) fn intrinsics(
    path: &Path,
    at: Loc,
    model: &str,
    width: usize,
    height: usize,
    p: &[f64],
) -> Result<Intrinsics> {
    let (count, fx, fy, cx, cy, dist) = param_layout(model).map_err(|m| at.error(path, m))?;
    if p.len() != count {
        return Err(at.error(
            path,
            format!("camera model {model} takes {count} parameters, found {}", p.len()),
        ));
    }
    if p[dist..].iter().any(|d| *d != 0.0) {
        return Err(at.error(
            path,
            format!(
                "camera model {model} has non-zero distortion {:?}; undistort first: colmap image_undistorter",
                &p[dist..]
            ),
        ));
    }
    Ok(Intrinsics {
        at,
        width,
        height,
        fx: p[fx],
        fy: p[fy],
        cx: p[cx],
        cy: p[cy],
    })
}

/// The world→camera rotation of a COLMAP quaternion (QW QX QY QZ), which must have norm 1.
pub(crate) fn rotation(path: &Path, at: Loc, q: [f64; 4]) -> Result<Matrix3<f64>> {
    let q = Quaternion::new(q[0], q[1], q[2], q[3]);
    let norm = q.norm();
    if (norm - 1.0).abs() > 1e-3 {
        return Err(at.error(path, format!("quaternion QW QX QY QZ has norm {norm}, expected 1")));
    }
    Ok(UnitQuaternion::from_quaternion(q).to_rotation_matrix().into_inner())
}

fn strip_extension(name: &str) -> String {
    match name.rsplit_once('.') {
        Some((stem, ext)) if !stem.is_empty() && !ext.contains('/') => stem.to_string(),
        _ => name.to_string(),
    }
}

/// Non-comment lines with their 1-based numbers.
fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l))
        .filter(|(_, l)| !l.trim_start().starts_with('#'))
}

fn numbers(path: &Path, line: usize, toks: &[&str]) -> Result<Vec<f64>> {
    toks.iter().map(|t| parse_number(path, line, t)).collect()
}

fn read_cameras(path: &Path) -> Result<HashMap<u64, Intrinsics>> {
    let text = read_text(path)?;
    let mut out = HashMap::new();
    for (line, l) in content_lines(&text) {
        let toks: Vec<&str> = l.split_whitespace().collect();
        if toks.is_empty() {
            continue;
        }
        if toks.len() < 4 {
            return Err(Error::parse(
                path,
                line,
                "expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS...",
            ));
        }
        let id: u64 = toks[0]
            .parse()
            .map_err(|_| Error::parse(path, line, format!("'{}' is not a camera id", toks[0])))?;
        let size = |t: &str| -> Result<usize> {
            t.parse::<usize>()
                .ok()
                .filter(|v| *v > 0)
                .ok_or_else(|| Error::parse(path, line, format!("'{t}' is not a positive image size")))
        };
        let (width, height) = (size(toks[2])?, size(toks[3])?);
        let p = numbers(path, line, &toks[4..])?;
        let intr = intrinsics(path, Loc::Line(line), toks[1], width, height, &p)?;
        if out.insert(id, intr).is_some() {
            return Err(Error::parse(path, line, format!("camera id {id} appears twice")));
        }
    }
    if out.is_empty() {
        return Err(Error::invalid(path, "no cameras"));
    }
    Ok(out)
}

fn read_images(path: &Path) -> Result<Vec<ImageEntry>> {
    let text = read_text(path)?;
    let mut out: Vec<ImageEntry> = Vec::new();
    let mut lines = content_lines(&text);
    while let Some((line, l)) = lines.next() {
        let toks: Vec<&str> = l.split_whitespace().collect();
        if toks.is_empty() {
            continue; // tolerate stray blank lines between entries
        }
        if toks.len() < 10 {
            return Err(Error::parse(
                path,
                line,
                format!(
                    "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, found {} fields",
                    toks.len()
                ),
            ));
        }
        let id: u64 = toks[0]
            .parse()
            .map_err(|_| Error::parse(path, line, format!("'{}' is not an image id", toks[0])))?;
        let v = numbers(path, line, &toks[1..8])?;
        let camera_id: u64 = toks[8]
            .parse()
            .map_err(|_| Error::parse(path, line, format!("'{}' is not a camera id", toks[8])))?;
        let r = rotation(path, Loc::Line(line), [v[0], v[1], v[2], v[3]])?;
        if out.iter().any(|e| e.id == id) {
            return Err(Error::parse(path, line, format!("image id {id} appears twice")));
        }
        out.push(ImageEntry {
            at: Loc::Line(line),
            id,
            r,
            t: Vector3::new(v[4], v[5], v[6]),
            camera_id,
            name: toks[9..].join(" "),
        });
        // The second line of the entry lists the 2D points (possibly empty); not needed.
        lines.next();
    }
    Ok(out)
}

/// Appends each 3D point to the samples of every image that observes it.
fn read_points(path: &Path, index_of: &HashMap<u64, usize>, samples: &mut [Vec<Point3<f64>>]) -> Result<()> {
    let text = read_text(path)?;
    for (line, l) in content_lines(&text) {
        let toks: Vec<&str> = l.split_whitespace().collect();
        if toks.is_empty() {
            continue;
        }
        if toks.len() < 8 || !(toks.len() - 8).is_multiple_of(2) {
            return Err(Error::parse(
                path,
                line,
                "expected POINT3D_ID X Y Z R G B ERROR then (IMAGE_ID POINT2D_IDX) pairs",
            ));
        }
        let xyz = numbers(path, line, &toks[1..4])?;
        let p = Point3::new(xyz[0], xyz[1], xyz[2]);
        for pair in toks[8..].chunks(2) {
            let image: u64 = pair[0]
                .parse()
                .map_err(|_| Error::parse(path, line, format!("'{}' is not an image id", pair[0])))?;
            let i = index_of
                .get(&image)
                .ok_or_else(|| Error::parse(path, line, format!("track refers to image {image}, not in images.txt")))?;
            samples[*i].push(p);
        }
    }
    Ok(())
}
