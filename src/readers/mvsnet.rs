//! MVSNet / BlendedMVS layout (Yao et al., ECCV 2018 / CVPR 2020):
//! `cams/XXXXXXXX_cam.txt`, images `images/XXXXXXXX.jpg|png` (BlendedMVS: `blended_images/`),
//! view pairs `pair.txt` (or `cams/pair.txt`), optional GT depth `depths/XXXXXXXX.pfm`
//! (BlendedMVS: `rendered_depth_maps/`) on the image's pixel grid.
//!
//! A cam file holds `extrinsic` + a 4×4 world→camera matrix, `intrinsic` + a 3×3 K, then
//! `DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM [DEPTH_MAX]]`. The view's `depth_range` is
//! DEPTH_MIN .. DEPTH_MAX, else DEPTH_MIN + DEPTH_INTERVAL·(DEPTH_NUM − 1), with DEPTH_NUM
//! defaulting to MVSNet's 192 planes ([`DEFAULT_DEPTH_NUM`]); the scene range is their union.
//! `pair.txt` (count, then per view its id and `n id score id score ...`) becomes
//! `scene.pairs`, best first; ids are the numeric file stems.
//!
//! View names are the stems ("00000000"). The cam files state no unit (mm for MVSNet's DTU,
//! none for BlendedMVS), so the unit is "arbitrary".

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::readers::depth_stats::union;
use crate::readers::read_gt_depth;
use crate::readers::{folder_name, load_images, parse_line, read_text};
use crate::scene::{DepthRange, GroundTruthFiles, Scene, View};
use nalgebra::{Matrix3, Matrix4};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Plane count MVSNet assumes when a cam file gives only DEPTH_MIN and DEPTH_INTERVAL.
pub const DEFAULT_DEPTH_NUM: f64 = 192.0;
const IMAGE_DIRS: [&str; 2] = ["images", "blended_images"];
const DEPTH_DIRS: [&str; 2] = ["depths", "rendered_depth_maps"];
const IMAGE_EXTS: [&str; 4] = ["jpg", "png", "jpeg", "JPG"];

/// One parsed cam file.
#[derive(Clone, Debug)]
pub struct CamFile {
    pub extrinsic: Matrix4<f64>,
    pub intrinsic: Matrix3<f64>,
    pub depth_range: DepthRange,
}

pub fn load(dir: &Path) -> Result<Scene> {
    let cam_dir = dir.join("cams");
    let mut cam_paths = Vec::new();
    for e in std::fs::read_dir(&cam_dir).map_err(|e| Error::io(&cam_dir, e))? {
        let p = e.map_err(|e| Error::io(&cam_dir, e))?.path();
        if p.is_file()
            && p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with("_cam.txt"))
        {
            cam_paths.push(p);
        }
    }
    cam_paths.sort();
    if cam_paths.is_empty() {
        return Err(Error::invalid(&cam_dir, "no *_cam.txt camera files"));
    }
    let names: Vec<String> = cam_paths
        .iter()
        .map(|p| folder_name(p).trim_end_matches("_cam.txt").to_string())
        .collect();
    let cams: Vec<CamFile> = cam_paths.iter().map(|p| read_cam(p)).collect::<Result<_>>()?;
    let image_dir = IMAGE_DIRS
        .iter()
        .map(|d| dir.join(d))
        .find(|d| d.is_dir())
        .ok_or_else(|| Error::invalid(dir, "no images/ (or blended_images/) folder"))?;
    let paths: Vec<PathBuf> = names
        .iter()
        .zip(&cam_paths)
        .map(|(n, cam)| {
            IMAGE_EXTS
                .iter()
                .map(|e| image_dir.join(format!("{n}.{e}")))
                .find(|p| p.is_file())
                .ok_or_else(|| Error::invalid(cam, format!("no image {n}.jpg or {n}.png in {}", image_dir.display())))
        })
        .collect::<Result<_>>()?;
    let pairs = match [dir.join("pair.txt"), cam_dir.join("pair.txt")]
        .into_iter()
        .find(|p| p.is_file())
    {
        Some(p) => read_pairs(&p, &names)?,
        None => Vec::new(),
    };
    let depth_dir = DEPTH_DIRS.iter().map(|d| dir.join(d)).find(|d| d.is_dir());
    let images = load_images(&paths)?;
    let mut views = Vec::with_capacity(names.len());
    let mut scene_range = None;
    for (((name, path), (image, rgb)), (cam, cam_path)) in names
        .into_iter()
        .zip(paths)
        .zip(images)
        .zip(cams.into_iter().zip(&cam_paths))
    {
        let e = cam.extrinsic;
        let camera = Camera::new(
            cam.intrinsic,
            e.fixed_view::<3, 3>(0, 0).into_owned(),
            e.fixed_view::<3, 1>(0, 3).into_owned(),
            image.width,
            image.height,
        );
        camera.validate().map_err(|m| Error::invalid(cam_path, m))?;
        let gt_depth = match depth_dir.as_ref().map(|d| d.join(format!("{name}.pfm"))) {
            Some(p) if p.is_file() => Some(read_gt_depth(&p, &path, image.width, image.height)?),
            _ => None,
        };
        scene_range = union(scene_range, Some(cam.depth_range));
        views.push(View {
            name,
            path,
            image,
            rgb,
            camera,
            gt_depth,
            depth_range: Some(cam.depth_range),
        });
    }
    Ok(Scene {
        name: folder_name(dir),
        root: dir.to_path_buf(),
        format: "mvsnet".into(),
        unit: "arbitrary".into(),
        views,
        depth_range: scene_range,
        gt_files: GroundTruthFiles::default(),
        pairs,
    })
}

