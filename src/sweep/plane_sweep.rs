//! The plane sweep: prepare a [`PlaneCost`] for the depth map once, score every depth plane
//! with it, optionally box-filter each plane's costs, fold the planes near → far into a running
//! winner-take-all, refine the winner with a parabola in inverse depth and report depth and
//! confidence.
//!
//! Planes are processed in chunks (one plane per worker for costs that allow concurrent calls,
//! `planes_per_call` for batched ones) and folded in order, so memory is one chunk of cost
//! slices plus the per-pixel winner — never W×H×planes, let alone ×sources.

use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::sweep::cost::{PlaneCost, SweepViews};
use crate::sweep::cost_filter::{CostFilter, TexturedBox, adaptive_box_filter_plane, texture_mask};
use crate::sweep::depth_planes::DepthPlanes;
use crate::sweep::sgm::Sgm;
use crate::sweep::texture_switch::{SceneChoice, TEXTURED_SHARE, TexturedScene, counted_pixels, distinct_share};
use crate::sweep::winner::{RunningWinner, WinnerMaps};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Side of the box filter on each plane's costs; 0 or 1 = off.
    pub box_filter: usize,
    /// Parabola refinement of the winning plane.
    pub subpixel: bool,
    /// A smaller box on textured pixels (with `box_filter` > 1).
    pub textured_box: Option<TexturedBox>,
    /// Beyond the paper: the guided filter with this ε (grey levels²) and the reference as
    /// guide instead of the box, over the same `box_filter` window
    /// ([`crate::sweep::cost_filter::guided_filter_plane`]).
    pub guided_eps: Option<f32>,
    /// Beyond the paper: a second filter that textured scenes get ([`TexturedScene`]).
    pub textured_scene: Option<TexturedScene>,
    /// More depth maps from the same costs: each plane's unfiltered costs are also filtered
    /// with each of these and folded into a winner of their own ([`SweepResult::extra`]), so
    /// a grid over filters costs one sweep (`mpsim infer --also-filters`).
    pub extra_filters: Vec<CostFilter>,
    /// Beyond the paper: semi-global matching over each filtered volume before the winner
    /// ([`Sgm`]); the sweep then holds the volume (planes × W×H floats per winner).
    pub sgm: Option<Sgm>,
}

impl Default for SweepOptions {
    fn default() -> Self {
        SweepOptions {
            box_filter: 0,
            subpixel: true,
            textured_box: None,
            guided_eps: None,
            textured_scene: None,
            extra_filters: Vec::new(),
            sgm: None,
        }
    }
}

impl SweepOptions {
    /// `width`, `height`: the reference image the sweep will run on.
    pub fn validate_for(&self, width: usize, height: usize) -> Result<()> {
        if self.box_filter > width.min(height) {
            return Err(Error::config(format!(
                "box filter {0}×{0} is larger than the {width}×{height} reference image",
                self.box_filter
            )));
        }
        if let Some(t) = self.textured_box
            && (t.size == 0 || t.size >= self.box_filter || !(t.min_std.is_finite() && t.min_std >= 0.0))
        {
            return Err(Error::config(format!(
                "--textured-box {} must be ≥ 1 and smaller than --box-filter {}, and --texture-std ≥ 0 (got {})",
                t.size, self.box_filter, t.min_std
            )));
        }
        if let Some(eps) = self.guided_eps {
            if !(eps.is_finite() && eps > 0.0) {
                return Err(Error::config(format!(
                    "--guided-eps must be a positive number (grey levels²), got {eps}"
                )));
            }
            if self.box_filter <= 1 {
                return Err(Error::config(
                    "--guided-eps filters over the --box-filter window: give --box-filter N (N ≥ 2)",
                ));
            }
            if self.textured_box.is_some() {
                return Err(Error::config(
                    "--guided-eps and --textured-box both choose the cost filter; use one of them",
                ));
            }
        }
        if let Some(t) = self.textured_scene {
            if self.textured_box.is_some() {
                return Err(Error::config(
                    "--textured-scene-filter and --textured-box both choose a smaller filter; use one of them",
                ));
            }
            if t.filter.size > width.min(height) {
                return Err(Error::config(format!(
                    "--textured-scene-filter {} is larger than the {width}×{height} reference image",
                    t.filter
                )));
            }
            t.validate(self.cost_filter())?;
        }
        for f in &self.extra_filters {
            if f.size > width.min(height) {
                return Err(Error::config(format!(
                    "--also-filters {f} is larger than the {width}×{height} reference image"
                )));
            }
        }
        Ok(())
    }

