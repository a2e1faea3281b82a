//! Ground-truth point cloud: samples every surface at a fixed spacing and keeps the points
//! that at least one camera sees (inside its image, facing it, not occluded), coloured by
//! their albedo. It plays the role of DTU's structured-light `stlNNN_total.ply`.

use super::ray::Ray;
use super::world::SynthWorld;
use crate::camera::Camera;
use data_prep::ply::PointCloud;
use rayon::prelude::*;

/// A point closer than this (mm) to the first hit along the camera ray counts as that hit.
const VISIBILITY_EPS_MM: f64 = 0.01;

pub fn visible_surface_cloud(world: &SynthWorld, cameras: &[Camera], spacing: f64) -> PointCloud {
    let centers: Vec<_> = cameras.iter().map(|c| c.center()).collect();
    let mut points = Vec::new();
    let mut colors = Vec::new();
    for object in &world.objects {
        let two_sided = object.shape.two_sided();
        let samples = object.shape.surface_samples(spacing);
        let kept: Vec<_> = samples
            .par_iter()
            .filter_map(|s| {
                let seen = cameras.iter().zip(&centers).any(|(cam, c)| {
                    let to_cam = c - s.p;
                    if !two_sided && s.normal.dot(&to_cam) <= 0.0 {
                        return false;
                    }
                    let (px, z) = cam.project(&s.p);
                    let inside = z > 0.0
                        && px.x >= -0.5
                        && px.y >= -0.5
                        && px.x < cam.width as f64 - 0.5
                        && px.y < cam.height as f64 - 0.5;
                    if !inside {
                        return false;
                    }
                    let dist = to_cam.norm();
                    let ray = Ray::new(*c, s.p - c);
                    !world.occluded(&ray, 1.0 - VISIBILITY_EPS_MM / dist)
                });
                seen.then(|| {
                    let albedo = object.material.texture.albedo(&s.p, spacing);
                    (s.p, albedo.map(|a| (a * 255.0).round().clamp(0.0, 255.0) as u8))
                })
            })
            .collect();
        for (p, rgb) in kept {
            points.push(p);
            colors.push(rgb);
        }
    }
    PointCloud { points, colors }
}
