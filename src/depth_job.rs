//! The depth-map job (reference view, its sources, a similarity, the plane sweep, its outputs)
//! as a library: a validated [`DepthJobSpec`], [`prepare`], [`build_cost`], [`sweep`] and
//! [`write_outputs`]. `mpsim infer`, `bench` and `reconstruct` are thin callers (their clap
//! arguments live in `commands/`).

use crate::error::{Error, Result};
use crate::eval::gt_check::gt_summary;
use crate::eval::sweep_record::SweepRecord;
use crate::io::atomic::write_bytes_atomic;
use crate::io::colmap_array::write_colmap_depth;
use crate::io::pfm::write_pfm;
use crate::learned::backend::BackendKind;
use crate::learned::inference::{
    Cascade, Engine, LearnedCost, LearnedCostOptions, MirrorAverage, ScoreCost, rank_group_weights,
};
use crate::learned::stereo::LearnedStereo;
use crate::learned::view_groups::LearnedGroups;
use crate::output::depth_png::{colorize_depth, encode_png};
use crate::output::error_png::error_image;
use crate::output::point_cloud::{depth_to_cloud, write_cloud};
use crate::readers::load_scene;
use crate::resources::{CostShape, JobSizes, NetShape, TimeEstimate, estimate_memory, estimate_time};
use crate::scene::{DepthRange, Scene};
use crate::sweep::blend::BlendedCost;
use crate::sweep::consensus::{Consensus, PairwiseConsensus};
use crate::sweep::cost::{PlaneCost, SweepViews};
use crate::sweep::cost_filter::{CostFilter, TexturedBox, filter_reach};
use crate::sweep::depth_planes::DepthPlanes;
use crate::sweep::descriptor::DescriptorCost;
use crate::sweep::mean_cost::MeanCost;
use crate::sweep::multi_scale::MultiScaleCost;
use crate::sweep::pairwise::{check_window, check_window_fits};
use crate::sweep::plane_sweep::{PlaneSweep, SweepOptions, SweepResult};
use crate::sweep::sad::Sad;
use crate::sweep::sgm::Sgm;
use crate::sweep::sift::Sift;
use crate::sweep::texture_switch::TexturedScene;
use crate::sweep::zncc::Zncc;
use crate::sweep_preset::SweepPreset;
use crate::view_selection::{ViewSelectionOptions, select_sources, sources_by_name};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Similarity {
    /// Mean absolute difference per (reference, source) pair.
    Sad,
    /// 1 − zero-mean normalised cross-correlation per pair.
    Zncc,
    /// Euclidean distance between dense SIFT descriptors of the pair (paper Table 1).
    Sift,
    /// The learned n-view similarity network (--model, default: the shipped model).
    Learned,
    /// The learned network on (reference, source) pairs, combined by --consensus (paper Table 1).
    LearnedStereo,
    /// Euclidean distance between learned 2-view descriptors of the pair (--model, a
    /// `[descriptor]` run; our stand-in for the paper's LIFT row).
    Descriptor,
}

impl Similarity {
    pub fn name(self) -> &'static str {
        match self {
            Similarity::Sad => "sad",
            Similarity::Zncc => "zncc",
            Similarity::Sift => "sift",
            Similarity::Learned => "learned",
            Similarity::LearnedStereo => "learned-stereo",
            Similarity::Descriptor => "descriptor",
        }
    }
}

/// What one depth map is made of, typed and validated ([`DepthJobSpec::validate`]);
/// [`DepthJobSpec::new`] gives `mpsim infer`'s defaults (the paper's: 5 views, 256 planes,
/// mean consensus, sub-pixel refinement).
#[derive(Clone, Debug)]
pub struct DepthJobSpec {
    pub scene: PathBuf,
    /// Scene layout (None: detected).
    pub format: Option<String>,
    /// Reference view by name.
    pub reference: String,
    pub similarity: Similarity,
    /// Views per depth map, reference included (ignored when `sources` is given).
    pub views: usize,
    /// Source views by name instead of the automatic selection.
    pub sources: Option<Vec<String>>,
    pub planes: usize,
    /// Depth range to sweep (None: the scene's).
    pub depth_range: Option<DepthRange>,
    /// Matching window (None: the similarity's default, see [`DepthJobSpec::window`]).
    pub window: Option<usize>,
    /// `--scale`: the views' resolution relative to the files (ignored with `working_side`).
    pub scale: f64,
    /// `--working-side N` (the `video` preset's 400): instead of `scale`, the views are halved
    /// until the reference's longer side is at most N pixels ([`DepthJobSpec::scale_for`]).
    pub working_side: Option<usize>,
    pub consensus: Consensus,
    pub box_filter: usize,
    /// `--textured-box M --texture-std T`: box M instead of `box_filter` on textured pixels.
    pub textured_box: Option<TexturedBox>,
    /// `--guided-eps E`: the guided filter (ε = E, the reference as guide) over the
    /// `box_filter` window instead of the box.
    pub guided_eps: Option<f32>,
    /// `--textured-scene-filter F --textured-scene-share S`: F instead of the cost filter
    /// when the scene's cost curves are distinctive on S % of the pixels.
    pub textured_scene: Option<TexturedScene>,
    /// `--sgm P1,P2[,T][,refine:R]`: semi-global matching over the filtered volume before the winner.
    pub sgm: Option<Sgm>,
    /// Whether `sgm` is a preset's, not given: a sweep whose volumes would not fit in memory
    /// then runs without SGM (and says so) instead of failing.
    pub sgm_from_preset: bool,
    pub subpixel: bool,
    /// Learned model (None: the shipped one).
    pub model: Option<PathBuf>,
    pub backend: BackendKind,
    pub tile: usize,
    pub planes_per_call: usize,
    /// Learned cascade: each pixel's K best ZNCC planes.
    pub prune: Option<usize>,
    /// `--feature-warp S`: each source's branch once (S positions per pixel and axis), its
    /// features sampled per plane.
    pub feature_warp: Option<usize>,
    pub engine: Engine,
    /// How the learned score becomes a cost (`--learned-cost`).
    pub learned_cost: ScoreCost,
    /// `--blend-zncc W`: the learned cost plus W × ZNCC (window `blend_window`, the job's
    /// consensus) per pixel and plane.
    pub blend_zncc: Option<f32>,
    /// The blended ZNCC's window (`--blend-window`).
    pub blend_window: usize,
    /// `--blend-box M`: the blended ZNCC box-filtered with M on its own, the learned term with
    /// `box_filter`, before the sum (None: the sum gets `box_filter`).
    pub blend_box: Option<usize>,
    /// `--coarse-weight W`: the cost plus W × the same cost on the views resampled by
    /// `coarse_scale`, per pixel and plane ([`MultiScaleCost`]).
    pub coarse_weight: Option<f32>,
    /// `--coarse-scale S`: the coarse term's resolution relative to the sweep's (default 0.5).
    pub coarse_scale: f64,
    /// `--mirror-average`: the learned cost averaged with its mirrored networks' ([`MeanCost`]).
    pub mirror_average: Option<MirrorAverage>,
    /// `--ensemble-model`: more models whose learned costs join the mean ([`MeanCost`]).
    pub ensemble: Vec<PathBuf>,
    /// `--view-groups G`: the learned network on G groups of sources, combined by the consensus.
    pub view_groups: Option<usize>,
    /// `--group-consensus`: how the groups combine instead (None: `consensus`, which then
    /// still applies to a `--blend-zncc` term's pairs).
    pub group_consensus: Option<Consensus>,
    /// `--group-decay D`: with the mean group consensus, group g of the ranking weighs D^g
    /// (None: [`DEFAULT_GROUP_DECAY`] with the mean, 1 with best-K).
    pub group_decay: Option<f32>,
    /// `--also-filters`: more depth maps from the same costs, one per filter
    /// ([`SweepOptions::extra_filters`]).
    pub also_filters: Vec<CostFilter>,
    /// The `--preset` applied to the options (None: none was, i.e. the options as given).
    pub preset: Option<SweepPreset>,
    /// error.png saturation (None: [`default_error_threshold`]).
    pub error_threshold: Option<f64>,
    /// points.ply leaves out pixels below this confidence.
    pub min_confidence: f32,
    /// `--align-sources`: each source's baseline rescaled so that its photo-consistent depth
    /// agrees with the other sources' ([`crate::source_scale`]), for video whose poses drift.
    pub align_sources: bool,
}

