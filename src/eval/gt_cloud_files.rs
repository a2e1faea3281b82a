//! Which GT cloud, observability mask and ground plane a cloud evaluation uses: the explicit
//! `--gt-cloud` / `--obs-mask` / `--plane`, else the scene's (DTU layout). An explicit GT cloud
//! drops the scene's mask and plane (they belong to the scene's GT, not to an arbitrary PLY)
//! unless they are named too.

use crate::error::{Error, Result};
use crate::scene::Scene;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq)]
pub struct GtCloudFiles {
    pub cloud: PathBuf,
    pub obs_mask: Option<PathBuf>,
    pub plane: Option<PathBuf>,
}

impl GtCloudFiles {
    pub fn resolve(
        scene: Option<&Scene>,
        gt_cloud: Option<&Path>,
        obs_mask: Option<&Path>,
        plane: Option<&Path>,
    ) -> Result<GtCloudFiles> {
        let files = scene.map(|s| s.gt_files.clone()).unwrap_or_default();
        let explicit = gt_cloud.is_some();
        let cloud = match (gt_cloud, files.cloud) {
            (Some(p), _) => p.to_path_buf(),
            (None, Some(p)) => p,
            (None, None) => {
                return Err(match scene {
                    Some(s) => Error::invalid(
                        &s.root,
                        format!(
                            "scene (format {}) has no GT point cloud; give --gt-cloud FILE",
                            s.format
                        ),
                    ),
                    None => Error::config("--cloud needs a GT cloud: --gt-cloud FILE, or --scene DIR of a DTU scene"),
                });
            }
        };
        let pick = |given: Option<&Path>, from_scene: Option<PathBuf>| {
            given
                .map(Path::to_path_buf)
                .or(if explicit { None } else { from_scene })
        };
        Ok(GtCloudFiles {
            cloud,
            obs_mask: pick(obs_mask, files.obs_mask),
            plane: pick(plane, files.plane),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::GroundTruthFiles;

    fn dtu_like() -> Scene {
        Scene {
            name: "scan24".into(),
            root: PathBuf::from("/data/dtu"),
            format: "dtu".into(),
            unit: "mm".into(),
            views: Vec::new(),
            depth_range: None,
            gt_files: GroundTruthFiles {
                cloud: Some("/data/dtu/Points/stl/stl024_total.ply".into()),
                obs_mask: Some("/data/dtu/ObsMask/ObsMask24_10.mat".into()),
                plane: Some("/data/dtu/ObsMask/Plane24.mat".into()),
            },
            pairs: Vec::new(),
        }
    }

    #[test]
    fn scene_files_unless_overridden() {
        let s = dtu_like();
        let f = GtCloudFiles::resolve(Some(&s), None, None, None).unwrap();
        assert_eq!(f.cloud, s.gt_files.cloud.clone().unwrap());
        assert_eq!(
            (f.obs_mask, f.plane),
            (s.gt_files.obs_mask.clone(), s.gt_files.plane.clone())
        );
        // Own GT: the scene's mask and plane do not apply, unless named.
        let f = GtCloudFiles::resolve(Some(&s), Some(Path::new("my.ply")), None, None).unwrap();
        assert_eq!((f.cloud, f.obs_mask, f.plane), (PathBuf::from("my.ply"), None, None));
        let f = GtCloudFiles::resolve(Some(&s), Some(Path::new("my.ply")), Some(Path::new("m.mat")), None).unwrap();
        assert_eq!(f.obs_mask, Some(PathBuf::from("m.mat")));
        // Scene GT with another mask.
        let f = GtCloudFiles::resolve(Some(&s), None, Some(Path::new("m.mat")), None).unwrap();
        assert_eq!(
            (f.obs_mask, f.plane),
            (Some(PathBuf::from("m.mat")), s.gt_files.plane.clone())
        );

        let mut none = dtu_like();
        none.gt_files = GroundTruthFiles::default();
        let e = GtCloudFiles::resolve(Some(&none), None, None, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/data/dtu") && e.contains("no GT point cloud") && e.contains("--gt-cloud"),
            "{e}"
        );
        let e = GtCloudFiles::resolve(None, None, None, None).unwrap_err().to_string();
        assert!(e.contains("--gt-cloud"), "{e}");
    }
}
