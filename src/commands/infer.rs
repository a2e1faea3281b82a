//! `mpsim infer`: one depth map by plane sweep (reference view, its nearest sources, a
//! similarity, winner-take-all) written as PFM depth and confidence, colourised PNGs, a coloured
//! PLY, the COLMAP dense array and `sweep.json`. The job is [`crate::depth_job`]; this file is
//! its arguments.

pub use crate::depth_job::Similarity;
use crate::depth_job::{
    DepthJobSpec, OUTPUT_FILES, default_error_threshold, record_for_filter, sweep, thread_pool, write_outputs,
};
use crate::error::{Error, Result};
use crate::learned::backend::BackendKind;
use crate::learned::inference::{Engine, MirrorAverage, ScoreCost};
use crate::readers::Format;
use crate::scene::DepthRange;
use crate::sweep::cost_filter::{CostFilter, TexturedBox};
use crate::sweep::texture_switch::TexturedScene;
use crate::sweep_preset::{GivenGroups, SweepPreset};
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
#[command(args_override_self = true)]
pub struct InferArgs {
    /// Scene folder.
    #[arg(long)]
    pub scene: PathBuf,
    /// Scene layout (default: detected from the folder).
    #[arg(long)]
    pub format: Option<String>,
    /// Reference view, by its name in the reader's order (Middlebury 2005: 0..6).
    #[arg(long = "ref")]
    pub reference: String,
    /// Output folder (created if missing; an existing one is replaced as a whole once the new
    /// result is complete, so it may hold only infer's own files).
    #[arg(long)]
    pub out: PathBuf,
    /// Source views by name, overriding the automatic selection (and --views).
    #[arg(long, value_delimiter = ',')]
    pub sources: Option<Vec<String>>,
    /// Error at which error.png saturates (dark red), in the scene's unit
    /// (default: on posed video 5 % of the depth range's middle, the video metric's tolerance at
    /// a typical depth; else 20 mm as in the paper, i.e. 20 for mm scenes, 0.02 for m; 1 % of
    /// the range otherwise).
    #[arg(long)]
    pub error_threshold: Option<f64>,
    /// Leave pixels with confidence below this out of points.ply.
    #[arg(long, default_value_t = 0.0)]
    pub min_confidence: f32,
    /// More depth maps from the same sweep, one per cost filter F ("N": N×N box, 0 none; "NgE":
    /// guided, ε = E), each exactly what `--box-filter N [--guided-eps E]` alone gives and
    /// written in full to --also-out: a grid over filters costs one sweep.
    #[arg(long, value_name = "F,..", value_delimiter = ',')]
    pub also_filters: Vec<CostFilter>,
    /// Where each --also-filters map goes: "{filter}" is replaced by its filter as written
    /// ("5", "21g64"); default "OUT-f{filter}" beside --out.
    #[arg(long, value_name = "PATTERN", requires = "also_filters")]
    pub also_out: Option<String>,
    #[command(flatten)]
    pub sweep: SweepArgs,
}

