//! A weighted sum of two plane costs, `primary + weight · secondary` (`--blend-zncc W`: the
//! learned cost plus W × a small-window ZNCC with pairwise consensus).
//!
//! Why: the two costs fail in different places. ZNCC with a small window keeps depth edges
//! sharp on Middlebury, where the learned network's 11×11 support blurs them, while the
//! network separates the near-miss planes a plain ZNCC 9×9 confuses; on the held-out scenes
//! the sum beats the learned cost alone everywhere (docs/results.md). The sum is taken per
//! pixel and plane before the sweep's box filter and winner search, so a plane the cascade did
//! not score (`+∞` in the primary) stays unscored. The secondary is computed on every plane
//! and pixel, scored or not, i.e. one ZNCC depth map's work: +11–13 % on the `--prune 16`
//! cascade (bundled Art sample: 10.8–11.0 s → 11.9–12.4 s; bad-2 27.80 → 26.12 %).

use crate::error::{Error, Result};
use crate::sweep::cost::{PlaneCost, PreparedCost, SweepViews};
use crate::sweep::cost_filter::box_filter_plane;
use crate::sweep::depth_planes::DepthPlanes;
use std::ops::Range;

/// `primary + weight · secondary`, plane by plane.
pub struct BlendedCost {
    primary: Box<dyn PlaneCost>,
    secondary: Box<dyn PlaneCost>,
    weight: f32,
    /// Box filters of the two terms, applied here before the sum (`--blend-box M`: the
    /// learned term keeps `--box-filter N`, ZNCC gets M); None: the sweep filters the sum.
    filters: Option<(usize, usize)>,
}

impl BlendedCost {
    /// Fails unless `weight` is finite and positive (0 would be the primary alone: leave the
    /// blend out instead).
    pub fn new(primary: Box<dyn PlaneCost>, secondary: Box<dyn PlaneCost>, weight: f32) -> Result<Self> {
        if !(weight.is_finite() && weight > 0.0) {
            return Err(Error::config(format!(
                "a blend weight must be a positive number, got {weight}"
            )));
        }
        Ok(BlendedCost {
            primary,
            secondary,
            weight,
            filters: None,
        })
    }

    /// Box-filters each term on its own before the sum: the primary with side `primary_box`,
    /// the secondary with `secondary_box` (≤ 1: unfiltered). The sweep must then not filter the
    /// sum again (`--blend-box` sets its box filter to none).
    ///
    /// Why: on textured Middlebury scenes ZNCC's best box is 5 and the network's 9; one box for
    /// the sum makes one of the two terms pay.
    pub fn with_filters(mut self, primary_box: usize, secondary_box: usize) -> Self {
        self.filters = Some((primary_box, secondary_box));
        self
    }
}

impl PlaneCost for BlendedCost {
    fn name(&self) -> String {
        match self.filters {
            None => format!("{}+{}·{}", self.primary.name(), self.weight, self.secondary.name()),
            Some((a, b)) => format!(
                "box{a}({})+{}·box{b}({})",
                self.primary.name(),
                self.weight,
                self.secondary.name()
            ),
        }
    }

    fn planes_per_call(&self) -> usize {
        self.primary.planes_per_call()
    }

    fn concurrent_calls(&self) -> bool {
        self.primary.concurrent_calls() && self.secondary.concurrent_calls()
    }

    fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, planes: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
        Ok(Box::new(PreparedBlend {
            primary: self.primary.prepare(views, planes)?,
            secondary: self.secondary.prepare(views, planes)?,
            secondary_parallel: self.secondary.concurrent_calls(),
            width: views.reference.image.width,
            pixels: views.reference.image.width * views.reference.image.height,
            weight: self.weight,
            filters: self.filters,
        }))
    }
}

struct PreparedBlend<'a> {
    primary: Box<dyn PreparedCost + 'a>,
    secondary: Box<dyn PreparedCost + 'a>,
    /// Whether the secondary may be called on several planes at once (a pairwise cost): its
    /// planes then run in parallel, after the primary (which parallelises inside its call).
    secondary_parallel: bool,
    width: usize,
    pixels: usize,
    weight: f32,
    filters: Option<(usize, usize)>,
}

