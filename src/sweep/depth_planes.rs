//! Fronto-parallel depth planes sampled uniformly in inverse depth (i.e. uniformly in
//! disparity), ordered near → far.

use crate::scene::DepthRange;

#[derive(Clone, Debug, PartialEq)]
pub struct DepthPlanes {
    inv_near: f64,
    inv_far: f64,
    count: usize,
}

impl DepthPlanes {
    /// `count` ≥ 2 planes from `range.min` (plane 0) to `range.max` (plane count−1).
    pub fn new(range: DepthRange, count: usize) -> Result<Self, String> {
        if count < 2 {
            return Err(format!("need at least 2 depth planes, got {count}"));
        }
        Ok(DepthPlanes {
            inv_near: 1.0 / range.min,
            inv_far: 1.0 / range.max,
            count,
        })
    }

    pub fn len(&self) -> usize {
        self.count
    }

    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Inverse-depth spacing between neighbouring planes.
    pub fn inverse_step(&self) -> f64 {
        (self.inv_near - self.inv_far) / (self.count - 1) as f64
    }

    /// Inverse depth at a (possibly fractional) plane index.
    pub fn inverse_depth_at(&self, index: f64) -> f64 {
        self.inv_near - index * self.inverse_step()
    }

    /// Depth of plane `i`.
    pub fn depth(&self, i: usize) -> f64 {
        1.0 / self.inverse_depth_at(i as f64)
    }

    /// Depth at a fractional plane index (sub-plane refinement happens in inverse depth).
    pub fn depth_at(&self, index: f64) -> f64 {
        1.0 / self.inverse_depth_at(index)
    }

    /// Fractional plane index of a depth (may lie outside 0..len−1).
    pub fn index_of(&self, depth: f64) -> f64 {
        (self.inv_near - 1.0 / depth) / self.inverse_step()
    }

    pub fn range(&self) -> DepthRange {
        DepthRange {
            min: 1.0 / self.inv_near,
            max: 1.0 / self.inv_far,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planes_are_uniform_in_inverse_depth() {
        let p = DepthPlanes::new(DepthRange::new(1.0, 4.0).unwrap(), 4).unwrap();
        assert!((p.depth(0) - 1.0).abs() < 1e-12 && (p.depth(3) - 4.0).abs() < 1e-12);
        let d: Vec<f64> = (0..4).map(|i| 1.0 / p.depth(i)).collect();
        assert!(((d[0] - d[1]) - (d[2] - d[3])).abs() < 1e-12);
        assert!((p.index_of(p.depth_at(1.37)) - 1.37).abs() < 1e-9);
    }
}