/// The sweep's options, shared by `infer` and `reconstruct`.
#[derive(clap::Args, Debug, Clone)]
pub struct SweepArgs {
    #[arg(long, value_enum, default_value_t = Similarity::Zncc)]
    pub similarity: Similarity,
    /// The setting --similarity learned starts from (README, "Presets"): auto (the default with
    /// the shipped model) is video for posed video and stills for every other layout; paper is
    /// the paper's bare sweep (the default with --model). A flag you give replaces its group of
    /// the preset: cost (--learned-cost), filter (--box-filter, --guided-eps,
    /// --textured-scene-filter, --textured-box), blend (--blend-zncc, --blend-window,
    /// --blend-box), --consensus, --feature-warp.
    #[arg(long, value_enum)]
    pub preset: Option<SweepPreset>,
    /// Views per depth map, reference included (the reference's nearest views are the sources).
    #[arg(long, default_value_t = 5)]
    pub views: usize,
    /// Depth planes, uniform in inverse depth over the depth range.
    #[arg(long, default_value_t = 256)]
    pub planes: usize,
    /// Matching window side in pixels (even sizes: the pixel is right-below the centre);
    /// default 32, for sift 64 (the SIFT patch, as in the paper).
    #[arg(long)]
    pub window: Option<usize>,
    /// Image scale (0.5 = half resolution); depth.pfm is at this resolution. Default 1, or
    /// the --preset's working side.
    #[arg(long, conflicts_with = "working_side")]
    pub scale: Option<f64>,
    /// Halve the views until the reference's longer side is at most N pixels (the video
    /// preset's 400: 640×480 video is swept at 320×240); depth.pfm is at that resolution.
    #[arg(long, value_name = "N")]
    pub working_side: Option<usize>,
    /// Pairwise consensus: "mean" or "bestk:K" (mean of the K best pairs); default mean, or
    /// the --preset's.
    #[arg(long)]
    pub consensus: Option<String>,
    /// Box filter side on each plane's costs (0 = off); default 0, or the --preset's.
    #[arg(long)]
    pub box_filter: Option<usize>,
    /// Beyond the paper: box side M (smaller than --box-filter; 1 = none) on the pixels where
    /// the reference is textured, i.e. its grey-level standard deviation over the --box-filter
    /// window reaches --texture-std.
    #[arg(long, value_name = "M", requires = "box_filter")]
    pub textured_box: Option<usize>,
    /// Grey-level standard deviation (0–255) from which a pixel counts as textured for
    /// --textured-box.
    #[arg(long, value_name = "T", default_value_t = 8.0, requires = "textured_box")]
    pub texture_std: f32,
    /// Beyond the paper: the guided filter (He et al. 2010; Hosni et al.'s cost-volume
    /// filtering) over the --box-filter window instead of the box, with the reference's grey
    /// image (0–255) as guide and ε = E (grey levels²): edge-aware aggregation.
    #[arg(long, value_name = "E", requires = "box_filter")]
    pub guided_eps: Option<f32>,
    /// Beyond the paper: a second cost filter F for textured scenes, "N" (N×N box) or "NgE"
    /// (guided, ε = E). The sweep finds the winners under both; the depth map is F's when F's
    /// winners are distinctive on at least --textured-scene-share % of the pixels, else the
    /// --box-filter filter's (docs/results.md, "The scene picks its filter").
    #[arg(long, value_name = "F", requires = "box_filter")]
    pub textured_scene_filter: Option<CostFilter>,
    /// Share (%) of distinctive pixels from which a scene counts as textured.
    #[arg(long, value_name = "S", default_value_t = crate::sweep::texture_switch::TEXTURED_SHARE, requires = "textured_scene_filter")]
    pub textured_scene_share: f32,
    /// The textured-scene test (and `--sgm …,refine:R`'s) counts only pixels that are not
    /// clipped (grey ≤ 1 or ≥ 254): a saturated backdrop measures nothing and says nothing
    /// about the scene's texture. The stills preset sets it.
    #[arg(long, requires = "textured_scene_filter")]
    pub textured_scene_skip_clipped: bool,
    /// Beyond the paper: semi-global matching (Hirschmüller 2008) over the filtered cost volume
    /// before the winner, 8 paths: a ±1-plane step costs P1, a larger jump P2, both in units of
    /// the volume's contrast (the median over pixels of mean − min of the cost curve), so one
    /// setting suits any similarity; with T > 0, P2 across a grey-level step ΔI is
    /// max(P1, P2 / (1 + ΔI / T)). `,refine:R` at the end: on a textured map (its winners
    /// before SGM distinctive on the --textured-scene-share of its pixels) SGM picks the basin
    /// and the unaggregated costs the depth, their best plane within R of SGM's, parabola on
    /// them. Holds the volume (planes × W×H floats per depth map). `off`: none (the stills
    /// preset sets 0.3,3,16,refine:1; the video preset none).
    #[arg(long, value_name = "P1,P2[,T][,refine:R]|off")]
    pub sgm: Option<crate::sweep::sgm::SgmFlag>,
    /// Depth range to sweep, in the scene's unit (default: the scene's own range).
    #[arg(long, num_args = 2, value_names = ["MIN", "MAX"], allow_negative_numbers = true)]
    pub depth_range: Option<Vec<f64>>,
    /// Trained model for --similarity learned / learned-stereo: a model.bpk (model.json beside
    /// it) or a run folder holding one; default: the shipped model compiled into mpsim (see the
    /// README).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Beyond the paper: average the learned cost with these models' costs on the same views
    /// (repeat the flag for several; each a model.bpk or run folder, wrapped like --model: view
    /// groups, pairs). An ensemble costs each model's whole work.
    #[arg(long, value_name = "FILE")]
    pub ensemble_model: Vec<PathBuf>,
    /// Backend that runs the learned network (wgpu needs the `wgpu` cargo feature).
    #[arg(long, value_enum, default_value_t = BackendKind::Flex)]
    pub backend: BackendKind,
    /// Largest input tile side of the fully convolutional learned sweep (paper: 128 → 25×25
    /// scores; larger tiles recompute less of the overlap between neighbouring tiles).
    #[arg(long, default_value_t = 192)]
    pub tile: usize,
    /// Planes the learned cost scores per call (the reference features are shared by all).
    #[arg(long, default_value_t = 8)]
    pub planes_per_call: usize,
    /// Learned cascade: a ZNCC 9×9 sweep nominates each pixel's K best planes and the network
    /// scores, per tile, only the planes its pixels nominated (±1); the others cost +∞.
    #[arg(long, value_name = "K")]
    pub prune: Option<usize>,
    /// Beyond the paper (MVSNet's way): run each source's branch once on its own image, at S
    /// positions per pixel and axis (2: also at the half-pixel shifts), and sample its features
    /// bilinearly where each plane warps a pixel, instead of warping the image and running the
    /// branch for every plane. Dense networks, host engine; memory: S² feature maps per source.
    #[arg(long, value_name = "S")]
    pub feature_warp: Option<usize>,
    /// Beyond the paper: score the sources of --similarity learned in G groups (blocks of the
    /// source ranking: the first ⌈m/G⌉, the next, …), each fused with the reference alone, and
    /// combine the groups per pixel by --consensus; robust to sources that spoil the fused score
    /// (occluded, drifted). Default: blocks of the model's trained size when there are more
    /// sources than that (9 views with a 5-view model: 2 groups of 4); 1 fuses all views.
    #[arg(long, value_name = "G")]
    pub view_groups: Option<usize>,
    /// How the groups of --view-groups (or the automatic ones) combine per pixel: "mean" or
    /// "bestk:K" (per plane, the mean of the K lowest group costs); default: --consensus. Lets a
    /// --blend-zncc term keep --consensus over its pairs while the groups combine otherwise.
    #[arg(long, value_name = "CONSENSUS")]
    pub group_consensus: Option<String>,
    /// With the mean group consensus: group g of the source ranking (0 = the best-ranked
    /// sources) weighs D^g, so later groups count less (1: the plain mean; 0 < D ≤ 1; default
    /// 0.25 with the mean, chosen on the validation frames at 9 views; refused with best-K).
    /// A --blend-zncc term with the mean consensus weighs each source's pair as its group.
    #[arg(long, value_name = "D")]
    pub group_decay: Option<f32>,
    /// How the learned score p(similar) becomes a cost: neg-log (−ln p), one-minus
    /// (1 − p, bounded, so one confident mismatch cannot dominate a --box-filter mean) or margin
    /// (z₀ − z₁ = ln p(not) − ln p(similar), what `[train.ranking]` trains; unbounded both
    /// ways, so a confident match weighs more in a --box-filter mean; the confidence map, a
    /// ratio of costs, is then only 0 or 1 where the costs are negative). Default neg-log, or
    /// the --preset's.
    #[arg(long, value_enum)]
    pub learned_cost: Option<ScoreCost>,
    /// Beyond the paper: add W × a small-window ZNCC (with --consensus) to the learned cost,
    /// per pixel and plane, before --box-filter: ZNCC keeps depth edges the network's 11×11
    /// support blurs (see docs/results.md for the weight chosen on validation scenes).
    #[arg(long, value_name = "W")]
    pub blend_zncc: Option<f32>,
    /// The window of --blend-zncc's ZNCC (default 5).
    #[arg(long, requires = "blend_zncc")]
    pub blend_window: Option<usize>,
    /// Beyond the paper: box-filter --blend-zncc's ZNCC with side M on its own, and the learned
    /// cost with --box-filter, before the sum (default: the sum gets --box-filter).
    #[arg(long, value_name = "M", requires = "blend_zncc")]
    pub blend_box: Option<usize>,
    /// Beyond the paper: add W × the similarity's cost on the views resampled by
    /// --coarse-scale, per pixel and plane, before --box-filter (a --blend-zncc term stays at
    /// full size): the network then also sees twice as far at 0.5, without retraining. Off in
    /// every preset: it did not help on the validation frames (docs/results.md, "A coarser second pass …").
    #[arg(long, value_name = "W")]
    pub coarse_weight: Option<f32>,
    /// The coarse term's resolution relative to the sweep's (default 0.5).
    #[arg(long, value_name = "S", requires = "coarse_weight")]
    pub coarse_scale: Option<f64>,
    /// Beyond the paper: average the learned cost with the same network's with every kernel
    /// mirrored, i.e. its score of the mirror images of the patches (a test-time augmentation):
    /// lr adds the left-right mirror (2× the network's work), all the left-right, up-down and
    /// both-ways mirrors (4×). No image or camera is flipped.
    #[arg(long, value_enum, value_name = "MIRRORS")]
    pub mirror_average: Option<MirrorAverage>,
    /// What computes the learned scores: host GEMMs (auto on CPU) or burn's own forward.
    #[arg(long, value_enum, default_value_t = Engine::Auto)]
    pub engine: Engine,
    /// Keep the integer winning plane (no parabola refinement).
    #[arg(long)]
    pub no_subpixel: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Beyond the paper, for posed video whose poses drift: one ZNCC 15×15 sweep with all
    /// sources gives a depth map; each source's factor is the scale of that map that warps it
    /// onto the reference best, and each baseline further than ±3 % from the sources' median is
    /// divided by its factor before the sweep, so the sources agree (any similarity; 2 sources
    /// or more; about one ZNCC sweep's time). On in the video preset; `--align-sources false`
    /// turns it off. docs/results.md, "Sources aligned to each other".
    #[arg(long, value_name = "BOOL", num_args = 0..=1, default_missing_value = "true")]
    pub align_sources: Option<bool>,
}

