//! A synthetic scene in world coordinates (mm): textured objects and lights, with the ray
//! queries the renderer and the ground-truth sampler share.

use super::light::PointLight;
use super::material::Material;
use super::ray::{Hit, Ray};
use super::shape::Shape;
use nalgebra::Point3;

#[derive(Clone, Debug)]
pub struct SynthObject {
    pub shape: Shape,
    pub material: Material,
    bound: (Point3<f64>, f64),
    /// n·h below which the specular lobe adds less than 1e-4 of the peak (skips the `powf`).
    specular_cutoff: f64,
}

impl SynthObject {
    pub fn new(shape: Shape, material: Material) -> Self {
        let bound = shape.bounding_sphere();
        let specular_cutoff = 1e-4f64.powf(1.0 / material.shininess.max(1e-6));
        SynthObject {
            shape,
            material,
            bound,
            specular_cutoff,
        }
    }
}

#[derive(Clone, Debug)]
pub struct SynthWorld {
    pub objects: Vec<SynthObject>,
    pub lights: Vec<PointLight>,
    /// Light reaching every surface regardless of lights and shadows (fraction of albedo).
    pub ambient: f64,
    /// Cast shadows from the lights.
    pub shadows: bool,
}

/// Offset (mm) that moves a shadow ray's origin off its surface.
const SURFACE_EPS_MM: f64 = 1e-4;

impl SynthWorld {
    /// Nearest hit with `t ≤ t_max` and the index of the object hit.
    pub fn trace(&self, ray: &Ray, t_max: f64) -> Option<(Hit, usize)> {
        let mut best: Option<(Hit, usize)> = None;
        let mut limit = t_max;
        for (i, o) in self.objects.iter().enumerate() {
            if let Some(h) = o.shape.intersect(ray, limit, &o.bound) {
                limit = h.t;
                best = Some((h, i));
            }
        }
        best
    }

    /// Whether anything lies on the ray with `t < t_max`.
    pub fn occluded(&self, ray: &Ray, t_max: f64) -> bool {
        self.objects
            .iter()
            .any(|o| o.shape.intersect(ray, t_max, &o.bound).is_some_and(|h| h.t < t_max))
    }

    /// Linear RGB radiance leaving the hit towards the ray's origin, and the bit mask of the
    /// lights that reach the point (bit i = light i; the renderer supersamples where it
    /// changes). `footprint` (mm) is the size of the pixel on the surface, which band-limits
    /// the texture.
    pub fn radiance(&self, ray: &Ray, hit: &Hit, object: usize, footprint: f64) -> ([f64; 3], u32) {
        let material = &self.objects[object].material;
        let cutoff = self.objects[object].specular_cutoff;
        let p = ray.at(hit.t);
        let view = -ray.dir.normalize();
        // Shade the side that faces the viewer (panels are two-sided).
        let n = if hit.normal.dot(&view) < 0.0 {
            -hit.normal
        } else {
            hit.normal
        };
        let albedo = material.texture.albedo(&p, footprint);
        let mut diffuse = self.ambient;
        let mut specular = 0.0;
        let mut lit = 0u32;
        for (i, light) in self.lights.iter().enumerate() {
            let to_light = light.position - p;
            let dist = to_light.norm();
            let l = to_light / dist;
            let n_dot_l = n.dot(&l);
            if n_dot_l <= 0.0 {
                continue;
            }
            if self.shadows {
                let shadow = Ray::new(p + n * SURFACE_EPS_MM, l);
                if self.occluded(&shadow, dist) {
                    continue;
                }
            }
            lit |= 1 << i;
            let e = light.intensity_at(dist);
            diffuse += e * n_dot_l;
            if material.specular > 0.0 {
                let n_dot_h = n.dot(&(l + view).normalize());
                if n_dot_h > cutoff {
                    specular += e * material.specular * n_dot_h.powf(material.shininess);
                }
            }
        }
        (albedo.map(|a| a * diffuse + specular), lit)
    }
}
