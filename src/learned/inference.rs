//! The network as a sweep cost ([`PlaneCost`]). Fully convolutional tiles, as in the paper
//! (Sec. 4): a T×T input tile (T = 128 for the 32×32 model) gives an S×S score grid (S = 25) at
//! stride 4. Scores live on the global anchor grid x = 4·m, y = 4·n (a score's 32×32 window is
//! x − 16 .. x + 15, the same convention as the training patches in [`crate::learned::data`]),
//! tiles are laid edge to edge on that grid, so every pixel lies between four scores and is
//! bilinearly interpolated. Windows reaching beyond the image read 0 (the normalised mean)
//! exactly as training patches do, so a score does not depend on the tile it was computed in.
//! The dense (`pool = false`) net scores every pixel (stride 1, no interpolation).
//!
//! Per depth map ([`PlaneCost::prepare`]) the views are normalised, the plane homographies built
//! and the reference branch run once per tile for all planes. Each call then runs one
//! (tile, plane) per rayon task: warp the sources through [`PlaneHomography`] (the training
//! warp), their branch, fusion with the stored reference features, the head — on the host
//! engine ([`crate::learned::host_net`]), in per-thread buffers. The tiles are balanced over the
//! grid (no mostly empty border tiles). [`Engine::Burn`] keeps burn's own forward per call and
//! tile (the implementation before the host engine; the GPU path).
//!
//! With `--feature-warp S` ([`crate::learned::feature_warp`]) each source's branch runs once per
//! depth map on its own image and the per-(tile, plane) task samples those features at the
//! warped positions instead of warping the source and running its branch.
//!
//! The cascade ([`Cascade`], `--prune K`): a ZNCC sweep nominates each pixel's K best planes;
//! a tile scores the union of its pixels' nominations (±1 plane for the sub-plane parabola) and
//! every other plane costs `INFINITY` there, so winner-take-all never picks it. Under a box
//! filter of side N each nomination also covers the pixels within ⌊N/2⌋ ([`Cascade::spread`]),
//! so the filtered cost of a nominated plane is the exact sweep's.
//!
//! Cost = −log p(similar) (or 1 − p), lower is better; `INFINITY` where the pixel's ray at
//! that depth falls outside every source image.

use crate::error::{Error, Result};
use crate::learned::backend::{BackendKind, to_vec};
use crate::learned::checkpoint::load_model;
use crate::learned::data::{NormalizedImage, warp_window};
use crate::learned::feature_warp::SourceFeatures;
use crate::learned::host_net::{HostNet, HostScratch, Plan, copy_row};
use crate::learned::model::{Fusion, MultiPatchNet, MultiPatchNetConfig};
use crate::scene::View;
use crate::sweep::consensus::{Accumulator, Consensus, PairwiseConsensus};
use crate::sweep::cost::{PlaneCost, PreparedCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;
use crate::sweep::homography::{PlaneHomography, apply};
use crate::sweep::pairwise::check_window_fits;
use crate::sweep::prune::PlaneCandidates;
use crate::sweep::zncc::Zncc;
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use nalgebra::Matrix3;
use rayon::prelude::*;
use std::cell::RefCell;
use std::ops::Range;
use std::path::Path;
use std::sync::Mutex;

/// How a probability of "similar" becomes a cost.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ScoreCost {
    /// −ln p(similar): separates confident scores, additive like a log-likelihood.
    #[default]
    NegLog,
    /// 1 − p(similar), bounded in [0, 1].
    OneMinus,
    /// z₀ − z₁, the negated similarity margin (= ln p(not) − ln p(similar)): what
    /// `[train.ranking]` ranks, unbounded both ways, so a confident match weighs more in a
    /// --box-filter mean than −ln p, which saturates at 0.
    Margin,
}

impl ScoreCost {
    /// The `--learned-cost` value.
    pub fn name(self) -> &'static str {
        match self {
            ScoreCost::NegLog => "neg-log",
            ScoreCost::OneMinus => "one-minus",
            ScoreCost::Margin => "margin",
        }
    }
}

/// Which forward computes the scores (both give the same scores to ~1e-6).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Engine {
    /// The host engine on CPU backends, burn's forward on a GPU backend.
    #[default]
    Auto,
    /// Host GEMMs (src/learned/host_net.rs), one (tile, plane) per thread.
    Host,
    /// burn's own forward (branch, fusion, head) per call and tile on the chosen --backend.
    Burn,
}

/// The cascade: a ZNCC sweep picks, per tile, the planes the network scores.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cascade {
    /// K: planes each pixel nominates (its K lowest ZNCC costs).
    pub keep: usize,
    /// Side of the ZNCC window (mean consensus over the sources).
    pub window: usize,
    /// Radius in pixels over which a nomination spreads: a pixel's candidates are also scored
    /// for every pixel within this distance (Chebyshev). The sweep's box filter of side N
    /// averages each plane over an N×N neighbourhood; with spread ⌊N/2⌋ that mean is the exact
    /// sweep's at every plane the pixel nominated, instead of a mean over whichever neighbours
    /// happened to be scored there (which lets sparsely scored planes win).
    pub spread: usize,
}

impl Cascade {
    /// A small window: cheap, and sharp enough that the true plane is usually among the K best.
    pub const DEFAULT_WINDOW: usize = 9;

    pub fn new(keep: usize) -> Self {
        Cascade {
            keep,
            window: Self::DEFAULT_WINDOW,
            spread: 0,
        }
    }

    /// Nominations spread over the box filter of side `box_filter` the sweep applies (0 or 1:
    /// none), see [`Cascade::spread`].
    pub fn for_box_filter(self, box_filter: usize) -> Self {
        self.with_spread(box_filter / 2)
    }

    /// Nominations spread over `spread` pixels: the reach of the sweep's cost filter
    /// ([`crate::sweep::cost_filter::filter_reach`]).
    pub fn with_spread(mut self, spread: usize) -> Self {
        self.spread = spread;
        self
    }
}

/// Sources scored in groups, each group fused with the reference on its own, the groups'
/// costs combined per pixel by a consensus (the classic costs' pairwise consensus, with groups
/// for pairs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grouping {
    /// Number of groups, each a block of the selection's ranking (the first ⌈m/G⌉ sources,
    /// the next, …; [`rank_blocks`]); None: one group per source, the 2-view mode.
    pub groups: Option<usize>,
    pub consensus: Consensus,
    /// With the mean consensus: group g of the ranking weighs `decay`^g (1: the plain mean).
    pub decay: f32,
}

/// Source order that makes the engine's strided groups (group g = positions g, g + G, …)
/// contiguous blocks of the ranking: `order[position]` = rank. Group g gets ⌈(m − g)/G⌉
/// sources, ranks after group g − 1's. Why blocks: the best-ranked sources stay together (with
/// G = 2 and 8 sources, the first group is the 5-view sweep's), and a run of bad views (a
/// tracking break on one side of a video) spoils one group, not all. Interleaved groups
/// measured 16.62 / 14.35 % within 5 % of the depth on SUN3D 000957 / 000959 at 9 views,
/// blocks 29.72 / 22.84 (5 views: 29.51 / 20.98).
pub fn rank_blocks(m: usize, groups: usize) -> Vec<usize> {
    let groups = groups.clamp(1, m.max(1));
    let mut order = vec![0; m];
    let mut rank = 0;
    for g in 0..groups {
        for position in (g..m).step_by(groups) {
            order[position] = rank;
            rank += 1;
        }
    }
    order
}