impl InferArgs {
    /// The output folder of each --also-filters map, in their order; refused when the pattern
    /// lacks "{filter}" or a folder is --out.
    pub fn also_outs(&self) -> Result<Vec<PathBuf>> {
        let pattern = match &self.also_out {
            Some(p) => p.clone(),
            None => format!("{}-f{{filter}}", self.out.display()),
        };
        if !self.also_filters.is_empty() && !pattern.contains("{filter}") {
            return Err(Error::config(format!(
                "--also-out {pattern}: the pattern must contain {{filter}} (one folder per filter)"
            )));
        }
        let outs: Vec<PathBuf> = self
            .also_filters
            .iter()
            .map(|f| PathBuf::from(pattern.replace("{filter}", &f.to_string())))
            .collect();
        if let Some(o) = outs.iter().find(|o| **o == self.out) {
            return Err(Error::config(format!(
                "--also-out names {} for a filter, the folder of --out",
                o.display()
            )));
        }
        Ok(outs)
    }

    /// The typed, validated job these arguments describe.
    pub fn spec(&self) -> Result<DepthJobSpec> {
        let spec = DepthJobSpec {
            error_threshold: self.error_threshold,
            min_confidence: self.min_confidence,
            also_filters: self.also_filters.clone(),
            ..self.sweep.spec(
                self.scene.clone(),
                self.reference.clone(),
                self.format.clone(),
                self.sources.clone(),
            )?
        };
        spec.validate()?;
        Ok(spec)
    }
}

