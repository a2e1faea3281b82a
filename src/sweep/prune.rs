//! Plane candidates for a cascade: a cheap cost (ZNCC) swept over every plane keeps, per
//! pixel, the K planes it likes best; an expensive cost then scores only what the pixels
//! nominated (the learned cost adds their direct neighbours, so that the parabola refinement
//! of a winner still has both sides). Memory is W·H·K, never the cost volume.

use crate::error::{Error, Result};
use crate::sweep::cost::{PlaneCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;
use rayon::prelude::*;

const NONE: u32 = u32::MAX;

/// Each pixel's K lowest-cost planes under one cost.
#[derive(Clone, Debug)]
pub struct PlaneCandidates {
    pub width: usize,
    pub height: usize,
    /// K.
    pub keep: usize,
    /// Plane indices, K per pixel, lowest cost first; `u32::MAX` where fewer than K planes
    /// had a finite cost.  // [W·H, K]
    planes: Vec<u32>,
}

impl PlaneCandidates {
    /// Sweeps `cost` over all planes (in parallel where it allows concurrent calls) and keeps
    /// each pixel's `keep` best planes.
    pub fn from_cost(
        cost: &dyn PlaneCost,
        views: &SweepViews,
        depth_planes: &DepthPlanes,
        keep: usize,
    ) -> Result<Self> {
        if keep == 0 {
            return Err(Error::config("a cascade must keep at least 1 plane per pixel"));
        }
        let (w, h) = (views.reference.image.width, views.reference.image.height);
        let pixels = w * h;
        let n = depth_planes.len();
        let prepared = cost.prepare(views, depth_planes)?;
        let per_call = cost.planes_per_call().max(1);
        let calls = if cost.concurrent_calls() {
            rayon::current_num_threads().max(1)
        } else {
            1
        };
        let chunk = (per_call * calls).min(n.max(1));
        let mut best_cost = vec![f32::INFINITY; pixels * keep]; // [W·H, K], ascending
        let mut best_plane = vec![NONE; pixels * keep]; // [W·H, K]
        let mut buf = vec![0f32; chunk * pixels]; // [chunk, W·H]
        let mut start = 0;
        while start < n {
            let end = (start + chunk).min(n);
            let buf = &mut buf[..(end - start) * pixels];
            let run = |(i, out): (usize, &mut [f32])| {
                let first = start + i * per_call;
                prepared.cost_planes(first..first + out.len() / pixels, out)
            };
            if cost.concurrent_calls() {
                buf.par_chunks_mut(per_call * pixels).enumerate().try_for_each(run)?;
            } else {
                buf.chunks_mut(per_call * pixels).enumerate().try_for_each(run)?;
            }
            // Fold the chunk into the per-pixel top K, in parallel over pixel ranges.
            const ROWS: usize = 4096;
            let slices: &[f32] = buf;
            best_cost
                .par_chunks_mut(ROWS * keep)
                .zip(best_plane.par_chunks_mut(ROWS * keep))
                .enumerate()
                .for_each(|(c, (bc, bp))| {
                    let first_pixel = c * ROWS;
                    for (i, (costs, planes)) in bc.chunks_exact_mut(keep).zip(bp.chunks_exact_mut(keep)).enumerate() {
                        for p in start..end {
                            let v = slices[(p - start) * pixels + first_pixel + i];
                            // NaN and INFINITY never enter.
                            if v < costs[keep - 1] {
                                let mut j = keep - 1;
                                while j > 0 && costs[j - 1] > v {
                                    costs[j] = costs[j - 1];
                                    planes[j] = planes[j - 1];
                                    j -= 1;
                                }
                                costs[j] = v;
                                planes[j] = p as u32;
                            }
                        }
                    }
                });
            start = end;
        }
        Ok(PlaneCandidates {
            width: w,
            height: h,
            keep,
            planes: best_plane,
        })
    }

    /// The candidate planes of pixel (x, y), best first.
    pub fn of_pixel(&self, x: usize, y: usize) -> impl Iterator<Item = usize> + '_ {
        let i = (y * self.width + x) * self.keep;
        self.planes[i..i + self.keep]
            .iter()
            .take_while(|&&p| p != NONE)
            .map(|&p| p as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{DepthRange, View};
    use crate::sweep::cost::PreparedCost;

    /// Cost |p − target(x)| (INFINITY in column 0): each pixel's best planes are its target
    /// and then alternately its neighbours.
    struct Distance;

    impl PlaneCost for Distance {
        fn name(&self) -> String {
            "distance".into()
        }
        fn concurrent_calls(&self) -> bool {
            true
        }
        fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, _: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
            Ok(Box::new(views.reference.image.width))
        }
    }

    impl PreparedCost for usize {
        fn cost_planes(&self, planes: std::ops::Range<usize>, out: &mut [f32]) -> Result<()> {
            let w = *self;
            for (p, plane) in planes.zip(out.chunks_exact_mut(w)) {
                for (x, c) in plane.iter_mut().enumerate() {
                    let target = 2 * x + 1;
                    *c = if x == 0 {
                        f32::INFINITY
                    } else {
                        (p as f32 - target as f32).abs() + 0.01 * p as f32
                    };
                }
            }
            Ok(())
        }
    }

    #[test]
    fn keeps_the_k_lowest_planes_per_pixel_in_order() {
        let view = View::blank(6, 1);
        let views = SweepViews {
            reference: &view,
            sources: vec![&view],
        };
        let planes = DepthPlanes::new(DepthRange::new(1.0, 2.0).unwrap(), 16).unwrap();
        let c = PlaneCandidates::from_cost(&Distance, &views, &planes, 3).unwrap();
        assert_eq!(c.of_pixel(0, 0).count(), 0, "no finite cost, no candidate");
        assert_eq!(c.of_pixel(1, 0).collect::<Vec<_>>(), [3, 2, 4]);
        assert_eq!(c.of_pixel(5, 0).collect::<Vec<_>>(), [11, 10, 12]);
        assert!(PlaneCandidates::from_cost(&Distance, &views, &planes, 0).is_err());
    }
}
