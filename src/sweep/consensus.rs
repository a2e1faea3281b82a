//! n-view cost from pairwise costs: score every (reference, source) pair for a plane and
//! combine the pairs per pixel. This is how the paper (and Häne et al.'s plane-sweep library)
//! runs SAD and ZNCC; a learned 2-view score plugs in the same way.

use crate::error::{Error, Result};
use crate::sweep::cost::{PlaneCost, PreparedCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;
use crate::sweep::homography::PlaneHomography;
use crate::sweep::pairwise::PairwiseCost;
use crate::sweep::warp::WarpedSource;
use std::ops::Range;
use std::str::FromStr;

/// How the pairwise costs of one pixel and plane become one cost. Pairs without a score
/// (INFINITY) never take part; a pixel with no scored pair gets INFINITY.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Consensus {
    /// Mean over the scored pairs.
    Mean,
    /// Mean of the K lowest pairwise costs (or of all scored pairs when fewer than K are
    /// scored): a source that is occluded at this pixel has a high cost and drops out.
    BestK(usize),
}

impl FromStr for Consensus {
    type Err = Error;

    /// "mean" or "bestk:K" (K ≥ 1).
    fn from_str(s: &str) -> Result<Self> {
        let s = s.trim();
        if s == "mean" {
            return Ok(Consensus::Mean);
        }
        if let Some(k) = s.strip_prefix("bestk:") {
            return match k.parse::<usize>() {
                Ok(k) if k >= 1 => Ok(Consensus::BestK(k)),
                _ => Err(Error::config(format!(
                    "consensus '{s}': K in bestk:K must be an integer ≥ 1"
                ))),
            };
        }
        Err(Error::config(format!(
            "unknown consensus '{s}'; expected 'mean' or 'bestk:K' (e.g. bestk:2)"
        )))
    }
}

impl std::fmt::Display for Consensus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Consensus::Mean => write!(f, "mean"),
            Consensus::BestK(k) => write!(f, "bestk:{k}"),
        }
    }
}

impl Consensus {
    /// Combines per-pair costs of one pixel (any order, INFINITY = no score).
    pub fn combine(&self, costs: &[f32]) -> f32 {
        let mut acc = Accumulator::new(*self, 1);
        for &c in costs {
            acc.add(std::slice::from_ref(&c));
        }
        let mut out = [0.0f32];
        acc.finish(&mut out);
        out[0]
    }
}

/// Running per-pixel state of a consensus over the pairs of one plane (never all pairs at once).
/// Its buffers are reused across planes (see [`Scratch`]); the learned 2-view mode combines its
/// pairs through the same code, so both consensus paths agree to the bit.
#[derive(Default)]
pub(crate) struct Accumulator {
    kind: Option<Consensus>,
    pixels: usize,
    /// Mean: sum of scored costs. BestK: the K lowest costs so far, sorted, pixel-major.  // [W·H] or [W·H, K]
    values: Vec<f32>,
    /// Mean: summed weights of the scored pairs (their number, unweighted).  // [W·H]
    counts: Vec<f32>,
}

impl Accumulator {
    pub(crate) fn new(kind: Consensus, pixels: usize) -> Self {
        let mut a = Accumulator::default();
        a.reset(kind, pixels);
        a
    }

    /// Starts a new plane (keeps the allocations).
    pub(crate) fn reset(&mut self, kind: Consensus, pixels: usize) {
        self.kind = Some(kind);
        self.pixels = pixels;
        self.values.clear();
        self.counts.clear();
        match kind {
            Consensus::Mean => {
                self.values.resize(pixels, 0.0);
                self.counts.resize(pixels, 0.0);
            }
            Consensus::BestK(k) => self.values.resize(pixels * k, f32::INFINITY),
        }
    }

    pub(crate) fn add(&mut self, pair: &[f32]) {
        self.add_weighted(pair, 1.0)
    }