impl SweepArgs {
    /// A job on `scene`'s view `reference` (layout `format`, or detected; `sources` instead of
    /// the view selection) with these options: consensus and depth range parsed, the --preset
    /// applied to the groups not given; not yet validated.
    pub fn spec(
        &self,
        scene: PathBuf,
        reference: String,
        format: Option<String>,
        sources: Option<Vec<String>>,
    ) -> Result<DepthJobSpec> {
        let depth_range = match self.depth_range.as_deref() {
            None => None,
            Some([min, max]) => {
                Some(DepthRange::new(*min, *max).map_err(|m| Error::config(format!("--depth-range: {m}")))?)
            }
            Some(v) => {
                return Err(Error::config(format!(
                    "--depth-range takes MIN MAX, got {} values",
                    v.len()
                )));
            }
        };
        // Checked here too: a sweep without groups never reaches LearnedGroups.
        if let Some(d) = self.group_decay {
            crate::learned::view_groups::check_group_decay(d)?;
        }
        let mut spec = DepthJobSpec {
            format,
            sources,
            views: self.views,
            planes: self.planes,
            depth_range,
            window: self.window,
            scale: self.scale.unwrap_or(1.0),
            working_side: self.working_side,
            consensus: self.consensus.as_deref().unwrap_or("mean").parse()?,
            box_filter: self.box_filter.unwrap_or(0),
            textured_box: self.textured_box.map(|size| TexturedBox {
                size,
                min_std: self.texture_std,
            }),
            guided_eps: self.guided_eps,
            textured_scene: self.textured_scene_filter.map(|filter| TexturedScene {
                filter,
                min_share: self.textured_scene_share,
                skip_clipped: self.textured_scene_skip_clipped,
            }),
            sgm: self.sgm.and_then(|f| f.0),
            subpixel: !self.no_subpixel,
            model: self.model.clone(),
            backend: self.backend,
            tile: self.tile,
            planes_per_call: self.planes_per_call,
            prune: self.prune,
            feature_warp: self.feature_warp,
            engine: self.engine,
            learned_cost: self.learned_cost.unwrap_or(ScoreCost::NegLog),
            blend_zncc: self.blend_zncc,
            blend_window: self.blend_window.unwrap_or(5),
            blend_box: self.blend_box,
            coarse_weight: self.coarse_weight,
            coarse_scale: self.coarse_scale.unwrap_or(0.5),
            mirror_average: self.mirror_average,
            ensemble: self.ensemble_model.clone(),
            view_groups: self.view_groups,
            group_decay: self.group_decay,
            group_consensus: self
                .group_consensus
                .as_deref()
                .map(|c| c.parse().map_err(|e| Error::config(format!("--group-consensus: {e}"))))
                .transpose()?,
            align_sources: self.align_sources.unwrap_or(false),
            ..DepthJobSpec::new(scene, reference, self.similarity)
        };
        self.apply_preset(&mut spec)?;
        Ok(spec)
    }