/// Each source's weight in the groups' weighted mean, in ranking order: the source of rank r
/// lies in block g of [`rank_blocks`] (group g holds ⌈(m − g)/G⌉ sources, after group g − 1's)
/// and weighs `decay`^g. A `--blend-zncc` term's pairs take the same weights, so both terms
/// trust the ranking alike.
pub fn rank_group_weights(m: usize, groups: usize, decay: f32) -> Vec<f32> {
    let groups = groups.clamp(1, m.max(1));
    let mut weights = Vec::with_capacity(m);
    // The same running product as the engine's group weights, so both terms agree to the bit.
    let mut weight = 1.0f32;
    for g in 0..groups {
        let size = (m - g).div_ceil(groups);
        weights.extend(std::iter::repeat_n(weight, size));
        weight *= decay;
    }
    weights
}

impl Grouping {
    /// The number of groups for `m` sources; fails unless 1 ≤ G ≤ m.
    pub fn groups_for(&self, m: usize) -> Result<usize> {
        match self.groups {
            None => Ok(m),
            Some(g) if (1..=m).contains(&g) => Ok(g),
            Some(g) => Err(Error::config(format!(
                "--view-groups {g}: needs between 1 and the {m} source views"
            ))),
        }
    }
}

#[derive(Clone, Debug)]
pub struct LearnedCostOptions {
    /// Largest input tile side (≥ the model's patch size; the paper uses 128). The host engine
    /// balances the tiles over the image, so most are a little smaller.
    pub tile: usize,
    /// Planes scored per call (the sweep folds each call's planes into its winner).
    pub planes_per_call: usize,
    pub cost: ScoreCost,
    pub backend: BackendKind,
    pub engine: Engine,
    /// Score only the planes a ZNCC pass nominates (None: every plane).
    pub cascade: Option<Cascade>,
    /// Run each source's branch once and sample its features at the warped positions
    /// ([`crate::learned::feature_warp`]) instead of the branch on every plane's warped image;
    /// the value is the feature map's positions per pixel and axis (1: the pixels; 2: also the
    /// half-pixel shifts).
    pub feature_warp: Option<usize>,
    /// The host engine computes the head's first convolution by Winograd's F(4×4, 3×3) or
    /// F(2×2, 5×5) ([`crate::learned::winograd`]; 2.25× / 2.78× fewer multiply-adds, the same
    /// scores to float rounding); false: by im2col, the reference it is tested and timed against.
    pub winograd: bool,
}

impl Default for LearnedCostOptions {
    fn default() -> Self {
        LearnedCostOptions {
            tile: 128,
            planes_per_call: 8,
            cost: ScoreCost::NegLog,
            backend: BackendKind::Flex,
            engine: Engine::Auto,
            cascade: None,
            feature_warp: None,
            winograd: true,
        }
    }
}

impl LearnedCostOptions {
    pub fn validate(&self, model: &MultiPatchNetConfig) -> Result<()> {
        let (p, stride) = (model.patch_size(), model.stride());
        if self.tile < p || !(self.tile - p).is_multiple_of(stride) {
            return Err(Error::config(format!(
                "tile = {} must be ≥ the patch size {p} and differ from it by a multiple of the score stride {stride}",
                self.tile
            )));
        }
        if self.planes_per_call == 0 {
            return Err(Error::config("planes_per_call must be > 0"));
        }
        if let Some(c) = self.cascade {
            if c.keep == 0 {
                return Err(Error::config("--prune K: K must be ≥ 1 plane per pixel"));
            }
            Zncc::new(c.window)?;
            if self.resolved_engine() == Engine::Burn {
                return Err(Error::config(
                    "the cascade (--prune) runs on the host engine only (--engine host, CPU backends)",
                ));
            }
        }
        if let Some(sub) = self.feature_warp {
            if !(1..=4).contains(&sub) {
                return Err(Error::config(format!(
                    "--feature-warp S: S (feature positions per pixel and axis) must be 1 to 4, got {sub}"
                )));
            }
            if model.branch.pool {
                return Err(Error::config(
                    "--feature-warp needs a dense network (pool = false): a pooled net's features lie on a stride-4 grid",
                ));
            }
            if self.resolved_engine() == Engine::Burn {
                return Err(Error::config(
                    "--feature-warp runs on the host engine only (--engine host, CPU backends)",
                ));
            }
        }
        Ok(())
    }

    /// The engine `Auto` stands for on this backend.
    fn resolved_engine(&self) -> Engine {
        match (self.engine, self.backend) {
            (Engine::Auto, BackendKind::Wgpu) => Engine::Burn,
            (Engine::Auto, _) => Engine::Host,
            (e, _) => e,
        }
    }
}

/// `--mirror-average`: which mirrored copies of the network ([`MultiPatchNet::mirrored`]) join
/// the learned cost's mean, a test-time augmentation (beyond the paper).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
pub enum MirrorAverage {
    /// The network and its left-right mirror: 2× the network's work.
    Lr,
    /// The network and its left-right, up-down and both-ways mirrors: 4× the work.
    All,
}

impl MirrorAverage {
    /// The (horizontal, vertical) mirrors besides the network itself.
    pub fn mirrors(self) -> &'static [(bool, bool)] {
        match self {
            MirrorAverage::Lr => &[(true, false)],
            MirrorAverage::All => &[(true, false), (false, true), (true, true)],
        }
    }

    /// How many networks the mean runs (the time factor of the learned term).
    pub fn networks(self) -> usize {
        1 + self.mirrors().len()
    }
}

/// The learned multi-view similarity as a [`PlaneCost`].
pub struct LearnedCost {
    model: MultiPatchNet,
    config: MultiPatchNetConfig,
    opts: LearnedCostOptions,
    device: Device,
    /// The parameters laid out for the host engine (None on the burn engine).
    host: Option<HostNet>,
}

impl LearnedCost {
    pub fn new(
        model: MultiPatchNet,
        config: MultiPatchNetConfig,
        opts: LearnedCostOptions,
        device: Device,
    ) -> Result<Self> {
        opts.validate(&config)?;
        let host = match opts.resolved_engine() {
            Engine::Host => {
                let net = HostNet::new(&model, &config)?;
                Some(if opts.winograd { net } else { net.without_winograd() })
            }
            _ => None,
        };
        Ok(LearnedCost {
            model,
            config,
            opts,
            device,
            host,
        })
    }

    /// Loads `model.bpk` (+ `model.json` beside it) onto the options' backend.
    pub fn load(path: &Path, opts: LearnedCostOptions) -> Result<Self> {
        let device = opts.backend.device()?;
        let (model, config) = load_model(path, &device)?;
        Self::new(model, config, opts, device)
    }

