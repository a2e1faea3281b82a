//! Sweep presets: the learned cost's sweep options chosen on validation data, one set per kind
//! of scene, so `mpsim infer --similarity learned` on a scene nobody tuned for gets the validated
//! setting and not the paper's bare sweep.
//!
//! A preset sets eight groups of options. A flag the user gives replaces its whole group (so
//! `--box-filter 9` is a plain 9×9 box, not a 9×9 guided filter with the preset's ε):
//!
//! | group | flags |
//! |---|---|
//! | cost | `--learned-cost` |
//! | filter | `--box-filter`, `--guided-eps`, `--textured-scene-filter`, `--textured-box` |
//! | blend | `--blend-zncc`, `--blend-window`, `--blend-box` |
//! | consensus | `--consensus` |
//! | warp | `--feature-warp` |
//! | poses | `--align-sources` |
//! | aggregation | `--sgm` |
//! | resolution | `--scale`, `--working-side` |
//!
//! The settings were chosen for the shipped model (docs/results.md): `stills` on the Middlebury
//! validation views, `video` on the SUN3D and HoloLens validation frames.

use crate::depth_job::{DepthJobSpec, Similarity};
use crate::learned::backend::BackendKind;
use crate::learned::inference::{Engine, ScoreCost};
use crate::readers::Format;
use crate::sweep::consensus::Consensus;
use crate::sweep::cost_filter::CostFilter;
use crate::sweep::sgm::Sgm;
use crate::sweep::texture_switch::TexturedScene;

/// `--preset`: which validated setting the learned sweep starts from.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SweepPreset {
    /// `video` for posed video (the `video` layout), `stills` for every other layout.
    Auto,
    /// The paper's sweep: −ln p, no cost filter, no blend, the mean over the sources, the
    /// image warped per plane.
    Paper,
    /// Photographs of a rig or a walk-around (chosen on Middlebury): the guided filter 15×15
    /// ε 16, the 5×5 box for textured scenes (from 78 % distinctive winners, clipped pixels not
    /// counted), semi-global matching with P1 = 0.3, P2 = 3 and the intensity-adaptive P2 at
    /// T = 16, + 8 × ZNCC 5×5, best-2 of the pairs.
    Stills,
    /// Posed video (chosen on SUN3D and HoloLens): the guided filter 31×31 ε 4096, the 5×5 box
    /// for textured scenes, + 8 × ZNCC 5×5, the mean of the pairs, the sources' baselines
    /// aligned to each other (filter and blend re-chosen with the alignment on), the views halved
    /// until the longer side is at most 400 pixels (640×480 → 320×240). No SGM: it won
    /// on the validation frames and lost on the held-out ones (docs/results.md, "Semi-global
    /// matching").
    Video,
}

/// Which option groups the user set (the preset leaves those alone).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GivenGroups {
    pub cost: bool,
    pub filter: bool,
    pub blend: bool,
    pub consensus: bool,
    pub warp: bool,
    pub poses: bool,
    pub aggregation: bool,
    pub resolution: bool,
}

/// The options of one preset, by group.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PresetSetting {
    pub learned_cost: ScoreCost,
    /// Box side, guided ε, textured-scene filter.
    pub filter: (usize, Option<f32>, Option<TexturedScene>),
    /// ZNCC weight and window.
    pub blend: Option<(f32, usize)>,
    /// Best-K of the pairs (with fewer than K + 1 sources the mean, which best-K then equals or
    /// cannot be computed).
    pub best_k: Option<usize>,
    pub feature_warp: Option<usize>,
    /// `--align-sources`: the sources' baselines rescaled to agree ([`crate::source_scale`]).
    pub align_sources: bool,
    /// `--sgm`: semi-global matching over the filtered volumes ([`Sgm`]).
    pub sgm: Option<Sgm>,
    /// `--working-side`: the views halved until the longer side is at most this (None: the
    /// files' resolution, or the `--scale` given).
    pub working_side: Option<usize>,
}

/// The video preset's working side: half resolution of both validation sensors (SUN3D 640×480,
/// HoloLens 540×360) beat full and quarter resolution on both (docs/results.md, "The video
/// preset's working resolution").
pub const VIDEO_WORKING_SIDE: usize = 400;

/// The textured-scene switch of the video preset: the 5×5 box where ≥ 79 % of the pixels'
/// winners are distinctive (docs/results.md, "The scene picks its filter").
const TEXTURED_SCENE: TexturedScene = TexturedScene {
    filter: CostFilter {
        size: 5,
        guided_eps: None,
    },
    min_share: crate::sweep::texture_switch::TEXTURED_SHARE,
    skip_clipped: false,
};