    /// The --preset (by default auto with the shipped model, paper with --model) on the groups
    /// of options not given; the layout it resolves by is detected here (file names only) when
    /// --format is left out.
    fn apply_preset(&self, spec: &mut DepthJobSpec) -> Result<()> {
        let preset = match self.preset {
            Some(p) => p,
            None if self.similarity == Similarity::Learned && self.model.is_none() => SweepPreset::Auto,
            None => return Ok(()),
        };
        if self.similarity != Similarity::Learned {
            if preset == SweepPreset::Paper {
                return Ok(());
            }
            return Err(Error::config(format!(
                "--preset {} sets the options of --similarity learned; --similarity {} has none (use --preset paper or leave it out)",
                preset.name(),
                self.similarity.name()
            )));
        }
        // Only auto depends on the layout; the others need no scene to resolve.
        let preset = match (preset, spec.format.as_deref()) {
            (SweepPreset::Auto, Some(name)) => preset.resolve(Format::parse(name)?),
            (SweepPreset::Auto, None) => preset.resolve(crate::readers::detect(&spec.scene)?),
            _ => preset,
        };
        let given = GivenGroups {
            cost: self.learned_cost.is_some(),
            filter: self.box_filter.is_some(),
            blend: self.blend_zncc.is_some() || self.blend_box.is_some(),
            consensus: self.consensus.is_some(),
            warp: self.feature_warp.is_some(),
            poses: self.align_sources.is_some(),
            aggregation: self.sgm.is_some(),
            resolution: self.scale.is_some() || self.working_side.is_some(),
        };
        preset.apply(spec, given);
        Ok(())
    }
}

pub fn run(args: InferArgs) -> anyhow::Result<()> {
    let spec = args.spec()?;
    let also_outs = args.also_outs()?;
    // The outputs replace --out as a whole at the end; refuse a target that cannot be replaced
    // now, not after the sweep.
    crate::io::output_dir::check_replaceable(&args.out, OUTPUT_FILES, "--out")?;
    for out in &also_outs {
        crate::io::output_dir::check_replaceable(out, OUTPUT_FILES, "--also-out")?;
    }
    let pool = thread_pool(args.sweep.threads)?;
    pool.install(|| -> Result<()> {
        let job = sweep(&spec)?;
        let threshold = spec
            .error_threshold
            .unwrap_or_else(|| default_error_threshold(&job.prep.scene.format, &job.prep.scene.unit, job.prep.range));
        // Each folder is one transaction; the main one last.
        for ((out, filter), result) in also_outs.iter().zip(&spec.also_filters).zip(&job.result.extra) {
            let record = record_for_filter(&job.record, *filter);
            write_outputs(out, &job.prep, result, &record, threshold, spec.min_confidence)?;
            eprintln!("wrote {} (filter {filter})", out.display());
        }
        write_outputs(
            &args.out,
            &job.prep,
            &job.result,
            &job.record,
            threshold,
            spec.min_confidence,
        )?;
        eprintln!("wrote {}", args.out.display());
        Ok(())
    })?;
    Ok(())
}
