//! One synthetic scan end to end: layout → render every view → GT cloud → files in the DTU
//! layout, each written atomically.

use super::cloud::{effective_spacing, visible_surface_cloud};
use super::config::SynthConfig;
use super::dtu_layout::{DtuLayout, write_calibration};
use super::layout::{LayoutStats, NOISE_STREAM, build_world, view_gains};
use super::render::{Exposure, RenderSettings, RenderedView, render_view};
use super::rig::rig_cameras;
use super::seed::derive;
use super::world::SynthWorld;
use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::gray_image::GrayImage;
use crate::io::atomic::write_bytes_atomic;
use crate::io::pfm::write_pfm;
use crate::scene::{DepthRange, GroundTruthFiles, Scene, View};
use rayon::prelude::*;
use std::path::Path;
use std::time::Instant;

/// Everything that defines one scan before rendering.
#[derive(Clone, Debug)]
pub struct SynthScene {
    pub scan: u32,
    /// Seed of this scan, derived from the config seed and the scan number.
    pub seed: u64,
    pub world: SynthWorld,
    pub cameras: Vec<Camera>,
    pub exposures: Vec<Exposure>,
    pub layout: LayoutStats,
}

/// The seed of scan `scan` under the config seed: scans are independent, and scan N is the
/// same scene whether it is made alone (`--first-scan N`) or among others.
pub fn scene_seed(config_seed: u64, scan: u32) -> u64 {
    derive(config_seed, scan as u64)
}

impl SynthScene {
    /// Fails only when the rig's calibration files (`cameras.dtu_calibration`) are unusable.
    pub fn new(config: &SynthConfig, scan: u32) -> Result<Self> {
        let seed = scene_seed(config.seed, scan);
        let (world, layout) = build_world(config, seed);
        let cameras = rig_cameras(&config.cameras)?;
        let gains = view_gains(config, seed, cameras.len());
        let noise = derive(seed, NOISE_STREAM);
        let exposures = gains
            .into_iter()
            .enumerate()
            .map(|(i, gain)| Exposure {
                gain,
                noise_sigma: config.exposure.noise_sigma,
                noise_seed: derive(noise, i as u64),
            })
            .collect();
        Ok(SynthScene {
            scan,
            seed,
            world,
            cameras,
            exposures,
            layout,
        })
    }

    pub fn render_settings(config: &SynthConfig) -> RenderSettings {
        RenderSettings {
            samples_per_axis: config.render.samples_per_axis,
            background: config.render.background,
        }
    }

    /// Renders view `i` (0-based).
    pub fn render(&self, config: &SynthConfig, i: usize) -> RenderedView {
        render_view(
            &self.world,
            &self.cameras[i],
            &Self::render_settings(config),
            &self.exposures[i],
        )
    }
}

impl SynthScene {
    /// Renders every view into an in-memory [`Scene`] (views named "1", "2", … by position,
    /// GT depth attached, depth range from the GT with a 5 % margin), for tests and
    /// experiments that need no files. `root` is only recorded as the scene's folder.
    pub fn to_scene(&self, config: &SynthConfig, root: &Path) -> Scene {
        let layout = DtuLayout::new(root);
        let views: Vec<View> = (0..self.cameras.len())
            .into_par_iter()
            .map(|i| {
                let r = self.render(config, i);
                View {
                    name: (i + 1).to_string(),
                    path: layout.image(self.scan, i + 1),
                    image: GrayImage::from_rgb(&r.rgb),
                    rgb: r.rgb,
                    camera: self.cameras[i].clone(),
                    gt_depth: Some(r.depth),
                    depth_range: None,
                }
            })
            .collect();
        let (lo, hi) = views
            .iter()
            .filter_map(|v| v.gt_depth.as_ref())
            .map(depth_stats)
            .fold((f32::INFINITY, 0f32), |(a, b), (lo, hi, _)| (a.min(lo), b.max(hi)));
        Scene {
            name: format!("scan{}", self.scan),
            root: root.to_path_buf(),
            format: "synth".into(),
            unit: "mm".into(),
            views,
            depth_range: DepthRange::new(lo as f64 * 0.95, hi as f64 * 1.05).ok(),
            gt_files: GroundTruthFiles {
                cloud: Some(layout.cloud(self.scan)),
                obs_mask: None,
                plane: None,
            },
            pairs: Vec::new(),
        }
    }
}

/// What was made, for the log line.
#[derive(Clone, Debug)]
pub struct ScanSummary {
    pub scan: u32,
    pub views: usize,
    pub width: usize,
    pub height: usize,
    pub objects_placed: usize,
    pub objects_requested: usize,
    pub lights: usize,
    pub cloud_points: usize,
    /// Spacing of the cloud samples (mm): the config's, or coarser for very large surfaces.
    pub cloud_spacing_mm: f64,
    /// Smallest and largest GT depth over all views (mm); `None` if no view sees a surface.
    pub depth_range: Option<(f32, f32)>,
    /// Fraction of pixels with GT depth, over all views.
    pub coverage: f64,
    pub render_seconds: f64,
    pub cloud_seconds: f64,
}

