//! Which cloud points a reference camera sees. [`visible_from`] is what prep uses: cull to the
//! camera's frustum, then Katz hidden-point removal from the camera centre. [`depth_map_check`]
//! is the independent check where a view has a GT depth map (a point is visible iff its depth
//! agrees with the map at its projection); tests compare the two on real data.

use crate::camera::PinholeCamera;
use crate::depth::DepthImage;
use crate::error::{PrepResult, invalid};
use crate::hpr::{HprOptions, hidden_point_removal};
use nalgebra::Point3;

/// Indices of the points in front of `camera` whose projection lies inside the image grown by
/// `margin_px` on every side.
///
/// Culling before the hull is both a speed-up (the hull sees only what can be sampled) and
/// harmless: an occluder of an in-image point lies on its line of sight, hence in the frustum.
/// The margin keeps the points just outside the border that shape HPR near it.
pub fn in_frustum(camera: &PinholeCamera, points: &[Point3<f64>], margin_px: f64) -> Vec<usize> {
    points
        .iter()
        .enumerate()
        .filter(|(_, p)| {
            let (px, z) = camera.project(p);
            z > 0.0 && camera.contains(px.x, px.y, -margin_px)
        })
        .map(|(i, _)| i)
        .collect()
}

/// What [`visible_from`] found for one reference camera.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReferenceVisibility {
    /// Points in the frustum (with margin).
    pub in_frustum: usize,
    /// Points given to the hull (after `max_points` subsampling).
    pub hull_input: usize,
    /// Indices into the cloud of the visible points, ascending.
    pub visible: Vec<usize>,
}

/// Frustum culling (with `margin_px`), then hidden-point removal from the camera centre.
pub fn visible_from(
    camera: &PinholeCamera,
    points: &[Point3<f64>],
    hpr: &HprOptions,
    margin_px: f64,
) -> PrepResult<ReferenceVisibility> {
    camera.validate()?;
    if points.is_empty() {
        return invalid("the ground-truth point cloud is empty");
    }
    if let Some(i) = points.iter().position(|p| !p.coords.iter().all(|v| v.is_finite())) {
        return invalid(format!("ground-truth point {i} ({}) is not finite", points[i]));
    }
    let frustum = in_frustum(camera, points, margin_px);
    if frustum.len() < 4 {
        return invalid(format!(
            "only {} ground-truth points lie in front of the camera and inside its image",
            frustum.len()
        ));
    }
    let culled: Vec<Point3<f64>> = frustum.iter().map(|&i| points[i]).collect();
    let visible_culled = hidden_point_removal(&culled, &camera.center(), hpr)?;
    Ok(ReferenceVisibility {
        in_frustum: frustum.len(),
        hull_input: if hpr.max_points == 0 {
            culled.len()
        } else {
            culled.len().min(hpr.max_points)
        },
        visible: visible_culled.into_iter().map(|i| frustum[i]).collect(),
    })
}

/// Depth-map visibility of each point in `camera`: `Some(true)` when its depth is within
/// `rel_tol` (relative) of the map's valid depth at its nearest pixel, `Some(false)` when the
/// map has a valid depth there that disagrees, `None` when it projects outside, behind the
/// camera, or onto an unknown pixel (no verdict).
pub fn depth_map_check(
    camera: &PinholeCamera,
    depth: &DepthImage,
    points: &[Point3<f64>],
    rel_tol: f64,
) -> PrepResult<Vec<Option<bool>>> {
    if (depth.width, depth.height) != (camera.width, camera.height) {
        return invalid(format!(
            "depth map is {}×{}, its camera's image is {}×{}",
            depth.width, depth.height, camera.width, camera.height
        ));
    }
    Ok(points
        .iter()
        .map(|p| {
            let (px, z) = camera.project(p);
            if z <= 0.0 {
                return None;
            }
            depth
                .nearest(px.x, px.y)
                .map(|d| ((z - d as f64).abs() / d as f64) <= rel_tol)
        })
        .collect())
}
