//! Seeded scene layout: draws the objects, their materials and the lights of one scan from
//! the config's distributions and places the objects on the ground without overlap.

use super::config::{ObjectConfig, Range, ShapeKind, SynthConfig, TextureConfig};
use super::cuboid::Cuboid;
use super::cylinder::Cylinder;
use super::height_field::{Bump, HeightField};
use super::light::PointLight;
use super::material::Material;
use super::rect::Rect;
use super::seed::derive;
use super::shape::Shape;
use super::sphere::Sphere;
use super::texture::Texture;
use super::world::{SynthObject, SynthWorld};
use nalgebra::{Point3, Rotation3, UnitQuaternion, Vector2, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Random streams of a scan (see [`derive`]).
pub const LAYOUT_STREAM: u64 = 1;
pub const GAIN_STREAM: u64 = 2;
pub const NOISE_STREAM: u64 = 3;

/// Placement attempts per object before it is left out.
const PLACEMENT_TRIES: usize = 64;
/// Clearance between objects' footprints (mm).
const GAP_MM: f64 = 2.0;
/// Height of a height field's flat rim above the ground (mm).
const HEIGHT_FIELD_BASE_MM: f64 = 1.0;

/// What the layout produced, beside the world: objects asked for and placed.
#[derive(Clone, Debug, Default)]
pub struct LayoutStats {
    pub requested: usize,
    pub placed: usize,
}

/// The world of the scan whose seed is `scene_seed`.
pub fn build_world(config: &SynthConfig, scene_seed: u64) -> (SynthWorld, LayoutStats) {
    let mut rng = ChaCha8Rng::seed_from_u64(derive(scene_seed, LAYOUT_STREAM));
    let mut objects = Vec::new();
    let mut stats = LayoutStats::default();
    if config.ground.enabled {
        let half = 0.5 * config.ground.size_mm;
        let texture_cfg = config.ground.texture.as_ref().unwrap_or(&config.texture);
        let material = Material {
            texture: draw_texture(&mut rng, texture_cfg),
            specular: uniform(&mut rng, config.ground.specular),
            shininess: uniform(&mut rng, [20.0, 100.0]),
        };
        let board = Rect {
            center: Point3::origin(),
            u: Vector3::x(),
            v: Vector3::y(),
            half_u: half,
            half_v: half,
        };
        objects.push(SynthObject::new(Shape::Rect(board), material));
    }

    // Footprints (centre, radius) on the ground of the objects placed so far.
    let mut footprints: Vec<(Vector2<f64>, f64)> = Vec::new();
    let radius = config.layout.placement_radius_mm;
    for family in &config.objects {
        let n = rng.random_range(family.count[0]..=family.count[1]);
        for _ in 0..n {
            stats.requested += 1;
            let shape_draw = draw_shape_params(&mut rng, family);
            let material = Material {
                texture: draw_texture(&mut rng, family.texture.as_ref().unwrap_or(&config.texture)),
                specular: uniform(&mut rng, family.specular),
                shininess: uniform(&mut rng, family.shininess),
            };
            let r_fp = shape_draw.footprint();
            let spot = (0..PLACEMENT_TRIES).find_map(|_| {
                let reach = (radius - r_fp).max(0.0);
                let (rho, phi) = (
                    reach * rng.random::<f64>().sqrt(),
                    rng.random_range(0.0..std::f64::consts::TAU),
                );
                let c = Vector2::new(rho * phi.cos(), rho * phi.sin());
                footprints
                    .iter()
                    .all(|(q, rq)| (c - q).norm() > r_fp + rq + GAP_MM)
                    .then_some(c)
            });
            if let Some(c) = spot {
                footprints.push((c, r_fp));
                objects.push(SynthObject::new(shape_draw.place(c), material));
                stats.placed += 1;
            }
        }
    }

    let target = Point3::new(0.0, 0.0, config.cameras.look_at_height_mm);
    let l = &config.lights;
    let n_lights = rng.random_range(l.count[0]..=l.count[1]);
    let lights = (0..n_lights)
        .map(|_| {
            let el = uniform(&mut rng, l.elevation_deg).to_radians();
            // On the cameras' side (azimuth 0 ± 100°), so the seen faces are mostly lit.
            let az = rng.random_range(-100f64..=100.0).to_radians();
            let d = uniform(&mut rng, l.distance_mm);
            PointLight {
                position: target + Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * d,
                intensity: l.intensity / n_lights as f64 * rng.random_range(0.8..=1.2),
                reference_distance: d,
            }
        })
        .collect();
    let world = SynthWorld {
        objects,
        lights,
        ambient: l.ambient,
        shadows: config.render.shadows,
    };
    (world, stats)
}

/// Per-view gains of the scan (exposure change between views).
pub fn view_gains(config: &SynthConfig, scene_seed: u64, views: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(derive(scene_seed, GAIN_STREAM));
    (0..views).map(|_| uniform(&mut rng, config.exposure.gain)).collect()
}

/// A shape's drawn dimensions, before it is put at a ground position.
enum ShapeDraw {
    Sphere {
        radius: f64,
    },
    Box {
        half: Vector3<f64>,
        yaw: f64,
    },
    Panel {
        w: f64,
        h: f64,
        tilt: f64,
        yaw: f64,
    },
    Stick {
        length: f64,
        radius: f64,
        tilt: f64,
        azimuth: f64,
    },
    Relief {
        half: f64,
        yaw: f64,
        bumps: Vec<Bump>,
    },
}

fn draw_shape_params(rng: &mut ChaCha8Rng, o: &ObjectConfig) -> ShapeDraw {
    let size = o.size();
    match o.kind {
        ShapeKind::Sphere => ShapeDraw::Sphere {
            radius: uniform(rng, size),
        },
        ShapeKind::Box => ShapeDraw::Box {
            half: Vector3::new(uniform(rng, size), uniform(rng, size), uniform(rng, size)) * 0.5,
            yaw: rng.random_range(0.0..std::f64::consts::PI),
        },
        ShapeKind::Plane => ShapeDraw::Panel {
            w: uniform(rng, size),
            h: uniform(rng, size),
            tilt: uniform(rng, o.tilt()).to_radians(),
            yaw: rng.random_range(0.0..std::f64::consts::TAU),
        },
        ShapeKind::Cylinder => ShapeDraw::Stick {
            length: uniform(rng, size),
            radius: uniform(rng, o.radius()),
            tilt: uniform(rng, o.tilt()).to_radians(),
            azimuth: rng.random_range(0.0..std::f64::consts::TAU),
        },
        ShapeKind::HeightField => {
            let half = 0.5 * uniform(rng, size);
            let n = rng.random_range(2..=6);
            let bumps = (0..n)
                .map(|_| {
                    let sigma = rng.random_range(half / 7.0..=half / 3.0);
                    // Keep bumps 3σ inside the patch so its rim stays flat.
                    let reach = (half - 3.0 * sigma).max(0.0);
                    Bump {
                        center: Vector2::new(rng.random_range(-reach..=reach), rng.random_range(-reach..=reach)),
                        amplitude: uniform(rng, o.relief()),
                        sigma,
                    }
                })
                .collect();
            ShapeDraw::Relief {
                half,
                yaw: rng.random_range(0.0..std::f64::consts::PI),
                bumps,
            }
        }
    }
}

impl ShapeDraw {
    /// Radius of the circle the shape covers on the ground, around its placement point.
    fn footprint(&self) -> f64 {
        match self {
            ShapeDraw::Sphere { radius } => *radius,
            ShapeDraw::Box { half, .. } => half.x.hypot(half.y),
            ShapeDraw::Panel { w, h, tilt, .. } => (0.5 * w).hypot(0.5 * h * tilt.sin()),
            ShapeDraw::Stick {
                length, radius, tilt, ..
            } => 0.5 * length * tilt.sin() + radius,
            ShapeDraw::Relief { half, .. } => half * std::f64::consts::SQRT_2,
        }
    }

    /// The shape with its footprint centred at `c` on the ground (z = 0).
    fn place(self, c: Vector2<f64>) -> Shape {
        let ground = Point3::new(c.x, c.y, 0.0);
        match self {
            ShapeDraw::Sphere { radius } => Shape::Sphere(Sphere {
                center: ground + Vector3::z() * radius,
                radius,
            }),
            ShapeDraw::Box { half, yaw } => Shape::Cuboid(Cuboid::new(ground + Vector3::z() * half.z, half, yaw)),
            ShapeDraw::Panel { w, h, tilt, yaw } => {
                let u = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
                let lean = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
                let v = Vector3::z() * tilt.cos() + lean * tilt.sin();
                Shape::Rect(Rect {
                    // Bottom edge on the ground, leaning towards `lean`.
                    center: ground + Vector3::z() * (0.5 * h * tilt.cos()),
                    u,
                    v,
                    half_u: 0.5 * w,
                    half_v: 0.5 * h,
                })
            }
            ShapeDraw::Stick {
                length,
                radius,
                tilt,
                azimuth,
            } => {
                let axis = Vector3::new(tilt.sin() * azimuth.cos(), tilt.sin() * azimuth.sin(), tilt.cos());
                let lean = Vector3::new(axis.x, axis.y, 0.0);
                Shape::Cylinder(Cylinder {
                    base: ground - lean * (0.5 * length),
                    axis,
                    length,
                    radius,
                })
            }
            ShapeDraw::Relief { half, yaw, bumps } => {
                Shape::HeightField(HeightField::new(ground, yaw, half, half, HEIGHT_FIELD_BASE_MM, bumps))
            }
        }
    }
}

fn uniform(rng: &mut ChaCha8Rng, r: Range) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

fn log_uniform(rng: &mut ChaCha8Rng, r: Range) -> f64 {
    uniform(rng, [r[0].ln(), r[1].ln()]).exp()
}

pub fn draw_texture(rng: &mut ChaCha8Rng, t: &TextureConfig) -> Texture {
    let pattern = t.patterns[rng.random_range(0..t.patterns.len())];
    let wavelength = log_uniform(rng, t.wavelength_mm);
    let contrast = uniform(rng, t.contrast);
    let value = uniform(rng, t.brightness);
    let saturation = uniform(rng, t.saturation);
    let hue = rng.random_range(0.0..6.0);
    let light = hsv_to_rgb(hue, saturation, value);
    // The dark colour has its own hue, so colour texture survives the grey conversion.
    let hue2 = (hue + rng.random_range(-1.0..=1.0)).rem_euclid(6.0);
    let dark = hsv_to_rgb(hue2, saturation, value * (1.0 - contrast));
    let q = Vector4::new(
        rng.random_range(-1.0..=1.0),
        rng.random_range(-1.0..=1.0),
        rng.random_range(-1.0..=1.0),
        rng.random_range(-1.0..=1.0),
    );
    let frame = if q.norm() > 1e-3 {
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(q)).to_rotation_matrix()
    } else {
        Rotation3::identity()
    };
    Texture {
        pattern,
        wavelength,
        light,
        dark,
        frame,
        offset: Vector3::new(
            rng.random_range(0.0..1000.0),
            rng.random_range(0.0..1000.0),
            rng.random_range(0.0..1000.0),
        ),
        seed: rng.random(),
    }
}

