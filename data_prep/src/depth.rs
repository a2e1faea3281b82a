//! A borrowed dense depth map (camera z, 0 or non-finite = unknown), the form in which mpsim
//! hands its `DepthMap`s to data_prep.

use crate::error::{PrepResult, invalid};

#[derive(Clone, Copy, Debug)]
pub struct DepthImage<'a> {
    pub width: usize,
    pub height: usize,
    /// Row-major, `width · height` values.
    pub data: &'a [f32],
}

impl<'a> DepthImage<'a> {
    pub fn new(width: usize, height: usize, data: &'a [f32]) -> PrepResult<Self> {
        if data.len() != width * height {
            return invalid(format!(
                "depth map has {} values, {width}×{height} needs {}",
                data.len(),
                width * height
            ));
        }
        Ok(DepthImage { width, height, data })
    }

    /// Valid depth at integer pixel (x, y), None when unknown or outside.
    #[inline]
    pub fn get(&self, x: i64, y: i64) -> Option<f32> {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return None;
        }
        let v = self.data[y as usize * self.width + x as usize];
        (v.is_finite() && v > 0.0).then_some(v)
    }

    /// Valid depth at the pixel nearest to (x, y) (pixel-centre convention).
    #[inline]
    pub fn nearest(&self, x: f64, y: f64) -> Option<f32> {
        self.get(x.round() as i64, y.round() as i64)
    }
}
