//! `sweep.json`, the record `mpsim infer` writes beside its depth map: which scene, reference,
//! scale and depth planes produced it. One type for the writer (`mpsim infer` fills every field)
//! and the reader (`mpsim eval`, which also accepts hand-written records, so every field is
//! optional there): the evaluator measures plane steps on the planes the sweep actually used.

use crate::error::{Error, Result};
use crate::scene::DepthRange;
use crate::sweep::depth_planes::DepthPlanes;
use std::path::{Path, PathBuf};

/// The sweep's record. Unknown fields are ignored when reading; absent ones are `None` (and
/// are not written).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize, serde::Serialize)]
pub struct SweepRecord {
    #[serde(skip)]
    pub path: PathBuf,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scene: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// The scene's length unit ("mm", "m", "arbitrary").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    /// View name (a string, or a number in hand-written records).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sources: Option<Vec<String>>,
    /// `--align-sources`: the factor each source's baseline was divided by, in `sources`' order
    /// (1: kept).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_scales: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub planes: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth_max: Option<f64>,
    /// `--similarity` (sad, zncc, sift, learned, learned-stereo).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub similarity: Option<String>,
    /// The `--preset` the options came from ("stills", "video", "paper"; absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// The cost's full name, e.g. "zncc-9-bestk:2".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cost: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub window: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub consensus: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub box_filter: Option<usize>,
    /// `--textured-box M --texture-std T` as [M, T].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub textured_box: Option<(usize, f32)>,
    /// `--guided-eps E`: the guided filter over the box window instead of the box.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guided_eps: Option<f32>,
    /// `--textured-scene-filter F --textured-scene-share S` as [F, S].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub textured_scene: Option<(String, f32)>,
    /// `--textured-scene-skip-clipped`: the texture tests counted only unclipped pixels.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub textured_scene_skip_clipped: bool,
    /// `--sgm P1,P2[,T][,refine:R]`: semi-global matching over the filtered volume.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sgm: Option<String>,
    /// The share (%) of distinctive pixels under the textured-scene filter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distinct_share: Option<f32>,
    /// Which filter the depth map is from: "textured_scene" or "box_filter".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub filter_used: Option<String>,
    /// With `--sgm …,refine:R`: the share (%) of distinctive pixels on the unaggregated costs,
    /// and whether the depth was therefore refined on them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sgm_refine_share: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sgm_refined: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub subpixel: Option<bool>,
    /// Sweep time.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seconds: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub width: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height: Option<usize>,
}

impl SweepRecord {
    /// `sweep.json` in the depth map's folder, if there is one; for the COLMAP copy `mpsim
    /// infer` writes (`OUT/colmap/stereo/depth_maps/IMAGE.photometric.bin`), the one in OUT.
    pub fn beside(depth: &Path) -> Result<Option<SweepRecord>> {
        let dir = depth.parent().unwrap_or(Path::new("."));
        let mut path = dir.join("sweep.json");
        if !path.is_file()
            && dir.ends_with("colmap/stereo/depth_maps")
            && let Some(out) = dir.ancestors().nth(3)
        {
            path = out.join("sweep.json");
        }
        if path.is_file() {
            Self::load(&path).map(Some)
        } else {
            Ok(None)
        }
    }

