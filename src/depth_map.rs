//! Dense per-pixel depth (camera z, in the scene's unit). A value is valid when it is finite
//! and > 0; 0 marks "unknown", the convention of COLMAP's and MVSNet's depth maps.

#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl DepthMap {
    pub fn new(width: usize, height: usize) -> Self {
        DepthMap {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    pub fn from_vec(width: usize, height: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), width * height, "DepthMap::from_vec: size mismatch");
        DepthMap { width, height, data }
    }

    #[inline]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    #[inline]
    pub fn is_valid(v: f32) -> bool {
        v.is_finite() && v > 0.0
    }

    pub fn valid_count(&self) -> usize {
        self.data.iter().filter(|v| Self::is_valid(**v)).count()
    }

    /// Multiplies every valid depth by `f` (a depth-scale change; unknown pixels stay unknown).
    pub fn multiply(&mut self, f: f32) {
        self.data
            .iter_mut()
            .filter(|d| Self::is_valid(**d))
            .for_each(|d| *d *= f);
    }

    /// Resamples to `s`× resolution by nearest valid value of the source footprint's centre
    /// (no averaging across depth discontinuities), consistent with `Camera::scaled`.
    pub fn scaled(&self, s: f64) -> DepthMap {
        let w = ((self.width as f64 * s).round() as usize).max(1);
        let h = ((self.height as f64 * s).round() as usize).max(1);
        let mut out = DepthMap::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let sx = (((x as f64 + 0.5) / s - 0.5).round().max(0.0) as usize).min(self.width - 1);
                let sy = (((y as f64 + 0.5) / s - 0.5).round().max(0.0) as usize).min(self.height - 1);
                out.data[y * w + x] = self.get(sx, sy);
            }
        }
        out
    }
}