/// Reads one `XXXXXXXX_cam.txt`.
pub fn read_cam(path: &Path) -> Result<CamFile> {
    let text = read_text(path)?;
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let mut rows = |what: &str, n: usize, m: usize| -> Result<Vec<f64>> {
        let (line, head) = lines
            .next()
            .ok_or_else(|| Error::invalid(path, format!("missing '{what}' section")))?;
        if head != what {
            return Err(Error::parse(path, line, format!("expected '{what}', found '{head}'")));
        }
        let mut out = Vec::with_capacity(n * m);
        for r in 0..n {
            let (line, l) = lines
                .next()
                .ok_or_else(|| Error::invalid(path, format!("'{what}' needs {n} rows, found {r}")))?;
            let v = parse_line(path, line, l)?;
            if v.len() != m {
                return Err(Error::parse(
                    path,
                    line,
                    format!("{what} row: expected {m} numbers, found {}", v.len()),
                ));
            }
            out.extend(v);
        }
        Ok(out)
    };
    let extrinsic = Matrix4::from_row_slice(&rows("extrinsic", 4, 4)?);
    let intrinsic = Matrix3::from_row_slice(&rows("intrinsic", 3, 3)?);
    let bottom = [
        extrinsic[(3, 0)],
        extrinsic[(3, 1)],
        extrinsic[(3, 2)],
        extrinsic[(3, 3)],
    ];
    if bottom != [0.0, 0.0, 0.0, 1.0] {
        return Err(Error::invalid(
            path,
            format!("extrinsic bottom row must be 0 0 0 1, found {bottom:?}"),
        ));
    }
    let (line, l) = lines
        .next()
        .ok_or_else(|| Error::invalid(path, "missing the DEPTH_MIN DEPTH_INTERVAL line"))?;
    let d = parse_line(path, line, l)?;
    let max = match d.as_slice() {
        [_, _, _, max] => *max,
        [min, step, num] => min + step * (num - 1.0),
        [min, step] => min + step * (DEFAULT_DEPTH_NUM - 1.0),
        _ => {
            return Err(Error::parse(
                path,
                line,
                format!(
                    "expected DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM [DEPTH_MAX]], found {} numbers",
                    d.len()
                ),
            ));
        }
    };
    let depth_range = DepthRange::new(d[0], max).map_err(|m| Error::parse(path, line, m))?;
    if let Some((line, l)) = lines.next() {
        return Err(Error::parse(path, line, format!("unexpected trailing content '{l}'")));
    }
    Ok(CamFile {
        extrinsic,
        intrinsic,
        depth_range,
    })
}

/// Reads `pair.txt` into per-view ordered source indices (views are matched by numeric id).
pub fn read_pairs(path: &Path, names: &[String]) -> Result<Vec<Vec<usize>>> {
    let index_of: HashMap<u64, usize> = names
        .iter()
        .enumerate()
        .filter_map(|(i, n)| n.parse::<u64>().ok().map(|id| (id, i)))
        .collect();
    if index_of.len() != names.len() {
        return Err(Error::invalid(
            path,
            "view names must be numeric ids for pair.txt to refer to them",
        ));
    }
    let text = read_text(path)?;
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let id = |line: usize, tok: &str| -> Result<usize> {
        let id: u64 = tok
            .parse()
            .map_err(|_| Error::parse(path, line, format!("'{tok}' is not a view id")))?;
        index_of
            .get(&id)
            .copied()
            .ok_or_else(|| Error::parse(path, line, format!("view id {id} has no cam file")))
    };
    let (line, l) = lines.next().ok_or_else(|| Error::invalid(path, "empty pair file"))?;
    let count: usize = l
        .parse()
        .map_err(|_| Error::parse(path, line, format!("expected the view count, found '{l}'")))?;
    let mut pairs = vec![Vec::new(); names.len()];
    for k in 0..count {
        let (line, l) = lines
            .next()
            .ok_or_else(|| Error::invalid(path, format!("says {count} views, lists {k}")))?;
        let reference = id(line, l)?;
        let (line, l) = lines
            .next()
            .ok_or_else(|| Error::invalid(path, format!("view {l} has no source line")))?;
        let toks: Vec<&str> = l.split_whitespace().collect();
        let n: usize = toks
            .first()
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| Error::parse(path, line, "expected the source count first"))?;
        // Checked: a count near usize::MAX would wrap 1 + 2n to a small number.
        let want = n.checked_mul(2).and_then(|t| t.checked_add(1));
        if want != Some(toks.len()) {
            return Err(Error::parse(
                path,
                line,
                format!(
                    "says {n} sources, so {} tokens (id score pairs), found {}",
                    want.map_or_else(|| "more than usize::MAX".to_string(), |w| w.to_string()),
                    toks.len()
                ),
            ));
        }
        let mut srcs = Vec::with_capacity(n);
        for pair in toks[1..].chunks(2) {
            let s = id(line, pair[0])?;
            crate::readers::parse_number(path, line, pair[1])?;
            if s == reference {
                return Err(Error::parse(path, line, "a view lists itself as its source"));
            }
            srcs.push(s);
        }
        pairs[reference] = srcs;
    }
    if let Some((line, l)) = lines.next() {
        return Err(Error::parse(
            path,
            line,
            format!("says {count} views, but more follows: '{l}'"),
        ));
    }
    Ok(pairs)
}