    /// How many whole cost volumes the sweep keeps for SGM: with `sgm`, one per winner (the
    /// sweep's own, a textured-scene filter's and each extra filter's); without, none.
    pub fn sgm_volumes(&self) -> usize {
        match self.sgm {
            Some(_) => 1 + usize::from(self.textured_scene.is_some()) + self.extra_filters.len(),
            None => 0,
        }
    }

    /// The share (%) of distinctive pixels from which a map counts as textured: the textured-scene
    /// switch's, or its default without one (`--sgm …,refine:R` tests it too).
    pub fn textured_share(&self) -> f32 {
        self.textured_scene.map_or(TEXTURED_SHARE, |t| t.min_share)
    }

    /// The sweep's own cost filter (`--box-filter N`, guided with `--guided-eps`).
    pub fn cost_filter(&self) -> CostFilter {
        CostFilter {
            size: self.box_filter,
            guided_eps: self.guided_eps,
        }
    }
}

/// One depth map and what came with it, at the reference's resolution.
#[derive(Clone, Debug)]
pub struct SweepResult {
    /// Metric depth (camera z, the scene's unit), 0 where no plane had a score.
    pub depth: DepthMap,
    /// Confidence in [0, 1] (the peak ratio, or the distinctiveness for signed costs; see
    /// [`crate::sweep::winner`]), 0 where no depth.
    pub confidence: DepthMap,
    /// Fractional winning plane index, NaN where no depth.  // [W·H]
    pub plane: Vec<f32>,
    /// Winning cost, INFINITY where no depth.  // [W·H]
    pub cost: Vec<f32>,
    /// With a textured-scene filter: what the scene's cost curves chose.
    pub scene_choice: Option<SceneChoice>,
    /// With `--sgm …,refine:R`: the share of distinctive pixels on the unaggregated costs, and
    /// whether that made the map textured, so its depth was refined on them.
    pub sgm_refine: Option<SceneChoice>,
    /// The depth maps under [`SweepOptions::extra_filters`], in their order: each exactly
    /// what a sweep with that filter alone gives.
    pub extra: Vec<SweepResult>,
}

impl SweepResult {
    /// The result of a finished winner: plane indices to depths through `planes`.
    fn from_maps(maps: WinnerMaps, planes: &DepthPlanes, width: usize, height: usize) -> SweepResult {
        let depth = maps
            .plane
            .iter()
            .map(|&p| {
                if p.is_finite() {
                    planes.depth_at(p as f64) as f32
                } else {
                    0.0
                }
            })
            .collect();
        SweepResult {
            depth: DepthMap::from_vec(width, height, depth),
            confidence: DepthMap::from_vec(width, height, maps.confidence),
            plane: maps.plane,
            cost: maps.cost,
            scene_choice: None,
            sgm_refine: None,
            extra: Vec::new(),
        }
    }
}

/// One cost call of a chunk: its first plane, its cost slices and the copies of them that the
/// side filters (the textured-scene filter, then the extra filters) get.
type PlaneCall<'a> = (usize, &'a mut [f32], Vec<&'a mut [f32]>);

pub struct PlaneSweep {
    options: SweepOptions,
    /// Draw a progress bar over the planes (on a terminal only; see [`Self::quiet`]).
    progress: bool,
}

impl PlaneSweep {
    pub fn new(options: SweepOptions) -> Self {
        PlaneSweep {
            options,
            progress: true,
        }
    }

    /// No progress bar (benchmarks, nested sweeps).
    pub fn quiet(mut self) -> Self {
        self.progress = false;
        self
    }

