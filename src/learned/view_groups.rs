//! `--view-groups G` (beyond the paper): the learned n-view network on groups of sources. The
//! sources are split into G groups (source k, in the selection's order, joins group k mod G, so
//! every group spans the ranking), each group is fused with the reference and scored on its
//! own, and `--consensus` combines the G group costs per pixel, as it combines pairs for the
//! classic costs.
//!
//! Why: the network's mean/variance fusion weighs every view alike, so one source that is
//! occluded, drifted or barely overlapping spoils the fused score of the whole tuple; more
//! views then bring more such sources (on SUN3D, 9 views scored 19.32 % within 5 % of the
//! depth against 21.27 % with 5, while ZNCC best-2 gained: 21.61 → 24.25). Groups the size the
//! network was trained on (4 sources) keep each score in distribution, and a best-K
//! consensus drops the spoilt groups. Each source's branch still runs once per plane; the
//! head runs once per group.
//!
//! Host engine only (the CPU path); `G = 1` is the plain learned cost.

use crate::error::{Error, Result};
use crate::learned::inference::{Grouping, LearnedCost};
use crate::sweep::consensus::Consensus;
use crate::sweep::cost::{PlaneCost, PreparedCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;

pub struct LearnedGroups {
    cost: LearnedCost,
    grouping: Grouping,
}

impl LearnedGroups {
    /// Fails for a cost on the burn engine, G = 0, or a fixed-view model (concat fusion) that
    /// cannot take a group's view count (checked per depth map, when the group size is known).
    pub fn new(cost: LearnedCost, groups: usize, consensus: Consensus) -> Result<Self> {
        if groups == 0 {
            return Err(Error::config("--view-groups G: G must be ≥ 1"));
        }
        if !cost.host_engine() {
            return Err(Error::config(
                "--view-groups runs on the host engine only (--engine host, CPU backends)",
            ));
        }
        Ok(LearnedGroups {
            cost,
            grouping: Grouping {
                groups: Some(groups),
                consensus,
            },
        })
    }
}

impl PlaneCost for LearnedGroups {
    fn name(&self) -> String {
        let g = self.grouping.groups.unwrap_or(0);
        format!("{}-groups{g}-{}", self.cost.name(), self.grouping.consensus)
    }

    fn planes_per_call(&self) -> usize {
        self.cost.planes_per_call()
    }

    fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, planes: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
        Ok(Box::new(self.cost.prepare_host(views, planes, Some(self.grouping))?))
    }
}