    /// The shipped model ([`crate::learned::shipped`]) on the options' backend.
    pub fn load_shipped(opts: LearnedCostOptions) -> Result<Self> {
        let device = opts.backend.device()?;
        let (model, config) = crate::learned::shipped::load_shipped(&device)?;
        Self::new(model, config, opts, device)
    }

    /// The same cost on the network with every kernel mirrored ([`MultiPatchNet::mirrored`]):
    /// it scores the mirror images of the patches, so its mean with this one is a test-time
    /// augmentation (`--mirror-average`).
    pub fn mirrored(&self, horizontal: bool, vertical: bool) -> Result<Self> {
        Self::new(
            self.model.mirrored(horizontal, vertical),
            self.config.clone(),
            self.opts.clone(),
            self.device.clone(),
        )
    }

    pub fn config(&self) -> &MultiPatchNetConfig {
        &self.config
    }

    pub fn options(&self) -> &LearnedCostOptions {
        &self.opts
    }

    /// Whether the host engine computes the scores (else burn's forward).
    pub fn host_engine(&self) -> bool {
        self.host.is_some()
    }

    /// Scores per tile side.
    fn tile_scores(&self) -> usize {
        self.config.output_size(self.opts.tile)
    }

    fn check_views(&self, n: usize) -> Result<()> {
        if !self.model.accepts_views(n) {
            return Err(Error::config(format!(
                "the {} model was trained for {} views and cannot score {n}",
                self.config.fusion, self.config.views
            )));
        }
        Ok(())
    }

    /// The 2-view ("stereo") cost of one (reference, source) pair, for the pairwise consensus
    /// of Table 1: the mean-fusion network on n = 2. Same layout as [`PreparedCost::cost_planes`].
    pub fn pair_cost_planes(
        &self,
        reference: &View,
        source: &View,
        depth_planes: &DepthPlanes,
        planes: Range<usize>,
        out: &mut [f32],
    ) -> Result<()> {
        let views = SweepViews {
            reference,
            sources: vec![source],
        };
        self.cost_planes(&views, depth_planes, planes, out)
    }

