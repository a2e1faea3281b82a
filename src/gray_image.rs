//! Single-channel f32 image, grey values on the 0–255 scale, row-major.

use crate::error::{Error, Result};
use std::path::Path;

#[derive(Clone, Debug, PartialEq)]
pub struct GrayImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl GrayImage {
    pub fn new(width: usize, height: usize) -> Self {
        GrayImage {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    pub fn from_vec(width: usize, height: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), width * height, "GrayImage::from_vec: size mismatch");
        GrayImage { width, height, data }
    }

    #[inline]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear sample at a sub-pixel position (pixel-centre convention). `None` outside the
    /// image: out-of-image samples are invalid, never clamped or wrapped.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f64 && y <= (self.height - 1) as f64) {
            return None;
        }
        let x0 = (x.floor() as usize).min(self.width.saturating_sub(2));
        let y0 = (y.floor() as usize).min(self.height.saturating_sub(2));
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let a = self.get(x0, y0);
        let b = self.get(x1, y0);
        let c = self.get(x0, y1);
        let d = self.get(x1, y1);
        Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy)
    }

    /// Rec. 601 luma of an RGB image.
    pub fn from_rgb(rgb: &image::RgbImage) -> Self {
        let (w, h) = rgb.dimensions();
        let data = rgb
            .pixels()
            .map(|p| 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32)
            .collect();
        GrayImage {
            width: w as usize,
            height: h as usize,
            data,
        }
    }

    /// Resamples by `s` with area averaging for s < 1 (bilinear otherwise), consistent with
    /// [`crate::camera::Camera::scaled`].
    pub fn scaled(&self, s: f64) -> GrayImage {
        let w = ((self.width as f64 * s).round() as usize).max(1);
        let h = ((self.height as f64 * s).round() as usize).max(1);
        let mut out = GrayImage::new(w, h);
        let inv = 1.0 / s;
        for y in 0..h {
            for x in 0..w {
                // Source footprint of output pixel (x, y) in source pixel-edge coordinates.
                let (sx0, sx1) = (x as f64 * inv, (x + 1) as f64 * inv);
                let (sy0, sy1) = (y as f64 * inv, (y + 1) as f64 * inv);
                out.data[y * w + x] = if s < 1.0 {
                    area_mean(self, sx0, sx1, sy0, sy1)
                } else {
                    self.sample(
                        ((sx0 + sx1) * 0.5 - 0.5).clamp(0.0, (self.width - 1) as f64),
                        ((sy0 + sy1) * 0.5 - 0.5).clamp(0.0, (self.height - 1) as f64),
                    )
                    .unwrap_or(0.0)
                };
            }
        }
        out
    }

    /// Loads any image file `image` can decode and converts it to grey.
    pub fn load(path: &Path) -> Result<(GrayImage, image::RgbImage)> {
        let img = open_image(path)?;
        let rgb = img.to_rgb8();
        Ok((GrayImage::from_rgb(&rgb), rgb))
    }
}

/// Decodes an image file (format from its content, else its extension), refusing incomplete
/// data: `image` decodes a truncated JPEG "successfully" with the missing rows grey (its
/// decoder runs in lenient mode), so a JPEG must be complete ([`check_jpeg_complete`]).
pub fn open_image(path: &Path) -> Result<image::DynamicImage> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let format = image::guess_format(&bytes)
        .ok()
        .or_else(|| image::ImageFormat::from_path(path).ok())
        .ok_or_else(|| Error::invalid(path, "not an image file this build can read (PNG, JPEG, PNM)"))?;
    if format == image::ImageFormat::Jpeg {
        check_jpeg_complete(path, &bytes)?;
    }
    let mut reader = image::ImageReader::new(std::io::Cursor::new(&bytes));
    reader.set_format(format);
    reader.decode().map_err(|e| Error::image(path, e))
}

/// A JPEG is complete when its last scan is followed by the end-of-image marker: inside
/// entropy-coded data a 0xFF byte is always followed by 0x00 or a restart marker, so FF D9
/// after the last start-of-scan (FF DA) means the scan data ended; a cut file has none there.
/// (Bytes after the EOI marker — padding, a camera's trailer, an appended image — are fine.)
fn check_jpeg_complete(path: &Path, bytes: &[u8]) -> Result<()> {
    let marker = |m: u8| move |w: &[u8]| w[0] == 0xFF && w[1] == m;
    let last_scan = bytes.windows(2).rposition(marker(0xDA));
    let complete = last_scan.is_some_and(|sos| bytes[sos..].windows(2).any(marker(0xD9)));
    if !complete {
        return Err(Error::invalid(
            path,
            format!(
                "truncated JPEG: no end-of-image marker after the {} ({} bytes)",
                if last_scan.is_some() {
                    "last scan's data"
                } else {
                    "headers (no scan at all)"
                },
                bytes.len()
            ),
        ));
    }
    Ok(())
}

fn area_mean(img: &GrayImage, x0: f64, x1: f64, y0: f64, y1: f64) -> f32 {
    let mut acc = 0.0f64;
    let mut wsum = 0.0f64;
    let mut yy = y0.floor() as usize;
    while (yy as f64) < y1 && yy < img.height {
        let wy = (y1.min(yy as f64 + 1.0) - y0.max(yy as f64)).max(0.0);
        let mut xx = x0.floor() as usize;
        while (xx as f64) < x1 && xx < img.width {
            let wx = (x1.min(xx as f64 + 1.0) - x0.max(xx as f64)).max(0.0);
            acc += (wx * wy) * img.get(xx, yy) as f64;
            wsum += wx * wy;
            xx += 1;
        }
        yy += 1;
    }
    if wsum > 0.0 { (acc / wsum) as f32 } else { 0.0 }
}

/// Resamples an RGB image by `s` the same way as [`GrayImage::scaled`] (per channel).
pub fn scale_rgb(rgb: &image::RgbImage, s: f64) -> image::RgbImage {
    if (s - 1.0).abs() < 1e-12 {
        return rgb.clone();
    }
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let channels: Vec<GrayImage> = (0..3)
        .map(|c| GrayImage::from_vec(w, h, rgb.pixels().map(|p| p[c] as f32).collect()).scaled(s))
        .collect();
    let (ow, oh) = (channels[0].width, channels[0].height);
    image::RgbImage::from_fn(ow as u32, oh as u32, |x, y| {
        let i = y as usize * ow + x as usize;
        image::Rgb([0, 1, 2].map(|c| channels[c].data[i].round().clamp(0.0, 255.0) as u8))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_is_exact_on_a_linear_ramp_and_invalid_outside() {
        let img = GrayImage::from_vec(
            4,
            3,
            (0..12).map(|i| (i % 4) as f32 * 2.0 + (i / 4) as f32 * 10.0).collect(),
        );
        assert!((img.sample(1.25, 0.5).unwrap() - (2.5 + 5.0)).abs() < 1e-5);
        assert!((img.sample(3.0, 2.0).unwrap() - 26.0).abs() < 1e-5);
        assert!(img.sample(-0.01, 1.0).is_none());
        assert!(img.sample(3.01, 1.0).is_none());
    }

    #[test]
    fn half_scale_averages_2x2_blocks() {
        let img = GrayImage::from_vec(4, 2, vec![0.0, 2.0, 4.0, 6.0, 2.0, 4.0, 6.0, 8.0]);
        let h = img.scaled(0.5);
        assert_eq!((h.width, h.height), (2, 1));
        assert!((h.data[0] - 2.0).abs() < 1e-6 && (h.data[1] - 6.0).abs() < 1e-6);
    }
}
