//! Ray-cast rendering of one view: exact per-pixel depth from the pixel-centre ray, colour
//! from n×n supersampled rays, then per-view gain and Gaussian sensor noise, quantised to
//! 8-bit RGB.

use super::ray::Ray;
use super::world::SynthWorld;
use crate::camera::Camera;
use crate::depth_map::DepthMap;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

#[derive(Clone, Debug)]
pub struct RenderSettings {
    pub samples_per_axis: usize,
    /// Radiance (0–255 scale, before gain) of rays that hit nothing.
    pub background: f64,
}

/// Per-view photometric state of the sensor.
#[derive(Clone, Debug)]
pub struct Exposure {
    /// Multiplies the radiance (exposure time × sensor gain).
    pub gain: f64,
    /// Additive Gaussian noise (grey levels).
    pub noise_sigma: f64,
    pub noise_seed: u64,
}

impl Exposure {
    /// No gain change and no noise: what exact photometric tests use.
    pub fn ideal() -> Self {
        Exposure {
            gain: 1.0,
            noise_sigma: 0.0,
            noise_seed: 0,
        }
    }
}

pub struct RenderedView {
    pub rgb: image::RgbImage,
    /// Camera z (mm) of the surface seen through each pixel centre; 0 where there is none.
    pub depth: DepthMap,
}

/// What the pixel-centre ray found: the object (`NONE` for background) and the lights that
/// reach the point. Pixels whose neighbours differ in either sit on an edge (an occlusion
/// boundary, a shadow edge) and are supersampled.
#[derive(Clone, Copy, PartialEq)]
struct CentreKey {
    object: u32,
    lit: u32,
}

const NONE: u32 = u32::MAX;

/// Renders `world` as seen by `camera`.
///
/// Every pixel gets one pixel-centre ray, which gives the exact depth and, away from edges,
/// the colour (the texture is band-limited to the pixel footprint, so one sample does not
/// alias). Pixels next to a change of object or of shadowing are re-shaded from n×n
/// sub-pixel rays (`samples_per_axis`), which antialiases silhouettes and shadow edges at a
/// fraction of the cost of supersampling everything.
pub fn render_view(
    world: &SynthWorld,
    camera: &Camera,
    settings: &RenderSettings,
    exposure: &Exposure,
) -> RenderedView {
    let (w, h) = (camera.width, camera.height);
    let kinv = camera.k.try_inverse().unwrap_or_else(nalgebra::Matrix3::identity);
    let rt = camera.r.transpose();
    let origin = camera.center();
    let focal = camera.k[(0, 0)].min(camera.k[(1, 1)]);
    let n = settings.samples_per_axis.max(1);
    // Direction through pixel (x, y) whose camera-frame z is 1: then the hit's t is its depth.
    let ray_at = |x: f64, y: f64| {
        let d_cam = kinv * Vector3::new(x, y, 1.0);
        Ray::new(origin, rt * (d_cam / d_cam.z))
    };
    // Colour of one ray, whose pixel is `scale` pixels wide.
    let shade = |ray: &Ray, scale: f64| -> ([f64; 3], CentreKey, f32) {
        match world.trace(ray, f64::INFINITY) {
            Some((hit, object)) => {
                // Footprint on the surface (mm), widened on slanted surfaces, over which the
                // texture is averaged.
                let cos = hit.normal.dot(&ray.dir.normalize()).abs().max(0.25);
                let footprint = hit.t * scale / focal / cos.sqrt();
                let (rgb, lit) = world.radiance(ray, &hit, object, footprint);
                let key = CentreKey {
                    object: object as u32,
                    lit,
                };
                (rgb.map(|v| v * 255.0), key, hit.t as f32)
            }
            None => ([settings.background; 3], CentreKey { object: NONE, lit: 0 }, 0.0),
        }
    };

    // Pass 1: pixel centres.
    let mut radiance = vec![[0f32; 3]; w * h];
    let mut depth = vec![0f32; w * h];
    let mut keys = vec![CentreKey { object: NONE, lit: 0 }; w * h];
    radiance
        .par_chunks_mut(w)
        .zip(depth.par_chunks_mut(w))
        .zip(keys.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, ((rad_row, depth_row), key_row))| {
            for x in 0..w {
                let (rgb, key, z) = shade(&ray_at(x as f64, y as f64), 1.0);
                rad_row[x] = rgb.map(|v| v as f32);
                key_row[x] = key;
                depth_row[x] = z;
            }
        });

    // Pass 2: supersample the pixels on edges.
    if n > 1 {
        let offsets: Vec<f64> = (0..n).map(|i| (i as f64 + 0.5) / n as f64 - 0.5).collect();
        let keys = &keys;
        radiance.par_chunks_mut(w).enumerate().for_each(|(y, rad_row)| {
            for x in 0..w {
                let k = keys[y * w + x];
                let on_edge = (x > 0 && keys[y * w + x - 1] != k)
                    || (x + 1 < w && keys[y * w + x + 1] != k)
                    || (y > 0 && keys[(y - 1) * w + x] != k)
                    || (y + 1 < h && keys[(y + 1) * w + x] != k);
                if !on_edge {
                    continue;
                }
                let mut acc = [0f64; 3];
                for &dy in &offsets {
                    for &dx in &offsets {
                        let (rgb, _, _) = shade(&ray_at(x as f64 + dx, y as f64 + dy), 1.0 / n as f64);
                        for c in 0..3 {
                            acc[c] += rgb[c];
                        }
                    }
                }
                let inv = 1.0 / (n * n) as f64;
                rad_row[x] = acc.map(|v| (v * inv) as f32);
            }
        });
    }

    // Sensor: gain, noise, 8-bit quantisation. Sequential so the noise stream is the same
    // for any thread count.
    let mut rng = ChaCha8Rng::seed_from_u64(exposure.noise_seed);
    let mut raw = Vec::with_capacity(w * h * 3);
    let mut spare: Option<f64> = None;
    for px in &radiance {
        for &v in px {
            let mut value = v as f64 * exposure.gain;
            if exposure.noise_sigma > 0.0 {
                let z = spare.take().unwrap_or_else(|| {
                    let (z0, z1) = gaussian_pair(&mut rng);
                    spare = Some(z1);
                    z0
                });
                value += exposure.noise_sigma * z;
            }
            raw.push(value.round().clamp(0.0, 255.0) as u8);
        }
    }
    let rgb = image::RgbImage::from_raw(w as u32, h as u32, raw).expect("buffer is w·h·3");
    RenderedView {
        rgb,
        depth: DepthMap::from_vec(w, h, depth),
    }
}

/// Two independent standard normal values (Box–Muller).
fn gaussian_pair(rng: &mut ChaCha8Rng) -> (f64, f64) {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random();
    let r = (-2.0 * u1.ln()).sqrt();
    let a = std::f64::consts::TAU * u2;
    (r * a.cos(), r * a.sin())
}
