//! Scene readers, one file per on-disk layout. [`load_scene`] detects the layout from the folder
//! (or takes `--format`), and every reader validates what it reads and names the file at fault.
//!
//! Detection looks at file and folder names, and every layout has a signature the others
//! lack, except the Middlebury 2005 and 2006 releases: their files are the same, but the 2006
//! copies store disparities in full-size pixels. For those [`detect`] looks at the data
//! ([`middlebury2006::detect_units`]: a GT warp under both readings). Should a folder still match
//! two layouts, or the data not settle it, [`detect`] refuses to guess and asks for `--format`.

pub mod colmap;
pub mod colmap_bin;
pub mod depth_stats;
pub mod dtu;
pub mod middlebury2003;
pub mod middlebury2005;
pub mod middlebury2006;
pub mod mview;
pub mod mvsnet;
pub mod strecha;
pub mod video;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::gray_image::GrayImage;
use crate::scene::Scene;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Every layout mpsim reads. The string form is what `--format` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Middlebury 2005 7-view (`view0..6.png`, `disp1.png`, `disp5.png`, `dmin.txt`); metric (mm).
    Middlebury2005,
    /// Middlebury 2006 copies: the 2005 layout with reduced-size images but `disp*.png` and
    /// `dmin.txt` in full-size pixels; metric (mm).
    Middlebury2006,
    /// Middlebury 2003 9-view (`im0..8.ppm`, `disp2.pgm`, `disp6.pgm`); depth up to scale.
    Middlebury2003,
    /// Posed video (`images/*.png`, `K.txt`, `poses.txt`, optional `depth/*.png` in mm); metres.
    Video,
    /// DTU MVS (`Rectified/scanN/rect_PPP_L_r5000.png`, `Calibration/cal18/pos_PPP.txt`); mm.
    Dtu,
    /// Strecha et al. (`images/NNNN.jpg`, `gt_dense_cameras/NNNN.jpg.camera`); metres.
    Strecha,
    /// Middlebury multi-view (`*_par.txt` with K, R, t per image).
    Mview,
    /// MVSNet / BlendedMVS (`cams/*_cam.txt`, `images/`, `pair.txt`).
    Mvsnet,
    /// COLMAP sparse model of an undistorted workspace (`sparse/*.bin` or `sparse/*.txt`, `images/`).
    Colmap,
}

impl Format {
    pub const ALL: &'static [Format] = &[
        Format::Middlebury2005,
        Format::Middlebury2006,
        Format::Middlebury2003,
        Format::Video,
        Format::Dtu,
        Format::Strecha,
        Format::Mview,
        Format::Mvsnet,
        Format::Colmap,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Format::Middlebury2005 => "middlebury2005",
            Format::Middlebury2006 => "middlebury2006",
            Format::Middlebury2003 => "middlebury2003",
            Format::Video => "video",
            Format::Dtu => "dtu",
            Format::Strecha => "strecha",
            Format::Mview => "mview",
            Format::Mvsnet => "mvsnet",
            Format::Colmap => "colmap",
        }
    }

    pub fn parse(s: &str) -> Result<Format> {
        Format::ALL
            .iter()
            .copied()
            .find(|f| f.name() == s)
            .ok_or_else(|| Error::config(format!("unknown scene format '{s}'; known formats: {}", format_names())))
    }

    /// Whether `dir` looks like this layout (cheap: file names only). The two Middlebury
    /// 7-view releases share their file names; [`detect`] separates them by content.
    pub fn matches(self, dir: &Path) -> bool {
        match self {
            Format::Middlebury2005 | Format::Middlebury2006 => {
                dir.join("view1.png").is_file() && dir.join("dmin.txt").is_file()
            }
            Format::Middlebury2003 => dir.join("im0.ppm").is_file() && dir.join("im2.ppm").is_file(),
            Format::Video => {
                dir.join("K.txt").is_file() && dir.join("poses.txt").is_file() && dir.join("images").is_dir()
            }
            Format::Dtu => dtu::looks_like(dir),
            Format::Strecha => dir.join("gt_dense_cameras").is_dir(),
            Format::Mview => mview::find_par_files(dir).map(|f| !f.is_empty()).unwrap_or(false),
            Format::Mvsnet => dir.join("cams").is_dir(),
            Format::Colmap => colmap::looks_like(dir),
        }
    }

    pub fn load(self, dir: &Path) -> Result<Scene> {
        match self {
            Format::Middlebury2005 => middlebury2005::load(dir),
            Format::Middlebury2006 => middlebury2006::load(dir),
            Format::Middlebury2003 => middlebury2003::load(dir),
            Format::Video => video::load(dir),
            Format::Dtu => dtu::load(dir),
            Format::Strecha => strecha::load(dir),
            Format::Mview => mview::load(dir),
            Format::Mvsnet => mvsnet::load(dir),
            Format::Colmap => colmap::load(dir),
        }
    }
}

fn format_names() -> String {
    Format::ALL.iter().map(|f| f.name()).collect::<Vec<_>>().join(", ")
}