    pub fn load(path: &Path) -> Result<SweepRecord> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let mut rec: SweepRecord = serde_json::from_str(&text)
            .map_err(|e| Error::parse(path, e.line(), format!("not a sweep record: {e}")))?;
        rec.path = path.to_path_buf();
        rec.validate()?;
        Ok(rec)
    }

    /// Checks the numeric fields, so a bad record is named here and not blamed on the depth map
    /// it describes.
    fn validate(&self) -> Result<()> {
        let bad = |key: &str, v: String, want: &str| {
            Err(Error::invalid(&self.path, format!("\"{key}\": {v} must be {want}")))
        };
        if let Some(s) = self.scale
            && !(s.is_finite() && s > 0.0)
        {
            return bad("scale", crate::limits::format_number(s), "finite and > 0");
        }
        if let Some(n) = self.planes
            && n < 2
        {
            return bad("planes", n.to_string(), "at least 2");
        }
        for (key, v) in [("depth_min", self.depth_min), ("depth_max", self.depth_max)] {
            if let Some(d) = v
                && !(d.is_finite() && d > 0.0)
            {
                return bad(key, crate::limits::format_number(d), "finite and > 0");
            }
        }
        for (key, v) in [("width", self.width), ("height", self.height)] {
            if v == Some(0) {
                return bad(key, "0".into(), "at least 1");
            }
        }
        Ok(())
    }

    /// The record as `sweep.json` text (pretty JSON).
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string_pretty(self).map_err(|e| Error::config(format!("sweep.json: {e}")))
    }

    /// The reference view's name.
    pub fn reference_name(&self) -> Option<String> {
        match self.reference.as_ref()? {
            serde_json::Value::String(s) => Some(s.clone()),
            serde_json::Value::Null => None,
            other => Some(other.to_string()),
        }
    }

    /// The sweep's planes, if the record names their count and range.
    pub fn depth_planes(&self) -> Result<Option<DepthPlanes>> {
        let (Some(n), Some(min), Some(max)) = (self.planes, self.depth_min, self.depth_max) else {
            return Ok(None);
        };
        let range = DepthRange::new(min, max).map_err(|m| Error::invalid(&self.path, m))?;
        DepthPlanes::new(range, n)
            .map(Some)
            .map_err(|m| Error::invalid(&self.path, m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_infer_record_and_ignores_extra_fields() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sweep.json");
        std::fs::write(
            &p,
            r#"{"scene":"Art","format":"middlebury2005","reference":"1","sources":["0","2"],"scale":0.5,
               "planes":128,"depth_min":2000.0,"depth_max":3000.0,"similarity":"zncc","window":5,
               "consensus":"mean","box_filter":3,"seconds":1.5,"width":695,"height":555}"#,
        )
        .unwrap();
        let rec = SweepRecord::beside(&dir.path().join("depth.pfm")).unwrap().unwrap();
        assert_eq!(rec.reference_name().as_deref(), Some("1"));
        assert_eq!(rec.scale, Some(0.5));
        let planes = rec.depth_planes().unwrap().unwrap();
        assert_eq!(planes.len(), 128);
        assert!((planes.depth(0) - 2000.0).abs() < 1e-9);

        std::fs::write(&p, r#"{"planes": 10, "depth_min": 5, "depth_max": 1, "reference": 3}"#).unwrap();
        let rec = SweepRecord::load(&p).unwrap();
        assert_eq!(rec.reference_name().as_deref(), Some("3"));
        let e = rec.depth_planes().unwrap_err().to_string();
        assert!(e.contains("sweep.json") && e.contains("0 < min < max"), "{e}");
        // What the writer writes, the reader reads back unchanged.
        let full = SweepRecord {
            scene: Some("Art".into()),
            unit: Some("mm".into()),
            reference: Some(serde_json::Value::String("1".into())),
            sources: Some(vec!["0".into(), "2".into()]),
            planes: Some(256),
            depth_min: Some(1.5),
            depth_max: Some(9.0),
            cost: Some("zncc-9-mean".into()),
            subpixel: Some(true),
            ..SweepRecord::default()
        };
        std::fs::write(&p, full.to_json().unwrap()).unwrap();
        let mut back = SweepRecord::load(&p).unwrap();
        back.path = PathBuf::new();
        assert_eq!(back, full);
        std::fs::write(&p, "{ not json").unwrap();
        let e = SweepRecord::load(&p).unwrap_err().to_string();
        assert!(e.contains("sweep.json:1") && e.contains("not a sweep record"), "{e}");
    }
}
