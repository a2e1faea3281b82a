//! Point light fixed in the world (DTU's lights are fixed while the camera moves).

use nalgebra::Point3;

#[derive(Clone, Debug)]
pub struct PointLight {
    pub position: Point3<f64>,
    /// Irradiance factor at `reference_distance`; falls off with the inverse square beyond.
    pub intensity: f64,
    pub reference_distance: f64,
}

impl PointLight {
    /// Intensity arriving at distance `d`.
    #[inline]
    pub fn intensity_at(&self, d: f64) -> f64 {
        self.intensity * (self.reference_distance / d).powi(2)
    }
}
