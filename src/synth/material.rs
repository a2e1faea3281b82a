//! Surface reflectance: a textured Lambertian albedo plus a white Blinn–Phong lobe.

use super::texture::Texture;

#[derive(Clone, Debug)]
pub struct Material {
    pub texture: Texture,
    /// Peak specular reflectance (0 = purely diffuse). Highlights are white and move with the
    /// viewpoint, the "specular" hard case.
    pub specular: f64,
    /// Blinn–Phong exponent: larger = smaller, sharper highlights.
    pub shininess: f64,
}