impl DepthJobSpec {
    /// The sweep's own options for this job (`mpsim infer` and `mpsim reconstruct` alike). With
    /// `--blend-box` the blend box-filters its two terms itself, so the sweep filters nothing.
    pub fn sweep_options(&self) -> SweepOptions {
        let given = self.given_sweep_options();
        if self.blend_box.is_none() {
            return given;
        }
        SweepOptions {
            box_filter: 0,
            guided_eps: None,
            textured_scene: None,
            ..given
        }
    }

    /// The sweep options as the flags give them, before `--blend-box` takes the filtering over:
    /// what [`prepare`] checks against the reference's size (the blend filters with these sizes).
    fn given_sweep_options(&self) -> SweepOptions {
        SweepOptions {
            box_filter: self.box_filter,
            subpixel: self.subpixel,
            textured_box: self.textured_box,
            guided_eps: self.guided_eps,
            textured_scene: self.textured_scene,
            extra_filters: self.also_filters.clone(),
            sgm: self.sgm,
        }
    }

    /// How far the cost filters reach (the blend's own box with `--blend-box`, which filters
    /// the learned term with `box_filter`; the larger of the two with a textured-scene filter).
    pub fn filter_reach(&self) -> usize {
        let own = filter_reach(self.box_filter, self.guided_eps.is_some());
        self.textured_scene.map_or(own, |t| own.max(t.filter.reach()))
    }

    pub fn new(scene: impl Into<PathBuf>, reference: impl Into<String>, similarity: Similarity) -> Self {
        DepthJobSpec {
            scene: scene.into(),
            format: None,
            reference: reference.into(),
            similarity,
            views: 5,
            sources: None,
            planes: 256,
            depth_range: None,
            window: None,
            scale: 1.0,
            working_side: None,
            consensus: Consensus::Mean,
            box_filter: 0,
            textured_box: None,
            guided_eps: None,
            textured_scene: None,
            sgm: None,
            sgm_from_preset: false,
            subpixel: true,
            model: None,
            backend: BackendKind::Flex,
            tile: 192,
            planes_per_call: 8,
            prune: None,
            feature_warp: None,
            engine: Engine::Auto,
            learned_cost: ScoreCost::NegLog,
            blend_zncc: None,
            blend_window: 5,
            blend_box: None,
            coarse_weight: None,
            mirror_average: None,
            ensemble: Vec::new(),
            coarse_scale: 0.5,
            view_groups: None,
            group_consensus: None,
            group_decay: None,
            also_filters: Vec::new(),
            preset: None,
            error_threshold: None,
            min_confidence: 0.0,
            align_sources: false,
        }
    }

    /// The learned cost's options as command-line flags (cost, filter, blend, consensus, warp),
    /// e.g. what a preset set.
    pub fn learned_options(&self) -> String {
        let mut flags = vec![format!("--learned-cost {}", self.learned_cost.name())];
        if self.box_filter > 0 {
            flags.push(format!("--box-filter {}", self.box_filter));
        }
        if let Some(e) = self.guided_eps {
            flags.push(format!("--guided-eps {}", crate::limits::format_number(e as f64)));
        }
        if let Some(t) = self.textured_scene {
            flags.push(format!("--textured-scene-filter {}", t.filter));
            if t.min_share != crate::sweep::texture_switch::TEXTURED_SHARE {
                let share = crate::limits::format_number(t.min_share as f64);
                flags.push(format!("--textured-scene-share {share}"));
            }
            if t.skip_clipped {
                flags.push("--textured-scene-skip-clipped".into());
            }
        }
        if let Some(s) = self.sgm {
            flags.push(format!("--sgm {s}"));
        }
        if let Some(w) = self.blend_zncc {
            flags.push(format!(
                "--blend-zncc {} --blend-window {}",
                crate::limits::format_number(w as f64),
                self.blend_window
            ));
        }
        flags.push(format!("--consensus {}", self.consensus));
        if let Some(s) = self.feature_warp {
            flags.push(format!("--feature-warp {s}"));
        }
        if self.align_sources {
            flags.push("--align-sources".into());
        }
        if let Some(n) = self.working_side {
            flags.push(format!("--working-side {n}"));
        }
        flags.join(" ")
    }

    /// The window, or the similarity's default (64 for sift, as in the paper; the shipped
    /// descriptor's 16 for descriptor, whose model must read patches of this side; 32 otherwise).
    pub fn window(&self) -> usize {
        self.window.unwrap_or(match self.similarity {
            Similarity::Sift => 64,
            Similarity::Descriptor => crate::learned::descriptor::DescriptorNetConfig::new().patch,
            _ => 32,
        })
    }

    /// The image scale of a sweep whose reference is `full` (width, height) pixels as loaded:
    /// `scale`, or with `working_side` N the largest 2⁻ᵏ (k ≥ 0) that brings the longer side to at
    /// most N. Halving, not an exact fit: the video preset was validated at half resolution of
    /// both of its sensors (640×480 and 540×360, i.e. 320 and 270 pixels wide), and halving keeps
    /// every such sensor on those scales.
    pub fn scale_for(&self, full: (usize, usize)) -> f64 {
        let Some(n) = self.working_side else { return self.scale };
        let side = full.0.max(full.1) as f64;
        let mut scale = 1.0;
        while side * scale > n as f64 {
            scale *= 0.5;
        }
        scale
    }

    /// This spec with `scale` fixed for a reference of `full` pixels and `working_side` cleared,
    /// for jobs that need one scale for several sweeps (a reconstruction resolves it once).
    pub fn at_scale_for(&self, full: (usize, usize)) -> DepthJobSpec {
        DepthJobSpec {
            scale: self.scale_for(full),
            working_side: None,
            ..self.clone()
        }
    }

    /// Checks what does not need the scene, so a typo fails before loading (messages name the
    /// command-line flags).
    pub fn validate(&self) -> Result<()> {
        if self.planes < 2 {
            return Err(Error::config(format!(
                "--planes must be at least 2, got {}",
                self.planes
            )));
        }
        if self.planes > crate::limits::MAX_PLANES {
            return Err(Error::config(format!(
                "--planes {} exceeds the limit of {} planes",
                self.planes,
                crate::limits::MAX_PLANES
            )));
        }
        if !(self.min_confidence.is_finite() && (0.0..=1.0).contains(&self.min_confidence)) {
            return Err(Error::config(format!(
                "--min-confidence must be in [0, 1] (the confidence's range), got {}",
                self.min_confidence
            )));
        }
        check_window(self.window())?;
        if !(self.scale.is_finite() && self.scale > 0.0 && self.scale <= 4.0) {
            return Err(Error::config(format!("--scale must be in (0, 4], got {}", self.scale)));
        }
        if let Some(n) = self.working_side
            && n < MIN_WORKING_SIDE
        {
            return Err(Error::config(format!(
                "--working-side must be at least {MIN_WORKING_SIDE} pixels, got {n}"
            )));
        }
        if self.sources.is_none() && self.views < 2 {
            return Err(Error::config(format!(
                "--views counts the reference too and must be at least 2, got {}",
                self.views
            )));
        }
        if let Some(t) = self.error_threshold
            && !(t.is_finite() && t > 0.0)
        {
            return Err(Error::config(format!("--error-threshold must be > 0, got {t}")));
        }
        if let Some(w) = self.coarse_weight {
            crate::sweep::multi_scale::check_coarse(self.coarse_scale, w)?;
        }
        Ok(())
    }
}

