//! Photometry of `mpsim synth`: diffuse scenes are consistent under ground-truth warps,
//! specular highlights move between views while the texture does not, per-view gain scales
//! the grey values, and the sensor noise has the configured strength.

use mpsim::camera::Camera;
use mpsim::depth_map::DepthMap;
use mpsim::gray_image::GrayImage;
use mpsim::synth::light::PointLight;
use mpsim::synth::material::Material;
use mpsim::synth::rect::Rect;
use mpsim::synth::rig::{intrinsics, look_at};
use mpsim::synth::shape::Shape;
use mpsim::synth::sphere::Sphere;
use mpsim::synth::texture::{Pattern, Texture};
use mpsim::synth::{Exposure, RenderSettings, SynthConfig, SynthObject, SynthScene, SynthWorld, render_view};
use nalgebra::{Point3, Rotation3, Vector3};
use std::path::Path;

/// A diffuse, noise-free, constant-exposure scene from the default object mix, three views
/// 10° apart.
const DIFFUSE: &str = r#"
seed = 11
[cameras]
views = 3
arcs = 1
azimuth_span_deg = 20.0
width = 160
height = 128
[exposure]
gain = [1.0, 1.0]
noise_sigma = 0.0
[ground]
specular = [0.0, 0.0]
[[object]]
kind = "box"
count = [2, 2]
specular = [0.0, 0.0]
[[object]]
kind = "sphere"
count = [2, 2]
specular = [0.0, 0.0]
[[object]]
kind = "cylinder"
count = [3, 3]
specular = [0.0, 0.0]
"#;

fn grey(rgb: &image::RgbImage) -> GrayImage {
    GrayImage::from_rgb(rgb)
}

/// For each reference pixel with GT depth whose point the source sees (its GT depth agrees
/// at all four bilinear neighbours, so no occlusion boundary is involved): (ref grey, source
/// grey sampled through the GT warp, pixel index).
fn gt_warp_pairs(
    ref_cam: &Camera,
    ref_img: &GrayImage,
    ref_depth: &DepthMap,
    src_cam: &Camera,
    src_img: &GrayImage,
    src_depth: &DepthMap,
) -> Vec<(f32, f32, usize)> {
    let mut out = Vec::new();
    for y in 0..ref_img.height {
        for x in 0..ref_img.width {
            let d = ref_depth.get(x, y) as f64;
            if d <= 0.0 {
                continue;
            }
            let p = ref_cam.unproject(x as f64, y as f64, d);
            let (q, z) = src_cam.project(&p);
            let Some(v) = src_img.sample(q.x, q.y) else { continue };
            let (x0, y0) = (q.x.floor() as usize, q.y.floor() as usize);
            let visible = [(0, 0), (1, 0), (0, 1), (1, 1)].iter().all(|(dx, dy)| {
                let (xx, yy) = ((x0 + dx).min(src_img.width - 1), (y0 + dy).min(src_img.height - 1));
                (src_depth.get(xx, yy) as f64 - z).abs() < 0.003 * z
            });
            if visible {
                out.push((ref_img.get(x, y), v, y * ref_img.width + x));
            }
        }
    }
    out
}

fn mean_abs(pairs: &[(f32, f32, usize)]) -> f64 {
    pairs.iter().map(|(a, b, _)| (a - b).abs() as f64).sum::<f64>() / pairs.len() as f64
}

#[test]
fn diffuse_scene_is_photometrically_consistent_under_gt_warps() {
    let config = SynthConfig::from_toml(DIFFUSE, Path::new("diffuse.toml")).unwrap();
    let scene = SynthScene::new(&config, 1).unwrap();
    let views: Vec<_> = (0..3).map(|i| scene.render(&config, i)).collect();
    let imgs: Vec<_> = views.iter().map(|v| grey(&v.rgb)).collect();
    for src in [0, 2] {
        let pairs = gt_warp_pairs(
            &scene.cameras[1],
            &imgs[1],
            &views[1].depth,
            &scene.cameras[src],
            &imgs[src],
            &views[src].depth,
        );
        assert!(
            pairs.len() > 160 * 128 / 2,
            "only {} pixels visible in both",
            pairs.len()
        );
        let warped = mean_abs(&pairs);
        // Without the warp (same pixel in the other view) the images disagree a lot.
        let unwarped = pairs
            .iter()
            .map(|(a, _, i)| (a - imgs[src].data[*i]).abs() as f64)
            .sum::<f64>()
            / pairs.len() as f64;
        assert!(
            warped < 1.5,
            "view {src} → 1: mean |Δgrey| {warped:.2} under the GT warp"
        );
        assert!(unwarped > 4.0 * warped, "unwarped {unwarped:.2} vs warped {warped:.2}");
    }
}

