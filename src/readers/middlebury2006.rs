//! Middlebury 2006 7-view sets as shared here (`Baby1` … `Wood2`): the 2005 layout and geometry
//! ([`super::middlebury2005`]) with ThirdSize images, but `disp1.png`, `disp5.png` and
//! `dmin.txt` in **full-size** pixels. The ThirdSize disparity is stored / 3 (generally
//! stored · s for images of size class s) and Z[mm] = 3740 · 160 / (stored + dmin).
//!
//! The layouts of the two releases are identical file by file, so [`detect_units`] tells them
//! apart from the data: it warps view 5 onto view 1 through view 1's stored disparity under
//! both readings (disparity = stored, and = stored · s) and keeps the one with clearly lower
//! photometric error. A wrong reading shifts every pixel by 2/3 of its disparity (tens of
//! pixels), so the right one wins by a wide margin (measured on all shared folders: the losing
//! error is ≥ 2.6× the winning one); closer than [`MAX_ERROR_RATIO`] is refused as ambiguous.
//! Full-size images read the same under both conventions and need no test.

use crate::error::{Error, Result};
use crate::gray_image::GrayImage;
use crate::readers::middlebury2005::{DisparityUnits, load_with, read_disparity, size_class};
use crate::scene::Scene;
use std::path::Path;

/// The winning reading's warp error must be below this fraction of the losing one's.
pub const MAX_ERROR_RATIO: f64 = 0.7;
/// Fewest GT pixels (valid under both readings) the photometric test needs.
pub const MIN_TEST_PIXELS: usize = 1000;

/// Loads a set whose disparities and `dmin` are in full-size pixels (`--format middlebury2006`).
pub fn load(dir: &Path) -> Result<Scene> {
    load_with(dir, DisparityUnits::FullSizePixels, "middlebury2006")
}

/// Outcome of the photometric test of [`disparity_evidence`].
#[derive(Clone, Copy, Debug)]
pub struct UnitsEvidence {
    /// Size class of the images (1, 1/2, 1/3).
    pub size_class: f64,
    /// Mean |I₁ − I₅(warped)| reading the stored values as image pixels (2005 convention).
    pub mae_image_pixels: f64,
    /// The same reading them as full-size pixels (2006 convention).
    pub mae_full_size: f64,
    /// Mean |I₁ − I₅| without warp, over the same pixels.
    pub mae_identity: f64,
    /// Pixels in each mean (valid GT landing inside the other view under both readings).
    pub pixels: usize,
}

impl UnitsEvidence {
    /// The reading with clearly lower error, or `None` when neither wins by [`MAX_ERROR_RATIO`].
    pub fn verdict(&self) -> Option<DisparityUnits> {
        let (a, b) = (self.mae_image_pixels, self.mae_full_size);
        if a < MAX_ERROR_RATIO * b {
            Some(DisparityUnits::ImagePixels)
        } else if b < MAX_ERROR_RATIO * a {
            Some(DisparityUnits::FullSizePixels)
        } else {
            None
        }
    }
}

/// Warps view 5 onto view 1 through `disp1.png` (or view 1 onto view 5 through `disp5.png`
/// when `disp1.png` is absent) under both disparity units. `None` for full-size images,
/// where the two readings coincide.
pub fn disparity_evidence(dir: &Path) -> Result<Option<UnitsEvidence>> {
    let (ref_k, src_k, sign) = if dir.join("disp1.png").is_file() {
        (1, 5, -1.0)
    } else if dir.join("disp5.png").is_file() {
        (5, 1, 1.0)
    } else {
        return Err(Error::invalid(
            dir,
            "Middlebury set without disp1.png or disp5.png: cannot tell whether its disparities \
             are in full-size pixels (name --format middlebury2005 or --format middlebury2006)",
        ));
    };
    let ref_path = dir.join(format!("view{ref_k}.png"));
    let (width, _) = image::image_dimensions(&ref_path).map_err(|e| Error::image(&ref_path, e))?;
    let s = size_class(width as usize);
    if s == 1.0 {
        return Ok(None);
    }
    let (reference, _) = GrayImage::load(&ref_path)?;
    let (w, h) = (reference.width, reference.height);
    let src_path = dir.join(format!("view{src_k}.png"));
    let (source, _) = GrayImage::load(&src_path)?;
    if (source.width, source.height) != (w, h) {
        return Err(Error::invalid(
            &src_path,
            format!("image is {}×{}, view {ref_k} is {w}×{h}", source.width, source.height),
        ));
    }
    let stored = read_disparity(&dir.join(format!("disp{ref_k}.png")), w, h)?;
    let (mut e_img, mut e_full, mut e_id, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for y in 0..h {
        for x in 0..w {
            let v = stored[y * w + x] as f64;
            if v == 0.0 {
                continue;
            }
            let xs_img = x as f64 + sign * v;
            let xs_full = x as f64 + sign * v * s;
            let (Some(a), Some(b)) = (source.sample(xs_img, y as f64), source.sample(xs_full, y as f64)) else {
                continue;
            };
            let i = reference.get(x, y);
            e_img += (i - a).abs() as f64;
            e_full += (i - b).abs() as f64;
            e_id += (i - source.get(x, y)).abs() as f64;
            n += 1;
        }
    }
    if n < MIN_TEST_PIXELS {
        return Err(Error::invalid(
            dir,
            format!(
                "only {n} GT pixels of view {ref_k} land in view {src_k}: cannot tell whether the \
                 disparities are in full-size pixels (name --format middlebury2005 or --format middlebury2006)"
            ),
        ));
    }
    let m = n as f64;
    Ok(Some(UnitsEvidence {
        size_class: s,
        mae_image_pixels: e_img / m,
        mae_full_size: e_full / m,
        mae_identity: e_id / m,
        pixels: n,
    }))
}

/// The disparity units of the Middlebury set in `dir`, from [`disparity_evidence`]; an error
/// naming the folder and suggesting `--format` when the test is ambiguous.
pub fn detect_units(dir: &Path) -> Result<DisparityUnits> {
    let Some(e) = disparity_evidence(dir)? else {
        return Ok(DisparityUnits::ImagePixels);
    };
    e.verdict().ok_or_else(|| {
        Error::invalid(
            dir,
            format!(
                "cannot tell whether this Middlebury set stores disparities in image pixels \
                 (2005 release: warp error {:.1}) or in full-size pixels (2006 copies: warp \
                 error {:.1}, {} pixels); name one with --format middlebury2005 or --format middlebury2006",
                e.mae_image_pixels, e.mae_full_size, e.pixels
            ),
        )
    })
}