    /// The host engine's per-depth-map state; `grouping`: split the sources into groups, score
    /// each group fused with the reference on its own and combine the groups per pixel (one
    /// source per group: the 2-view mode) instead of fusing all views.
    pub(crate) fn prepare_host<'a>(
        &'a self,
        views: &'a SweepViews<'a>,
        depth_planes: &'a DepthPlanes,
        grouping: Option<Grouping>,
    ) -> Result<PreparedLearned<'a>> {
        let net = self
            .host
            .as_ref()
            .ok_or_else(|| Error::config("the learned cost was built for the burn engine, not the host one"))?;
        let m = views.sources.len();
        if m == 0 {
            return Err(Error::config("the sweep needs at least one source view"));
        }
        let groups = match grouping {
            None => 1,
            Some(g) => g.groups_for(m)?,
        };
        self.check_views(1 + m.div_ceil(groups))?;
        // The engine groups by stride; this order makes its groups blocks of the ranking.
        let ordered: Vec<&'a View> = rank_blocks(m, groups).into_iter().map(|k| views.sources[k]).collect();
        let r = views.reference;
        let (w, h) = (r.image.width, r.image.height);
        let nw = self.config.input_norm();
        let (reference, sources) = rayon::join(
            || NormalizedImage::for_net(&r.image, nw),
            || {
                ordered
                    .par_iter()
                    .map(|v| NormalizedImage::for_net(&v.image, nw))
                    .collect::<Vec<_>>()
            },
        );
        let base: Vec<PlaneHomography> = ordered
            .iter()
            .map(|v| PlaneHomography::new(&r.camera, &v.camera))
            .collect();
        let homs: Vec<Matrix3<f64>> = (0..depth_planes.len())
            .flat_map(|p| base.iter().map(move |b| b.at_depth(depth_planes.depth(p))))
            .collect(); // [planes · m]
        let layout = TileLayout::new(&self.config, w, h, self.opts.tile);
        // Every tile's plan for all of its scores, and its reference branch, once for all planes.
        let (plans, ref_features): (Vec<Plan>, Vec<Vec<f32>>) = layout
            .tiles
            .par_iter()
            .map(|tile| {
                TILE_SCRATCH.with_borrow_mut(|s| {
                    let mut plan = Plan::default();
                    net.plan(tile.tw, tile.th, |_, _| true, &mut plan, &mut s.mask);
                    let features = reference_features(net, &reference, tile, &plan, s); // [fh·fw, c2]
                    (plan, features)
                })
            })
            .unzip();
        let cascade = match self.opts.cascade {
            None => None,
            Some(c) => Some(cascade_anchors(c, views, depth_planes, &layout)?),
        };
        let source_features = match self.opts.feature_warp {
            Some(sub) => Some(
                sources
                    .iter()
                    .map(|s| SourceFeatures::compute(net, s, sub))
                    .collect::<Result<Vec<_>>>()?,
            ),
            None => None,
        };
        Ok(PreparedLearned {
            net,
            cost: self.opts.cost,
            reference: r,
            ordered,
            sources,
            homs,
            layout,
            plans,
            ref_features,
            source_features,
            cascade,
            groups,
            pairs: grouping.is_some_and(|g| g.groups.is_none()),
            consensus: grouping.map(|g| g.consensus),
            decay: grouping.map_or(1.0, |g| g.decay),
            blocks: Mutex::new(Vec::new()),
        })
    }

    /// FLOPs the host engine executes for an exact sweep of `planes` planes over a `width`×`height`
    /// reference with `sources` sources (overlap between tiles included, as computed): the
    /// reference branch once per tile, then per plane and tile the sources' branch and the head.
    pub fn sweep_flops(&self, width: usize, height: usize, sources: usize, planes: usize) -> Result<f64> {
        let net = self
            .host
            .as_ref()
            .ok_or_else(|| Error::config("FLOPs are counted for the host engine only"))?;
        let layout = TileLayout::new(&self.config, width, height, self.opts.tile);
        let (mut plan, mut tmp) = (Plan::default(), Vec::new());
        let mut flops = 0.0;
        let c = net.feature_channels() as f64;
        for tile in &layout.tiles {
            net.plan(tile.tw, tile.th, |_, _| true, &mut plan, &mut tmp);
            let branch = net.branch_flops(&plan);
            // Feature warping: a bilinear sample (4 multiply-adds per channel) per branch output.
            let source = match self.opts.feature_warp {
                Some(_) => 8.0 * c * plan.fused.positions().len() as f64,
                None => branch,
            };
            flops += branch + planes as f64 * (sources as f64 * source + net.head_flops(&plan));
        }
        if let (Some(sub), Some(r)) = (self.opts.feature_warp, net.branch_radius()) {
            // Each source's branch over its image and margin, at sub² phases.
            let positions = (sub * (width + 2 * r)) * (sub * (height + 2 * r));
            flops += sources as f64 * positions as f64 * net.branch_flops_per_position();
        }
        Ok(flops)
    }

    /// Scores of one tile for the planes' homographies: [P, S, S] costs (the benchmark's unit;
    /// the host engine runs the planes in parallel, the burn engine as one batch).
    pub(crate) fn score_tile(
        &self,
        reference: &NormalizedImage,
        sources: &[NormalizedImage],
        homs: &[Vec<Matrix3<f64>>],
        origin: (f64, f64),
    ) -> Result<Vec<f32>> {
        let Some(net) = &self.host else {
            return self.burn_score_tile(reference, sources, homs, origin);
        };
        let (t, s, stride) = (self.opts.tile, self.tile_scores(), self.config.stride());
        let tile = Tile {
            gx0: 0,
            gy0: 0,
            sw: s,
            sh: s,
            ox: origin.0,
            oy: origin.1,
            tw: t,
            th: t,
        };
        debug_assert_eq!(self.config.patch_size() + (s - 1) * stride, t);
        let (plan, rf) = TILE_SCRATCH.with_borrow_mut(|sc| {
            let mut plan = Plan::default();
            net.plan(t, t, |_, _| true, &mut plan, &mut sc.mask);
            let rf = reference_features(net, reference, &tile, &plan, sc);
            (plan, rf)
        });
        let mut out = vec![0f32; homs.len() * s * s];
        out.par_chunks_mut(s * s).zip(homs.par_iter()).for_each(|(o, hp)| {
            TILE_SCRATCH.with_borrow_mut(|sc| {
                host_tile_plane(
                    net,
                    self.opts.cost,
                    &tile,
                    &plan,
                    &rf,
                    sources,
                    None,
                    hp,
                    1,
                    false,
                    o,
                    sc,
                )
            })
        });
        Ok(out)
    }

    /// [`Self::score_tile`] through burn's forward: the reference branch, the sources' branch on
    /// [P·m, 1, T, T], fusion and head.
    fn burn_score_tile(
        &self,
        reference: &NormalizedImage,
        sources: &[NormalizedImage],
        homs: &[Vec<Matrix3<f64>>],
        origin: (f64, f64),
    ) -> Result<Vec<f32>> {
        let t = self.opts.tile;
        let planes = homs.len();
        let m = sources.len();
        let mut ref_tile = vec![0f32; t * t];
        warp_window(reference, None, origin.0, origin.1, t, t, &mut ref_tile);
        let fref = self
            .model
            .branch(Tensor::from_data(TensorData::new(ref_tile, [1, 1, t, t]), &self.device)); // [1, C, h, w]
        let mut src = vec![0f32; planes * m * t * t];
        src.chunks_mut(t * t).enumerate().for_each(|(i, out)| {
            let (p, k) = (i / m, i % m);
            warp_window(&sources[k], Some(&homs[p][k]), origin.0, origin.1, t, t, out);
        });
        let fsrc = self.model.branch(Tensor::from_data(
            TensorData::new(src, [planes * m, 1, t, t]),
            &self.device,
        )); // [P·m, C, h, w]
        let [_, c, h, w] = fsrc.dims();
        let fused = self.model.fuse_with_reference(fref, fsrc.reshape([planes, m, c, h, w])); // [P, C_f, h, w]
        let logits = self.model.head(fused); // [P, 2, S, S]
        let [_, _, s, _] = logits.dims();
        let log_p = log_softmax(logits, 1); // [P, 2, S, S]
        let similar = log_p.clone().narrow(1, 1, 1).reshape([planes, s, s]); // [P, S, S] ln p₁
        to_vec(match self.opts.cost {
            ScoreCost::NegLog => similar.neg(),
            ScoreCost::OneMinus => similar.exp().neg().add_scalar(1.0),
            // ln p₀ − ln p₁ = z₀ − z₁.
            ScoreCost::Margin => log_p.narrow(1, 0, 1).reshape([planes, s, s]) - similar,
        }) // [P, S, S]
    }

    /// One call of the burn engine: normalise, tile uniformly, [`Self::burn_score_tile`] per tile,
    /// interpolate. Everything is redone per call, as before the host engine existed.
    pub(crate) fn burn_cost_planes(
        &self,
        views: &SweepViews,
        depth_planes: &DepthPlanes,
        planes: Range<usize>,
        out: &mut [f32],
    ) -> Result<()> {
        self.check_views(1 + views.sources.len())?;
        let r = views.reference;
        let (w, h) = (r.image.width, r.image.height);
        let np = planes.len();
        if out.len() != np * w * h {
            return Err(Error::config(format!(
                "cost buffer has {} values, expected {np}·{w}·{h}",
                out.len()
            )));
        }
        let nw = self.config.input_norm();
        let reference = NormalizedImage::for_net(&r.image, nw);
        let sources: Vec<NormalizedImage> = views
            .sources
            .iter()
            .map(|v| NormalizedImage::for_net(&v.image, nw))
            .collect();
        let base: Vec<PlaneHomography> = views
            .sources
            .iter()
            .map(|v| PlaneHomography::new(&r.camera, &v.camera))
            .collect();
        let homs: Vec<Vec<Matrix3<f64>>> = planes
            .clone()
            .map(|p| base.iter().map(|b| b.at_depth(depth_planes.depth(p))).collect())
            .collect();

        // Global anchor grid (every `stride` pixels from pixel 0) and the tiles covering it.
        let stride = self.config.stride();
        let s = self.tile_scores();
        let gx = (w - 1).div_ceil(stride) + 1;
        let gy = (h - 1).div_ceil(stride) + 1;
        let (tx, ty) = (gx.div_ceil(s), gy.div_ceil(s));
        let half = (self.config.patch_size() / 2) as f64;
        let tiles: Vec<(usize, usize)> = (0..ty).flat_map(|j| (0..tx).map(move |i| (i, j))).collect();
        let scored: Vec<Vec<f32>> = tiles
            .par_iter()
            .map(|&(i, j)| {
                let origin = ((i * s * stride) as f64 - half, (j * s * stride) as f64 - half);
                self.burn_score_tile(&reference, &sources, &homs, origin)
            })
            .collect::<Result<_>>()?;
        // Scatter tiles into the grid: grid[p][gy][gx].
        let mut grid = vec![0f32; np * gx * gy];
        for (&(i, j), v) in tiles.iter().zip(&scored) {
            for p in 0..np {
                for b in 0..s.min(gy - j * s) {
                    for a in 0..s.min(gx - i * s) {
                        grid[(p * gy + j * s + b) * gx + i * s + a] = v[(p * s + b) * s + a];
                    }
                }
            }
        }
        // Bilinear interpolation to pixels; INFINITY where no source sees the ray.
        out.par_chunks_mut(w * h).enumerate().for_each(|(p, plane)| {
            let g = &grid[p * gx * gy..(p + 1) * gx * gy];
            for y in 0..h {
                let (y0, y1, wy) = anchors(y, stride, gy);
                for x in 0..w {
                    plane[y * w + x] = if !seen(homs[p].iter().zip(&views.sources), x, y) {
                        f32::INFINITY
                    } else {
                        let (x0, x1, wx) = anchors(x, stride, gx);
                        let top = lerp(g[y0 * gx + x0], g[y0 * gx + x1], wx);
                        let bot = lerp(g[y1 * gx + x0], g[y1 * gx + x1], wx);
                        lerp(top, bot, wy)
                    };
                }
            }
        });
        Ok(())
    }
}

