//! DTU MVS (Jensen et al., CVPR 2014) in its original layout:
//! `Rectified/scanN/rect_PPP_L_r5000.png` (position PPP = 001..049, light L = 0..6) and
//! `Calibration/cal18/pos_PPP.txt` (3×4 projection P = K[R t], world in mm), decomposed with
//! [`Camera::from_projection`].
//!
//! The scene folder is either the DTU root holding exactly one scan under `Rectified/` (with
//! several, the error lists them; pass `Rectified/scanN` instead), or that `Rectified/scanN`
//! folder itself. Light 3 (the paper's choice) is used when every position has it, else the
//! lowest light present for all positions.
//!
//! View names are the positions without zero padding ("1".."49"). Unit: mm. Ground truth, when
//! present in DTU's own layout, is listed in `scene.gt_files`: `Points/stl/stlNNN_total.ply`
//! (NNN = scan zero-padded to 3 digits), `ObsMask/ObsMaskN_10.mat`, `ObsMask/PlaneN.mat`.
//! mpsim extension (written by the synthetic generator): `Depths/scanN/depth_PPP.pfm`, GT depth
//! on the image's pixel grid, becomes `view.gt_depth`. Depth range: the robust range of those
//! GT depths ([`crate::readers::depth_stats`]), else the paper's 450–1000 mm
//! ([`PAPER_DEPTH_RANGE_MM`]).

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::readers::depth_stats::gt_depth_range;
use crate::readers::read_gt_depth;
use crate::readers::{folder_name, load_images, read_number_rows};
use crate::scene::{DepthRange, GroundTruthFiles, Scene, View};
use nalgebra::Matrix3x4;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The depth range the paper sweeps on DTU (mm).
pub const PAPER_DEPTH_RANGE_MM: (f64, f64) = (450.0, 1000.0);
/// The light the paper uses (all positions lit from the same diffuse direction).
pub const DEFAULT_LIGHT: u32 = 3;

/// Whether `dir` is a DTU root or a `Rectified/scanN` folder of one.
pub fn looks_like(dir: &Path) -> bool {
    if dir.join("Rectified").is_dir() && dir.join("Calibration").join("cal18").is_dir() {
        return true;
    }
    is_scan_folder(dir)
        && dir
            .parent()
            .and_then(Path::parent)
            .is_some_and(|root| root.join("Calibration").join("cal18").is_dir())
}

fn is_scan_folder(dir: &Path) -> bool {
    let name = folder_name(dir);
    name.strip_prefix("scan").is_some_and(|n| n.parse::<u32>().is_ok())
        && dir
            .parent()
            .is_some_and(|p| p.file_name().is_some_and(|n| n == "Rectified"))
}

/// (DTU root, scan folder, scan number) for either accepted form of `dir`.
fn resolve(dir: &Path) -> Result<(PathBuf, PathBuf, u32)> {
    let scan_dir = if is_scan_folder(dir) {
        dir.to_path_buf()
    } else {
        let rect = dir.join("Rectified");
        let mut scans = Vec::new();
        for e in std::fs::read_dir(&rect).map_err(|e| Error::io(&rect, e))? {
            let p = e.map_err(|e| Error::io(&rect, e))?.path();
            if p.is_dir() && folder_name(&p).starts_with("scan") {
                scans.push(p);
            }
        }
        scans.sort();
        match scans.len() {
            0 => return Err(Error::invalid(&rect, "no scanN folder")),
            1 => scans.remove(0),
            _ => {
                let names: Vec<String> = scans.iter().map(|p| folder_name(p)).collect();
                return Err(Error::invalid(
                    &rect,
                    format!(
                        "holds several scans ({}); pass one of them, e.g. {}",
                        names.join(", "),
                        scans[0].display()
                    ),
                ));
            }
        }
    };
    let name = folder_name(&scan_dir);
    let scan: u32 = name
        .strip_prefix("scan")
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| Error::invalid(&scan_dir, "scan folder must be named scanN (N a number)"))?;
    let root = scan_dir
        .parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .ok_or_else(|| Error::invalid(&scan_dir, "scan folder has no DTU root above Rectified/"))?;
    Ok((root, scan_dir, scan))
}

/// Parses `rect_PPP_L_r5000.png` into (position, light).
fn parse_image_name(name: &str) -> Option<(u32, u32)> {
    let rest = name.strip_prefix("rect_")?.strip_suffix("_r5000.png")?;
    let (pos, light) = rest.split_once('_')?;
    Some((pos.parse().ok()?, light.parse().ok()?))
}

