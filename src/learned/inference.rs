//! The network as a sweep cost ([`PlaneCost`]). Fully convolutional tiles, as in the paper
//! (Sec. 4): a T×T input tile (T = 128 for the 32×32 model) gives an S×S score grid (S = 25) at
//! stride 4. Scores live on the global anchor grid x = 4·m, y = 4·n (a score's 32×32 window is
//! x − 16 .. x + 15, the same convention as the training patches in [`crate::learned::data`]),
//! tiles are laid edge to edge on that grid (tile origin = 4·S·t − 16), so every pixel lies
//! between four scores and is bilinearly interpolated. Windows reaching beyond the image read 0
//! (the normalised mean) exactly as training patches do.
//!
//! Per tile the reference branch runs once and is reused for all planes of the call; the
//! sources are warped through [`PlaneHomography`] (the training warp) for every plane.
//! Cost = −log p(similar) (or 1 − p), lower is better; `INFINITY` where the pixel's ray at
//! that depth falls outside every source image.

use crate::error::{Error, Result};
use crate::learned::backend::{BackendKind, to_vec};
use crate::learned::checkpoint::load_model;
use crate::learned::data::{NormalizedImage, warp_window};
use crate::learned::model::{MultiPatchNet, MultiPatchNetConfig};
use crate::scene::View;
use crate::sweep::cost::{PlaneCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;
use crate::sweep::homography::{PlaneHomography, apply};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use rayon::prelude::*;
use std::ops::Range;
use std::path::Path;

/// How a probability of "similar" becomes a cost.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ScoreCost {
    /// −ln p(similar): separates confident scores, additive like a log-likelihood.
    #[default]
    NegLog,
    /// 1 − p(similar), bounded in [0, 1].
    OneMinus,
}

#[derive(Clone, Debug)]
pub struct LearnedCostOptions {
    /// Input tile side (≥ the model's patch size; the paper uses 128).
    pub tile: usize,
    /// Planes scored per call (the reference features are shared across them).
    pub planes_per_call: usize,
    pub cost: ScoreCost,
    pub backend: BackendKind,
}

impl Default for LearnedCostOptions {
    fn default() -> Self {
        LearnedCostOptions {
            tile: 128,
            planes_per_call: 8,
            cost: ScoreCost::NegLog,
            backend: BackendKind::Flex,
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
        Ok(())
    }
}

/// The learned multi-view similarity as a [`PlaneCost`].
pub struct LearnedCost {
    model: MultiPatchNet,
    config: MultiPatchNetConfig,
    opts: LearnedCostOptions,
    device: Device,
}

impl LearnedCost {
    pub fn new(
        model: MultiPatchNet,
        config: MultiPatchNetConfig,
        opts: LearnedCostOptions,
        device: Device,
    ) -> Result<Self> {
        opts.validate(&config)?;
        Ok(LearnedCost {
            model,
            config,
            opts,
            device,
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

    pub fn config(&self) -> &MultiPatchNetConfig {
        &self.config
    }

    /// Scores per tile side.
    fn tile_scores(&self) -> usize {
        self.config.output_size(self.opts.tile)
    }

    /// The 2-view ("stereo") cost of one (reference, source) pair, for the pairwise consensus
    /// of Table 1: the mean-fusion network on n = 2. Same layout as [`PlaneCost::cost_planes`].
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

    /// Scores of one tile for the planes' homographies: [P, S, S] costs.
    pub(crate) fn score_tile(
        &self,
        reference: &NormalizedImage,
        sources: &[NormalizedImage],
        homs: &[Vec<nalgebra::Matrix3<f64>>],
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
        let log_p = log_softmax(logits, 1).narrow(1, 1, 1).reshape([planes, s, s]); // [P, S, S]
        let mut v = to_vec(log_p)?;
        for x in &mut v {
            *x = match self.opts.cost {
                ScoreCost::NegLog => -*x,
                ScoreCost::OneMinus => 1.0 - x.exp(),
            };
        }
        Ok(v)
    }
}

impl PlaneCost for LearnedCost {
    fn name(&self) -> String {
        format!("learned-{}", self.config.fusion)
    }

    fn planes_per_call(&self) -> usize {
        self.opts.planes_per_call
    }

    fn cost_planes(
        &self,
        views: &SweepViews,
        depth_planes: &DepthPlanes,
        planes: Range<usize>,
        out: &mut [f32],
    ) -> Result<()> {
        let n = 1 + views.sources.len();
        if !self.model.accepts_views(n) {
            return Err(Error::config(format!(
                "the {} model was trained for {} views and cannot score {n}",
                self.config.fusion, self.config.views
            )));
        }
        let r = views.reference;
        let (w, h) = (r.image.width, r.image.height);
        let np = planes.len();
        if out.len() != np * w * h {
            return Err(Error::config(format!(
                "cost buffer has {} values, expected {np}·{w}·{h}",
                out.len()
            )));
        }
        let reference = NormalizedImage::new(&r.image);
        let sources: Vec<NormalizedImage> = views.sources.iter().map(|v| NormalizedImage::new(&v.image)).collect();
        let base: Vec<PlaneHomography> = views
            .sources
            .iter()
            .map(|v| PlaneHomography::new(&r.camera, &v.camera))
            .collect();
        let homs: Vec<Vec<nalgebra::Matrix3<f64>>> = planes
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
                self.score_tile(&reference, &sources, &homs, origin)
            })
            .collect::<Result<_>>()?;
        // Scatter tiles into the grid: grid[p][gy][gx].
        let mut grid = vec![0f32; np * gx * gy];
        for (&(i, j), v) in tiles.iter().zip(&scored) {
            for p in 0..np {
                for b in 0..s {
                    let y = j * s + b;
                    if y >= gy {
                        break;
                    }
                    for a in 0..s {
                        let x = i * s + a;
                        if x >= gx {
                            break;
                        }
                        grid[(p * gy + y) * gx + x] = v[(p * s + b) * s + a];
                    }
                }
            }
        }
        // Bilinear interpolation to pixels; INFINITY where no source sees the ray.
        out.par_chunks_mut(w * h).enumerate().for_each(|(p, plane)| {
            let g = &grid[p * gx * gy..(p + 1) * gx * gy];
            for y in 0..h {
                let fy = y as f64 / stride as f64;
                let y0 = (fy.floor() as usize).min(gy - 1);
                let y1 = (y0 + 1).min(gy - 1);
                let wy = (fy - y0 as f64) as f32;
                for x in 0..w {
                    let seen = homs[p].iter().zip(&views.sources).any(|(hm, v)| {
                        let (u, vv) = apply(hm, x as f64, y as f64);
                        u >= 0.0 && vv >= 0.0 && u <= (v.image.width - 1) as f64 && vv <= (v.image.height - 1) as f64
                    });
                    plane[y * w + x] = if !seen {
                        f32::INFINITY
                    } else {
                        let fx = x as f64 / stride as f64;
                        let x0 = (fx.floor() as usize).min(gx - 1);
                        let x1 = (x0 + 1).min(gx - 1);
                        let wx = (fx - x0 as f64) as f32;
                        let top = g[y0 * gx + x0] * (1.0 - wx) + g[y0 * gx + x1] * wx;
                        let bot = g[y1 * gx + x0] * (1.0 - wx) + g[y1 * gx + x1] * wx;
                        top * (1.0 - wy) + bot * wy
                    };
                }
            }
        });
        Ok(())
    }
}
