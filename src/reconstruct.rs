//! A whole scene: one depth map per listed view, then one fused point cloud
//! ([`crate::fusion`]). The job behind `mpsim reconstruct`.
//!
//! Layout of the output folder:
//! - `depth/<view>.pfm`, `depth/<view>.confidence.pfm`, `depth/<view>.png`: each view's depth
//!   map (metric, the scene's unit, at `--scale`), confidence and a colour image of it;
//! - `depth/<view>.json`: the settings and timing of that view's sweep, written last, so its
//!   presence says the view is complete. A rerun with the same settings skips the view (`force`
//!   redoes it), which makes an interrupted reconstruction restartable;
//! - `fused.ply` (binary little-endian: x y z, nx ny nz, red green blue) and
//!   `reconstruct.json` (settings, per-view seconds, the fusion summary), written last;
//! - `colmap/`: the same depth maps as a COLMAP dense workspace (images and cameras at the depth
//!   maps' size, sparse points, depth and normal maps, `stereo/fusion.cfg`;
//!   [`crate::io::colmap_workspace`]), which COLMAP's `stereo_fusion` fuses as it is. Pixels
//!   below `--min-confidence` have no depth there, as in mpsim's fusion.
//!
//! `shard = (i, n)` computes only the views at positions i, i + n, i + 2n, … of the view list
//! (0 ≤ i < n) and does not fuse, so a batch scheduler can split the views over machines that
//! share the output folder; a final `fuse_only` call fuses what the shards wrote.

use crate::depth_job::{DepthJobSpec, build_cost, colmap_image_name, prepare_scene};
use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::fusion::{DepthView, FusionOptions, FusionSummary, fuse};
use crate::io::atomic::write_bytes_atomic;
use crate::io::colmap_workspace::{WorkspaceSummary, WorkspaceView, workspace_image_name, write_workspace};
use crate::io::pfm::{read_pfm, write_pfm};
use crate::output::depth_png::{colorize_depth, encode_png};
use crate::output::point_cloud::write_cloud;
use crate::readers::load_scene;
use crate::scene::Scene;
use crate::sweep::plane_sweep::PlaneSweep;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// The COLMAP dense workspace of the depth maps, in OUT ([`crate::io::colmap_workspace`]).
pub const COLMAP_WORKSPACE: &str = "colmap";

/// Which views get a depth map.
#[derive(Clone, Debug, PartialEq)]
pub enum ViewList {
    All,
    Names(Vec<String>),
}

impl std::str::FromStr for ViewList {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        if s == "all" {
            return Ok(ViewList::All);
        }
        let names: Vec<String> = s
            .split(',')
            .map(str::trim)
            .filter(|n| !n.is_empty())
            .map(String::from)
            .collect();
        if names.is_empty() {
            return Err(Error::config(format!(
                "--refs '{s}': expected 'all' or a comma-separated list of view names"
            )));
        }
        Ok(ViewList::Names(names))
    }
}

/// `--shard I/N`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let bad = || Error::config(format!("--shard '{s}': expected I/N with 0 ≤ I < N, e.g. 0/4"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

/// Everything one reconstruction needs. `sweep` carries the per-view sweep settings
/// (`reference` and `out` are filled in per view).
#[derive(Clone)]
pub struct ReconstructJob {
    pub sweep: DepthJobSpec,
    pub refs: ViewList,
    pub out: PathBuf,
    pub shard: Option<Shard>,
    pub fuse_only: bool,
    pub force: bool,
    pub fusion: FusionOptions,
}

/// File-name stem of a view (COLMAP names may hold '/').
fn stem(view: &str) -> String {
    view.replace(['/', '\\'], "__")
}

/// The sweep settings a view's record must match for the view to be skipped.
fn settings(args: &DepthJobSpec) -> serde_json::Value {
    json!({
        "scene": args.scene.display().to_string(),
        "format": args.format,
        "similarity": args.similarity.name(),
        "views": args.views,
        "planes": args.planes,
        "window": args.window,
        "scale": args.scale,
        "consensus": args.consensus.to_string(),
        "box_filter": args.box_filter,
        "textured_box": args.textured_box.map(|t| (t.size, t.min_std)),
        "guided_eps": args.guided_eps,
        "textured_scene": args.textured_scene.map(|t| (t.filter.to_string(), t.min_share)),
        "sgm": args.sgm.map(|s| s.to_string()),
        "view_groups": args.view_groups,
        "depth_range": args.depth_range.map(|r| [r.min, r.max]),
        "model": args.model.as_ref().map(|m| m.display().to_string()),
        "prune": args.prune,
        "feature_warp": args.feature_warp,
        "align_sources": args.align_sources,
        "learned_cost": format!("{:?}", args.learned_cost),
        "blend_zncc": args.blend_zncc.map(|w| (w, args.blend_window)),
        "blend_box": args.blend_box,
        "coarse": args.coarse_weight.map(|w| (w, args.coarse_scale)),
        "mirror_average": args.mirror_average,
        "ensemble": args.ensemble.iter().map(|m| m.display().to_string()).collect::<Vec<_>>(),
        "subpixel": args.subpixel,
        "version": env!("CARGO_PKG_VERSION"),
    })
}