/// `--also-filters` gives depth maps exactly like separate sweeps with those filters, so it
/// refuses what would make them differ or collide.
fn check_also_filters(spec: &DepthJobSpec) -> Result<()> {
    if spec.also_filters.is_empty() {
        return Ok(());
    }
    if spec.blend_box.is_some() {
        return Err(Error::config(
            "--also-filters filters the sweep's costs; with --blend-box the blend filters its terms itself",
        ));
    }
    if spec.prune.is_some() {
        return Err(Error::config(
            "--also-filters: the cascade (--prune) spreads its nominations over the --box-filter reach, so other filters would see other planes; sweep them one by one",
        ));
    }
    for (i, f) in spec.also_filters.iter().enumerate() {
        if spec.also_filters[..i].contains(f) {
            return Err(Error::config(format!("--also-filters names {f} twice")));
        }
    }
    Ok(())
}

/// A swept depth map and its record, not yet written.
pub struct DepthJob {
    pub prep: PreparedSweep,
    pub result: SweepResult,
    pub record: SweepRecord,
}

/// Builds the similarity the sweep runs. The one place that maps `--similarity` to a cost.
pub fn build_cost(spec: &DepthJobSpec, sources: usize) -> Result<Box<dyn PlaneCost>> {
    let consensus = spec.consensus;
    if let Consensus::BestK(k) = consensus
        && k > sources
    {
        return Err(Error::config(format!(
            "consensus bestk:{k} needs at least {k} source views, the sweep has {sources}"
        )));
    }
    if spec.prune.is_some()
        && matches!(
            spec.similarity,
            Similarity::Sad | Similarity::Zncc | Similarity::Sift | Similarity::Descriptor
        )
    {
        return Err(Error::config(format!(
            "--prune is a cascade for the learned similarities; --similarity {} scores every plane anyway",
            spec.similarity.name()
        )));
    }
    if spec.feature_warp.is_some() && !matches!(spec.similarity, Similarity::Learned | Similarity::LearnedStereo) {
        return Err(Error::config(format!(
            "--feature-warp samples the learned branch's features; --similarity {} has none",
            spec.similarity.name()
        )));
    }
    if (spec.mirror_average.is_some() || !spec.ensemble.is_empty())
        && !matches!(spec.similarity, Similarity::Learned | Similarity::LearnedStereo)
    {
        return Err(Error::config(format!(
            "--mirror-average and --ensemble-model average learned networks; --similarity {} has none",
            spec.similarity.name()
        )));
    }
    if spec.view_groups.is_some() && spec.similarity != Similarity::Learned {
        return Err(Error::config(format!(
            "--view-groups splits the sources of --similarity learned; --similarity {} is not it",
            spec.similarity.name()
        )));
    }
    if spec.blend_zncc.is_some() && !matches!(spec.similarity, Similarity::Learned | Similarity::LearnedStereo) {
        return Err(Error::config(format!(
            "--blend-zncc adds ZNCC to a learned cost; --similarity {} is not one",
            spec.similarity.name()
        )));
    }
    if spec.blend_box.is_some() && spec.blend_zncc.is_none() {
        return Err(Error::config(
            "--blend-box filters the ZNCC of --blend-zncc W; give --blend-zncc",
        ));
    }
    check_also_filters(spec)?;
    if spec.blend_box.is_some() && spec.textured_box.is_some() {
        return Err(Error::config(
            "--blend-box and --textured-box both choose box filters; use one of them",
        ));
    }
    if spec.blend_box.is_some() && spec.textured_scene.is_some() {
        return Err(Error::config(
            "--blend-box filters the blend's terms itself; --textured-scene-filter switches the sweep's --box-filter",
        ));
    }
    if spec.blend_box.is_some() && spec.guided_eps.is_some() {
        return Err(Error::config(
            "--blend-box and --guided-eps both choose the cost filter; use one of them",
        ));
    }
    // The learned groups' per-source weights (`--group-decay`), which a blended ZNCC's pairs follow.
    let mut pair_weights: Option<Vec<f32>> = None;
    let cost: Box<dyn PlaneCost> = match spec.similarity {
        Similarity::Sad => Box::new(PairwiseConsensus::new(Sad::new(spec.window())?, consensus)),
        Similarity::Zncc => Box::new(PairwiseConsensus::new(Zncc::new(spec.window())?, consensus)),
        Similarity::Sift => Box::new(PairwiseConsensus::new(Sift::new(spec.window())?, consensus)),
        Similarity::Descriptor => {
            let model = spec.model.as_ref().ok_or_else(|| {
                Error::config(
                    "--similarity descriptor needs --model FILE: a model.bpk (or run folder) trained from a config with a [descriptor] section, e.g. runs/descriptor",
                )
            })?;
            let cost = DescriptorCost::load(model)?;
            let patch = cost.config().patch;
            if patch != spec.window() {
                return Err(Error::config(format!(
                    "{} reads {patch}×{patch} patches; pass --window {patch} (or leave --window out for a 16×16 model), got {}",
                    model.display(),
                    spec.window()
                )));
            }
            Box::new(PairwiseConsensus::new(cost, consensus))
        }
        Similarity::Learned | Similarity::LearnedStereo => {
            let opts = LearnedCostOptions {
                tile: spec.tile,
                planes_per_call: spec.planes_per_call,
                backend: spec.backend,
                engine: spec.engine,
                // Nominations spread over the cost filter's reach (twice the box's for guided).
                cascade: spec.prune.map(|k| Cascade::new(k).with_spread(spec.filter_reach())),
                cost: spec.learned_cost,
                feature_warp: spec.feature_warp,
                winograd: true,
            };
            let cost = match &spec.model {
                Some(model) => LearnedCost::load(model, opts)?,
                None => LearnedCost::load_shipped(opts)?,
            };
            let groups = match spec.similarity {
                Similarity::LearnedStereo => None,
                _ => spec.view_groups.or_else(|| auto_view_groups(&cost, sources)),
            };
            let group_consensus = spec.group_consensus.unwrap_or(consensus);
            let decay = spec.group_decay.unwrap_or(match group_consensus {
                Consensus::Mean => DEFAULT_GROUP_DECAY,
                Consensus::BestK(_) => 1.0,
            });
            if let Some(groups) = groups
                && decay != 1.0
            {
                pair_weights = Some(rank_group_weights(sources, groups, decay));
            }
            // The network as the job asks for it: on pairs, on groups of sources, or whole.
            let wrap = |cost: LearnedCost| -> Result<Box<dyn PlaneCost>> {
                Ok(match (spec.similarity, groups) {
                    (Similarity::LearnedStereo, _) => Box::new(LearnedStereo::new(cost, consensus)?),
                    (_, Some(groups)) => Box::new(LearnedGroups::weighted(cost, groups, group_consensus, decay)?),
                    (_, None) => Box::new(cost),
                })
            };
            let mut networks = vec![cost];
            for model in &spec.ensemble {
                let member = LearnedCost::load(model, networks[0].options().clone())?;
                networks.push(member);
            }
            if let Some(mirrors) = spec.mirror_average {
                let mut mirrored = Vec::new();
                for net in &networks {
                    for &(horizontal, vertical) in mirrors.mirrors() {
                        mirrored.push(net.mirrored(horizontal, vertical)?);
                    }
                }
                networks.extend(mirrored);
            }
            if networks.len() == 1 {
                wrap(networks.remove(0))?
            } else {
                Box::new(MeanCost::new(
                    networks.into_iter().map(wrap).collect::<Result<Vec<_>>>()?,
                )?)
            }
        }
    };
    // The coarse term is the similarity's own cost, inside a --blend-zncc: the blend's ZNCC is
    // there for the depth edges, which a coarse copy of it would blur (validation, docs/results.md).
    let cost: Box<dyn PlaneCost> = match spec.coarse_weight {
        Some(w) => Box::new(MultiScaleCost::new(cost, spec.coarse_scale, w)?),
        None => cost,
    };
    Ok(match spec.blend_zncc {
        None => cost,
        Some(weight) => {
            let window = Zncc::new(spec.blend_window)
                .map_err(|e| Error::config(format!("--blend-window {}: {e}", spec.blend_window)))?;
            let mut zncc = PairwiseConsensus::new(window, consensus);
            if let (Some(weights), Consensus::Mean) = (pair_weights, consensus) {
                zncc = zncc.with_source_weights(weights)?;
            }
            let blend = BlendedCost::new(cost, Box::new(zncc), weight)?;
            Box::new(match spec.blend_box {
                Some(m) => blend.with_filters(spec.box_filter, m),
                None => blend,
            })
        }
    })
}

