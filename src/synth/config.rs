//! `configs/synth.toml`: every parameter of the synthetic-scene generator, with defaults that
//! give DTU-like scenes, and a validation that names the file and the offending key.
//!
//! Ranges are `[min, max]` pairs; each scene draws its own value from them (uniformly, or
//! log-uniformly for wavelengths), from a seed derived from `seed` and the scan number.

use super::texture::Pattern;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub type Range = [f64; 2];

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    /// Base seed; scan N's layout, lights, exposures and noise derive from (seed, N).
    pub seed: u64,
    pub cameras: RigConfig,
    pub render: RenderConfig,
    pub lights: LightsConfig,
    pub exposure: ExposureConfig,
    /// Default texture distribution of objects (and of the ground unless it has its own).
    pub texture: TextureConfig,
    pub ground: GroundConfig,
    pub layout: LayoutConfig,
    /// Object families (`[[object]]` tables), placed on the ground without overlap.
    #[serde(rename = "object")]
    pub objects: Vec<ObjectConfig>,
}

/// Cameras on arcs of a sphere around the object, like DTU's robot positions: `arcs` arcs
/// from the highest elevation (first, shortest) to the lowest (last, longest), visited in
/// alternating direction; the number of cameras per arc follows the arc's length.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RigConfig {
    pub views: usize,
    pub arcs: usize,
    /// Distance of every camera centre from the look-at point (mm).
    pub radius_mm: f64,
    /// Elevation of the lowest and the highest arc above the ground plane (degrees).
    pub elevation_deg: Range,
    /// Azimuth extent of every arc (degrees), centred on azimuth 0.
    pub azimuth_span_deg: f64,
    /// Height of the look-at point above the ground (mm).
    pub look_at_height_mm: f64,
    pub width: usize,
    pub height: usize,
    /// Horizontal field of view (degrees); square pixels, principal point at the centre.
    pub fov_x_deg: f64,
    /// Use DTU's real camera poses instead of generated arcs: a `Calibration/cal18` folder
    /// (relative to the config file). `views` picks positions 1..=views; `arcs`, `radius_mm`,
    /// `elevation_deg`, `azimuth_span_deg` and `fov_x_deg` are then unused, and the 1600×1200
    /// intrinsics are scaled and centre-cropped to `width`×`height`.
    pub dtu_calibration: Option<PathBuf>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Supersampling: n×n rays per pixel for the colour (depth is always the pixel centre).
    pub samples_per_axis: usize,
    /// Grey value (0–255) of pixels that see no surface.
    pub background: f64,
    pub shadows: bool,
    /// Spacing of the ground-truth point cloud samples (mm).
    pub cloud_spacing_mm: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct LightsConfig {
    /// Number of point lights per scene, `[min, max]`.
    pub count: [usize; 2],
    /// Ambient light (fraction of albedo).
    pub ambient: f64,
    /// Total intensity of all lights at their distance to the scene centre (split evenly).
    pub intensity: f64,
    pub elevation_deg: Range,
    pub distance_mm: Range,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExposureConfig {
    /// Per-view gain (exposure × sensor gain), drawn for every view; `[1, 1]` = constant.
    pub gain: Range,
    /// Standard deviation of additive Gaussian sensor noise (grey levels, 0–255 scale).
    pub noise_sigma: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct TextureConfig {
    /// Patterns to draw from (uniformly; list one twice to weight it).
    pub patterns: Vec<Pattern>,
    /// Period of the coarsest pattern component (mm), drawn log-uniformly.
    pub wavelength_mm: Range,
    /// 0 = no visible texture, 1 = black to full colour.
    pub contrast: Range,
    /// Brightest albedo of the texture (0–1).
    pub brightness: Range,
    /// Colour saturation (0 = grey).
    pub saturation: Range,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundConfig {
    /// A square textured board under the objects (DTU's table); without it, everything
    /// around the objects is background (depth 0).
    pub enabled: bool,
    pub size_mm: f64,
    pub specular: Range,
    /// Texture distribution of the board (default: the top-level `[texture]`).
    pub texture: Option<TextureConfig>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct LayoutConfig {
    /// Objects are placed inside this disc around the look-at point (mm).
    pub placement_radius_mm: f64,
}

/// The primitives a config may name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeKind {
    Sphere,
    Box,
    Plane,
    HeightField,
    Cylinder,
}

impl ShapeKind {
    pub fn name(self) -> &'static str {
        match self {
            ShapeKind::Sphere => "sphere",
            ShapeKind::Box => "box",
            ShapeKind::Plane => "plane",
            ShapeKind::HeightField => "height_field",
            ShapeKind::Cylinder => "cylinder",
        }
    }

    /// Default `size_mm`: sphere radius, box edge, panel edge, patch edge, cylinder length.
    fn default_size(self) -> Range {
        match self {
            ShapeKind::Sphere => [20.0, 50.0],
            ShapeKind::Box => [30.0, 90.0],
            ShapeKind::Plane => [50.0, 120.0],
            ShapeKind::HeightField => [80.0, 150.0],
            ShapeKind::Cylinder => [40.0, 140.0],
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectConfig {
    pub kind: ShapeKind,
    /// How many per scene, `[min, max]`.
    #[serde(default = "one_one")]
    pub count: [usize; 2],
    /// Sphere radius, box edge, panel edge, height-field patch edge or cylinder length (mm).
    pub size_mm: Option<Range>,
    /// Cylinder radius (mm); cylinders only. Default [0.8, 3]: thin structures.
    pub radius_mm: Option<Range>,
    /// Height of the bumps (mm); height fields only. Default [5, 30].
    pub relief_mm: Option<Range>,
    /// Tilt from vertical (degrees); cylinders and planes only. Default [0, 30].
    pub tilt_deg: Option<Range>,
    #[serde(default = "default_specular")]
    pub specular: Range,
    #[serde(default = "default_shininess")]
    pub shininess: Range,
    /// Texture distribution (default: the top-level `[texture]`).
    pub texture: Option<TextureConfig>,
}

fn one_one() -> [usize; 2] {
    [1, 1]
}
fn default_specular() -> Range {
    [0.0, 0.5]
}
fn default_shininess() -> Range {
    [10.0, 200.0]
}

impl ObjectConfig {
    pub fn size(&self) -> Range {
        self.size_mm.unwrap_or(self.kind.default_size())
    }
    pub fn radius(&self) -> Range {
        self.radius_mm.unwrap_or([0.8, 3.0])
    }
    pub fn relief(&self) -> Range {
        self.relief_mm.unwrap_or([5.0, 30.0])
    }
    pub fn tilt(&self) -> Range {
        self.tilt_deg.unwrap_or([0.0, 30.0])
    }
}

impl Default for SynthConfig {
    fn default() -> Self {
        // Spelled out (as in configs/synth.toml) rather than left to the per-kind fallbacks.
        let object = |kind: ShapeKind, count| ObjectConfig {
            kind,
            count,
            size_mm: Some(kind.default_size()),
            radius_mm: (kind == ShapeKind::Cylinder).then_some([0.8, 3.0]),
            relief_mm: (kind == ShapeKind::HeightField).then_some([5.0, 30.0]),
            tilt_deg: matches!(kind, ShapeKind::Cylinder | ShapeKind::Plane).then_some([0.0, 30.0]),
            specular: default_specular(),
            shininess: default_shininess(),
            texture: None,
        };
        SynthConfig {
            seed: 2017,
            cameras: RigConfig::default(),
            render: RenderConfig::default(),
            lights: LightsConfig::default(),
            exposure: ExposureConfig::default(),
            texture: TextureConfig::default(),
            ground: GroundConfig::default(),
            layout: LayoutConfig::default(),
            objects: vec![
                object(ShapeKind::HeightField, [0, 1]),
                object(ShapeKind::Box, [1, 3]),
                object(ShapeKind::Sphere, [1, 3]),
                object(ShapeKind::Plane, [0, 2]),
                object(ShapeKind::Cylinder, [2, 6]),
            ],
        }
    }
}

impl Default for RigConfig {
    fn default() -> Self {
        RigConfig {
            views: 49,
            arcs: 6,
            radius_mm: 600.0,
            elevation_deg: [25.0, 65.0],
            azimuth_span_deg: 110.0,
            look_at_height_mm: 40.0,
            width: 640,
            height: 512,
            fov_x_deg: 31.0,
            dtu_calibration: None,
        }
    }
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            samples_per_axis: 2,
            background: 8.0,
            shadows: true,
            cloud_spacing_mm: 0.5,
        }
    }
}

impl Default for LightsConfig {
    fn default() -> Self {
        LightsConfig {
            count: [1, 3],
            ambient: 0.12,
            intensity: 0.85,
            elevation_deg: [30.0, 80.0],
            distance_mm: [600.0, 1200.0],
        }
    }
}

impl Default for ExposureConfig {
    fn default() -> Self {
        ExposureConfig {
            gain: [0.8, 1.25],
            noise_sigma: 1.0,
        }
    }
}

impl Default for TextureConfig {
    fn default() -> Self {
        TextureConfig {
            patterns: vec![
                Pattern::Noise,
                Pattern::Noise,
                Pattern::Checker,
                Pattern::Stripes,
                Pattern::Plain,
            ],
            wavelength_mm: [2.0, 40.0],
            contrast: [0.05, 0.9],
            brightness: [0.5, 0.95],
            saturation: [0.0, 0.6],
        }
    }
}

impl Default for GroundConfig {
    fn default() -> Self {
        GroundConfig {
            enabled: true,
            size_mm: 500.0,
            specular: [0.0, 0.05],
            texture: None,
        }
    }
}

impl Default for LayoutConfig {
    fn default() -> Self {
        LayoutConfig {
            placement_radius_mm: 130.0,
        }
    }
}

impl SynthConfig {
    /// Reads, parses and validates a TOML config; every error names `path`.
    pub fn load(path: &Path) -> Result<SynthConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let mut config = Self::from_toml(&text, path)?;
        // Paths in the file are relative to the file.
        if let (Some(dir), Some(parent)) = (&config.cameras.dtu_calibration, path.parent())
            && dir.is_relative()
        {
            config.cameras.dtu_calibration = Some(parent.join(dir));
        }
        if let Some(dir) = &config.cameras.dtu_calibration
            && !dir.is_dir()
        {
            return Err(Error::invalid(
                path,
                format!("cameras.dtu_calibration: {} is not a folder", dir.display()),
            ));
        }
        Ok(config)
    }

    /// Parses and validates TOML text; `path` is named in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<SynthConfig> {
        let config: SynthConfig = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
                .unwrap_or(0);
            Error::parse(path, line, e.message().trim().to_string())
        })?;
        config.validate(path)?;
        Ok(config)
    }

    /// Checks every value; `path` is the config file named in the error.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let bad = |msg: String| Err(Error::invalid(path, msg));
        let c = &self.cameras;
        if c.views == 0 || c.views > crate::limits::MAX_SYNTH_VIEWS {
            return bad(format!(
                "cameras.views must be in 1..={}, got {}",
                crate::limits::MAX_SYNTH_VIEWS,
                c.views
            ));
        }
        if c.dtu_calibration.is_none() && (c.arcs == 0 || c.arcs > c.views) {
            return bad(format!(
                "cameras.arcs must be in 1..=views ({}), got {}",
                c.views, c.arcs
            ));
        }
        positive(path, "cameras.radius_mm", c.radius_mm)?;
        range(path, "cameras.elevation_deg", c.elevation_deg, 0.0, 89.0)?;
        if c.elevation_deg[0] <= 0.0 {
            return bad(format!(
                "cameras.elevation_deg must be above the ground (> 0), got {:?}",
                c.elevation_deg
            ));
        }
        within(path, "cameras.azimuth_span_deg", c.azimuth_span_deg, 0.0, 360.0)?;
        finite(path, "cameras.look_at_height_mm", c.look_at_height_mm)?;
        if c.width < 2 || c.height < 2 || c.width > 20_000 || c.height > 20_000 {
            return bad(format!(
                "cameras.width and cameras.height must be in 2..=20000, got {}×{}",
                c.width, c.height
            ));
        }
        within(path, "cameras.fov_x_deg", c.fov_x_deg, 1.0, 150.0)?;

        let r = &self.render;
        if !(1..=8).contains(&r.samples_per_axis) {
            return bad(format!(
                "render.samples_per_axis must be in 1..=8, got {}",
                r.samples_per_axis
            ));
        }
        within(path, "render.background", r.background, 0.0, 255.0)?;
        within(path, "render.cloud_spacing_mm", r.cloud_spacing_mm, 0.05, 100.0)?;

        let l = &self.lights;
        if l.count[0] == 0 || l.count[0] > l.count[1] || l.count[1] > 16 {
            return bad(format!(
                "lights.count must be [min, max] with 1 ≤ min ≤ max ≤ 16, got {:?}",
                l.count
            ));
        }
        within(path, "lights.ambient", l.ambient, 0.0, 1.0)?;
        within(path, "lights.intensity", l.intensity, 0.0, 10.0)?;
        range(path, "lights.elevation_deg", l.elevation_deg, 1.0, 90.0)?;
        range(path, "lights.distance_mm", l.distance_mm, 1.0, 1e6)?;

        range(path, "exposure.gain", self.exposure.gain, 1e-3, 100.0)?;
        within(path, "exposure.noise_sigma", self.exposure.noise_sigma, 0.0, 255.0)?;

        self.texture.validate(path, "texture")?;
        let g = &self.ground;
        if g.enabled {
            within(path, "ground.size_mm", g.size_mm, 1.0, 1e5)?;
        }
        range(path, "ground.specular", g.specular, 0.0, 10.0)?;
        if let Some(t) = &g.texture {
            t.validate(path, "ground.texture")?;
        }
        within(
            path,
            "layout.placement_radius_mm",
            self.layout.placement_radius_mm,
            0.0,
            1e5,
        )?;

        for (i, o) in self.objects.iter().enumerate() {
            let key = format!("object[{i}] ({})", o.kind.name());
            if o.count[0] > o.count[1] || o.count[1] > 1000 {
                return bad(format!(
                    "{key}.count must be [min, max] with min ≤ max ≤ 1000, got {:?}",
                    o.count
                ));
            }
            range(path, &format!("{key}.size_mm"), o.size(), 1e-3, 1e5)?;
            let only = |field: &str, set: bool, kinds: &[ShapeKind]| -> Result<()> {
                if set && !kinds.contains(&o.kind) {
                    let names: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
                    return Err(Error::invalid(
                        path,
                        format!("{key}.{field} applies to {} only", names.join(" and ")),
                    ));
                }
                Ok(())
            };
            only("radius_mm", o.radius_mm.is_some(), &[ShapeKind::Cylinder])?;
            only("relief_mm", o.relief_mm.is_some(), &[ShapeKind::HeightField])?;
            only(
                "tilt_deg",
                o.tilt_deg.is_some(),
                &[ShapeKind::Cylinder, ShapeKind::Plane],
            )?;
            range(path, &format!("{key}.radius_mm"), o.radius(), 1e-3, 1e5)?;
            range(path, &format!("{key}.relief_mm"), o.relief(), 0.0, 1e5)?;
            range(path, &format!("{key}.tilt_deg"), o.tilt(), 0.0, 80.0)?;
            range(path, &format!("{key}.specular"), o.specular, 0.0, 10.0)?;
            range(path, &format!("{key}.shininess"), o.shininess, 1.0, 1e5)?;
            if let Some(t) = &o.texture {
                t.validate(path, &format!("{key}.texture"))?;
            }
        }
        Ok(())
    }
}

