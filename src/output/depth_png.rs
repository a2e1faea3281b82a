//! Colourised depth: Turbo over inverse depth across the swept range (near = dark red, far =
//! blue, uniform in disparity like the planes), black where there is no depth. Turbo's
//! near-black first 8 % is skipped so the far end stays distinguishable from "no depth".

use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;
use crate::output::colormap::turbo;
use crate::scene::DepthRange;
use std::path::Path;

pub fn colorize_depth(depth: &DepthMap, range: DepthRange) -> image::RgbImage {
    let (inv_near, inv_far) = (1.0 / range.min, 1.0 / range.max);
    image::RgbImage::from_fn(depth.width as u32, depth.height as u32, |x, y| {
        let d = depth.get(x as usize, y as usize);
        if !DepthMap::is_valid(d) {
            return image::Rgb([0, 0, 0]);
        }
        let t = ((1.0 / d as f64 - inv_far) / (inv_near - inv_far)) as f32;
        image::Rgb(turbo(0.08 + 0.92 * t))
    })
}

/// Encodes `img` as PNG and writes it atomically.
pub fn write_png(path: &Path, img: &image::RgbImage) -> Result<()> {
    write_bytes_atomic(path, &encode_png(path, img)?)
}

pub fn encode_png(path: &Path, img: &image::RgbImage) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| Error::image(path, e))?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn near_is_red_far_is_blue_unknown_black() {
        let d = DepthMap::from_vec(3, 1, vec![1.0, 4.0, 0.0]);
        let img = colorize_depth(&d, DepthRange::new(1.0, 4.0).unwrap());
        let (near, far) = (img.get_pixel(0, 0).0, img.get_pixel(1, 0).0);
        assert!(near[0] > near[2] && far[2] > far[0], "{near:?} {far:?}");
        assert_eq!(img.get_pixel(2, 0).0, [0, 0, 0]);
    }
}