/// The weight ratio of consecutive view groups in their mean (`--group-decay`): group g of the
/// source ranking weighs 0.25^g. Why: the first group holds the best-ranked sources (with 9
/// views and the shipped 5-view model, exactly the 5-view sweep's); later groups add evidence
/// but, on a drifting video, also sources whose poses disagree. Chosen on the validation frames
/// at 9 views (SUN3D 000957–000963 every 2nd, within 5 % of the depth: plain mean 20.49, 0.5
/// 21.70, 0.25 22.20, 5 views 21.92; HoloLens 00180–00196 every 4th: mean 62.56, 0.25 62.92,
/// 5 views 61.50). A `--blend-zncc` term's pairs (mean consensus) take the same weights by their
/// sources' groups ([`rank_group_weights`]): otherwise its ZNCC trusts the later sources as much
/// as the first (validation at 9 views, SUN3D 000955–000963 every 2nd: 26.15 → 26.74; HoloLens
/// 00180–00196 every 4th: 62.92 → 62.77).
pub const DEFAULT_GROUP_DECAY: f32 = 0.25;

/// Without `--view-groups`: the groups a learned n-view model (mean or mean_var fusion) gets
/// when the sweep has more sources than it was trained with, i.e. blocks of the ranking of at
/// most its trained size ([`crate::learned::inference::rank_blocks`]). With the shipped model
/// (5 views), 9 views score as 2 groups of 4: its fused score stays in the distribution it was
/// trained on, and the 5-view sweep's sources form the first group. None otherwise (a fixed-view
/// model, the burn engine, or no more sources than trained).
fn auto_view_groups(cost: &LearnedCost, sources: usize) -> Option<usize> {
    let config = cost.config();
    let trained = config.views.saturating_sub(1).max(1);
    (config.fusion.any_views() && cost.host_engine() && sources > trained).then(|| sources.div_ceil(trained))
}

/// A rayon pool with `threads` workers (all cores when None or 0).
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    if let Some(n) = threads
        && n > crate::limits::MAX_THREADS
    {
        return Err(Error::config(format!(
            "--threads {n} exceeds the limit of {} (this machine has {} cores; leave --threads out to use them all)",
            crate::limits::MAX_THREADS,
            std::thread::available_parallelism().map_or(1, |n| n.get())
        )));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| Error::config(format!("cannot start worker threads: {e}")))
}

/// The scene cut down to the reference and its sources (scaled), with everything the sweep needs.
pub struct PreparedSweep {
    pub scene: Scene,
    /// Index of the reference in `scene.views`; the sources are all the others, in order.
    pub reference: usize,
    pub sources: Vec<usize>,
    pub range: DepthRange,
    pub planes: DepthPlanes,
    /// What `--align-sources` found and applied (None: not asked for, or fewer than 2 sources).
    pub source_scales: Option<crate::source_scale::SourceScales>,
    /// The views' scale relative to the files (`--scale`, or what `--working-side` chose).
    pub scale: f64,
    /// Why the preset's SGM does not fit ([`preset_sgm_refused`]); the sweep then runs without.
    pub sgm_dropped: Option<String>,
}

impl PreparedSweep {
    pub fn views(&self) -> SweepViews<'_> {
        SweepViews {
            reference: &self.scene.views[self.reference],
            sources: self.sources.iter().map(|&i| &self.scene.views[i]).collect(),
        }
    }
}

/// Loads the scene, picks the sources, scales the views that take part and fixes the planes.
pub fn prepare(spec: &DepthJobSpec) -> Result<PreparedSweep> {
    spec.validate()?;
    prepare_scene(spec, load_scene(&spec.scene, spec.format.as_deref())?)
}

/// [`prepare`] for a scene already in memory.
pub fn prepare_scene(spec: &DepthJobSpec, full: Scene) -> Result<PreparedSweep> {
    spec.validate()?;
    let r = full.view_index(&spec.reference).ok_or_else(|| {
        Error::config(format!(
            "--ref: no view named '{}' in {}; views are {}",
            spec.reference,
            spec.scene.display(),
            full.view_names()
        ))
    })?;
    let sources = match &spec.sources {
        Some(names) => {
            let s = sources_by_name(&full, r, names)?;
            if s.is_empty() {
                return Err(Error::config("--sources names no view"));
            }
            if let Some((i, _)) = s.iter().enumerate().find(|(i, v)| s[..*i].contains(v)) {
                return Err(Error::config(format!("--sources names view '{}' twice", names[i])));
            }
            s
        }
        None => select_sources(&full, r, spec.views - 1, &ViewSelectionOptions::default())?,
    };
    let range = match spec.depth_range {
        Some(range) => range,
        None => full.views[r].depth_range.or(full.depth_range).ok_or_else(|| {
            Error::config(format!(
                "scene {} ({}) defines no depth range; pass --depth-range MIN MAX (in {})",
                spec.scene.display(),
                full.format,
                full.unit
            ))
        })?,
    };
    let planes = DepthPlanes::new(range, spec.planes).map_err(Error::config)?;
    // Memory and time from the sizes, before anything is scaled or swept.
    let (fw, fh) = (full.views[r].image.width, full.views[r].image.height);
    let scale = spec.scale_for((fw, fh));
    if let Some(side) = spec.working_side {
        let (w, h) = crate::eval::resolution::scaled_size(fw, fh, scale);
        eprintln!(
            "working side {side}: --scale {} ({fw}×{fh} → {w}×{h}; --scale S sets it instead)",
            crate::limits::format_number(scale)
        );
    }
    let mut sizes = job_sizes(spec, (fw, fh), full.views.len(), 1 + sources.len(), 0.0)?;
    let memory = crate::limits::total_memory_bytes();
    let sgm_dropped = preset_sgm_refused(spec, &sizes, memory);
    if sgm_dropped.is_some() {
        sizes.sgm_volumes = 0;
    }
    check_resources(spec, &sizes, memory)?;
    // Only the views that take part are scaled (a DTU scan has 49).
    let mut full = full;
    let mut all: Vec<Option<crate::scene::View>> = std::mem::take(&mut full.views).into_iter().map(Some).collect();
    let views: Vec<crate::scene::View> = std::iter::once(r)
        .chain(sources.iter().copied())
        .filter_map(|i| all[i].take())
        .collect();
    drop(all);
    let n = views.len();
    let scene = Scene { views, ..full }.into_scaled(scale);
    let reference = &scene.views[0].image;
    check_window_fits(spec.window(), reference.width, reference.height)?;
    spec.given_sweep_options()
        .validate_for(reference.width, reference.height)?;
    let mut scene = scene;
    let source_scales = if spec.align_sources && n > 2 {
        Some(align_sources(&mut scene, &planes)?)
    } else {
        None
    };
    Ok(PreparedSweep {
        scene,
        reference: 0,
        sources: (1..n).collect(),
        range,
        planes,
        source_scales,
        scale,
        sgm_dropped,
    })
}