impl PlaneCost for LearnedCost {
    fn name(&self) -> String {
        let cost = match self.opts.cost {
            ScoreCost::NegLog => "",
            ScoreCost::OneMinus => "-one-minus",
            ScoreCost::Margin => "-margin",
        };
        let warp = match self.opts.feature_warp {
            Some(sub) => format!("-feature-warp{sub}"),
            None => String::new(),
        };
        match self.opts.cascade {
            Some(c) if c.spread > 0 => format!(
                "learned-{}{cost}{warp}-prune{}-spread{}",
                self.config.fusion, c.keep, c.spread
            ),
            Some(c) => format!("learned-{}{cost}{warp}-prune{}", self.config.fusion, c.keep),
            None => format!("learned-{}{cost}{warp}", self.config.fusion),
        }
    }

    fn planes_per_call(&self) -> usize {
        self.opts.planes_per_call
    }

    fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, planes: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
        if self.host.is_some() {
            return Ok(Box::new(self.prepare_host(views, planes, None)?));
        }
        self.check_views(1 + views.sources.len())?;
        Ok(Box::new(PreparedBurn {
            cost: self,
            views,
            depth_planes: planes,
        }))
    }
}

/// The burn engine's "preparation": nothing is kept, every call redoes its setup.
struct PreparedBurn<'a> {
    cost: &'a LearnedCost,
    views: &'a SweepViews<'a>,
    depth_planes: &'a DepthPlanes,
}

impl PreparedCost for PreparedBurn<'_> {
    fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()> {
        self.cost.burn_cost_planes(self.views, self.depth_planes, planes, out)
    }
}

/// One tile of the anchor grid: scores `gx0 .. gx0 + sw` × `gy0 .. gy0 + sh`, computed from the
/// `tw`×`th` input whose top-left pixel is (ox, oy).
#[derive(Clone, Debug)]
struct Tile {
    gx0: usize,
    gy0: usize,
    sw: usize,
    sh: usize,
    ox: f64,
    oy: f64,
    tw: usize,
    th: usize,
}

/// The anchor grid and its balanced tiles (row-major, `tx` per row).
#[derive(Clone, Debug)]
struct TileLayout {
    stride: usize,
    gx: usize,
    gy: usize,
    tx: usize,
    tiles: Vec<Tile>,
    /// Grid column → (tile column, column inside the tile); rows likewise.
    col: Vec<(usize, usize)>,
    row: Vec<(usize, usize)>,
    /// First score of each tile in a plane's tile-major block list.
    offset: Vec<usize>,
}

impl TileLayout {
    /// Tiles of at most `max_tile` input pixels a side, as few as that allows, of (nearly) equal
    /// size: cutting 370 rows into 4 × 93 instead of 3 × 118 + 16 computes the same scores with
    /// no border tile that is mostly outside the image.
    fn new(config: &MultiPatchNetConfig, width: usize, height: usize, max_tile: usize) -> Self {
        let stride = config.stride();
        let s_max = config.output_size(max_tile).max(1);
        let gx = (width - 1).div_ceil(stride) + 1;
        let gy = (height - 1).div_ceil(stride) + 1;
        let split = |g: usize| -> Vec<(usize, usize)> {
            let n = g.div_ceil(s_max);
            let (base, extra) = (g / n, g % n);
            let mut start = 0;
            (0..n)
                .map(|i| {
                    let len = base + usize::from(i < extra);
                    start += len;
                    (start - len, len)
                })
                .collect()
        };
        let (xs, ys) = (split(gx), split(gy));
        let patch = config.patch_size();
        let half = (patch / 2) as f64;
        let mut tiles = Vec::new();
        for &(gy0, sh) in &ys {
            for &(gx0, sw) in &xs {
                tiles.push(Tile {
                    gx0,
                    gy0,
                    sw,
                    sh,
                    ox: (gx0 * stride) as f64 - half,
                    oy: (gy0 * stride) as f64 - half,
                    tw: patch + (sw - 1) * stride,
                    th: patch + (sh - 1) * stride,
                });
            }
        }
        let map = |parts: &[(usize, usize)]| -> Vec<(usize, usize)> {
            parts
                .iter()
                .enumerate()
                .flat_map(|(i, &(_, len))| (0..len).map(move |a| (i, a)))
                .collect()
        };
        let mut offset = Vec::with_capacity(tiles.len());
        let mut acc = 0;
        for t in &tiles {
            offset.push(acc);
            acc += t.sw * t.sh;
        }
        TileLayout {
            stride,
            gx,
            gy,
            tx: xs.len(),
            col: map(&xs),
            row: map(&ys),
            tiles,
            offset,
        }
    }
}

/// The cascade's choice: per anchor of the grid, the planes the network scores there.
struct AnchorPlanes {
    /// u64 words per anchor.
    words: usize,
    bits: Vec<u64>, // [gy·gx, words]
}

impl AnchorPlanes {
    fn has(&self, anchor: usize, p: usize) -> bool {
        self.bits[anchor * self.words + p / 64] >> (p % 64) & 1 == 1
    }
}

/// Runs the cascade's ZNCC pass and marks, for every anchor, the planes some pixel reading it
/// nominated (each pixel's K best, ±1), spread over [`Cascade::spread`]: a pixel's own
/// candidates are then scored at every anchor it or a pixel within the spread interpolates
/// from, and nothing else is.
fn cascade_anchors(
    c: Cascade,
    views: &SweepViews,
    depth_planes: &DepthPlanes,
    layout: &TileLayout,
) -> Result<AnchorPlanes> {
    let t0 = std::time::Instant::now();
    let (w, h) = (views.reference.image.width, views.reference.image.height);
    check_window_fits(c.window, w, h)?;
    let zncc = PairwiseConsensus::new(Zncc::new(c.window)?, Consensus::Mean);
    let candidates = PlaneCandidates::from_cost(&zncc, views, depth_planes, c.keep)?;
    let n = depth_planes.len();
    let words = n.div_ceil(64);
    let mut bits = vec![0u64; layout.gx * layout.gy * words];
    let r = c.spread;
    // The anchors read by the pixels in [v − r, v + r] (clipped): contiguous, since a pixel
    // reads its anchor a0 and a0 + 1.
    let span = |v: usize, len: usize, n_anchors: usize| {
        let (lo, _, _) = anchors(v.saturating_sub(r), layout.stride, n_anchors);
        let (a0, a1, t) = anchors((v + r).min(len - 1), layout.stride, n_anchors);
        (lo, if t > 0.0 { a1 } else { a0 })
    };
    // Separably (a pixel's anchor span is a product of a column and a row range): first per
    // pixel row, the planes each anchor column gets from that row, then per anchor row the
    // union over the pixel rows that span it; both passes in parallel over rows.
    let or_into = |dst: &mut [u64], src: &[u64]| dst.iter_mut().zip(src).for_each(|(b, &m)| *b |= m);
    let row_words = layout.gx * words;
    let mut by_row = vec![0u64; h * row_words]; // [H, gx, words]
    by_row.par_chunks_mut(row_words).enumerate().for_each(|(y, out)| {
        let mut wanted = vec![0u64; words]; // one pixel's candidates ±1
        for x in 0..w {
            wanted.fill(0);
            for p in candidates.of_pixel(x, y) {
                for q in p.saturating_sub(1)..=(p + 1).min(n - 1) {
                    wanted[q / 64] |= 1 << (q % 64);
                }
            }
            let (ax0, ax1) = span(x, w, layout.gx);
            for ax in ax0..=ax1 {
                or_into(&mut out[ax * words..(ax + 1) * words], &wanted);
            }
        }
    });
    let row_spans: Vec<(usize, usize)> = (0..h).map(|y| span(y, h, layout.gy)).collect();
    bits.par_chunks_mut(row_words).enumerate().for_each(|(ay, out)| {
        for (y, &(ay0, ay1)) in row_spans.iter().enumerate() {
            if (ay0..=ay1).contains(&ay) {
                or_into(out, &by_row[y * row_words..(y + 1) * row_words]);
            }
        }
    });
    let kept: u64 = bits.iter().map(|b| b.count_ones() as u64).sum();
    eprintln!(
        "cascade: ZNCC {0}×{0} top-{1} (±1 plane, spread {2} px) in {3:.2} s → the network scores {4:.1} % of the anchor·planes",
        c.window,
        c.keep,
        c.spread,
        t0.elapsed().as_secs_f64(),
        100.0 * kept as f64 / (layout.gx * layout.gy * n).max(1) as f64,
    );
    Ok(AnchorPlanes { words, bits })
}

