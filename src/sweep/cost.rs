//! The one interface between the sweep and a similarity: score a batch of whole planes for every
//! reference pixel. Pairwise costs (SAD, ZNCC + consensus) and the learned n-view network both
//! implement it, so swapping them never touches the sweep.
//!
//! A cost is used in two steps: [`PlaneCost::prepare`] does the work that depends on the views
//! and planes but not on the plane being scored (normalised images, homographies, the
//! reference's window sums or network features, a cascade's candidate planes) once per depth
//! map, and the [`PreparedCost`] it returns scores batches of planes. No cache keyed by the
//! views is needed: the prepared state lives exactly as long as the sweep that uses it.

use crate::error::Result;
use crate::scene::View;
use crate::sweep::depth_planes::DepthPlanes;
use std::ops::Range;

/// The views of one depth map: the reference and its selected sources.
pub struct SweepViews<'a> {
    pub reference: &'a View,
    pub sources: Vec<&'a View>,
}

pub trait PlaneCost: Sync {
    /// Short name for logs and tables ("zncc-7", "learned", ...).
    fn name(&self) -> String;

    /// How many planes one call should receive for efficiency (the learned cost batches many;
    /// pairwise costs are happy with one; see [`Self::concurrent_calls`]).
    fn planes_per_call(&self) -> usize {
        1
    }

    /// Whether the sweep may call [`PreparedCost::cost_planes`] from several threads at once on
    /// disjoint plane ranges. Pairwise costs say yes (the sweep then runs planes in parallel);
    /// a batched network that parallelises inside one call keeps the default, no.
    fn concurrent_calls(&self) -> bool {
        false
    }

    /// The per-depth-map setup for these views and planes (see the module docs). Errors here
    /// (no source view, a model that cannot score this many views) stop the sweep before any
    /// plane is scored.
    fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, planes: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>>;

    /// [`Self::prepare`] and one [`PreparedCost::cost_planes`] call: for one-off scoring (tests,
    /// tools). A sweep prepares once and scores many batches instead.
    fn cost_planes(
        &self,
        views: &SweepViews,
        depth_planes: &DepthPlanes,
        planes: Range<usize>,
        out: &mut [f32],
    ) -> Result<()> {
        self.prepare(views, depth_planes)?.cost_planes(planes, out)
    }
}

/// A [`PlaneCost`] set up for one depth map.
pub trait PreparedCost: Sync {
    /// Writes the cost of planes `planes` into `out`, plane-major: `out[(p − planes.start)·W·H + y·W + x]`
    /// with W×H the reference size. Lower is better; `f32::INFINITY` where no score exists
    /// (e.g. every source sample fell outside its image, or a cascade did not score the plane).
    fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()>;
}
