//! Where a synthetic scan goes: DTU's file layout, so the DTU reader, prep, train, infer and
//! eval run on it unchanged.
//!
//! ```text
//! Rectified/scanN/rect_PPP_3_r5000.png   8-bit RGB, PPP = 1-based position, light index 3
//! Calibration/cal18/pos_PPP.txt          P = K[R t] (3 rows of 4), world in mm; shared by scans
//! Points/stl/stlNNN_total.ply            GT cloud of the visible surfaces
//! Depths/scanN/depth_PPP.pfm             GT depth (camera z, mm), 0 = no surface
//! Synth/scanN.json                       how the scan was made (seed, objects, lights, gains)
//! ```

use crate::camera::Camera;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// The light index in the image names (DTU's diffuse "light 3").
pub const LIGHT_INDEX: u32 = 3;

#[derive(Clone, Debug)]
pub struct DtuLayout {
    pub root: PathBuf,
}

impl DtuLayout {
    pub fn new(root: &Path) -> Self {
        DtuLayout {
            root: root.to_path_buf(),
        }
    }

    /// `position` is 1-based.
    pub fn image(&self, scan: u32, position: usize) -> PathBuf {
        self.root
            .join("Rectified")
            .join(format!("scan{scan}"))
            .join(format!("rect_{position:03}_{LIGHT_INDEX}_r5000.png"))
    }

    pub fn calibration(&self, position: usize) -> PathBuf {
        self.root
            .join("Calibration")
            .join("cal18")
            .join(format!("pos_{position:03}.txt"))
    }

    pub fn cloud(&self, scan: u32) -> PathBuf {
        self.root
            .join("Points")
            .join("stl")
            .join(format!("stl{scan:03}_total.ply"))
    }

    pub fn depth(&self, scan: u32, position: usize) -> PathBuf {
        self.root
            .join("Depths")
            .join(format!("scan{scan}"))
            .join(format!("depth_{position:03}.pfm"))
    }

    pub fn manifest(&self, scan: u32) -> PathBuf {
        self.root.join("Synth").join(format!("scan{scan}.json"))
    }
}

/// The text of a DTU calibration file: the 3×4 projection matrix, one row a line. Numbers are
/// written in Rust's shortest round-trip form, so reading them back gives the same f64.
pub fn projection_text(camera: &Camera) -> String {
    let p = camera.projection();
    let mut s = String::new();
    for r in 0..3 {
        let row: Vec<String> = (0..4).map(|c| format!("{}", p[(r, c)])).collect();
        s.push_str(&row.join(" "));
        s.push('\n');
    }
    s
}

/// Parses a calibration file written by [`projection_text`] (or DTU's own) into P.
pub fn read_projection(path: &Path) -> Result<nalgebra::Matrix3x4<f64>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut values = Vec::with_capacity(12);
    for (i, line) in text.lines().enumerate() {
        for tok in line.split_whitespace() {
            let v: f64 = tok
                .parse()
                .map_err(|_| Error::parse(path, i + 1, format!("'{tok}' is not a number")))?;
            values.push(v);
        }
    }
    if values.len() != 12 {
        return Err(Error::parse(
            path,
            0,
            format!("expected 12 numbers (3×4 projection matrix), found {}", values.len()),
        ));
    }
    Ok(nalgebra::Matrix3x4::from_row_slice(&values))
}

/// Writes the rig's calibration files, refusing to replace files of a different rig: every
/// scan in a DTU tree shares `cal18`, so another rig would silently invalidate older scans.
pub fn write_calibration(layout: &DtuLayout, cameras: &[Camera]) -> Result<()> {
    for (i, cam) in cameras.iter().enumerate() {
        let path = layout.calibration(i + 1);
        let text = projection_text(cam);
        if path.exists() {
            let old = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
            if old == text {
                continue;
            }
            return Err(Error::invalid(
                &path,
                "holds a different camera than this config's rig; scans in one folder share \
                 Calibration/cal18, so write into a fresh --out folder (or delete it)",
            ));
        }
        crate::io::atomic::write_bytes_atomic(&path, text.as_bytes())?;
    }
    Ok(())
}