    /// [`Accumulator::add`] with the pair weighing `weight` in the mean (Σ w·c / Σ w over the
    /// finite costs; `--group-decay`). Best-K ignores it.
    pub(crate) fn add_weighted(&mut self, pair: &[f32], weight: f32) {
        match self.kind.unwrap_or(Consensus::Mean) {
            Consensus::Mean => {
                for ((s, n), &c) in self.values.iter_mut().zip(self.counts.iter_mut()).zip(pair) {
                    if c.is_finite() {
                        *s += weight * c;
                        *n += weight;
                    }
                }
            }
            Consensus::BestK(k) => {
                for (best, &c) in self.values.chunks_exact_mut(k).zip(pair) {
                    // Insertion into the sorted K lowest; NaN and INFINITY never enter.
                    if c < best[k - 1] {
                        let mut i = k - 1;
                        while i > 0 && best[i - 1] > c {
                            best[i] = best[i - 1];
                            i -= 1;
                        }
                        best[i] = c;
                    }
                }
            }
        }
    }

    pub(crate) fn finish(&self, out: &mut [f32]) {
        debug_assert_eq!(out.len(), self.pixels);
        match self.kind.unwrap_or(Consensus::Mean) {
            Consensus::Mean => {
                for ((o, &s), &n) in out.iter_mut().zip(&self.values).zip(&self.counts) {
                    *o = if n > 0.0 { s / n } else { f32::INFINITY };
                }
            }
            Consensus::BestK(k) => {
                for (o, best) in out.iter_mut().zip(self.values.chunks_exact(k)) {
                    let (mut s, mut n) = (0.0f32, 0u32);
                    for &c in best.iter().take_while(|c| c.is_finite()) {
                        s += c;
                        n += 1;
                    }
                    *o = if n > 0 { s / n as f32 } else { f32::INFINITY };
                }
            }
        }
    }
}

/// Per-thread buffers of [`PairwiseConsensus::cost_planes`], kept between planes: fresh
/// W×H allocations per plane cost page faults (10 % of a full-resolution sweep).
#[derive(Default)]
struct Scratch {
    pair: Vec<f32>, // [W·H]
    acc: Accumulator,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// A [`PlaneCost`] made of a [`PairwiseCost`] between the reference and each source, combined
/// per pixel by a [`Consensus`]. The sweep may call it from several threads at once (one plane
/// per call); each call streams the sources one at a time, so memory is a few W×H buffers per
/// thread, never a W×H×planes×sources volume.
pub struct PairwiseConsensus<C: PairwiseCost> {
    pub cost: C,
    pub consensus: Consensus,
    /// Per source (in the sweep's order), its pair's weight in the mean; empty: all 1. Best-K
    /// ignores it.
    source_weights: Vec<f32>,
}

impl<C: PairwiseCost> PairwiseConsensus<C> {
    pub fn new(cost: C, consensus: Consensus) -> Self {
        PairwiseConsensus {
            cost,
            consensus,
            source_weights: Vec::new(),
        }
    }

    /// The mean weighs source k's pair `weights[k]` (finite, > 0; one per source of the sweep,
    /// checked when it is prepared): how a `--blend-zncc` term follows `--group-decay`.
    pub fn with_source_weights(mut self, weights: Vec<f32>) -> Result<Self> {
        if let Some(w) = weights.iter().find(|w| !(w.is_finite() && **w > 0.0)) {
            return Err(Error::config(format!(
                "a pair's weight in the consensus must be finite and > 0, got {w}"
            )));
        }
        self.source_weights = weights;
        Ok(self)
    }
}

/// [`PairwiseConsensus`] set up for one depth map: the reference's prepared data (e.g. its
/// window sums) and the pairs' plane homographies, computed once for all planes.
pub struct PreparedConsensus<'a, C: PairwiseCost> {
    owner: &'a PairwiseConsensus<C>,
    views: &'a SweepViews<'a>,
    depth_planes: &'a DepthPlanes,
    reference: C::Prepared,
    homographies: Vec<PlaneHomography>,
}

impl<C: PairwiseCost> PlaneCost for PairwiseConsensus<C> {
    fn name(&self) -> String {
        let weighted = if self.source_weights.is_empty() {
            ""
        } else {
            "-rank-weighted"
        };
        format!("{}-{}{weighted}", self.cost.name(), self.consensus)
    }

    fn concurrent_calls(&self) -> bool {
        true
    }

    fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, planes: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
        Ok(Box::new(self.prepare_consensus(views, planes)?))
    }
}

impl<C: PairwiseCost> PairwiseConsensus<C> {
    /// [`PlaneCost::prepare`] with the concrete type (a cascade scores through it directly).
    pub fn prepare_consensus<'a>(
        &'a self,
        views: &'a SweepViews<'a>,
        depth_planes: &'a DepthPlanes,
    ) -> Result<PreparedConsensus<'a, C>> {
        if views.sources.is_empty() {
            return Err(Error::config("the sweep needs at least one source view"));
        }
        if !self.source_weights.is_empty() && self.source_weights.len() != views.sources.len() {
            return Err(Error::config(format!(
                "the consensus has weights for {} sources, the sweep has {}",
                self.source_weights.len(),
                views.sources.len()
            )));
        }
        let reference = views.reference;
        Ok(PreparedConsensus {
            owner: self,
            views,
            depth_planes,
            reference: self.cost.prepare(&reference.image),
            homographies: views
                .sources
                .iter()
                .map(|s| PlaneHomography::new(&reference.camera, &s.camera))
                .collect(),
        })
    }
}

impl<C: PairwiseCost> PreparedCost for PreparedConsensus<'_, C> {
    fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()> {
        let views = self.views;
        let reference = views.reference;
        let (w, h) = (reference.image.width, reference.image.height);
        let pixels = w * h;
        if out.len() != planes.len() * pixels {
            return Err(Error::config(format!(
                "cost buffer holds {} values, {} planes of {w}×{h} need {}",
                out.len(),
                planes.len(),
                planes.len() * pixels
            )));
        }
        let (cost, consensus) = (&self.owner.cost, self.owner.consensus);
        SCRATCH.with_borrow_mut(|scratch| {
            let Scratch { pair, acc } = scratch;
            pair.resize(pixels, 0.0);
            for (p, plane_out) in planes.zip(out.chunks_exact_mut(pixels)) {
                let depth = self.depth_planes.depth(p);
                acc.reset(consensus, pixels);
                for (k, (src, hom)) in views.sources.iter().zip(&self.homographies).enumerate() {
                    let warped = WarpedSource::new(&src.image, hom.at_depth(depth), w, h);
                    cost.pair_cost(&reference.image, &self.reference, &warped, pair);
                    let weight = self.owner.source_weights.get(k).copied().unwrap_or(1.0);
                    acc.add_weighted(pair, weight); // [W·H] pairwise → running consensus
                }
                acc.finish(plane_out); // [W·H]
            }
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    const INF: f32 = f32::INFINITY;

    #[test]
    fn consensus_parses_and_prints() {
        assert_eq!("mean".parse::<Consensus>().unwrap(), Consensus::Mean);
        assert_eq!("bestk:2".parse::<Consensus>().unwrap(), Consensus::BestK(2));
        assert_eq!(Consensus::BestK(3).to_string(), "bestk:3");
        for bad in ["bestk:0", "bestk:x", "best", "median"] {
            let e = bad.parse::<Consensus>().unwrap_err().to_string();
            assert!(e.contains(bad.split(':').next().unwrap()), "{bad}: {e}");
        }
    }

    #[test]
    fn mean_and_best_k_arithmetic() {
        let c = [0.4f32, 0.1, INF, 0.7, 0.2];
        assert!((Consensus::Mean.combine(&c) - (0.4 + 0.1 + 0.7 + 0.2) / 4.0).abs() < 1e-6);
        assert!((Consensus::BestK(2).combine(&c) - 0.15).abs() < 1e-6);
        assert!((Consensus::BestK(3).combine(&c) - (0.1 + 0.2 + 0.4) / 3.0).abs() < 1e-6);
        // Fewer scored pairs than K: the mean of those that are scored.
        assert!((Consensus::BestK(3).combine(&[INF, 0.5, INF, 0.3]) - 0.4).abs() < 1e-6);
        assert_eq!(Consensus::Mean.combine(&[INF, INF]), INF);
        assert_eq!(Consensus::BestK(2).combine(&[INF, INF]), INF);
    }
}