/// `--align-sources` on a prepared scene (view 0 the reference, the rest its sources): each
/// source's factor against the others, printed, and its centre moved ([`crate::source_scale`]).
fn align_sources(scene: &mut Scene, planes: &DepthPlanes) -> Result<crate::source_scale::SourceScales> {
    use crate::source_scale::{SourceScaleOptions, apply_source_scales, estimate_source_scales};
    let t = Instant::now();
    let sources: Vec<usize> = (1..scene.views.len()).collect();
    let scales = estimate_source_scales(scene, 0, &sources, planes, &SourceScaleOptions::default())?;
    let (reference, sources) = scene.views.split_at_mut(1);
    let report: Vec<String> = sources
        .iter()
        .zip(scales.factors.iter().zip(scales.pixels.iter().zip(&scales.applied)))
        .map(|(v, (f, (p, a)))| {
            if *a {
                format!("{} ×{f:.3} ({p} px)", v.name)
            } else {
                format!("{} ×{f:.3} kept ({p} px)", v.name)
            }
        })
        .collect();
    let mut sources: Vec<&mut crate::scene::View> = sources.iter_mut().collect();
    apply_source_scales(&reference[0].camera, &mut sources, &scales);
    eprintln!(
        "align sources: depth scale of each source against the sources' median: {} ({:.2} s; baselines divided by it beyond ±3 %)",
        report.join(", "),
        t.elapsed().as_secs_f64()
    );
    Ok(scales)
}

/// The sizes [`crate::resources`] estimates from: the reference as loaded (`full`), the scene's
/// `loaded_views`, the sweep's `views` (reference included), the current rayon pool's threads
/// and the network's shape for the learned costs (read from `model.json`, not the weights).
pub fn job_sizes(
    spec: &DepthJobSpec,
    full: (usize, usize),
    loaded_views: usize,
    views: usize,
    resident_bytes: f64,
) -> Result<JobSizes> {
    let (width, height) = crate::eval::resolution::scaled_size(full.0, full.1, spec.scale_for(full));
    let window = spec.window();
    let cost = match spec.similarity {
        Similarity::Sad => CostShape::Sad { window },
        Similarity::Zncc => CostShape::Zncc { window },
        Similarity::Sift => CostShape::Sift { window },
        Similarity::Descriptor => CostShape::Descriptor {
            window,
            macs_per_pixel: descriptor_config(spec)?.dense_macs_per_pixel(),
        },
        Similarity::Learned | Similarity::LearnedStereo => {
            let pairs = spec.similarity == Similarity::LearnedStereo;
            let net = learned_config(spec)?;
            CostShape::Learned {
                net: NetShape {
                    kernel: net.branch.kernel,
                    channels1: net.branch.channels1,
                    channels2: net.branch.channels2,
                    pool: net.branch.pool,
                    head_kernel: net.head_kernel,
                    head_channels: net.head_channels,
                    fused_channels: net.fused_channels(if pairs { 2 } else { views }),
                    parameters: net.parameter_count(),
                },
                tile: spec.tile,
                planes_per_call: spec.planes_per_call,
                pairs,
                prune: spec.prune,
                feature_warp: spec.feature_warp,
                // Every member counted at the first model's size (an ensemble of one architecture).
                networks: (1 + spec.ensemble.len()) * spec.mirror_average.map_or(1, MirrorAverage::networks),
            }
        }
    };
    Ok(JobSizes {
        full_width: full.0,
        full_height: full.1,
        width,
        height,
        loaded_views,
        views,
        planes: spec.planes,
        threads: rayon::current_num_threads(),
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        best_k: match spec.consensus {
            Consensus::BestK(k) => k,
            Consensus::Mean => 0,
        },
        cost,
        resident_bytes,
        side_winners: usize::from(spec.textured_scene.is_some()) + spec.also_filters.len(),
        sgm_volumes: spec.sweep_options().sgm_volumes(),
        coarse_scale: spec.coarse_weight.map(|_| spec.coarse_scale),
    })
}

/// The learned network's config: `--model`'s `model.json`, or the shipped model's.
fn learned_config(spec: &DepthJobSpec) -> Result<crate::learned::model::MultiPatchNetConfig> {
    use crate::learned::checkpoint::{load_model_config, resolve_model_path};
    match &spec.model {
        Some(model) => load_model_config(&resolve_model_path(model)?),
        None => {
            static SHIPPED: std::sync::OnceLock<crate::learned::model::MultiPatchNetConfig> =
                std::sync::OnceLock::new();
            if let Some(c) = SHIPPED.get() {
                return Ok(c.clone());
            }
            let device = BackendKind::Flex.device()?;
            let (_, config) = crate::learned::shipped::load_shipped(&device)?;
            Ok(SHIPPED.get_or_init(|| config).clone())
        }
    }
}

/// The `--model` of `--similarity descriptor` (its config sizes the estimate; the file is small).
fn descriptor_config(spec: &DepthJobSpec) -> Result<crate::learned::descriptor::DescriptorNetConfig> {
    use crate::learned::checkpoint::resolve_model_path;
    let model = spec
        .model
        .as_ref()
        .ok_or_else(|| Error::config("--similarity descriptor needs --model FILE (e.g. runs/descriptor)"))?;
    let (_, config) =
        crate::learned::descriptor::load_descriptor(&resolve_model_path(model)?, &BackendKind::Flex.device()?)?;
    Ok(config)
}

/// The smallest `--working-side`: a side below it leaves too few pixels for the network's
/// 32-pixel windows (the paper's patch) and the cost filters.
pub const MIN_WORKING_SIDE: usize = 32;

/// Sweeps estimated to take longer than this print the estimate before they start.
pub const ANNOUNCE_SECONDS: f64 = 10.0;

/// Refuses a job whose estimated peak memory exceeds `memory` (the message names the options
/// that drive it, the estimate and the memory present), and prints the estimated sweep time when
/// it exceeds [`ANNOUNCE_SECONDS`]. Returns the time estimate.
pub fn check_resources(spec: &DepthJobSpec, sizes: &JobSizes, memory: Option<u64>) -> Result<TimeEstimate> {
    estimate_memory(sizes).check(memory).map_err(|why| {
        let prune = spec.prune.map(|k| format!(", --prune {k}")).unwrap_or_default();
        Error::config(format!(
            "--similarity {} at {}×{} (--scale {}), {} views, --planes {}, --threads {}{prune}: {why}",
            spec.similarity.name(),
            sizes.width,
            sizes.height,
            crate::limits::format_number(spec.scale_for((sizes.full_width, sizes.full_height))),
            sizes.views,
            sizes.planes,
            sizes.threads
        ))
    })?;
    let time = estimate_time(sizes);
    if time.seconds > ANNOUNCE_SECONDS {
        eprintln!(
            "sweep: {}; peak memory ~{}",
            time.message(),
            crate::limits::format_bytes(estimate_memory(sizes).total())
        );
    }
    Ok(time)
}

/// The sizes of the largest of a reconstruction's depth maps of `views` (the loaded scene
/// resident) and the estimated seconds of all of them.
fn reconstruction_sizes(spec: &DepthJobSpec, scene: &Scene, views: &[&str]) -> Result<(Option<JobSizes>, f64)> {
    let resident = scene.resident_bytes();
    let per_view = spec
        .sources
        .as_ref()
        .map_or(spec.views, |s| s.len() + 1)
        .min(scene.views.len());
    let mut total = 0.0;
    let mut largest: Option<JobSizes> = None;
    for name in views {
        let Some(i) = scene.view_index(name) else { continue };
        let (w, h) = (scene.views[i].image.width, scene.views[i].image.height);
        let sizes = job_sizes(spec, (w, h), scene.views.len(), per_view, resident)?;
        total += estimate_time(&sizes).seconds;
        if largest.is_none_or(|l| sizes.pixels() > l.pixels()) {
            largest = Some(sizes);
        }
    }
    Ok((largest, total))
}