/// Detects the layout of `dir`; errors when none or more than one layout matches.
pub fn detect(dir: &Path) -> Result<Format> {
    if !dir.is_dir() {
        return Err(Error::invalid(dir, "scene folder does not exist or is not a folder"));
    }
    let mut found: Vec<Format> = Format::ALL.iter().copied().filter(|f| f.matches(dir)).collect();
    if found.contains(&Format::Middlebury2005) && found.contains(&Format::Middlebury2006) {
        let keep = match middlebury2006::detect_units(dir)? {
            middlebury2005::DisparityUnits::ImagePixels => Format::Middlebury2005,
            middlebury2005::DisparityUnits::FullSizePixels => Format::Middlebury2006,
        };
        found.retain(|f| !matches!(f, Format::Middlebury2005 | Format::Middlebury2006) || *f == keep);
    }
    match found.as_slice() {
        [f] => Ok(*f),
        [] => Err(Error::invalid(
            dir,
            format!(
                "no known scene layout found (looked for: {}); name one with --format",
                format_names()
            ),
        )),
        several => Err(Error::invalid(
            dir,
            format!(
                "folder matches several scene layouts ({}); name one with --format",
                several.iter().map(|f| f.name()).collect::<Vec<_>>().join(", ")
            ),
        )),
    }
}

/// Loads the scene in `dir`, with the layout named by `format` or detected.
pub fn load_scene(dir: &Path, format: Option<&str>) -> Result<Scene> {
    let f = match format {
        Some(name) => Format::parse(name)?,
        None => detect(dir)?,
    };
    if !dir.is_dir() {
        return Err(Error::invalid(dir, "scene folder does not exist or is not a folder"));
    }
    let scene = f.load(dir)?;
    if scene.views.is_empty() {
        return Err(Error::invalid(dir, "scene has no views"));
    }
    Ok(scene)
}

/// Reads a whole text file, naming it on failure.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

/// Parses every whitespace-separated token of `text` as f64, naming the file and line of a bad one.
pub(crate) fn parse_numbers(path: &Path, text: &str) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        out.extend(parse_line(path, i + 1, line)?);
    }
    Ok(out)
}

/// Parses the whitespace-separated tokens of one line (1-based `line`) as finite f64.
pub(crate) fn parse_line(path: &Path, line: usize, text: &str) -> Result<Vec<f64>> {
    text.split_whitespace()
        .map(|tok| parse_number(path, line, tok))
        .collect()
}

/// The non-empty lines of `path`, each parsed as exactly `count` finite numbers, with their
/// 1-based line numbers; `what` names a row in the error ("row-major 4×4 pose").
pub(crate) fn read_number_rows(path: &Path, count: usize, what: &str) -> Result<Vec<(usize, Vec<f64>)>> {
    let text = read_text(path)?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v = parse_line(path, i + 1, line)?;
        if v.len() != count {
            return Err(Error::parse(
                path,
                i + 1,
                format!("expected {count} numbers ({what}), found {}", v.len()),
            ));
        }
        rows.push((i + 1, v));
    }
    Ok(rows)
}

/// Parses one token as a finite f64, naming file and line otherwise.
pub(crate) fn parse_number(path: &Path, line: usize, tok: &str) -> Result<f64> {
    let v: f64 = tok
        .parse()
        .map_err(|_| Error::parse(path, line, format!("'{tok}' is not a number")))?;
    if !v.is_finite() {
        return Err(Error::parse(path, line, format!("non-finite value '{tok}'")));
    }
    Ok(v)
}

/// Checks a camera with [`Camera::validate`] and names `path` on failure.
pub(crate) fn check_camera(path: &Path, camera: &Camera) -> Result<()> {
    camera.validate().map_err(|m| Error::invalid(path, m))
}

/// The scene name: the folder's last component.
pub(crate) fn folder_name(dir: &Path) -> String {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// File stem as a String ("00003" for `images/00003.png`).
pub(crate) fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Files in `dir` whose extension is one of `exts` (case-insensitive), sorted by name.
pub(crate) fn list_files(dir: &Path, exts: &[&str]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        let ok = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| exts.iter().any(|x| x.eq_ignore_ascii_case(e)));
        if ok && path.is_file() {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

/// Loads images in parallel (decoding dominates scene loading), keeping the order of `paths`.
pub(crate) fn load_images(paths: &[PathBuf]) -> Result<Vec<(GrayImage, image::RgbImage)>> {
    paths.par_iter().map(|p| GrayImage::load(p)).collect()
}

/// Errors unless the image is `w`×`h`, naming the image and where the expected size came from.
pub(crate) fn check_image_size(path: &Path, image: &GrayImage, w: usize, h: usize, source: &str) -> Result<()> {
    if (image.width, image.height) != (w, h) {
        return Err(Error::invalid(
            path,
            format!("image is {}×{}, but {source} says {w}×{h}", image.width, image.height),
        ));
    }
    Ok(())
}

/// Reads a GT depth PFM that belongs to `image_path` and checks it has the image's size.
pub(crate) fn read_gt_depth(
    path: &Path,
    image_path: &Path,
    width: usize,
    height: usize,
) -> Result<crate::depth_map::DepthMap> {
    let d = crate::io::pfm::read_pfm(path)?;
    if (d.width, d.height) != (width, height) {
        return Err(Error::invalid(
            path,
            format!(
                "depth map is {}×{}, its image {} is {width}×{height}",
                d.width,
                d.height,
                image_path.display()
            ),
        ));
    }
    Ok(d)
}