/// Renders scan `scan` of `config` into `out` (DTU layout).
pub fn write_scan(config: &SynthConfig, out: &Path, scan: u32) -> Result<ScanSummary> {
    let layout = DtuLayout::new(out);
    let scene = SynthScene::new(config, scan)?;
    write_calibration(&layout, &scene.cameras)?;

    let t0 = Instant::now();
    let per_view: Vec<Result<(f32, f32, usize)>> = (0..scene.cameras.len())
        .into_par_iter()
        .map(|i| {
            let view = scene.render(config, i);
            let img_path = layout.image(scan, i + 1);
            write_bytes_atomic(&img_path, &encode_png(&view.rgb, &img_path)?)?;
            write_pfm(&layout.depth(scan, i + 1), &view.depth)?;
            Ok(depth_stats(&view.depth))
        })
        .collect();
    let render_seconds = t0.elapsed().as_secs_f64();
    let (mut lo, mut hi, mut covered) = (f32::INFINITY, 0f32, 0usize);
    for r in per_view {
        let (a, b, n) = r?;
        lo = lo.min(a);
        hi = hi.max(b);
        covered += n;
    }

    let t1 = Instant::now();
    let cloud_spacing = effective_spacing(&scene.world, config.render.cloud_spacing_mm);
    let cloud = visible_surface_cloud(&scene.world, &scene.cameras, cloud_spacing);
    let cloud_path = layout.cloud(scan);
    data_prep::ply::write_point_cloud(&cloud_path, &cloud).map_err(|e| Error::invalid(&cloud_path, e.to_string()))?;
    let cloud_seconds = t1.elapsed().as_secs_f64();

    let manifest = manifest(config, &scene);
    let manifest_path = layout.manifest(scan);
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| Error::invalid(&manifest_path, e.to_string()))?;
    write_bytes_atomic(&manifest_path, text.as_bytes())?;

    let (w, h) = (config.cameras.width, config.cameras.height);
    Ok(ScanSummary {
        scan,
        views: scene.cameras.len(),
        width: w,
        height: h,
        objects_placed: scene.layout.placed,
        objects_requested: scene.layout.requested,
        lights: scene.world.lights.len(),
        cloud_points: cloud.points.len(),
        cloud_spacing_mm: cloud_spacing,
        depth_range: (covered > 0).then_some((lo, hi)),
        coverage: covered as f64 / (w * h * scene.cameras.len()) as f64,
        render_seconds,
        cloud_seconds,
    })
}

pub fn encode_png(rgb: &image::RgbImage, path: &Path) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    rgb.write_with_encoder(image::codecs::png::PngEncoder::new(&mut bytes))
        .map_err(|e| Error::image(path, e))?;
    Ok(bytes)
}

/// (min, max, count) of the valid depths.
fn depth_stats(d: &DepthMap) -> (f32, f32, usize) {
    d.data
        .iter()
        .filter(|v| DepthMap::is_valid(**v))
        .fold((f32::INFINITY, 0f32, 0usize), |(lo, hi, n), &v| {
            (lo.min(v), hi.max(v), n + 1)
        })
}

/// Provenance of a scan: its seed, the config, and the drawn objects, lights and gains.
fn manifest(config: &SynthConfig, scene: &SynthScene) -> serde_json::Value {
    let objects: Vec<serde_json::Value> = scene
        .world
        .objects
        .iter()
        .map(|o| {
            let (c, r) = o.shape.bounding_sphere();
            let t = &o.material.texture;
            serde_json::json!({
                "kind": o.shape.kind(),
                "bounding_sphere_mm": { "center": [c.x, c.y, c.z], "radius": r },
                "pattern": t.pattern,
                "wavelength_mm": t.wavelength,
                "light_albedo": t.light,
                "dark_albedo": t.dark,
                "specular": o.material.specular,
                "shininess": o.material.shininess,
            })
        })
        .collect();
    let lights: Vec<serde_json::Value> = scene
        .world
        .lights
        .iter()
        .map(|l| {
            serde_json::json!({
                "position_mm": [l.position.x, l.position.y, l.position.z],
                "intensity": l.intensity,
                "reference_distance_mm": l.reference_distance,
            })
        })
        .collect();
    let gains: Vec<f64> = scene.exposures.iter().map(|e| e.gain).collect();
    serde_json::json!({
        "generator": "mpsim synth",
        "scan": scene.scan,
        "scene_seed": scene.seed,
        "unit": "mm",
        "objects": objects,
        "lights": lights,
        "ambient": scene.world.ambient,
        "view_gains": gains,
        "config": config,
    })
}