impl PreparedCost for PreparedBlend<'_> {
    fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()> {
        use rayon::prelude::*;
        self.primary.cost_planes(planes.clone(), out)?;
        let mut second = vec![0f32; out.len()]; // [planes, W·H]
        if self.secondary_parallel && self.pixels > 0 {
            second
                .par_chunks_mut(self.pixels)
                .zip(planes.clone().into_par_iter())
                .try_for_each(|(slice, p)| self.secondary.cost_planes(p..p + 1, slice))?;
        } else {
            self.secondary.cost_planes(planes, &mut second)?;
        }
        if let Some((a, b)) = self.filters {
            let (width, height) = (self.width, self.pixels / self.width.max(1));
            out.par_chunks_mut(self.pixels.max(1))
                .zip(second.par_chunks_mut(self.pixels.max(1)))
                .for_each(|(p, s)| {
                    box_filter_plane(p, width, height, a);
                    box_filter_plane(s, width, height, b);
                });
        }
        let w = self.weight;
        // +∞ + finite stays +∞ (an unscored plane stays unscored); a secondary +∞ (the pixel
        // warps outside every source) also removes the plane, as it would on its own.
        out.par_iter_mut().zip(&second).for_each(|(o, &s)| *o += w * s);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{DepthRange, View};

    /// A cost that is the same constant at every pixel of plane p: `offset + p`.
    struct Constant(f32, bool);
    impl PlaneCost for Constant {
        fn name(&self) -> String {
            format!("c{}", self.0)
        }
        fn concurrent_calls(&self) -> bool {
            self.1
        }
        fn prepare<'a>(&'a self, _: &'a SweepViews<'a>, _: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
            Ok(Box::new(PreparedConstant(self.0)))
        }
    }
    struct PreparedConstant(f32);
    impl PreparedCost for PreparedConstant {
        fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()> {
            let per = out.len() / planes.len();
            for (i, p) in planes.enumerate() {
                let v = if self.0.is_infinite() {
                    self.0
                } else {
                    self.0 + p as f32
                };
                out[i * per..(i + 1) * per].fill(v);
            }
            Ok(())
        }
    }

    #[test]
    fn adds_the_weighted_secondary_and_keeps_unscored_planes_unscored() {
        let reference = View::blank(4, 3);
        let views = SweepViews {
            reference: &reference,
            sources: vec![&reference],
        };
        let planes = DepthPlanes::new(DepthRange::new(1.0, 2.0).unwrap(), 4).unwrap();
        for parallel in [false, true] {
            let blend =
                BlendedCost::new(Box::new(Constant(1.0, false)), Box::new(Constant(10.0, parallel)), 0.5).unwrap();
            let mut out = vec![0f32; 2 * 12];
            blend.cost_planes(&views, &planes, 1..3, &mut out).unwrap();
            // plane 1: (1 + 1) + 0.5·(10 + 1) = 7.5; plane 2: 3 + 0.5·12 = 9
            assert!(out[..12].iter().all(|&v| v == 7.5), "{out:?}");
            assert!(out[12..].iter().all(|&v| v == 9.0), "{out:?}");
            assert_eq!(blend.name(), "c1+0.5·c10");
        }
        let blend = BlendedCost::new(
            Box::new(Constant(f32::INFINITY, false)),
            Box::new(Constant(1.0, true)),
            2.0,
        )
        .unwrap();
        let mut out = vec![0f32; 12];
        blend.cost_planes(&views, &planes, 0..1, &mut out).unwrap();
        assert!(out.iter().all(|v| *v == f32::INFINITY));
    }

    #[test]
    fn refuses_a_weight_that_is_not_positive() {
        for w in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            let err = BlendedCost::new(Box::new(Constant(0.0, false)), Box::new(Constant(0.0, false)), w)
                .err()
                .unwrap();
            assert!(err.to_string().contains("blend weight"), "{err}");
        }
    }
}
