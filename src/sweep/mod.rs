//! Plane-sweep stereo: fronto-parallel planes in the reference frame, each source warped by the
//! plane-induced homography, a [`cost::PlaneCost`] scoring whole planes, winner-take-all.
//!
//! - [`plane_sweep::PlaneSweep`] runs any [`cost::PlaneCost`] over [`depth_planes::DepthPlanes`].
//! - [`consensus::PairwiseConsensus`] builds an n-view cost from a [`pairwise::PairwiseCost`]
//!   ([`sad::Sad`], [`zncc::Zncc`], [`sift::Sift`], the learned [`descriptor::DescriptorCost`]) and a
//!   [`consensus::Consensus`] (mean, best-K).
//! - [`blend::BlendedCost`]: a weighted sum of two costs (the learned cost + W × ZNCC).
//! - [`mean_cost::MeanCost`]: the mean of several costs (an ensemble, e.g. a mirrored network).
//! - [`multi_scale::MultiScaleCost`]: a cost plus the same cost on the views at a coarser scale.
//! - [`texture_switch::TexturedScene`]: a textured scene gets a smaller cost filter.
//! - [`sgm::Sgm`]: semi-global matching over the filtered cost volume before the winner.
//! - [`prune::PlaneCandidates`]: each pixel's K best planes under a cheap cost, for cascades.
//! - [`warp`] samples a source through the plane homography; [`window_sums`] gives box sums
//!   whose cost does not grow with the window; [`winner`] streams the winner-take-all.

pub mod blend;
pub mod consensus;
pub mod cost;
pub mod cost_filter;
pub mod depth_planes;
pub mod descriptor;
pub mod homography;
pub mod mean_cost;
pub mod multi_scale;
pub mod pairwise;
pub mod plane_sweep;
pub mod prune;
pub mod sad;
pub mod sgm;
pub mod sift;
pub mod simd;
pub mod subpixel;
pub mod texture_switch;
pub mod warp;
pub mod window_sums;
pub mod winner;
pub mod zncc;