/// [`preset_sgm_refused`] for the largest of a reconstruction's depth maps of `views`.
pub fn reconstruction_sgm_refused(
    spec: &DepthJobSpec,
    scene: &Scene,
    views: &[&str],
    memory: Option<u64>,
) -> Result<Option<String>> {
    let (largest, _) = reconstruction_sizes(spec, scene, views)?;
    Ok(largest.and_then(|sizes| preset_sgm_refused(spec, &sizes, memory)))
}

/// A reconstruction's depth maps of `views` (names in `scene`) before the first one starts: the
/// memory of the largest with the whole loaded scene resident (refused like
/// [`check_resources`]), and the estimated time per view and in total, printed when the total
/// exceeds [`ANNOUNCE_SECONDS`]. Returns the total seconds.
pub fn check_reconstruction(spec: &DepthJobSpec, scene: &Scene, views: &[&str], memory: Option<u64>) -> Result<f64> {
    let (largest, total) = reconstruction_sizes(spec, scene, views)?;
    let Some(sizes) = largest else { return Ok(0.0) };
    estimate_memory(&sizes).check(memory).map_err(|why| {
        Error::config(format!(
            "reconstruct: the largest depth map ({}×{}, --scale {}, --planes {}, --threads {}) with the loaded scene: {why}",
            sizes.width,
            sizes.height,
            crate::limits::format_number(spec.scale_for((sizes.full_width, sizes.full_height))),
            sizes.planes,
            sizes.threads
        ))
    })?;
    if total > ANNOUNCE_SECONDS {
        eprintln!(
            "reconstruct: {} depth maps, estimated {} s in total (~{} s each)",
            views.len(),
            crate::resources::format_seconds(total),
            crate::resources::format_seconds(total / views.len().max(1) as f64),
        );
    }
    Ok(total)
}

/// Why a preset's SGM is left out of a sweep of these `sizes` on a machine with `memory` bytes
/// (`None`: it fits, the job does not fit even without it, or the SGM is the user's, whose sweep
/// then fails by name as any too large job does): its volumes alone over the sweep's own limit
/// ([`crate::sweep::plane_sweep::check_sgm_memory`]), or the job's estimate over `memory` with
/// them and within it without. Decided before the estimate refuses the job, so the preset's SGM
/// never makes a job fail that runs without it.
pub fn preset_sgm_refused(spec: &DepthJobSpec, sizes: &JobSizes, memory: Option<u64>) -> Option<String> {
    if !spec.sgm_from_preset || sizes.sgm_volumes == 0 {
        return None;
    }
    let without = JobSizes {
        sgm_volumes: 0,
        ..*sizes
    };
    if estimate_memory(&without).check(memory).is_err() {
        return None;
    }
    if let Err(e) =
        crate::sweep::plane_sweep::check_sgm_memory(sizes.width * sizes.height, sizes.planes, sizes.sgm_volumes)
    {
        return Some(e.to_string());
    }
    estimate_memory(sizes).check(memory).err().map(|why| {
        format!(
            "--sgm at {}×{}, --planes {}: {why}",
            sizes.width, sizes.height, sizes.planes
        )
    })
}

/// `spec` without the preset's SGM (the message says why and how to leave it out up front).
pub fn without_preset_sgm(spec: &DepthJobSpec, why: &str) -> DepthJobSpec {
    eprintln!("preset: {why}. Sweeping without the preset's SGM instead (`--sgm off` leaves it out up front).");
    DepthJobSpec {
        sgm: None,
        sgm_from_preset: false,
        ..spec.clone()
    }
}

/// One depth map: prepares the views, builds the cost, sweeps (printing the workload, the time
/// and, with GT, bad-1/2/4) and fills the record `sweep.json` holds; writes nothing.
pub fn sweep(spec: &DepthJobSpec) -> Result<DepthJob> {
    let prep = prepare(spec)?;
    let views = prep.views();
    let (w, h) = (views.reference.image.width, views.reference.image.height);
    let without_sgm;
    let spec = match &prep.sgm_dropped {
        Some(why) => {
            without_sgm = without_preset_sgm(spec, why);
            &without_sgm
        }
        None => spec,
    };
    let cost = build_cost(spec, prep.sources.len())?;
    let options = spec.sweep_options();
    let source_names: Vec<String> = views.sources.iter().map(|v| v.name.clone()).collect();
    // The workload up front (planes are limited to MAX_PLANES), so a long sweep says so.
    let workload = (w * h) as f64 * prep.planes.len() as f64 * views.sources.len() as f64;
    eprintln!(
        "sweep: {} ref {} sources [{}], {w}×{h}, {} planes {:.4}..{:.4} {}, {}: {:.3} G pixel·plane·view evaluations",
        prep.scene.name,
        views.reference.name,
        source_names.join(", "),
        prep.planes.len(),
        prep.range.min,
        prep.range.max,
        prep.scene.unit,
        cost.name(),
        workload / 1e9
    );
    if let Some(p) = spec.preset.filter(|p| *p != SweepPreset::Paper) {
        eprintln!(
            "preset {}: {} (the groups of options not given on the command line; --preset paper for the paper's sweep)",
            p.name(),
            spec.learned_options()
        );
    }
    let t = Instant::now();
    let textured_share = options.textured_share();
    let result = PlaneSweep::new(options).run(&views, &prep.planes, cost.as_ref())?;
    let seconds = t.elapsed().as_secs_f64();
    let evals = (w * h * prep.planes.len() * views.sources.len()) as f64;
    eprintln!(
        "sweep: {seconds:.2} s ({:.1} M pixel·plane·view/s, {} threads)",
        evals / seconds / 1e6,
        rayon::current_num_threads()
    );
    // Which pixels both texture tests counted (texture_switch's docs).
    let counted = if spec.textured_scene.is_some_and(|t| t.skip_clipped) {
        "the unclipped "
    } else {
        ""
    };
    if let (Some(c), Some(t)) = (result.scene_choice, spec.textured_scene) {
        eprintln!(
            "scene texture: {:.1} % of {counted}pixels distinctive under filter {} (textured from {} %): {}",
            c.share,
            t.filter,
            t.min_share,
            if c.textured {
                format!("textured, filter {}", t.filter)
            } else {
                format!("not textured, filter {}", spec.sweep_options().cost_filter())
            }
        );
    }
    if let (Some(c), Some(sgm)) = (result.sgm_refine, spec.sgm) {
        eprintln!(
            "sgm {sgm}: {:.1} % of {counted}pixels distinctive before SGM (textured from {} %): {}",
            c.share,
            textured_share,
            if c.textured {
                "textured, depth refined on the unaggregated costs"
            } else {
                "not textured, SGM's depth"
            }
        );
    }
    if let Some(gt) = &views.reference.gt_depth {
        let s = gt_summary(&result.depth, gt, &prep.planes);
        eprintln!(
            "ground truth: {} px, bad-1 {:.2} %, bad-2 {:.2} %, bad-4 {:.2} % (planes), no estimate {:.2} %",
            s.pixels,
            100.0 * s.bad1,
            100.0 * s.bad2,
            100.0 * s.bad4,
            100.0 * s.missing
        );
    }
    let meta = SweepRecord {
        path: PathBuf::new(),
        scene: Some(spec.scene.display().to_string()),
        format: Some(prep.scene.format.clone()),
        unit: Some(prep.scene.unit.clone()),
        reference: Some(serde_json::Value::String(views.reference.name.clone())),
        sources: Some(source_names),
        source_scales: prep
            .source_scales
            .as_ref()
            .map(|s| (0..s.factors.len()).map(|k| s.moved_by(k)).collect()),
        scale: Some(prep.scale),
        planes: Some(prep.planes.len()),
        depth_min: Some(prep.range.min),
        depth_max: Some(prep.range.max),
        similarity: Some(spec.similarity.name().into()),
        preset: spec.preset.map(|p| p.name().into()),
        cost: Some(cost.name()),
        window: Some(spec.window()),
        consensus: Some(spec.consensus.to_string()),
        box_filter: Some(spec.box_filter),
        textured_box: spec.textured_box.map(|t| (t.size, t.min_std)),
        guided_eps: spec.guided_eps,
        textured_scene: spec.textured_scene.map(|t| (t.filter.to_string(), t.min_share)),
        textured_scene_skip_clipped: spec.textured_scene.is_some_and(|t| t.skip_clipped),
        sgm: spec.sgm.map(|s| s.to_string()),
        distinct_share: result.scene_choice.map(|c| c.share),
        sgm_refine_share: result.sgm_refine.map(|c| c.share),
        sgm_refined: result.sgm_refine.map(|c| c.textured),
        filter_used: result.scene_choice.map(|c| {
            if c.textured {
                "textured_scene".into()
            } else {
                "box_filter".into()
            }
        }),
        subpixel: Some(spec.subpixel),
        seconds: Some(seconds),
        width: Some(w),
        height: Some(h),
    };
    Ok(DepthJob {
        prep,
        result,
        record: meta,
    })
}