/// The stills preset's textured-scene share. 79 % was set between the Middlebury validation
/// maps' shares without SGM (74 | 83 %). With the preset's SGM the switch reads more distinctive
/// winners, and the gap on the same maps is Plastic 77.0 % (the guided filter is better: 14.00
/// against 20.00 bad-2) | Midd1 78.8 % (the 5×5 box is better: 15.58 against 17.34); 78 % is its
/// middle (docs/results.md, "The stills switch re-placed for SGM"). It also sets the SGM
/// refinement's gate ([`crate::sweep::plane_sweep::SweepOptions::textured_share`]).
pub const STILLS_TEXTURED_SHARE: f32 = 78.0;

/// The stills preset's switch: from [`STILLS_TEXTURED_SHARE`], clipped pixels not counted
/// (`--textured-scene-skip-clipped`; [`crate::sweep::texture_switch`]'s docs: DTU's white
/// backdrop).
const STILLS_TEXTURED_SCENE: TexturedScene = TexturedScene {
    min_share: STILLS_TEXTURED_SHARE,
    skip_clipped: true,
    ..TEXTURED_SCENE
};

impl SweepPreset {
    pub fn name(self) -> &'static str {
        match self {
            SweepPreset::Auto => "auto",
            SweepPreset::Paper => "paper",
            SweepPreset::Stills => "stills",
            SweepPreset::Video => "video",
        }
    }

    /// The preset `auto` stands for on a scene of this layout (the others stand for themselves).
    pub fn resolve(self, format: Format) -> SweepPreset {
        match (self, format) {
            (SweepPreset::Auto, Format::Video) => SweepPreset::Video,
            (SweepPreset::Auto, _) => SweepPreset::Stills,
            (p, _) => p,
        }
    }

    /// The options of a resolved preset (`auto` is resolved as `stills`).
    pub fn setting(self) -> PresetSetting {
        let learned = |box_filter, eps, switch, weight| PresetSetting {
            learned_cost: ScoreCost::Margin,
            filter: (box_filter, Some(eps), Some(switch)),
            blend: Some((weight, 5)),
            best_k: None,
            feature_warp: Some(1),
            align_sources: false,
            sgm: None,
            working_side: None,
        };
        match self {
            SweepPreset::Paper => PresetSetting {
                learned_cost: ScoreCost::NegLog,
                filter: (0, None, None),
                blend: None,
                best_k: None,
                feature_warp: None,
                align_sources: false,
                sgm: None,
                working_side: None,
            },
            // docs/results.md, "SGM in the stills preset": the lowest bad-2 sum over the ten
            // Middlebury validation maps, 95.37 against 117.98 without SGM; refine:1 ("SGM picks
            // the basin, the data the depth") 92.98.
            SweepPreset::Auto | SweepPreset::Stills => PresetSetting {
                best_k: Some(2),
                sgm: Some(Sgm {
                    p1: 0.3,
                    p2: 3.0,
                    edge: 16.0,
                    refine: Some(1),
                }),
                ..learned(15, 16.0, STILLS_TEXTURED_SCENE, 8.0)
            },
            SweepPreset::Video => PresetSetting {
                align_sources: true,
                working_side: Some(VIDEO_WORKING_SIDE),
                ..learned(31, 4096.0, TEXTURED_SCENE, 8.0)
            },
        }
    }

    /// Sets the groups of `spec` the user did not give to this preset's ([`resolve`](Self::resolve)
    /// `auto` first: unresolved it is `stills`) and records it in `spec.preset`. Only
    /// `--similarity learned` has the options; feature warping only runs on the host engine, so
    /// the warp group stays the image warp on wgpu or with `--engine burn`.
    pub fn apply(self, spec: &mut DepthJobSpec, given: GivenGroups) {
        if spec.similarity != Similarity::Learned {
            return;
        }
        spec.preset = Some(self);
        let s = self.setting();
        if !given.cost {
            spec.learned_cost = s.learned_cost;
        }
        if !given.filter {
            (spec.box_filter, spec.guided_eps, spec.textured_scene) = s.filter;
        }
        if !given.blend
            && let Some((weight, window)) = s.blend
        {
            spec.blend_zncc = Some(weight);
            spec.blend_window = window;
        }
        let sources = spec.sources.as_ref().map_or(spec.views.saturating_sub(1), |s| s.len());
        if !given.consensus
            && let Some(k) = s.best_k
            && sources > k
        {
            spec.consensus = Consensus::BestK(k);
        }
        let host = spec.backend != BackendKind::Wgpu && spec.engine != Engine::Burn;
        if !given.warp && host {
            spec.feature_warp = s.feature_warp;
        }
        if !given.poses {
            spec.align_sources = s.align_sources;
        }
        if !given.aggregation {
            spec.sgm = s.sgm;
            spec.sgm_from_preset = s.sgm.is_some();
        }
        if !given.resolution {
            spec.working_side = s.working_side;
        }
    }
}