impl ReconstructJob {
    fn depth_dir(&self) -> PathBuf {
        self.out.join("depth")
    }

    /// The views to reconstruct, in the scene's order.
    fn view_names(&self, scene: &Scene) -> Result<Vec<String>> {
        match &self.refs {
            ViewList::All => Ok(scene.views.iter().map(|v| v.name.clone()).collect()),
            ViewList::Names(names) => {
                for n in names {
                    if scene.view_index(n).is_none() {
                        return Err(Error::config(format!(
                            "--refs: no view named '{n}' in {}; views are {}",
                            self.sweep.scene.display(),
                            scene.view_names()
                        )));
                    }
                }
                Ok(names.clone())
            }
        }
    }

    /// Whether `view` already has a complete depth map made with these settings.
    fn is_done(&self, view: &str) -> bool {
        let dir = self.depth_dir();
        let record = dir.join(format!("{}.json", stem(view)));
        let Ok(text) = std::fs::read_to_string(&record) else {
            return false;
        };
        let Ok(value) = serde_json::from_str::<serde_json::Value>(&text) else {
            return false;
        };
        value.get("settings") == Some(&settings(&self.sweep)) && dir.join(format!("{}.pfm", stem(view))).is_file()
    }

    /// Runs the job: depth maps (unless `fuse_only`), then fusion (unless sharded).
    pub fn run(&self) -> Result<ReconstructSummary> {
        self.fusion.validate(usize::MAX)?;
        if self.out.exists() && !self.out.is_dir() {
            return Err(Error::invalid(&self.out, "--out is a file; name a folder"));
        }
        let scene = load_scene(&self.sweep.scene, self.sweep.format.as_deref())?;
        let names = self.view_names(&scene)?;
        if names.len() < 2 {
            return Err(Error::config("a reconstruction needs at least 2 views (--refs)"));
        }
        // One scale for every depth map (fusion and the skip test read `sweep.scale`): what
        // `--working-side` picks for the first listed view.
        if self.sweep.working_side.is_some()
            && let Some(first) = scene.view_index(&names[0])
        {
            let im = &scene.views[first].image;
            let job = ReconstructJob {
                sweep: self.sweep.at_scale_for((im.width, im.height)),
                ..self.clone()
            };
            return job.run_loaded(&scene, &names);
        }
        self.run_loaded(&scene, &names)
    }