/// The record of the depth map under `filter` of `--also-filters`: the job's, with `filter` the
/// sweep's only cost filter (the textured-scene switch and its outcome belong to the main map).
pub fn record_for_filter(record: &SweepRecord, filter: CostFilter) -> SweepRecord {
    SweepRecord {
        box_filter: Some(filter.size),
        guided_eps: filter.guided_eps,
        textured_box: None,
        textured_scene: None,
        textured_scene_skip_clipped: false,
        distinct_share: None,
        filter_used: None,
        ..record.clone()
    }
}

/// The error at which error maps saturate: for posed video (`format` "video") 5 % of the middle
/// of the depth range, the video metric's tolerance at a typical depth (the paper's 20 mm
/// saturates nearly every pixel of a 1–5 m room); otherwise the paper's 20 mm in the scene's
/// unit, or 1 % of the depth range when the unit is unknown.
pub fn default_error_threshold(format: &str, unit: &str, range: DepthRange) -> f64 {
    if format == crate::readers::Format::Video.name() {
        return 0.05 * (range.min + range.max) / 2.0;
    }
    match unit {
        "mm" => 20.0,
        "cm" => 2.0,
        "m" => 0.02,
        _ => (range.max - range.min) / 100.0,
    }
}

/// Every file `mpsim infer` writes into `--out` (error.png only with GT).
pub const OUTPUT_FILES: &[&str] = &[
    "depth.pfm",
    "confidence.pfm",
    "depth.png",
    "error.png",
    "points.ply",
    "sweep.json",
    COLMAP_DEPTH,
];

/// The depth map again in COLMAP's dense array format ([`crate::io::colmap_array`]), where
/// COLMAP's workspace keeps it: `*` is the reference image's name (with its extension, as
/// COLMAP names depth maps: `view1.png.photometric.bin`).
pub const COLMAP_DEPTH: &str = "colmap/stereo/depth_maps/*.photometric.bin";

/// The image name COLMAP would use for `view`: its path under the scene's `images/` folder, or
/// its file name.
pub fn colmap_image_name(scene: &Scene, view: &crate::scene::View) -> String {
    let name = view
        .path
        .strip_prefix(scene.root.join("images"))
        .ok()
        .filter(|p| !p.as_os_str().is_empty())
        .or_else(|| view.path.file_name().map(Path::new))
        .map(|p| p.to_string_lossy().into_owned());
    name.unwrap_or_else(|| view.name.clone())
}

/// Writes every output as one transaction ([`crate::io::output_dir`]): into a staging folder
/// beside OUT, then swapped in, so OUT holds either the previous complete result or the new one,
/// never a mix, and never loses the previous one on failure.
pub fn write_outputs(
    out: &Path,
    prep: &PreparedSweep,
    result: &SweepResult,
    meta: &SweepRecord,
    error_threshold: f64,
    min_confidence: f32,
) -> Result<()> {
    let reference = &prep.scene.views[prep.reference];
    // Everything that can fail without touching the disk happens first.
    let depth_png = encode_png(&out.join("depth.png"), &colorize_depth(&result.depth, prep.range))?;
    let error_png = match &reference.gt_depth {
        Some(gt) => Some(encode_png(
            &out.join("error.png"),
            &error_image(&result.depth, gt, error_threshold),
        )?),
        None => None,
    };
    let cloud = depth_to_cloud(
        &result.depth,
        &reference.camera,
        &reference.rgb,
        Some(&result.confidence),
        min_confidence,
    );
    let json = meta.to_json()?;
    let colmap_depth = COLMAP_DEPTH.replace('*', &colmap_image_name(&prep.scene, reference));
    let mut files: Vec<(&str, Writer)> = vec![
        ("depth.pfm", Box::new(|p| write_pfm(p, &result.depth))),
        ("confidence.pfm", Box::new(|p| write_pfm(p, &result.confidence))),
        ("depth.png", Box::new(|p| write_bytes_atomic(p, &depth_png))),
    ];
    files.push((&colmap_depth, Box::new(|p| write_colmap_depth(p, &result.depth))));
    if let Some(bytes) = &error_png {
        files.push(("error.png", Box::new(move |p| write_bytes_atomic(p, bytes))));
    }
    files.push(("points.ply", Box::new(|p| write_cloud(p, &cloud))));
    // Last: its presence says the rest is complete.
    files.push(("sweep.json", Box::new(|p| write_bytes_atomic(p, json.as_bytes()))));
    write_all_or_nothing(out, &files)
}

/// Writes one output file at the path it is given.
type Writer<'a> = Box<dyn Fn(&Path) -> Result<()> + 'a>;

