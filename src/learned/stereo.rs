//! The learned 2-view "stereo" mode of the paper's Table 1: the mean-fusion network scores each
//! (reference, source) pair on its own and the classic consensus (mean or best-K) combines the
//! pairs, exactly as for SAD and ZNCC. It isolates what the n-view fusion adds over pairwise use.
//!
//! On the host engine the reference branch runs once per tile for all pairs and planes (the
//! pairs share it) and the pairs are combined per pixel through the classic consensus code.

use crate::error::{Error, Result};
use crate::learned::inference::{Grouping, LearnedCost};
use crate::sweep::consensus::Consensus;
use crate::sweep::cost::{PlaneCost, PreparedCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;
use rayon::prelude::*;
use std::ops::Range;

pub struct LearnedStereo {
    pair: LearnedCost,
    consensus: Consensus,
}

impl LearnedStereo {
    /// Fails unless the model accepts 2 views (mean fusion, or concat trained on 2).
    pub fn new(pair: LearnedCost, consensus: Consensus) -> Result<Self> {
        let cfg = pair.config();
        if !(cfg.fusion.any_views() || cfg.views == 2) {
            return Err(Error::config(format!(
                "the 2-view stereo mode needs a mean-fusion model (or one trained on 2 views); this one is {} for {} views",
                cfg.fusion, cfg.views
            )));
        }
        Ok(LearnedStereo { pair, consensus })
    }
}

impl PlaneCost for LearnedStereo {
    fn name(&self) -> String {
        match self.pair.options().cascade {
            Some(c) => format!("learned-stereo-{}-prune{}", self.consensus, c.keep),
            None => format!("learned-stereo-{}", self.consensus),
        }
    }

    fn planes_per_call(&self) -> usize {
        self.pair.planes_per_call()
    }

    fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, planes: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
        if self.pair.host_engine() {
            return Ok(Box::new(self.pair.prepare_host(
                views,
                planes,
                Some(Grouping {
                    groups: None,
                    consensus: self.consensus,
                    decay: 1.0,
                }),
            )?));
        }
        // The burn engine: one pair at a time through the 2-view cost, as before the host engine.
        Ok(Box::new(PreparedBurnStereo {
            owner: self,
            views,
            depth_planes: planes,
        }))
    }
}

struct PreparedBurnStereo<'a> {
    owner: &'a LearnedStereo,
    views: &'a SweepViews<'a>,
    depth_planes: &'a DepthPlanes,
}

impl PreparedCost for PreparedBurnStereo<'_> {
    fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()> {
        let views = self.views;
        let m = views.sources.len();
        // One pair at a time: [m, P·W·H] (P = planes in this call, a handful).
        let len = out.len();
        let mut pairs = vec![0f32; m * len];
        for (k, buf) in pairs.chunks_mut(len).enumerate() {
            let pair = SweepViews {
                reference: views.reference,
                sources: vec![views.sources[k]],
            };
            self.owner
                .pair
                .burn_cost_planes(&pair, self.depth_planes, planes.clone(), buf)?;
        }
        out.par_chunks_mut(4096).enumerate().for_each(|(c, chunk)| {
            let mut costs = vec![0f32; m];
            for (i, o) in chunk.iter_mut().enumerate() {
                let idx = c * 4096 + i;
                for (k, v) in costs.iter_mut().enumerate() {
                    *v = pairs[k * len + idx];
                }
                *o = self.owner.consensus.combine(&costs);
            }
        });
        Ok(())
    }
}
