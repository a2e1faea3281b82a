//! What one depth map is written as: colourised depth and GT-error PNGs, a coloured point
//! cloud. (The PFM depth and confidence maps are [`crate::io::pfm`].)

pub mod colormap;
pub mod depth_png;
pub mod error_png;
pub mod figure;
pub mod point_cloud;
