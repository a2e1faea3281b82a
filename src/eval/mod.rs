//! `mpsim eval`: depth maps against GT depth maps, and point clouds against GT clouds with the
//! DTU protocol; results as [`crate::table::Table`] rows ([`report`]).

pub mod cloud_metrics;
pub mod density;
pub mod depth_eval;
pub mod depth_metrics;
pub mod ground_plane;
pub mod gt_check;
pub mod gt_cloud_files;
pub mod nearest;
pub mod obs_mask;
pub mod report;
pub mod resolution;
pub mod sweep_record;