pub fn load(dir: &Path) -> Result<Scene> {
    let (root, scan_dir, scan) = resolve(dir)?;
    // position → lights present
    let mut lights: BTreeMap<u32, BTreeSet<u32>> = BTreeMap::new();
    for e in std::fs::read_dir(&scan_dir).map_err(|e| Error::io(&scan_dir, e))? {
        let p = e.map_err(|e| Error::io(&scan_dir, e))?.path();
        if let Some((pos, light)) = p.file_name().and_then(|n| n.to_str()).and_then(parse_image_name) {
            lights.entry(pos).or_default().insert(light);
        }
    }
    if lights.is_empty() {
        return Err(Error::invalid(&scan_dir, "no rect_PPP_L_r5000.png images"));
    }
    let common: BTreeSet<u32> = lights
        .values()
        .skip(1)
        .fold(lights.values().next().cloned().unwrap_or_default(), |acc, s| {
            acc.intersection(s).copied().collect()
        });
    let light = if common.contains(&DEFAULT_LIGHT) {
        DEFAULT_LIGHT
    } else {
        *common.iter().next().ok_or_else(|| {
            Error::invalid(
                &scan_dir,
                "no light index is present for every position; cannot pick one",
            )
        })?
    };
    let positions: Vec<u32> = lights.keys().copied().collect();
    let paths: Vec<PathBuf> = positions
        .iter()
        .map(|p| scan_dir.join(format!("rect_{p:03}_{light}_r5000.png")))
        .collect();
    let images = load_images(&paths)?;
    let cal_dir = root.join("Calibration").join("cal18");
    let depth_dir = root.join("Depths").join(format!("scan{scan}"));
    let mut views = Vec::with_capacity(paths.len());
    for ((pos, path), (image, rgb)) in positions.iter().zip(paths).zip(images) {
        let cal = cal_dir.join(format!("pos_{pos:03}.txt"));
        let p = read_projection(&cal)?;
        let camera = Camera::from_projection(&p, image.width, image.height).map_err(|m| Error::invalid(&cal, m))?;
        let depth_path = depth_dir.join(format!("depth_{pos:03}.pfm"));
        let gt_depth = if depth_path.is_file() {
            Some(read_gt_depth(&depth_path, &path, image.width, image.height)?)
        } else {
            None
        };
        views.push(View {
            name: pos.to_string(),
            path,
            image,
            rgb,
            camera,
            gt_depth,
            depth_range: None,
        });
    }
    let depth_range = match gt_depth_range(&views, 3) {
        Some(r) => r,
        None => DepthRange::new(PAPER_DEPTH_RANGE_MM.0, PAPER_DEPTH_RANGE_MM.1).map_err(Error::config)?,
    };
    let existing = |p: PathBuf| p.is_file().then_some(p);
    let gt_files = GroundTruthFiles {
        cloud: existing(root.join("Points").join("stl").join(format!("stl{scan:03}_total.ply"))),
        obs_mask: existing(root.join("ObsMask").join(format!("ObsMask{scan}_10.mat"))),
        plane: existing(root.join("ObsMask").join(format!("Plane{scan}.mat"))),
    };
    Ok(Scene {
        name: format!("scan{scan}"),
        root: root.clone(),
        format: "dtu".into(),
        unit: "mm".into(),
        views,
        depth_range: Some(depth_range),
        gt_files,
        pairs: Vec::new(),
    })
}

/// Reads a DTU `pos_PPP.txt`: three lines of four numbers.
pub fn read_projection(path: &Path) -> Result<Matrix3x4<f64>> {
    let rows = read_number_rows(path, 4, "one row of the 3×4 projection matrix")?;
    if rows.len() != 3 {
        return Err(Error::invalid(
            path,
            format!("expected 3 rows of the 3×4 projection matrix, found {}", rows.len()),
        ));
    }
    let flat: Vec<f64> = rows.into_iter().flat_map(|(_, v)| v).collect();
    Ok(Matrix3x4::from_row_slice(&flat))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_names_parse() {
        assert_eq!(parse_image_name("rect_001_3_r5000.png"), Some((1, 3)));
        assert_eq!(parse_image_name("rect_049_0_r5000.png"), Some((49, 0)));
        assert_eq!(parse_image_name("rect_001_max.png"), None);
        assert_eq!(parse_image_name("rect_0x1_3_r5000.png"), None);
    }
}
