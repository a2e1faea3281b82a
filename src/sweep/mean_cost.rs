//! The mean of several plane costs, plane by plane (`--mirror-average`: the learned cost and
//! its mirrored network's; any ensemble of costs on the same views).
//!
//! Why a mean and not a sum: a `--blend-zncc W` around it then keeps its meaning, W × ZNCC
//! against one network's worth of cost. A plane one member did not score (`+∞`, a cascade's
//! unscored plane or a pixel that warps outside every source) stays unscored.

use crate::error::{Error, Result};
use crate::sweep::cost::{PlaneCost, PreparedCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;
use std::ops::Range;

/// `(c₁ + … + c_k) / k`, plane by plane.
pub struct MeanCost {
    members: Vec<Box<dyn PlaneCost>>,
}

impl MeanCost {
    /// Fails for no members.
    pub fn new(members: Vec<Box<dyn PlaneCost>>) -> Result<Self> {
        if members.is_empty() {
            return Err(Error::config("a mean of costs needs at least one cost"));
        }
        Ok(MeanCost { members })
    }
}

impl PlaneCost for MeanCost {
    fn name(&self) -> String {
        let names: Vec<String> = self.members.iter().map(|m| m.name()).collect();
        format!("mean({})", names.join(","))
    }

    fn planes_per_call(&self) -> usize {
        self.members[0].planes_per_call()
    }

    fn concurrent_calls(&self) -> bool {
        self.members.iter().all(|m| m.concurrent_calls())
    }

    fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, planes: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
        let members = self
            .members
            .iter()
            .map(|m| m.prepare(views, planes))
            .collect::<Result<Vec<_>>>()?;
        Ok(Box::new(PreparedMean { members }))
    }
}

struct PreparedMean<'a> {
    members: Vec<Box<dyn PreparedCost + 'a>>,
}

impl PreparedCost for PreparedMean<'_> {
    fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()> {
        use rayon::prelude::*;
        let (first, rest) = self.members.split_first().expect("MeanCost::new refuses no members");
        first.cost_planes(planes.clone(), out)?;
        if rest.is_empty() {
            return Ok(());
        }
        let mut other = vec![0f32; out.len()]; // [planes, W·H]
        for member in rest {
            member.cost_planes(planes.clone(), &mut other)?;
            out.par_iter_mut().zip(&other).for_each(|(o, &c)| *o += c);
        }
        let inv = 1.0 / self.members.len() as f32;
        out.par_iter_mut().for_each(|o| *o *= inv);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{DepthRange, View};

    /// The same value at every pixel of plane p: `offset + scale · p`.
    struct Ramp(f32, f32);
    impl PlaneCost for Ramp {
        fn name(&self) -> String {
            format!("r{}", self.0)
        }
        fn prepare<'a>(&'a self, _: &'a SweepViews<'a>, _: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
            Ok(Box::new(PreparedRamp(self.0, self.1)))
        }
    }
    struct PreparedRamp(f32, f32);
    impl PreparedCost for PreparedRamp {
        fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()> {
            let per = out.len() / planes.len();
            for (i, p) in planes.enumerate() {
                out[i * per..(i + 1) * per].fill(self.0 + self.1 * p as f32);
            }
            Ok(())
        }
    }

    #[test]
    fn averages_its_members_and_keeps_unscored_planes_unscored() {
        let reference = View::blank(4, 3);
        let views = SweepViews {
            reference: &reference,
            sources: vec![&reference],
        };
        let planes = DepthPlanes::new(DepthRange::new(1.0, 2.0).unwrap(), 4).unwrap();
        let mean = MeanCost::new(vec![Box::new(Ramp(1.0, 1.0)), Box::new(Ramp(3.0, 3.0))]).unwrap();
        assert_eq!(mean.name(), "mean(r1,r3)");
        let mut out = vec![0f32; 2 * 12];
        mean.cost_planes(&views, &planes, 1..3, &mut out).unwrap();
        // plane 1: (2 + 6) / 2 = 4; plane 2: (3 + 9) / 2 = 6
        assert!(out[..12].iter().all(|&v| v == 4.0), "{out:?}");
        assert!(out[12..].iter().all(|&v| v == 6.0), "{out:?}");

        let mean = MeanCost::new(vec![Box::new(Ramp(0.0, 1.0)), Box::new(Ramp(f32::INFINITY, 0.0))]).unwrap();
        let mut out = vec![0f32; 12];
        mean.cost_planes(&views, &planes, 2..3, &mut out).unwrap();
        assert!(out.iter().all(|v| *v == f32::INFINITY));
        assert!(MeanCost::new(Vec::new()).is_err());
    }
}
