//! `--view-groups G` (beyond the paper): the learned n-view network on groups of sources. The
//! sources are split into G blocks of the selection's ranking (the first ⌈m/G⌉ sources, then
//! the next, …; [`crate::learned::inference::rank_blocks`]), each group is fused with the
//! reference and scored on its own, and `--consensus` combines the G group costs per pixel, as
//! it combines pairs for the classic costs. Without `--view-groups`, a sweep with more sources
//! than the model was trained with gets blocks of the trained size automatically
//! (`depth_job::auto_view_groups`: 9 views with the shipped 5-view model are 2 groups of 4).
//!
//! Why: the network's mean/variance fusion weighs every view alike, so sources that do not fit
//! (occluded, drifted, a tracking break) spoil the fused score of the whole tuple, and more
//! views bring more of them. On SUN3D 000957 the four frames before it are off (two-view ZNCC
//! sweeps with any of 000941–000953 put ≤ 5 % of the pixels within 5 % of the GT depth); fused
//! with the four good ones (9 views) the learned map fell from 29.5 to 15.0 % within 5 %, ZNCC's
//! mean only from 30.9 to 30.3. As two blocks of 4 with the mean consensus: 29.7 %. The spoilt
//! group's cost is nearly flat over the planes, so it shifts the mean without moving its
//! minimum; the good group keeps its trained-size score. Interleaved groups (source k in group
//! k mod G) put bad views in every group and gave 16.6 %. Each source's branch still runs
//! once per plane; the head runs once per group.
//!
//! The groups' mean is weighted by rank (`--group-decay`, default
//! [`crate::depth_job::DEFAULT_GROUP_DECAY`]): group g weighs 0.25^g, so the best-ranked block
//! leads and the others refine it.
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
        Self::weighted(cost, groups, consensus, 1.0)
    }

    /// [`LearnedGroups::new`] with group g of the ranking weighing `decay`^g in the mean
    /// consensus (`--group-decay`; 1 is the plain mean).
    pub fn weighted(cost: LearnedCost, groups: usize, consensus: Consensus, decay: f32) -> Result<Self> {
        check_group_decay(decay)?;
        if decay != 1.0 && consensus != Consensus::Mean {
            return Err(Error::config(format!(
                "--group-decay {decay} weighs the mean of the groups; the group consensus is {consensus}"
            )));
        }
        if groups == 0 {
            return Err(Error::config("--view-groups G: G must be ≥ 1"));
        }
        if let Consensus::BestK(k) = consensus
            && k > groups
        {
            return Err(Error::config(format!(
                "group consensus bestk:{k} needs at least {k} view groups, the sweep has {groups}"
            )));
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
                decay,
            },
        })
    }
}

/// `--group-decay D` must lie in (0, 1].
pub fn check_group_decay(decay: f32) -> Result<()> {
    if decay.is_finite() && decay > 0.0 && decay <= 1.0 {
        Ok(())
    } else {
        Err(Error::config(format!("--group-decay {decay}: must be in (0, 1]")))
    }
}

impl PlaneCost for LearnedGroups {
    fn name(&self) -> String {
        let g = self.grouping.groups.unwrap_or(0);
        let decay = match self.grouping.decay {
            1.0 => String::new(),
            d => format!("-decay{d}"),
        };
        format!("{}-groups{g}-{}{decay}", self.cost.name(), self.grouping.consensus)
    }

    fn planes_per_call(&self) -> usize {
        self.cost.planes_per_call()
    }

    fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, planes: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
        Ok(Box::new(self.cost.prepare_host(views, planes, Some(self.grouping))?))
    }
}
