//! Ground-truth depth maps → one world point cloud (Middlebury's disp1 + disp5, HoloLens depth
//! frames): every valid pixel centre is back-projected through its view's camera.

use crate::camera::PinholeCamera;
use crate::depth::DepthImage;
use crate::error::{PrepResult, invalid};
use nalgebra::Point3;

/// Back-projects every `stride`-th valid pixel (in x and y) of `depth` through `camera`.
/// Fails when the depth map and the camera disagree in size or the camera is unusable.
pub fn lift_depth_map(camera: &PinholeCamera, depth: &DepthImage, stride: usize) -> PrepResult<Vec<Point3<f64>>> {
    camera.validate()?;
    if (depth.width, depth.height) != (camera.width, camera.height) {
        return invalid(format!(
            "depth map is {}×{}, its camera's image is {}×{}",
            depth.width, depth.height, camera.width, camera.height
        ));
    }
    if stride == 0 {
        return invalid("lift stride must be ≥ 1");
    }
    let k_inv = camera
        .k
        .try_inverse()
        .ok_or_else(|| crate::error::PrepError::Invalid("camera intrinsics K are singular".into()))?;
    let r_t = camera.r.transpose();
    let mut points = Vec::new();
    for y in (0..depth.height).step_by(stride) {
        for x in (0..depth.width).step_by(stride) {
            if let Some(z) = depth.get(x as i64, y as i64) {
                let ray = k_inv * nalgebra::Vector3::new(x as f64, y as f64, 1.0);
                let c = ray * (z as f64 / ray.z);
                points.push(Point3::from(r_t * (c - camera.t)));
            }
        }
    }
    Ok(points)
}

/// Lifts several views' depth maps into one cloud (concatenated in the given order).
pub fn lift_depth_maps(views: &[(&PinholeCamera, DepthImage)], stride: usize) -> PrepResult<Vec<Point3<f64>>> {
    let mut cloud = Vec::new();
    for (i, (camera, depth)) in views.iter().enumerate() {
        let points = lift_depth_map(camera, depth, stride)
            .map_err(|e| crate::error::PrepError::Invalid(format!("depth map {i}: {e}")))?;
        cloud.extend(points);
    }
    if cloud.is_empty() {
        return invalid("the ground-truth depth maps have no valid pixel");
    }
    Ok(cloud)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn lifted_points_project_back_to_their_pixel_and_depth() {
        let k = Matrix3::new(100.0, 0.0, 4.5, 0.0, 110.0, 3.0, 0.0, 0.0, 1.0);
        let r = nalgebra::Rotation3::from_euler_angles(0.2, 0.1, -0.3).into_inner();
        let cam = PinholeCamera {
            k,
            r,
            t: Vector3::new(0.5, -1.0, 2.0),
            width: 10,
            height: 7,
        };
        let data: Vec<f32> = (0..70)
            .map(|i| if i % 5 == 0 { 0.0 } else { 3.0 + i as f32 * 0.1 })
            .collect();
        let depth = DepthImage::new(10, 7, &data).unwrap();
        let pts = lift_depth_map(&cam, &depth, 1).unwrap();
        assert_eq!(pts.len(), 56);
        // The first valid pixel is (1, 0).
        let (px, z) = cam.project(&pts[0]);
        assert!((px.x - 1.0).abs() < 1e-9 && px.y.abs() < 1e-9 && (z - data[1] as f64).abs() < 1e-5);
        let wrong = DepthImage::new(7, 10, &data).unwrap();
        assert!(
            lift_depth_map(&cam, &wrong, 1)
                .unwrap_err()
                .to_string()
                .contains("7×10")
        );
        let empty = vec![0.0f32; 70];
        let e = lift_depth_maps(&[(&cam, DepthImage::new(10, 7, &empty).unwrap())], 1).unwrap_err();
        assert!(e.to_string().contains("no valid pixel"), "{e}");
    }
}