/// Writes each (name, writer) into a staging folder and swaps it in as `out`; on the first
/// failure the staging folder is dropped and `out` keeps what it held.
fn write_all_or_nothing(out: &Path, files: &[(&str, Writer)]) -> Result<()> {
    let staged = crate::io::output_dir::StagedDir::begin(out, OUTPUT_FILES, "--out")?;
    for (name, write) in files {
        write(&staged.path().join(name))?;
    }
    staged.commit()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::commands::infer::InferArgs;
    use crate::gray_image::GrayImage;
    use crate::scene::{GroundTruthFiles, View};
    use clap::Parser;
    use nalgebra::{Matrix3, Vector3};

    #[derive(Parser)]
    struct Wrap {
        #[command(flatten)]
        args: InferArgs,
    }

    fn args(extra: &[&str]) -> DepthJobSpec {
        let mut v = vec!["mpsim", "--scene", "/s", "--ref", "a", "--out", "/o", "--window", "3"];
        v.extend_from_slice(extra);
        Wrap::parse_from(v).args.spec().unwrap()
    }

    /// Error maps saturate at the video metric's 5 % of a typical depth on posed video and at the
    /// paper's 20 mm elsewhere.
    #[test]
    fn error_maps_saturate_at_the_scenes_tolerance() {
        let range = DepthRange { min: 1.0, max: 5.0 };
        assert!((default_error_threshold("video", "m", range) - 0.15).abs() < 1e-12);
        assert_eq!(default_error_threshold("strecha", "m", range), 0.02);
        assert_eq!(default_error_threshold("dtu", "mm", range), 20.0);
        assert!((default_error_threshold("middlebury2005", "px", range) - 0.04).abs() < 1e-12);
    }

    /// `--working-side N` halves until the longer side fits, landscape or portrait; without it
    /// `--scale` stands, and the sizes the estimates read follow the same scale.
    #[test]
    fn working_side_picks_the_largest_halving_that_fits() {
        let side = |n| DepthJobSpec {
            working_side: n,
            scale: 0.7,
            ..DepthJobSpec::new("/s", "a", Similarity::Zncc)
        };
        let video = side(Some(400));
        assert_eq!(video.scale_for((640, 480)), 0.5, "SUN3D");
        assert_eq!(video.scale_for((540, 360)), 0.5, "HoloLens");
        assert_eq!(video.scale_for((360, 540)), 0.5, "portrait");
        assert_eq!(video.scale_for((400, 300)), 1.0, "already fits");
        assert_eq!(video.scale_for((1280, 720)), 0.25, "720p: 320×180");
        assert_eq!(video.scale_for((1920, 1080)), 0.125, "1080p: 240×135");
        assert_eq!(side(None).scale_for((1920, 1080)), 0.7);
        let fixed = video.at_scale_for((640, 480));
        assert_eq!((fixed.scale, fixed.working_side), (0.5, None));
        let sizes = job_sizes(&video, (640, 480), 10, 5, 0.0).unwrap();
        assert_eq!((sizes.width, sizes.height), (320, 240));
        assert!(side(Some(MIN_WORKING_SIDE - 1)).validate().is_err());
    }

    /// A preset's SGM that would not fit in memory is dropped with the reason, before the job's
    /// estimate would refuse the whole job; the user's is not (the estimate names it instead), a
    /// volume that fits keeps it, and a job too large without SGM is left to the estimate.
    #[test]
    fn a_presets_sgm_too_large_for_memory_is_left_out_and_the_users_is_not() {
        const GIB: u64 = 1 << 30;
        let preset = DepthJobSpec {
            sgm: Some("0.3,3,16".parse().unwrap()),
            sgm_from_preset: true,
            window: Some(5),
            ..DepthJobSpec::new("/s", "a", Similarity::Zncc)
        };
        let sizes = |spec: &DepthJobSpec, full, planes| {
            job_sizes(&DepthJobSpec { planes, ..spec.clone() }, full, 5, 5, 0.0).unwrap()
        };
        // DTU at full size with 4096 planes: ~29 GiB of volume.
        let dtu = sizes(&preset, (1600, 1200), 4096);
        let why = preset_sgm_refused(&preset, &dtu, Some(16 * GIB)).expect("the volume does not fit");
        assert!(why.contains("--sgm") && why.contains("GiB"), "{why}");
        assert!(
            check_resources(&preset, &dtu, Some(16 * GIB)).is_err(),
            "with SGM the job is refused"
        );
        let without = JobSizes { sgm_volumes: 0, ..dtu };
        assert!(
            check_resources(&preset, &without, Some(16 * GIB)).is_ok(),
            "without it it runs"
        );
        let small = sizes(&preset, (100, 100), 64);
        assert!(
            preset_sgm_refused(&preset, &small, Some(16 * GIB)).is_none(),
            "a small volume fits"
        );
        assert!(
            preset_sgm_refused(&preset, &dtu, Some(1 << 20)).is_none(),
            "too large without SGM too: the estimate refuses it by name"
        );
        let given = DepthJobSpec {
            sgm_from_preset: false,
            ..preset
        };
        assert!(preset_sgm_refused(&given, &dtu, Some(16 * GIB)).is_none());
    }

    /// Two 16×12 views 1 unit apart, without a depth range (like Strecha's fountain).
    fn rangeless_scene() -> Scene {
        let k = Matrix3::new(20.0, 0.0, 7.5, 0.0, 20.0, 5.5, 0.0, 0.0, 1.0);
        let view = |name: &str, x: f64| View {
            name: name.into(),
            path: name.into(),
            image: GrayImage::new(16, 12),
            rgb: image::RgbImage::new(16, 12),
            camera: Camera::new(k, Matrix3::identity(), Vector3::new(-x, 0.0, 0.0), 16, 12),
            gt_depth: None,
            depth_range: None,
        };
        Scene {
            name: "fountain".into(),
            root: "/s".into(),
            format: "strecha".into(),
            unit: "m".into(),
            views: vec![view("a", 0.0), view("b", 1.0)],
            depth_range: None,
            gt_files: GroundTruthFiles::default(),
            pairs: Vec::new(),
        }
    }

    #[test]
    fn a_failing_write_keeps_the_previous_result_whole() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("o");
        let ok: Writer = Box::new(|p: &Path| write_bytes_atomic(p, b"old"));
        write_all_or_nothing(
            &out,
            &[
                ("depth.pfm", ok),
                ("sweep.json", Box::new(|p: &Path| write_bytes_atomic(p, b"{}"))),
            ],
        )
        .unwrap();
        let new: Writer = Box::new(|p: &Path| write_bytes_atomic(p, b"new"));
        let fail: Writer = Box::new(|p: &Path| Err(Error::io(p, std::io::Error::other("no space left on device"))));
        let e = write_all_or_nothing(&out, &[("depth.pfm", new), ("points.ply", fail)]).unwrap_err();
        assert!(e.to_string().contains("no space left"), "{e}");
        assert_eq!(std::fs::read(out.join("depth.pfm")).unwrap(), b"old");
        assert!(out.join("sweep.json").is_file() && !out.join("points.ply").exists());
        assert_eq!(
            std::fs::read_dir(tmp.path()).unwrap().count(),
            1,
            "staging folder left behind"
        );
    }

    #[test]
    fn missing_depth_range_asks_for_the_flag() {
        let e = prepare_scene(&args(&["--views", "2"]), rangeless_scene())
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("defines no depth range") && e.contains("--depth-range MIN MAX"),
            "{e}"
        );
        let p = prepare_scene(&args(&["--views", "2", "--depth-range", "2", "9"]), rangeless_scene()).unwrap();
        assert_eq!(p.range, DepthRange::new(2.0, 9.0).unwrap());
        assert_eq!(p.planes.len(), 256);
        assert_eq!(p.scene.views.len(), 2);
    }

    #[test]
    fn learned_defaults_to_the_shipped_model_and_names_a_missing_one() {
        // (--preset paper: the default preset would detect the layout of the made-up folder.)
        let cost = build_cost(&args(&["--similarity", "learned", "--preset", "paper"]), 4).unwrap();
        assert!(cost.name().starts_with("learned"), "{}", cost.name());
        let e = build_cost(
            &args(&["--similarity", "learned-stereo", "--model", "missing/m.bpk"]),
            4,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("missing/m"), "{e}");
        let model = concat!(env!("CARGO_MANIFEST_DIR"), "/runs/tiny/model.bpk");
        let cost = build_cost(&args(&["--similarity", "learned", "--model", model]), 4).unwrap();
        assert!(cost.name().starts_with("learned"), "{}", cost.name());
        let cost = build_cost(
            &args(&[
                "--similarity",
                "learned-stereo",
                "--model",
                model,
                "--consensus",
                "bestk:2",
            ]),
            4,
        )
        .unwrap();
        assert_eq!(cost.name(), "learned-stereo-bestk:2");
        assert_eq!(
            build_cost(&args(&["--similarity", "sad"]), 4).unwrap().name(),
            "sad-3-mean"
        );
        let sift = |extra: &[&str]| {
            let mut v = vec!["mpsim", "--scene", "/s", "--ref", "a", "--out", "/o"];
            v.extend_from_slice(&["--similarity", "sift"]);
            v.extend_from_slice(extra);
            build_cost(&Wrap::parse_from(v).args.spec().unwrap(), 4).unwrap().name()
        };
        assert_eq!(sift(&[]), "sift-64-mean");
        assert_eq!(sift(&["--window", "32", "--consensus", "bestk:2"]), "sift-32-bestk:2");
    }
}
