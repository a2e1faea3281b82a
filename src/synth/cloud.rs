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

/// Most surface samples tested (≈ 40 bytes each while testing); a finer requested spacing is
/// coarsened to stay below it.
pub const MAX_SURFACE_SAMPLES: f64 = 20e6;

/// The spacing actually used for `requested`: coarser when the surfaces would need more than
/// [`MAX_SURFACE_SAMPLES`] samples.
pub fn effective_spacing(world: &SynthWorld, requested: f64) -> f64 {
    let area: f64 = world.objects.iter().map(|o| o.shape.area()).sum();
    requested.max((area / MAX_SURFACE_SAMPLES).sqrt())
}

/// The visible surface points at `spacing` (mm) apart.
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
    PointCloud {
        points,
        colors,
        normals: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::material::Material;
    use crate::synth::rect::Rect;
    use crate::synth::rig::look_at;
    use crate::synth::shape::Shape;
    use crate::synth::sphere::Sphere;
    use crate::synth::texture::{Pattern, Texture};
    use crate::synth::world::SynthObject;
    use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

    fn material() -> Material {
        Material {
            texture: Texture {
                pattern: Pattern::Plain,
                wavelength: 1.0,
                light: [0.5, 0.5, 0.5],
                dark: [0.5, 0.5, 0.5],
                frame: Rotation3::identity(),
                offset: Vector3::zeros(),
                seed: 0,
            },
            specular: 0.0,
            shininess: 1.0,
        }
    }

    fn sphere_on_board(board_half: f64) -> SynthWorld {
        let board = Rect {
            center: Point3::origin(),
            u: Vector3::x(),
            v: Vector3::y(),
            half_u: board_half,
            half_v: board_half,
        };
        let sphere = Sphere {
            center: Point3::new(0.0, 0.0, 30.0),
            radius: 30.0,
        };
        SynthWorld {
            objects: vec![
                SynthObject::new(Shape::Rect(board), material()),
                SynthObject::new(Shape::Sphere(sphere), material()),
            ],
            lights: vec![],
            ambient: 1.0,
            shadows: false,
        }
    }

    #[test]
    fn only_what_a_camera_sees_is_kept() {
        let world = sphere_on_board(100.0);
        let k = Matrix3::new(300.0, 0.0, 99.5, 0.0, 300.0, 99.5, 0.0, 0.0, 1.0);
        // Straight above, looking down (the look-at helper needs a non-vertical axis).
        let cam = look_at(k, &Point3::new(0.0, 1.0, 600.0), &Point3::origin(), 200, 200);
        let cloud = visible_surface_cloud(&world, &[cam], 2.0);
        assert!(!cloud.points.is_empty());
        for p in &cloud.points {
            if p.z > 0.5 {
                // On the sphere: only the upper part faces a camera 600 mm above.
                assert!(p.z > 30.0 - 1e-9, "hidden sphere point kept: {p:?}");
            } else {
                // On the board: not under the sphere.
                assert!(p.coords.xy().norm() > 1.0, "board point under the sphere kept: {p:?}");
            }
        }
        // Half the sphere (≈5655 mm² at 4 mm²) and the board (40000 mm² minus a shadow).
        let on_sphere = cloud.points.iter().filter(|p| p.z > 0.5).count();
        assert!((1200..1600).contains(&on_sphere), "{on_sphere} sphere points");
    }

    #[test]
    fn huge_surfaces_get_a_coarser_spacing() {
        assert_eq!(effective_spacing(&sphere_on_board(100.0), 0.5), 0.5);
        let huge = effective_spacing(&sphere_on_board(10_000.0), 0.5);
        assert!((huge - (4e8f64 / MAX_SURFACE_SAMPLES).sqrt()).abs() < 0.01, "{huge}");
    }
}
