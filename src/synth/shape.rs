//! The closed set of synthetic primitives and what the renderer and the ground-truth sampler
//! ask of each: exact ray intersection, a bounding sphere, and surface samples.

use super::cuboid::Cuboid;
use super::cylinder::Cylinder;
use super::height_field::HeightField;
use super::ray::{Hit, Ray, may_hit_sphere};
use super::rect::Rect;
use super::sphere::Sphere;
use nalgebra::{Point3, Vector3};

/// A point on a surface with its outward unit normal (ground-truth cloud sample).
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    pub p: Point3<f64>,
    pub normal: Vector3<f64>,
}

#[derive(Clone, Debug)]
pub enum Shape {
    Sphere(Sphere),
    Cuboid(Cuboid),
    Rect(Rect),
    Cylinder(Cylinder),
    HeightField(HeightField),
}

impl Shape {
    /// The config name of the primitive (`kind = "..."`).
    pub fn kind(&self) -> &'static str {
        match self {
            Shape::Sphere(_) => "sphere",
            Shape::Cuboid(_) => "box",
            Shape::Rect(_) => "plane",
            Shape::Cylinder(_) => "cylinder",
            Shape::HeightField(_) => "height_field",
        }
    }

    /// Centre and radius of a sphere that encloses the shape.
    pub fn bounding_sphere(&self) -> (Point3<f64>, f64) {
        match self {
            Shape::Sphere(s) => (s.center, s.radius),
            Shape::Cuboid(s) => s.bounding_sphere(),
            Shape::Rect(s) => s.bounding_sphere(),
            Shape::Cylinder(s) => s.bounding_sphere(),
            Shape::HeightField(s) => s.bounding_sphere(),
        }
    }

    /// Nearest hit with `T_MIN < t ≤ t_max`. `bound` is [`Shape::bounding_sphere`], passed in
    /// so the caller can cache it.
    #[inline]
    pub fn intersect(&self, ray: &Ray, t_max: f64, bound: &(Point3<f64>, f64)) -> Option<Hit> {
        if !may_hit_sphere(ray, &bound.0, bound.1, t_max) {
            return None;
        }
        match self {
            Shape::Sphere(s) => s.intersect(ray, t_max),
            Shape::Cuboid(s) => s.intersect(ray, t_max),
            Shape::Rect(s) => s.intersect(ray, t_max),
            Shape::Cylinder(s) => s.intersect(ray, t_max),
            Shape::HeightField(s) => s.intersect(ray, t_max),
        }
    }

    /// Whether both sides of the surface can be seen (an open panel); closed shapes are seen
    /// from outside only.
    pub fn two_sided(&self) -> bool {
        matches!(self, Shape::Rect(_) | Shape::HeightField(_))
    }

    /// Surface area (mm²), exact except for height fields (bounded by their slope).
    pub fn area(&self) -> f64 {
        use std::f64::consts::PI;
        match self {
            Shape::Sphere(s) => 4.0 * PI * s.radius * s.radius,
            Shape::Cuboid(s) => 8.0 * (s.half.x * s.half.y + s.half.y * s.half.z + s.half.x * s.half.z),
            Shape::Rect(s) => 4.0 * s.half_u * s.half_v,
            Shape::Cylinder(s) => 2.0 * PI * s.radius * (s.length + s.radius),
            Shape::HeightField(s) => 4.0 * s.half_x * s.half_y * (1.0 + s.slope_bound().powi(2)).sqrt(),
        }
    }

    /// Points covering the whole surface at roughly `spacing` apart.
    pub fn surface_samples(&self, spacing: f64) -> Vec<SurfacePoint> {
        match self {
            Shape::Sphere(s) => s.surface_samples(spacing),
            Shape::Cuboid(s) => s.surface_samples(spacing),
            Shape::Rect(s) => s.surface_samples(spacing),
            Shape::Cylinder(s) => s.surface_samples(spacing),
            Shape::HeightField(s) => s.surface_samples(spacing),
        }
    }
}

/// Cell-centred 1-D grid over `[-half, half]` with at most `spacing` between samples.
pub(crate) fn grid_1d(half: f64, spacing: f64) -> impl Iterator<Item = f64> {
    let n = ((2.0 * half / spacing).ceil() as usize).max(1);
    let step = 2.0 * half / n as f64;
    (0..n).map(move |i| -half + (i as f64 + 0.5) * step)
}
