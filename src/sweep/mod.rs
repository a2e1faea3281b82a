//! Plane-sweep stereo: fronto-parallel planes in the reference frame, each source warped by the
//! plane-induced homography, a [`cost::PlaneCost`] scoring whole planes, winner-take-all.

pub mod cost;
pub mod depth_planes;
pub mod homography;