impl TextureConfig {
    fn validate(&self, path: &Path, key: &str) -> Result<()> {
        if self.patterns.is_empty() {
            return Err(Error::invalid(path, format!("{key}.patterns is empty")));
        }
        range(path, &format!("{key}.wavelength_mm"), self.wavelength_mm, 1e-3, 1e5)?;
        range(path, &format!("{key}.contrast"), self.contrast, 0.0, 1.0)?;
        range(path, &format!("{key}.brightness"), self.brightness, 0.0, 1.0)?;
        range(path, &format!("{key}.saturation"), self.saturation, 0.0, 1.0)?;
        Ok(())
    }
}

fn finite(path: &Path, key: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(path, format!("{key} must be a finite number, got {v}")))
    }
}

fn positive(path: &Path, key: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            path,
            format!("{key} must be a finite number > 0, got {v}"),
        ))
    }
}

fn within(path: &Path, key: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(Error::invalid(path, format!("{key} must be in [{lo}, {hi}], got {v}")))
    }
}

/// A `[min, max]` pair inside `[lo, hi]`.
fn range(path: &Path, key: &str, r: Range, lo: f64, hi: f64) -> Result<()> {
    if r.iter().all(|v| v.is_finite() && *v >= lo && *v <= hi) && r[0] <= r[1] {
        Ok(())
    } else {
        Err(Error::invalid(
            path,
            format!(
                "{key} must be [min, max] with {lo} ≤ min ≤ max ≤ {hi}, got [{}, {}]",
                r[0], r[1]
            ),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_an_empty_file_means_defaults() {
        let p = Path::new("synth.toml");
        SynthConfig::default().validate(p).unwrap();
        let c = SynthConfig::from_toml("", p).unwrap();
        assert_eq!(c.cameras.views, 49);
        assert_eq!(c.objects.len(), 5);
    }

    #[test]
    fn shipped_config_equals_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/synth.toml");
        let shipped = SynthConfig::load(&path).unwrap();
        let json = |c: &SynthConfig| serde_json::to_string(c).unwrap();
        assert_eq!(json(&shipped), json(&SynthConfig::default()));
    }

    #[test]
    fn misplaced_option_is_rejected() {
        let text = "[[object]]\nkind = \"sphere\"\nradius_mm = [1.0, 2.0]\n";
        let e = SynthConfig::from_toml(text, Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.toml") && e.contains("radius_mm applies to cylinder only"),
            "{e}"
        );
    }

    #[test]
    fn typo_in_a_key_is_rejected_with_its_line() {
        let text = "seed = 3\n[cameras]\nveiws = 4\n";
        let e = SynthConfig::from_toml(text, Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("c.toml:3:") && e.contains("veiws"), "{e}");
    }
}