#[test]
fn exposure_gain_scales_grey_values_between_views() {
    let text = DIFFUSE.replace("gain = [1.0, 1.0]", "gain = [0.7, 1.4]");
    let config = SynthConfig::from_toml(&text, Path::new("gain.toml")).unwrap();
    let scene = SynthScene::new(&config, 1).unwrap();
    let (g0, g1) = (scene.exposures[0].gain, scene.exposures[1].gain);
    assert!((g0 - g1).abs() > 0.01, "gains {g0} and {g1} should differ");
    let v0 = scene.render(&config, 0);
    let v1 = scene.render(&config, 1);
    let pairs = gt_warp_pairs(
        &scene.cameras[1],
        &grey(&v1.rgb),
        &v1.depth,
        &scene.cameras[0],
        &grey(&v0.rgb),
        &v0.depth,
    );
    // Linear radiance: the ratio of corresponding grey values is the ratio of the gains
    // (away from saturation and from the darkest values, where quantisation dominates).
    let mut ratios: Vec<f64> = pairs
        .iter()
        .filter(|(a, b, _)| *a > 40.0 && *a < 250.0 && *b > 40.0 && *b < 250.0)
        .map(|(a, b, _)| (*b / *a) as f64)
        .collect();
    assert!(ratios.len() > 1000);
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    assert!(
        (median - g0 / g1).abs() < 0.02 * g0 / g1,
        "median ratio {median:.4}, gains give {:.4}",
        g0 / g1
    );
}

#[test]
fn sensor_noise_has_the_configured_sigma_and_is_seeded() {
    let config = SynthConfig::from_toml(DIFFUSE, Path::new("diffuse.toml")).unwrap();
    let scene = SynthScene::new(&config, 1).unwrap();
    let settings = SynthScene::render_settings(&config);
    let clean = render_view(&scene.world, &scene.cameras[0], &settings, &Exposure::ideal());
    let noisy_exposure = Exposure {
        gain: 1.0,
        noise_sigma: 3.0,
        noise_seed: 99,
    };
    let noisy = render_view(&scene.world, &scene.cameras[0], &settings, &noisy_exposure);
    let again = render_view(&scene.world, &scene.cameras[0], &settings, &noisy_exposure);
    assert_eq!(noisy.rgb, again.rgb);
    assert_eq!(noisy.depth, clean.depth, "noise must not touch the GT depth");
    let diffs: Vec<f64> = clean
        .rgb
        .as_raw()
        .iter()
        .zip(noisy.rgb.as_raw())
        .filter(|(c, _)| **c > 15 && **c < 240)
        .map(|(c, n)| *n as f64 - *c as f64)
        .collect();
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    let sd = (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / diffs.len() as f64).sqrt();
    // Rounding both images adds ~1/12 of variance per quantisation: σ² ≈ 9 + 2/12.
    assert!(mean.abs() < 0.1, "noise mean {mean}");
    assert!((sd - (9.0f64 + 1.0 / 6.0).sqrt()).abs() < 0.15, "noise sd {sd}");
}

fn noise_texture(seed: u64, wavelength: f64) -> Texture {
    Texture {
        pattern: Pattern::Noise,
        wavelength,
        light: [0.85, 0.75, 0.6],
        dark: [0.25, 0.2, 0.2],
        frame: Rotation3::from_euler_angles(0.3, 0.5, 0.1),
        offset: Vector3::new(3.0, 7.0, 11.0),
        seed,
    }
}

