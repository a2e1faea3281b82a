//! Middlebury multi-view (Seitz et al., CVPR 2006: temple, dino in their full, Ring and
//! SparseRing variants): one `NAME_par.txt` whose first line is the image count, then one line
//! per image `imgname.png k11..k33 r11..r33 t1 t2 t3` with P = K [R t] (world→camera); the
//! images sit beside it. `*_ang.txt` (gantry angles) is not needed.
//!
//! View names are the image stems ("templeSR0001"). Unit: metres (the object is ~10 cm).
//! Depth range: the data set's `README.txt` states the object's tight bounding box; depth is
//! affine in the point, so projecting its 8 corners into a view bounds every object depth
//! exactly. That is each view's `depth_range`, their union the scene's. Without a stated box:
//! `None`.

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::readers::depth_stats::union;
use crate::readers::{folder_name, load_images, parse_line, parse_number, read_text, stem};
use crate::scene::{DepthRange, GroundTruthFiles, Scene, View};
use nalgebra::{Matrix3, Point3, Vector3};
use std::path::{Path, PathBuf};

/// The `*_par.txt` files in `dir`.
pub fn find_par_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        if p.is_file()
            && p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with("_par.txt"))
        {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

/// One parsed `_par.txt` line.
struct ParEntry {
    name: String,
    line: usize,
    camera_k: Matrix3<f64>,
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

pub fn load(dir: &Path) -> Result<Scene> {
    let par = match find_par_files(dir)?.as_slice() {
        [p] => p.clone(),
        [] => return Err(Error::invalid(dir, "no *_par.txt camera file")),
        several => {
            let names: Vec<String> = several.iter().map(|p| folder_name(p)).collect();
            return Err(Error::invalid(
                dir,
                format!("several camera files ({}); keep one per folder", names.join(", ")),
            ));
        }
    };
    let entries = read_par(&par)?;
    let paths: Vec<PathBuf> = entries.iter().map(|e| dir.join(&e.name)).collect();
    for (p, e) in paths.iter().zip(&entries) {
        if !p.is_file() {
            return Err(Error::parse(
                &par,
                e.line,
                format!("image {} does not exist", p.display()),
            ));
        }
    }
    let bbox = read_bounding_box(dir)?;
    let images = load_images(&paths)?;
    let mut views = Vec::with_capacity(entries.len());
    let mut scene_range = None;
    for ((e, path), (image, rgb)) in entries.into_iter().zip(paths).zip(images) {
        let camera = Camera::new(e.camera_k, e.r, e.t, image.width, image.height);
        camera.validate().map_err(|m| Error::parse(&par, e.line, m))?;
        let depth_range = bbox.as_ref().and_then(|b| box_depth_range(&camera, b));
        scene_range = union(scene_range, depth_range);
        views.push(View {
            name: stem(&path),
            path,
            image,
            rgb,
            camera,
            gt_depth: None,
            depth_range,
        });
    }
    Ok(Scene {
        name: folder_name(dir),
        root: dir.to_path_buf(),
        format: "mview".into(),
        unit: "m".into(),
        views,
        depth_range: scene_range,
        gt_files: GroundTruthFiles::default(),
        pairs: Vec::new(),
    })
}

fn read_par(path: &Path) -> Result<Vec<ParEntry>> {
    let text = read_text(path)?;
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l))
        .filter(|(_, l)| !l.trim().is_empty());
    let (first, count_text) = lines.next().ok_or_else(|| Error::invalid(path, "empty camera file"))?;
    let count: usize = count_text.trim().parse().map_err(|_| {
        Error::parse(
            path,
            first,
            format!("expected the image count, found '{}'", count_text.trim()),
        )
    })?;
    // Not `with_capacity(count)`: the count is the file's word, checked against its lines below.
    let mut out = Vec::new();
    for (line, l) in lines {
        let mut toks = l.split_whitespace();
        let name = toks.next().unwrap_or_default().to_string();
        let rest: Vec<&str> = toks.collect();
        if rest.len() != 21 {
            return Err(Error::parse(
                path,
                line,
                format!(
                    "expected an image name and 21 numbers (K, R, t), found {} numbers",
                    rest.len()
                ),
            ));
        }
        let v = parse_line(path, line, &rest.join(" "))?;
        out.push(ParEntry {
            name,
            line,
            camera_k: Matrix3::from_row_slice(&v[0..9]),
            r: Matrix3::from_row_slice(&v[9..18]),
            t: Vector3::new(v[18], v[19], v[20]),
        });
    }
    if out.len() != count {
        return Err(Error::invalid(
            path,
            format!("first line says {count} images, the file lists {}", out.len()),
        ));
    }
    Ok(out)
}

/// The bounding box stated in `dir/README.txt` ("bounding box" line, then `(x y z)` twice).
pub fn read_bounding_box(dir: &Path) -> Result<Option<[Point3<f64>; 2]>> {
    let path = dir.join("README.txt");
    if !path.is_file() {
        return Ok(None);
    }
    let text = read_text(&path)?;
    let lines: Vec<(usize, &str)> = text.lines().enumerate().map(|(i, l)| (i + 1, l)).collect();
    let Some(at) = lines
        .iter()
        .position(|(_, l)| l.to_lowercase().contains("bounding box"))
    else {
        return Ok(None);
    };
    let corners: Vec<(usize, &str)> = lines[at + 1..]
        .iter()
        .copied()
        .filter(|(_, l)| !l.trim().is_empty())
        .take(2)
        .collect();
    let mut pts = Vec::new();
    for (line, l) in corners {
        let inner = l
            .trim()
            .strip_prefix('(')
            .and_then(|s| s.strip_suffix(')'))
            .ok_or_else(|| {
                Error::parse(
                    &path,
                    line,
                    format!("expected a corner '(x y z)', found '{}'", l.trim()),
                )
            })?;
        let v: Vec<f64> = inner
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .map(|t| parse_number(&path, line, t))
            .collect::<Result<_>>()?;
        if v.len() != 3 {
            return Err(Error::parse(
                &path,
                line,
                format!("a corner needs 3 coordinates, found {}", v.len()),
            ));
        }
        pts.push(Point3::new(v[0], v[1], v[2]));
    }
    if pts.len() != 2 {
        return Err(Error::invalid(&path, "bounding box needs two corner lines"));
    }
    let lo = pts[0].inf(&pts[1]);
    let hi = pts[0].sup(&pts[1]);
    Ok(Some([lo, hi]))
}

/// Depth interval of the box's corners in `camera`; `None` if a corner is behind the camera.
pub fn box_depth_range(camera: &Camera, b: &[Point3<f64>; 2]) -> Option<DepthRange> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for i in 0..8 {
        let p = Point3::new(b[i & 1].x, b[(i >> 1) & 1].y, b[(i >> 2) & 1].z);
        let z = camera.to_camera(&p).z;
        lo = lo.min(z);
        hi = hi.max(z);
    }
    DepthRange::new(lo, hi).ok()
}
