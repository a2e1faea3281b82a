//! A coloured point cloud from a depth map: every valid pixel unprojected with the reference
//! camera (world coordinates, the scene's unit), coloured by the reference image.

use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use data_prep::ply::{PlyError, PointCloud, write_point_cloud};
use std::path::Path;

/// Points of the valid pixels of `depth` whose confidence (if given) is at least `min_confidence`.
pub fn depth_to_cloud(
    depth: &DepthMap,
    camera: &Camera,
    rgb: &image::RgbImage,
    confidence: Option<&DepthMap>,
    min_confidence: f32,
) -> PointCloud {
    let mut cloud = PointCloud::default();
    let same_size = rgb.width() as usize == depth.width && rgb.height() as usize == depth.height;
    for y in 0..depth.height {
        for x in 0..depth.width {
            let d = depth.get(x, y);
            if !DepthMap::is_valid(d) || confidence.is_some_and(|c| c.get(x, y) < min_confidence) {
                continue;
            }
            cloud.points.push(camera.unproject(x as f64, y as f64, d as f64));
            cloud.colors.push(if same_size {
                rgb.get_pixel(x as u32, y as u32).0
            } else {
                [200, 200, 200]
            });
        }
    }
    cloud
}

/// Writes the cloud as binary little-endian PLY, atomically.
pub fn write_cloud(path: &Path, cloud: &PointCloud) -> Result<()> {
    write_point_cloud(path, cloud).map_err(|e| match e {
        PlyError::Io { path, source } => Error::io(path, source),
        PlyError::Format { path, msg } => Error::invalid(path, msg),
    })
}