/// A textured shiny sphere on a textured board, one light.
fn shiny_world(specular: f64) -> SynthWorld {
    let board = Rect {
        center: Point3::origin(),
        u: Vector3::x(),
        v: Vector3::y(),
        half_u: 250.0,
        half_v: 250.0,
    };
    let sphere = Sphere {
        center: Point3::new(0.0, 0.0, 40.0),
        radius: 40.0,
    };
    SynthWorld {
        objects: vec![
            SynthObject::new(
                Shape::Rect(board),
                Material {
                    texture: noise_texture(1, 12.0),
                    specular: 0.0,
                    shininess: 10.0,
                },
            ),
            SynthObject::new(
                Shape::Sphere(sphere),
                Material {
                    texture: noise_texture(2, 8.0),
                    specular,
                    shininess: 60.0,
                },
            ),
        ],
        lights: vec![PointLight {
            position: Point3::new(500.0, -200.0, 700.0),
            intensity: 0.7,
            reference_distance: 900.0,
        }],
        ambient: 0.15,
        shadows: true,
    }
}

#[test]
fn specular_highlights_move_between_views_while_the_texture_does_not() {
    let mut rig = SynthConfig::default().cameras;
    rig.width = 160;
    rig.height = 128;
    let k = intrinsics(&rig);
    let target = Point3::new(0.0, 0.0, 40.0);
    let cams: Vec<Camera> = [-10f64, 10.0]
        .iter()
        .map(|az| {
            let (az, el) = (az.to_radians(), 40f64.to_radians());
            let c = target + Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * 600.0;
            look_at(k, &c, &target, 160, 128)
        })
        .collect();
    let settings = RenderSettings {
        samples_per_axis: 2,
        background: 0.0,
    };
    let shiny = shiny_world(0.8);
    let matte = shiny_world(0.0);
    let render = |w: &SynthWorld, c: &Camera| render_view(w, c, &settings, &Exposure::ideal());
    let s: Vec<_> = cams.iter().map(|c| render(&shiny, c)).collect();
    let d: Vec<_> = cams.iter().map(|c| render(&matte, c)).collect();

    // The highlight is what the specular lobe adds: shiny − matte of the same view. Its peak,
    // back-projected with the GT depth, is a different point of the sphere in each view.
    let peaks: Vec<Point3<f64>> = (0..2)
        .map(|v| {
            let (gs, gd) = (grey(&s[v].rgb), grey(&d[v].rgb));
            let (i, added) = gs
                .data
                .iter()
                .zip(&gd.data)
                .map(|(a, b)| a - b)
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert!(added > 60.0, "view {v}: highlight adds only {added} grey levels");
            let (x, y) = (i % 160, i / 160);
            let p = cams[v].unproject(x as f64, y as f64, s[v].depth.get(x, y) as f64);
            assert!(
                ((p - Point3::new(0.0, 0.0, 40.0)).norm() - 40.0).abs() < 1.0,
                "peak not on the sphere"
            );
            p
        })
        .collect();
    let moved = (peaks[0] - peaks[1]).norm();
    // Views 20° apart: the mirror point moves by ~10° of arc, ≈ 7 mm on a 40 mm sphere.
    assert!(moved > 4.0, "highlight moved only {moved:.2} mm");

    // The texture stays: the matte views agree under the GT warp, the shiny ones do not
    // where the highlight is.
    let pairs = |imgs: &[mpsim::synth::RenderedView]| {
        gt_warp_pairs(
            &cams[0],
            &grey(&imgs[0].rgb),
            &imgs[0].depth,
            &cams[1],
            &grey(&imgs[1].rgb),
            &imgs[1].depth,
        )
    };
    let matte_pairs = pairs(&d);
    let shiny_pairs = pairs(&s);
    let matte_err = mean_abs(&matte_pairs);
    assert!(matte_err < 2.0, "matte warp error {matte_err:.2}");
    // Resampling a sharp shadow edge leaves a few large residuals even in the matte pair,
    // so compare the 99.5th percentiles: only the highlight moves a lot.
    let p995 = |pairs: &[(f32, f32, usize)]| {
        let mut e: Vec<f32> = pairs.iter().map(|(a, b, _)| (a - b).abs()).collect();
        e.sort_by(f32::total_cmp);
        e[e.len() * 995 / 1000]
    };
    let (matte_tail, shiny_tail) = (p995(&matte_pairs), p995(&shiny_pairs));
    assert!(matte_tail < 12.0, "matte 99.5 % warp error {matte_tail}");
    assert!(
        shiny_tail > 3.0 * matte_tail,
        "shiny tail {shiny_tail} vs matte {matte_tail}"
    );
}