    pub fn run(&self, views: &SweepViews, planes: &DepthPlanes, cost: &dyn PlaneCost) -> Result<SweepResult> {
        let reference = views.reference;
        let (w, h) = (reference.image.width, reference.image.height);
        let pixels = w * h;
        if pixels == 0 {
            return Err(Error::invalid(&reference.path, "reference image is empty"));
        }
        self.options.validate_for(w, h)?;
        // Once per depth map: everything that does not depend on the plane being scored.
        let prepared = cost.prepare(views, planes)?;
        let textured = self
            .options
            .textured_box
            .map(|t| (t, texture_mask(&reference.image, self.options.box_filter, t.min_std)));
        let per_call = cost.planes_per_call().max(1);
        let concurrent = cost.concurrent_calls();
        let calls_per_chunk = if concurrent {
            rayon::current_num_threads().max(1)
        } else {
            1
        };
        let chunk_planes = per_call * calls_per_chunk;
        // indicatif draws to stderr only when it is a terminal (never in logs or tests).
        let bar = if self.progress {
            ProgressBar::new(planes.len() as u64).with_style(
                ProgressStyle::with_template("sweep [{bar:30}] {pos}/{len} planes ({elapsed}, ETA {eta})")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            )
        } else {
            ProgressBar::hidden()
        };
        let switch = self.options.textured_scene;
        let mut winner = RunningWinner::new(pixels, planes.len());
        // The side filters: each gets a copy of every unfiltered slice and a winner of its own.
        let side_filters: Vec<CostFilter> = switch
            .map(|t| t.filter)
            .into_iter()
            .chain(self.options.extra_filters.iter().copied())
            .collect();
        let mut side_winners: Vec<RunningWinner> = side_filters
            .iter()
            .map(|_| RunningWinner::new(pixels, planes.len()))
            .collect();
        // With SGM every winner's filtered volume is kept whole and folded once aggregated.
        let keep = |on: bool| {
            if on {
                Vec::with_capacity(planes.len() * pixels)
            } else {
                Vec::new()
            }
        };
        let sgm = self.options.sgm;
        if sgm.is_some() {
            check_sgm_memory(pixels, planes.len(), self.options.sgm_volumes())?;
        }
        let mut volume = keep(sgm.is_some());
        let mut side_volumes: Vec<Vec<f32>> = side_filters.iter().map(|_| keep(sgm.is_some())).collect();
        let chunk_len = chunk_planes.min(planes.len()) * pixels;
        let mut chunk = vec![0.0f32; chunk_len];
        let mut side_chunks: Vec<Vec<f32>> = side_filters.iter().map(|_| vec![0.0f32; chunk_len]).collect();
        let mut start = 0;
        while start < planes.len() {
            let end = (start + chunk_planes).min(planes.len());
            let len = (end - start) * pixels;
            let buf = &mut chunk[..len];
            let mut side_calls: Vec<_> = side_chunks
                .iter_mut()
                .map(|c| c[..len].chunks_mut(per_call * pixels))
                .collect();
            let calls: Vec<PlaneCall> = buf
                .chunks_mut(per_call * pixels)
                .enumerate()
                .map(|(i, b)| {
                    let copies = side_calls.iter_mut().filter_map(|c| c.next()).collect();
                    (start + i * per_call, b, copies)
                })
                .collect();
            let run_call = |(first, out, copies): PlaneCall| -> Result<()> {
                let n = out.len() / pixels;
                prepared.cost_planes(first..first + n, out)?;
                for (filter, copy) in side_filters.iter().zip(copies) {
                    copy.copy_from_slice(out);
                    for slice in copy.chunks_exact_mut(pixels) {
                        filter.apply(slice, &reference.image.data, w, h);
                    }
                }
                if self.options.box_filter > 1 {
                    for slice in out.chunks_exact_mut(pixels) {
                        match &textured {
                            Some((t, mask)) => {
                                adaptive_box_filter_plane(slice, w, h, self.options.box_filter, *t, mask)
                            }
                            None => self.options.cost_filter().apply(slice, &reference.image.data, w, h),
                        }
                    }
                }
                Ok(())
            };
            if concurrent {
                calls.into_par_iter().try_for_each(run_call)?;
            } else {
                calls.into_iter().try_for_each(run_call)?;
            }
            if sgm.is_some() {
                volume.extend_from_slice(buf);
                for (kept, copy) in side_volumes.iter_mut().zip(&side_chunks) {
                    kept.extend_from_slice(&copy[..len]);
                }
            } else {
                winner.fold(buf);
                for (side, copy) in side_winners.iter_mut().zip(&side_chunks) {
                    side.fold(&copy[..len]);
                }
            }
            bar.inc((end - start) as u64);
            start = end;
        }
        bar.finish_and_clear();
        let subpixel = self.options.subpixel;
        // The pixels the texture tests count: all, or with --textured-scene-skip-clipped those
        // not clipped (texture_switch's docs).
        let counted = match switch {
            Some(t) if t.skip_clipped => counted_pixels(&reference.image),
            _ => vec![true; pixels],
        };
        let (mut maps, side_maps) = match sgm {
            Some(sgm) => {
                let guide = &reference.image.data;
                let refine_share = self.options.textured_share();
                let unaggregated_winner = |raw: &[f32]| {
                    let mut winner = RunningWinner::new(pixels, planes.len());
                    winner.fold(raw);
                    winner.finish(false)
                };
                // Each volume is aggregated, and dropped, before the next one is: one
                // aggregation's buffers at a time.
                let settle = |mut winner: RunningWinner, raw: Vec<f32>| {
                    winner.fold(&sgm.aggregate(&raw, guide, w, h));
                    let Some(radius) = sgm.refine else {
                        return (winner.finish(subpixel), None);
                    };
                    // refine:R on a textured map only: one whose unaggregated winners are
                    // distinctive on the textured-scene share of its pixels.
                    let share = distinct_share(&unaggregated_winner(&raw), &counted);
                    let choice = SceneChoice::at(share, refine_share);
                    let maps = if choice.textured {
                        let mut maps = winner.finish(false);
                        maps.refine_on(&raw, radius as usize, subpixel);
                        maps
                    } else {
                        winner.finish(subpixel)
                    };
                    (maps, Some(choice))
                };
                let maps = settle(winner, volume);
                let sides: Vec<_> = side_winners
                    .into_iter()
                    .zip(side_volumes)
                    .map(|(s, v)| settle(s, v))
                    .collect();
                (maps, sides)
            }
            None => (
                (winner.finish(subpixel), None),
                side_winners.into_iter().map(|s| (s.finish(subpixel), None)).collect(),
            ),
        };
        let mut side_maps = side_maps.into_iter();
        let mut scene_choice = None;
        if let Some(t) = switch
            && let Some((mut textured_maps, textured_refine)) = side_maps.next()
        {
            let choice = t.choose(&textured_maps, &counted);
            if choice.textured {
                // A small filter leaves the unscored border band (the network's window) empty
                // that the large one reaches into: those pixels keep the large filter's winner.
                textured_maps.fill_from(&maps.0);
                maps = (textured_maps, textured_refine);
            }
            scene_choice = Some(choice);
        }
        let result = |(maps, sgm_refine): (WinnerMaps, Option<SceneChoice>)| SweepResult {
            sgm_refine,
            ..SweepResult::from_maps(maps, planes, w, h)
        };
        Ok(SweepResult {
            scene_choice,
            extra: side_maps.map(result).collect(),
            ..result(maps)
        })
    }
}

/// Refuses an `--sgm` sweep whose volumes (one per winner: the sweep's own, a textured-scene
/// filter's and each `--also-filters` one) and aggregation buffers would not fit in memory.
pub fn check_sgm_memory(pixels: usize, planes: usize, winners: usize) -> Result<()> {
    let threads = rayon::current_num_threads();
    let need = (pixels as u64) * (planes as u64) * 4 * winners as u64
        + crate::sweep::sgm::working_bytes(pixels, planes, threads);
    if let Some(total) = crate::limits::total_memory_bytes()
        && need > total / 4 * 3
    {
        let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
        return Err(Error::config(format!(
            "--sgm keeps the cost volume: {planes} planes × {pixels} pixels × {winners} depth map(s) needs {:.1} GiB, more than 3/4 of this machine's {:.1} GiB; use fewer --planes, a smaller --scale or fewer --also-filters",
            gib(need),
            gib(total)
        )));
    }
    Ok(())
}