/// Per-thread buffers of the host engine (grown on first use, reused for every tile).
#[derive(Default)]
struct TileScratch {
    net: HostScratch,
    plan: Plan,      // a cascade task's plan
    mask: Vec<bool>, // plan building
    input: Vec<f32>, // one warped tile   [th·tw]
    feat: Vec<f32>,  // one view's branch [fh·fw, c2]
    fused: Vec<f32>, // fused features    [fh·fw, C_f]
}

thread_local! {
    static TILE_SCRATCH: RefCell<TileScratch> = RefCell::new(TileScratch::default());
}

/// The reference branch of one tile at the positions of its full `plan`: `[fh·fw, c2]`.
fn reference_features(
    net: &HostNet,
    reference: &NormalizedImage,
    tile: &Tile,
    plan: &Plan,
    s: &mut TileScratch,
) -> Vec<f32> {
    s.input.resize(tile.tw * tile.th, 0.0);
    warp_window(reference, None, tile.ox, tile.oy, tile.tw, tile.th, &mut s.input);
    let mut out = Vec::new();
    net.branch_planned(&s.input, plan, &mut out, &mut s.net);
    out
}

/// [`warp_window`] at `positions` of the `tw`-wide tile only (y·tw + x), same arithmetic.
fn warp_positions(
    image: &NormalizedImage,
    h: &Matrix3<f64>,
    ox: f64,
    oy: f64,
    tw: usize,
    positions: &[u32],
    out: &mut [f32],
) {
    for &pos in positions {
        let (i, j) = (pos as usize % tw, pos as usize / tw);
        let (u, v) = apply(h, ox + i as f64, oy + j as f64);
        out[pos as usize] = image.sample(u, v);
    }
}

/// Costs of one tile and plane on the host engine at the positions of `plan`: `out`
/// `[groups, sh, sw]`, group g fusing the reference with sources g, g + groups, … (1 group:
/// all views fused; one per source: the pairs, reference + that source); `INFINITY` at scores
/// the plan leaves out.
#[allow(clippy::too_many_arguments)]
fn host_tile_plane(
    net: &HostNet,
    cost: ScoreCost,
    tile: &Tile,
    plan: &Plan,
    ref_feat: &[f32],
    sources: &[NormalizedImage],
    warped: Option<&[SourceFeatures]>,
    homs: &[Matrix3<f64>],
    groups: usize,
    pairs: bool,
    out: &mut [f32],
    s: &mut TileScratch,
) {
    let TileScratch {
        net: ns,
        input,
        feat,
        fused,
        ..
    } = s;
    let (tw, th) = (tile.tw, tile.th);
    let (fw, fh) = (plan.fused.w, plan.fused.h);
    let c = net.feature_channels();
    debug_assert_eq!(ref_feat.len(), fw * fh * c);
    let scores = tile.sw * tile.sh;
    let m = sources.len();
    let at = plan.fused.positions(); // the feature positions the head reads
    input.resize(tw * th, 0.0);
    let rows = |q: u32, c: usize| (q as usize * c)..(q as usize + 1) * c;
    let radius = net.branch_radius().unwrap_or(0) as f64;
    let mut branch = |k: usize, feat: &mut Vec<f32>, ns: &mut HostScratch| {
        if let Some(features) = warped {
            // Feature warping: fused position (i, j) is the window centred on tile pixel
            // (i + r, j + r); its source features are sampled where that pixel's ray meets the plane.
            feat.resize(fw * fh * c, 0.0);
            for &q in at {
                let (i, j) = (q as usize % fw, q as usize / fw);
                let (u, v) = apply(&homs[k], tile.ox + i as f64 + radius, tile.oy + j as f64 + radius);
                features[k].sample_into(u, v, &mut feat[rows(q, c)]);
            } // [fh·fw, c2] at the plan's positions
            return;
        }
        warp_positions(
            &sources[k],
            &homs[k],
            tile.ox,
            tile.oy,
            tw,
            plan.input.positions(),
            input,
        ); // [th·tw]
        net.branch_planned(input, plan, feat, ns); // [fh·fw, c2]
    };
    if pairs {
        let mean_var = net.fusion() == Fusion::MeanVar;
        let cf = if mean_var { 2 * c } else { c };
        fused.resize(fw * fh * cf, 0.0);
        for k in 0..m {
            branch(k, feat, ns);
            // Mean fusion of n = 2, in burn's order: (Σ sources + reference) / n; mean_var
            // appends the variance ((a − b)/2)².
            for &q in at {
                let (r, o) = (rows(q, c), rows(q, cf));
                let f = &mut fused[o];
                for (i, (&a, &b)) in feat[r.clone()].iter().zip(&ref_feat[r]).enumerate() {
                    let mean = (a + b) / 2.0;
                    f[i] = mean;
                    if mean_var {
                        f[c + i] = ((a - mean).powi(2) + (b - mean).powi(2)) / 2.0;
                    }
                }
            }
            net.head_planned(
                fused,
                fw,
                &plan.scores,
                cost,
                &mut out[k * scores..(k + 1) * scores],
                ns,
            );
        }
        return;
    }
    for g in 0..groups {
        // This group's sources (no buffer: this runs once per tile and plane).
        let members = || (g..m).step_by(groups);
        let size = (m - g).div_ceil(groups);
        match net.fusion() {
            Fusion::Mean => {
                fused.resize(fw * fh * c, 0.0);
                for (slot, k) in members().enumerate() {
                    branch(k, feat, ns);
                    for &q in at {
                        let r = rows(q, c);
                        if slot == 0 {
                            copy_row(&mut fused[r.clone()], &feat[r]);
                        } else {
                            fused[r.clone()].iter_mut().zip(&feat[r]).for_each(|(f, &a)| *f += a); // Σ sources
                        }
                    }
                }
                let n = (size + 1) as f32;
                for &q in at {
                    let r = rows(q, c);
                    fused[r.clone()]
                        .iter_mut()
                        .zip(&ref_feat[r])
                        .for_each(|(f, &b)| *f = (*f + b) / n); // [fh·fw, c2]
                }
            }
            Fusion::MeanVar => {
                // [fh·fw, 2·c2]: Σ f in the first half, Σ f² in the second, then mean and
                // variance E[f²] − mean² (features are tanh outputs in [−1, 1]: no cancellation
                // worth a second pass).
                let cf = 2 * c;
                fused.resize(fw * fh * cf, 0.0);
                // Each row split into its two halves, so the loops vectorise (no index into the
                // second half to bounds-check).
                for &q in at {
                    let (sum, squares) = fused[rows(q, cf)].split_at_mut(c);
                    let b = &ref_feat[rows(q, c)];
                    for ((s, s2), &b) in sum.iter_mut().zip(squares.iter_mut()).zip(b) {
                        *s = b;
                        *s2 = b * b;
                    }
                }
                for k in members() {
                    if let Some(features) = warped {
                        // Feature warping: each sample goes straight into the sums.
                        let origin = (tile.ox + radius, tile.oy + radius);
                        features[k].accumulate_warped(&homs[k], at, fw, origin, fused);
                        continue;
                    }
                    branch(k, feat, ns);
                    for &q in at {
                        let (sum, squares) = fused[rows(q, cf)].split_at_mut(c);
                        let a = &feat[rows(q, c)];
                        for ((s, s2), &a) in sum.iter_mut().zip(squares.iter_mut()).zip(a) {
                            *s += a;
                            *s2 += a * a;
                        }
                    }
                }
                let inv = 1.0 / (size + 1) as f32;
                for &q in at {
                    let (mean, var) = fused[rows(q, cf)].split_at_mut(c);
                    for (m, v) in mean.iter_mut().zip(var.iter_mut()) {
                        *m *= inv;
                        *v = (*v * inv - *m * *m).max(0.0);
                    }
                }
            }
            Fusion::Concat => {
                // Channels in view order, reference first: [fh·fw, (1 + group size)·c2].
                let cf = (size + 1) * c;
                fused.resize(fw * fh * cf, 0.0);
                for &q in at {
                    copy_row(&mut fused[rows(q, cf)][..c], &ref_feat[rows(q, c)]);
                }
                for (slot, k) in members().enumerate() {
                    branch(k, feat, ns);
                    for &q in at {
                        copy_row(
                            &mut fused[rows(q, cf)][(slot + 1) * c..(slot + 2) * c],
                            &feat[rows(q, c)],
                        );
                    }
                }
            }
        }
        net.head_planned(
            fused,
            fw,
            &plan.scores,
            cost,
            &mut out[g * scores..(g + 1) * scores],
            ns,
        );
    }
}