    /// [`ReconstructJob::run`] on the loaded scene and its listed views (`sweep.scale` fixed).
    fn run_loaded(&self, scene: &Scene, names: &[String]) -> Result<ReconstructSummary> {
        std::fs::create_dir_all(self.depth_dir()).map_err(|e| Error::io(self.depth_dir(), e))?;
        let mine: Vec<&String> = names
            .iter()
            .enumerate()
            .filter(|(i, _)| self.shard.is_none_or(|s| i % s.count == s.index))
            .map(|(_, n)| n)
            .collect();
        let mut per_view = Vec::new();
        if !self.fuse_only {
            // Memory (the loaded scene resident) and time of the views to compute, before any.
            let todo: Vec<&str> = mine
                .iter()
                .filter(|n| self.force || !self.is_done(n))
                .map(|n| n.as_str())
                .collect();
            let memory = crate::limits::total_memory_bytes();
            // The preset's SGM left out of every map where the largest would not fit with it.
            if let Some(why) = crate::depth_job::reconstruction_sgm_refused(&self.sweep, scene, &todo, memory)? {
                let job = ReconstructJob {
                    sweep: crate::depth_job::without_preset_sgm(&self.sweep, &why),
                    ..self.clone()
                };
                return job.run_loaded(scene, names);
            }
            crate::depth_job::check_reconstruction(&self.sweep, scene, &todo, memory)?;
            let cost = build_cost(&self.sweep, self.sweep.views.saturating_sub(1).max(1))?;
            let progress = indicatif::ProgressBar::new(mine.len() as u64);
            progress.set_style(
                indicatif::ProgressStyle::with_template(
                    "reconstruct [{bar:30}] {pos}/{len} views, {elapsed} elapsed, ETA {eta} {msg}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            for name in &mine {
                progress.set_message((*name).clone());
                if !self.force && self.is_done(name) {
                    per_view.push(json!({"view": name, "skipped": true}));
                    progress.inc(1);
                    continue;
                }
                let seconds = self.depth_map(scene, name, cost.as_ref())?;
                per_view.push(json!({"view": name, "seconds": seconds}));
                progress.inc(1);
            }
            progress.finish_and_clear();
        }
        if self.shard.is_some_and(|s| s.count > 1) {
            return Ok(ReconstructSummary {
                views: per_view,
                fusion: None,
                workspace: None,
            });
        }
        let missing: Vec<&String> = names.iter().filter(|n| !self.is_done(n)).collect();
        if !missing.is_empty() {
            return Err(Error::config(format!(
                "cannot fuse: {} of {} views have no depth map with these settings in {} ({}); run their shards first",
                missing.len(),
                names.len(),
                self.depth_dir().display(),
                missing
                    .iter()
                    .take(8)
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        self.check_fusion_memory(scene, names)?;
        let loaded = self.load_depth_maps(scene, names)?;
        let t = Instant::now();
        let summary = self.fuse_views(&loaded)?;
        let fusion_seconds = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let workspace = self.write_colmap_workspace(&loaded)?;
        let workspace_seconds = t.elapsed().as_secs_f64();
        let record = json!({
            "settings": settings(&self.sweep),
            "views": names,
            "depth_maps": per_view,
            "fusion": {
                "min_views": self.fusion.min_views,
                "max_depth_diff": self.fusion.max_depth_diff,
                "max_reprojection": self.fusion.max_reprojection,
                "min_confidence": self.fusion.min_confidence,
                "summary": summary,
                "seconds": fusion_seconds,
            },
            "colmap_workspace": {
                "path": COLMAP_WORKSPACE,
                "images": workspace.images,
                "points3D": workspace.points3d,
                "observations": workspace.observations,
                "seconds": workspace_seconds,
            },
        });
        let text = serde_json::to_string_pretty(&record).map_err(|e| Error::config(e.to_string()))?;
        write_bytes_atomic(&self.out.join("reconstruct.json"), text.as_bytes())?;
        Ok(ReconstructSummary {
            views: per_view,
            fusion: Some((summary, fusion_seconds)),
            workspace: Some(workspace),
        })
    }

    /// One view's depth map into `depth/`; returns its sweep seconds.
    fn depth_map(&self, scene: &Scene, name: &str, cost: &dyn crate::sweep::cost::PlaneCost) -> Result<f64> {
        let mut args = self.sweep.clone();
        args.reference = name.to_string();
        // Only the reference and its sources are cloned into the sweep's scene.
        let r = scene
            .view_index(name)
            .ok_or_else(|| Error::config(format!("no view '{name}'")))?;
        let sources = match &args.sources {
            Some(s) => crate::view_selection::sources_by_name(scene, r, s)?,
            None => crate::view_selection::select_sources(
                scene,
                r,
                args.views - 1,
                &crate::view_selection::ViewSelectionOptions::default(),
            )?,
        };
        args.sources = Some(sources.iter().map(|&i| scene.views[i].name.clone()).collect());
        let sub = Scene {
            views: std::iter::once(r)
                .chain(sources.iter().copied())
                .map(|i| scene.views[i].clone())
                .collect(),
            name: scene.name.clone(),
            root: scene.root.clone(),
            format: scene.format.clone(),
            unit: scene.unit.clone(),
            depth_range: scene.depth_range,
            gt_files: scene.gt_files.clone(),
            pairs: Vec::new(),
        };
        let prep = prepare_scene(&args, sub)?;
        let t = Instant::now();
        let result = PlaneSweep::new(args.sweep_options()).run(&prep.views(), &prep.planes, cost)?;
        let seconds = t.elapsed().as_secs_f64();
        let dir = self.depth_dir();
        let s = stem(name);
        let png = encode_png(
            &dir.join(format!("{s}.png")),
            &colorize_depth(&result.depth, prep.range),
        )?;
        write_pfm(&dir.join(format!("{s}.pfm")), &result.depth)?;
        write_pfm(&dir.join(format!("{s}.confidence.pfm")), &result.confidence)?;
        write_bytes_atomic(&dir.join(format!("{s}.png")), &png)?;
        let record = json!({
            "settings": settings(&self.sweep),
            "view": name,
            "sources": args.sources,
            "depth_min": prep.range.min,
            "depth_max": prep.range.max,
            "width": result.depth.width,
            "height": result.depth.height,
            "seconds": seconds,
        });
        let text = serde_json::to_string_pretty(&record).map_err(|e| Error::config(e.to_string()))?;
        write_bytes_atomic(&dir.join(format!("{s}.json")), text.as_bytes())?;
        Ok(seconds)
    }

    /// Refuses a fusion whose memory estimate ([`crate::resources::estimate_fusion_memory`])
    /// exceeds the machine's, before any depth map is read back.
    fn check_fusion_memory(&self, scene: &Scene, names: &[String]) -> Result<()> {
        let pixels = names
            .iter()
            .filter_map(|n| scene.view_index(n))
            .map(|i| {
                let im = &scene.views[i].image;
                let (w, h) = crate::eval::resolution::scaled_size(im.width, im.height, self.sweep.scale);
                (w * h) as f64
            })
            .fold(0.0, f64::max);
        crate::resources::estimate_fusion_memory(names.len(), pixels, self.fusion.min_views, scene.resident_bytes())
            .check(crate::limits::total_memory_bytes())
            .map_err(|why| Error::config(format!("reconstruct: fusing {} depth maps: {why}", names.len())))
    }

    /// Fuses the depth maps into `fused.ply`.
    fn fuse_views(&self, loaded: &[LoadedView]) -> Result<FusionSummary> {
        let views: Vec<DepthView> = loaded
            .iter()
            .map(|l| DepthView {
                name: &l.name,
                camera: &l.camera,
                depth: &l.depth,
                confidence: Some(&l.confidence),
                rgb: &l.rgb,
            })
            .collect();
        let (cloud, summary) = fuse(&views, &self.fusion)?;
        if cloud.points.is_empty() {
            return Err(Error::config(format!(
                "fusion kept no point of {} candidate pixels (every pixel had fewer than --min-views {} agreeing views); loosen --max-depth-diff / --max-reprojection or lower --min-views",
                summary.candidate_pixels, self.fusion.min_views
            )));
        }
        write_cloud(&self.out.join("fused.ply"), &cloud)?;
        Ok(summary)
    }

    /// Writes the depth maps as the COLMAP workspace `colmap/`. COLMAP's fusion gets the pixels
    /// mpsim's fusion uses: below --min-confidence there is no depth.
    fn write_colmap_workspace(&self, loaded: &[LoadedView]) -> Result<WorkspaceSummary> {
        let masked: Vec<DepthMap> = loaded
            .iter()
            .map(|l| {
                let data = l
                    .depth
                    .data
                    .iter()
                    .zip(&l.confidence.data)
                    .map(|(d, c)| if *c >= self.fusion.min_confidence { *d } else { 0.0 })
                    .collect();
                DepthMap::from_vec(l.depth.width, l.depth.height, data)
            })
            .collect();
        let workspace: Vec<WorkspaceView> = loaded
            .iter()
            .zip(&masked)
            .map(|(l, depth)| WorkspaceView {
                image_name: l.image_name.clone(),
                camera: &l.camera,
                depth,
                rgb: &l.rgb,
            })
            .collect();
        write_workspace(&self.out.join(COLMAP_WORKSPACE), &workspace, self.fusion.max_depth_diff)
    }

    /// Every view's depth map and confidence from `depth/`, with its camera and colours at the
    /// depth map's resolution (the sweep's --scale).
    fn load_depth_maps(&self, scene: &Scene, names: &[String]) -> Result<Vec<LoadedView>> {
        let dir = self.depth_dir();
        let mut loaded = Vec::with_capacity(names.len());
        for name in names {
            let s = stem(name);
            let depth = read_pfm(&dir.join(format!("{s}.pfm")))?;
            let confidence = read_pfm(&dir.join(format!("{s}.confidence.pfm")))?;
            let v = &scene.views[scene
                .view_index(name)
                .ok_or_else(|| Error::config(format!("no view '{name}'")))?];
            let scale = self.sweep.scale;
            let camera = if (scale - 1.0).abs() < 1e-12 {
                v.camera.clone()
            } else {
                v.camera.scaled(scale, depth.width, depth.height)
            };
            let rgb = if v.rgb.width() as usize == depth.width && v.rgb.height() as usize == depth.height {
                v.rgb.clone()
            } else {
                image::imageops::resize(
                    &v.rgb,
                    depth.width as u32,
                    depth.height as u32,
                    image::imageops::FilterType::Triangle,
                )
            };
            loaded.push(LoadedView {
                name: name.clone(),
                image_name: workspace_image_name(&colmap_image_name(scene, v)),
                camera,
                depth,
                confidence,
                rgb,
            });
        }
        Ok(loaded)
    }
}

/// One view as fusion reads it back from `depth/`.
struct LoadedView {
    name: String,
    /// Its name in the COLMAP workspace.
    image_name: String,
    camera: crate::camera::Camera,
    depth: DepthMap,
    confidence: DepthMap,
    rgb: image::RgbImage,
}

/// What [`ReconstructJob::run`] did.
#[derive(Debug)]
pub struct ReconstructSummary {
    /// Per view: name and seconds, or skipped.
    pub views: Vec<serde_json::Value>,
    /// The fusion summary and its seconds (None for a shard).
    pub fusion: Option<(FusionSummary, f64)>,
    /// The COLMAP workspace written beside the fused cloud (None for a shard).
    pub workspace: Option<WorkspaceSummary>,
}