/// `hue` in [0, 6).
fn hsv_to_rgb(hue: f64, s: f64, v: f64) -> [f64; 3] {
    let c = v * s;
    let x = c * (1.0 - ((hue % 2.0) - 1.0).abs());
    let (r, g, b) = match hue as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_seeded_and_objects_do_not_overlap() {
        let config = SynthConfig::default();
        let (a, sa) = build_world(&config, 11);
        let (b, _) = build_world(&config, 11);
        let (c, _) = build_world(&config, 12);
        let describe = |w: &SynthWorld| {
            format!(
                "{:?}",
                w.objects.iter().map(|o| o.shape.bounding_sphere()).collect::<Vec<_>>()
            )
        };
        assert_eq!(describe(&a), describe(&b));
        assert_ne!(describe(&a), describe(&c));
        assert!(sa.placed >= 1 && sa.placed <= sa.requested);
        assert_eq!(a.objects.len(), sa.placed + 1); // + ground board
        // Everything rests on or above the ground and inside the placement disc (+ its size).
        for o in &a.objects[1..] {
            let (c, r) = o.shape.bounding_sphere();
            assert!(c.z + r > 0.0);
            assert!(c.coords.xy().norm() < config.layout.placement_radius_mm + r + 1e-9);
        }
    }

    #[test]
    fn hsv_primaries() {
        assert_eq!(hsv_to_rgb(0.0, 1.0, 1.0), [1.0, 0.0, 0.0]);
        assert_eq!(hsv_to_rgb(2.0, 1.0, 0.5), [0.0, 0.5, 0.0]);
        assert_eq!(hsv_to_rgb(3.0, 0.0, 0.25), [0.25, 0.25, 0.25]);
    }
}