/// The host engine prepared for one depth map (see the module docs).
pub(crate) struct PreparedLearned<'a> {
    net: &'a HostNet,
    cost: ScoreCost,
    reference: &'a View,
    /// The sources in the engine's order ([`rank_blocks`]); `sources` and `homs` follow it.
    ordered: Vec<&'a View>,
    sources: Vec<NormalizedImage>,
    /// Plane homographies, `m` per plane.  // [planes · m]
    homs: Vec<Matrix3<f64>>,
    layout: TileLayout,
    /// Per tile, the plan computing all of its scores.
    plans: Vec<Plan>,
    /// The reference branch per tile.  // per tile [fh·fw, c2]
    ref_features: Vec<Vec<f32>>,
    /// With `--feature-warp`: each source's branch over its whole image, in `sources`' order.
    source_features: Option<Vec<SourceFeatures>>,
    /// The cascade's choice of planes per anchor (None: all planes).
    cascade: Option<AnchorPlanes>,
    /// Source groups scored alone (1: all views fused; one per source: the 2-view mode);
    /// source k of `ordered` is in group k mod `groups`.
    groups: usize,
    /// One source per group, fused in the 2-view order of burn's mean (the stereo mode).
    pairs: bool,
    /// How the groups combine per pixel (None with one group).
    consensus: Option<Consensus>,
    /// [`Grouping::decay`].
    decay: f32,
    /// One call's tile scores, kept between calls.  // [P, groups · gx·gy] tile-major
    blocks: Mutex<Vec<f32>>,
}

impl PreparedCost for PreparedLearned<'_> {
    fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()> {
        let r = self.reference;
        let (w, h) = (r.image.width, r.image.height);
        let np = planes.len();
        if out.len() != np * w * h {
            return Err(Error::config(format!(
                "cost buffer has {} values, expected {np}·{w}·{h}",
                out.len()
            )));
        }
        let m = self.sources.len();
        let groups = self.groups;
        let layout = &self.layout;
        let per_plane = groups * layout.gx * layout.gy;
        let mut blocks = self.blocks.lock().unwrap_or_else(|p| p.into_inner());
        blocks.resize(np * per_plane, 0.0);
        // One task per (plane, tile), each writing its own [groups, sh, sw] block.
        let mut tasks: Vec<(usize, usize, &mut [f32])> = Vec::with_capacity(np * layout.tiles.len());
        for (i, mut rest) in blocks.chunks_mut(per_plane).enumerate() {
            for (t, tile) in layout.tiles.iter().enumerate() {
                let (block, tail) = rest.split_at_mut(groups * tile.sw * tile.sh);
                tasks.push((planes.start + i, t, block));
                rest = tail;
            }
        }
        tasks.into_par_iter().for_each(|(p, t, block)| {
            let tile = &layout.tiles[t];
            let homs = &self.homs[p * m..(p + 1) * m];
            let run = |plan: &Plan, block: &mut [f32], s: &mut TileScratch| {
                let rf = &self.ref_features[t];
                host_tile_plane(
                    self.net,
                    self.cost,
                    tile,
                    plan,
                    rf,
                    &self.sources,
                    self.source_features.as_deref(),
                    homs,
                    groups,
                    self.pairs,
                    block,
                    s,
                )
            };
            let Some(cascade) = &self.cascade else {
                return TILE_SCRATCH.with_borrow_mut(|s| run(&self.plans[t], block, s));
            };
            // The cascade: only the anchors that want this plane (and what they read).
            let wanted = |a: usize, b: usize| cascade.has((tile.gy0 + b) * layout.gx + tile.gx0 + a, p);
            let count = (0..tile.sh)
                .flat_map(|b| (0..tile.sw).map(move |a| (a, b)))
                .filter(|&(a, b)| wanted(a, b))
                .count();
            if count == 0 {
                block.fill(f32::INFINITY);
            } else if count == tile.sw * tile.sh {
                TILE_SCRATCH.with_borrow_mut(|s| run(&self.plans[t], block, s));
            } else {
                TILE_SCRATCH.with_borrow_mut(|s| {
                    let mut plan = std::mem::take(&mut s.plan);
                    self.net.plan(tile.tw, tile.th, wanted, &mut plan, &mut s.mask);
                    run(&plan, block, s);
                    s.plan = plan;
                });
            }
        });
        // Interpolate to pixels, one row per task.
        let blocks: &[f32] = &blocks;
        out.par_chunks_mut(w).enumerate().for_each(|(row, dst)| {
            let (i, y) = (row / h, row % h);
            let p = planes.start + i;
            let plane = &blocks[i * per_plane..(i + 1) * per_plane];
            let homs = &self.homs[p * m..(p + 1) * m];
            match self.consensus {
                None => self.interpolate_row(plane, 0, 1, homs, y, dst),
                Some(consensus) => ROW_CONSENSUS.with_borrow_mut(|(acc, group)| {
                    acc.reset(consensus, w);
                    group.resize(w, 0.0);
                    // Group g weighs decay^g in a mean (--group-decay; 1: the plain mean).
                    let mut weight = 1.0f32;
                    for g in 0..groups {
                        self.interpolate_row(plane, g, groups, homs, y, group);
                        acc.add_weighted(group, weight); // [W] group g → running consensus
                        weight *= self.decay;
                    }
                    acc.finish(dst); // [W]
                }),
            }
        });
        Ok(())
    }
}

thread_local! {
    /// Per-thread consensus of the grouped modes: the accumulator and one group's row.
    static ROW_CONSENSUS: RefCell<(Accumulator, Vec<f32>)> = RefCell::new(Default::default());
}

impl PreparedLearned<'_> {
    /// Row y of group `g` (of `groups`) of one plane's tile blocks, interpolated to pixels;
    /// `INFINITY` where none of the group's sources (g, g + groups, …; `homs` holds all m
    /// sources' homographies of the plane) sees the pixel's ray.
    fn interpolate_row(
        &self,
        plane: &[f32],
        g: usize,
        groups: usize,
        homs: &[Matrix3<f64>],
        y: usize,
        dst: &mut [f32],
    ) {
        let group = || {
            let sources = self.ordered.iter().skip(g).step_by(groups);
            homs.iter().skip(g).step_by(groups).zip(sources)
        };
        let layout = &self.layout;
        let value = |gxi: usize, gyi: usize| {
            let ((i, a), (j, b)) = (layout.col[gxi], layout.row[gyi]);
            let t = j * layout.tx + i;
            let tile = &layout.tiles[t];
            plane[groups * layout.offset[t] + (g * tile.sh + b) * tile.sw + a]
        };
        let (y0, y1, wy) = anchors(y, layout.stride, layout.gy);
        for (x, d) in dst.iter_mut().enumerate() {
            let (x0, x1, wx) = anchors(x, layout.stride, layout.gx);
            // Only the anchors with a weight are read (the dense net: one per pixel).
            let row = |yi: usize| match wx == 0.0 {
                true => value(x0, yi),
                false => lerp(value(x0, yi), value(x1, yi), wx),
            };
            let v = match wy == 0.0 {
                true => row(y0),
                false => lerp(row(y0), row(y1), wy),
            };
            // Unscored (+∞, most of a cascade's planes) needs no visibility test: +∞ either way.
            *d = if v == f32::INFINITY || !seen(group(), x, y) {
                f32::INFINITY
            } else {
                v
            };
        }
    }
}

/// The two anchors of pixel coordinate `v` on a grid of `n` anchors every `stride` pixels, and
/// the weight of the second.
#[inline]
fn anchors(v: usize, stride: usize, n: usize) -> (usize, usize, f32) {
    let a0 = (v / stride).min(n - 1);
    let a1 = (a0 + 1).min(n - 1);
    // (v − stride·a0) / stride: exact in f32 for the strides in use (1 and 4).
    (a0, a1, (v - a0 * stride) as f32 / stride as f32)
}

/// a·(1 − t) + b·t, and exactly `a` at t = 0 even when b is infinite (a cascade's unscored
/// neighbour tile must not turn a pixel on an anchor into NaN).
#[inline]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    if t == 0.0 { a } else { a * (1.0 - t) + b * t }
}

/// Whether some source sees reference pixel (x, y), each with its homography of the plane.
#[inline]
fn seen<'v>(sources: impl IntoIterator<Item = (&'v Matrix3<f64>, &'v &'v View)>, x: usize, y: usize) -> bool {
    sources.into_iter().any(|(hm, v)| {
        let (u, vv) = apply(hm, x as f64, y as f64);
        u >= 0.0 && vv >= 0.0 && u <= (v.image.width - 1) as f64 && vv <= (v.image.height - 1) as f64
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learned::model::BranchConfig;

    /// Balanced tiles partition the anchor grid exactly, and each tile's input yields exactly
    /// its scores.
    #[test]
    fn balanced_tiles_cover_the_grid_once() {
        let dense = MultiPatchNetConfig::new()
            .with_branch(BranchConfig::new().with_pool(false))
            .with_head_kernel(3);
        for cfg in [MultiPatchNetConfig::new(), dense] {
            for (w, h, tile) in [
                (463, 370, 128),
                (463, 370, 192),
                (40, 33, 128),
                (1, 1, 128),
                (600, 97, 256),
            ] {
                let l = TileLayout::new(&cfg, w, h, tile);
                let mut hits = vec![0u8; l.gx * l.gy];
                let s_max = cfg.output_size(tile);
                for t in &l.tiles {
                    assert!(t.sw <= s_max && t.sh <= s_max);
                    assert_eq!((cfg.output_size(t.tw), cfg.output_size(t.th)), (t.sw, t.sh));
                    for b in 0..t.sh {
                        for a in 0..t.sw {
                            hits[(t.gy0 + b) * l.gx + t.gx0 + a] += 1;
                        }
                    }
                }
                assert!(hits.iter().all(|&n| n == 1), "{w}×{h} tile {tile}");
                // Sizes differ by at most one score per direction.
                let sws: Vec<usize> = l.tiles.iter().map(|t| t.sw).collect();
                assert!(sws.iter().max().unwrap() - sws.iter().min().unwrap() <= 1);
            }
        }
    }

    #[test]
    fn anchors_and_lerp() {
        assert_eq!(anchors(0, 4, 10), (0, 1, 0.0));
        assert_eq!(anchors(6, 4, 10), (1, 2, 0.5));
        assert_eq!(anchors(36, 4, 10), (9, 9, 0.0));
        assert_eq!(anchors(5, 1, 10), (5, 6, 0.0));
        assert_eq!(lerp(2.0, f32::INFINITY, 0.0), 2.0);
        assert_eq!(lerp(2.0, 4.0, 0.25), 2.5);
        assert!(lerp(2.0, f32::INFINITY, 0.5).is_infinite());
    }
}
