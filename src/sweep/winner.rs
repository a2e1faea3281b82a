//! Streaming winner-take-all: planes are folded in, near → far, into a per-pixel running
//! winner that keeps exactly what the outputs need — the winner's cost and its two neighbours'
//! (for the parabola) and the best cost away from the winner (for the confidence) — so the
//! sweep never holds the cost volume.
//!
//! Confidence: the peak ratio 1 − c₁/c₂ ∈ [0, 1], with c₁ the winning cost and c₂ the lowest
//! cost among planes that are not the winner or its direct neighbours (a neighbour of a
//! sharp minimum is nearly as good and says nothing about ambiguity). 0: a second, equally
//! good depth exists; 1: c₁ = 0 or no other plane has a score. This is the "naive peak ratio"
//! (PKRN) of Hu & Mordohai's confidence survey, mapped to [0, 1]; it assumes costs ≥ 0 (SAD,
//! 1 − ZNCC). A map with a negative winning cost anywhere (the learned margin) gets the
//! distinctiveness below as its confidence instead: there the peak ratio is 1 on most pixels
//! (Wood1, learned margin: every percentile), so `--min-confidence` filtered nothing.
//!
//! Distinctiveness: (c₂ₘ − c₁)/(c̄ − c₁) ∈ [0, 1], with c₂ₘ the second-lowest local minimum
//! of the pixel's cost curve (the runner-up depth hypothesis, as in Hu & Mordohai's PKR) and
//! c̄ the mean of its scored costs: how far the runner-up stands from the winner, as a share
//! of how far the typical plane stands. (The peak ratio's c₂ is often the winner's own slope
//! two planes away on a smooth curve, so it measures sharpness more than ambiguity.) Unlike
//! the peak ratio it is unchanged by adding a constant to or scaling the costs, so it means
//! the same for signed costs (the learned margin) as for SAD; the textured-scene switch
//! ([`crate::sweep::texture_switch`]) uses it.

use crate::sweep::subpixel::parabola_offset;
use rayon::prelude::*;

const NONE: u32 = u32::MAX;

#[derive(Clone, Copy, Debug)]
struct PixelWinner {
    best: f32,
    best_plane: u32,
    /// Cost of plane best − 1 and best + 1 (INFINITY until known / outside).
    before: f32,
    after: f32,
    /// Lowest cost over planes with |p − best| > 1 seen so far.
    second: f32,
    /// Lowest cost over planes 0..=p−2 (p = next plane): `second` when a new winner appears at p.
    lagged_min: f32,
    /// Costs of planes p−1 and p−2.
    prev1: f32,
    prev2: f32,
    /// Sum and count of the finite costs (for the mean in the distinctiveness).
    sum: f32,
    scored: u32,
    /// The lowest and second-lowest local minima of the curve so far (the lowest is the
    /// winner's cost once the curve is closed).
    minimum: f32,
    second_minimum: f32,
}

impl PixelWinner {
    const EMPTY: PixelWinner = PixelWinner {
        best: f32::INFINITY,
        best_plane: NONE,
        before: f32::INFINITY,
        after: f32::INFINITY,
        second: f32::INFINITY,
        lagged_min: f32::INFINITY,
        prev1: f32::INFINITY,
        prev2: f32::INFINITY,
        sum: 0.0,
        scored: 0,
        minimum: f32::INFINITY,
        second_minimum: f32::INFINITY,
    };

    /// A local minimum of cost `c`.
    #[inline]
    fn local_minimum(&mut self, c: f32) {
        if c < self.minimum {
            self.second_minimum = self.minimum;
            self.minimum = c;
        } else if c < self.second_minimum {
            self.second_minimum = c;
        }
    }

    /// Plane p − 1 is a local minimum once plane p's cost `c` is known: below p − 2 (or the
    /// first plane) and not above p.
    #[inline]
    fn close_previous(&mut self, p: u32, c: f32) {
        if p >= 1 && self.prev1.is_finite() && (p == 1 || self.prev1 < self.prev2) && self.prev1 <= c {
            self.local_minimum(self.prev1);
        }
    }

    #[inline]
    fn fold(&mut self, p: u32, cost: f32) {
        // NaN would compare false everywhere and silently lose the pixel: treat as no score.
        let c = if cost.is_nan() { f32::INFINITY } else { cost };
        if c.is_finite() {
            self.sum += c;
            self.scored += 1;
        }
        self.close_previous(p, c);
        if p >= 2 {
            self.lagged_min = self.lagged_min.min(self.prev2);
        }
        if self.best_plane != NONE && p == self.best_plane + 1 {
            self.after = c;
        }
        if c < self.best {
            // Every plane ≤ p − 2 is non-adjacent to the new winner p.
            self.second = self.lagged_min;
            self.best = c;
            self.best_plane = p;
            self.before = self.prev1;
            self.after = f32::INFINITY;
        } else if self.best_plane == NONE || p > self.best_plane + 1 {
            self.second = self.second.min(c);
        }
        self.prev2 = self.prev1;
        self.prev1 = c;
    }
}

/// The per-pixel running winner over planes folded in order.
pub struct RunningWinner {
    pixels: Vec<PixelWinner>,
    planes: usize,
    next_plane: usize,
}

/// What the winner-take-all produces per pixel.
#[derive(Clone, Debug)]
pub struct WinnerMaps {
    /// Fractional plane index (parabola-refined when asked), NaN where no plane has a score.  // [W·H]
    pub plane: Vec<f32>,
    /// Winning cost, INFINITY where none.  // [W·H]
    pub cost: Vec<f32>,
    /// Confidence in [0, 1], 0 where none: the peak ratio, or the distinctiveness where the
    /// costs are signed.  // [W·H]
    pub confidence: Vec<f32>,
    /// Distinctiveness (c₂ₘ − c₁)/(c̄ − c₁) in [0, 1], 0 where none.  // [W·H]
    pub distinctiveness: Vec<f32>,
}

impl WinnerMaps {
    /// Takes `other`'s winner at the pixels that have none here.
    pub fn fill_from(&mut self, other: &WinnerMaps) {
        for i in 0..self.plane.len() {
            if !self.plane[i].is_finite() {
                self.plane[i] = other.plane[i];
                self.cost[i] = other.cost[i];
                self.confidence[i] = other.confidence[i];
                self.distinctiveness[i] = other.distinctiveness[i];
            }
        }
    }
}

impl WinnerMaps {
    /// Moves each pixel's plane to the best cost of `volume` (plane-major, [planes][W·H]: the
    /// costs before SGM's aggregation) within `radius` planes of the plane it has (a whole
    /// plane: `finish(false)`'s), parabola-refined on `volume` with `subpixel`. The winning
    /// cost and the confidences stay those the maps were made from (SGM's: they say how sure
    /// the basin is).
    pub fn refine_on(&mut self, volume: &[f32], radius: usize, subpixel: bool) {
        let n = self.plane.len();
        if n == 0 {
            return;
        }
        let planes = volume.len() / n;
        let cost = |k: usize, p: usize| volume[k * n + p];
        self.plane.par_iter_mut().enumerate().for_each(|(p, plane)| {
            if !plane.is_finite() {
                return;
            }
            let centre = plane.round() as usize;
            let window = centre.saturating_sub(radius)..(centre + radius + 1).min(planes);
            let Some(best) = window
                .filter(|&k| cost(k, p).is_finite())
                .min_by(|&a, &b| cost(a, p).total_cmp(&cost(b, p)))
            else {
                return;
            };
            let offset = if subpixel && best > 0 && best + 1 < planes {
                parabola_offset(cost(best - 1, p), cost(best, p), cost(best + 1, p))
            } else {
                0.0
            };
            *plane = best as f32 + offset;
        });
    }
}

impl RunningWinner {
    pub fn new(pixels: usize, planes: usize) -> Self {
        RunningWinner {
            pixels: vec![PixelWinner::EMPTY; pixels],
            planes,
            next_plane: 0,
        }
    }

    /// Folds the costs of planes next..next+k (plane-major, `costs.len() = k·pixels`).
    pub fn fold(&mut self, costs: &[f32]) {
        let n = self.pixels.len();
        if n == 0 {
            return;
        }
        let k = costs.len() / n;
        assert_eq!(costs.len(), k * n, "RunningWinner::fold: partial plane");
        assert!(
            self.next_plane + k <= self.planes,
            "RunningWinner::fold: more planes than announced"
        );
        let first = self.next_plane as u32;
        const CHUNK: usize = 4096;
        self.pixels.par_chunks_mut(CHUNK).enumerate().for_each(|(ci, chunk)| {
            let start = ci * CHUNK;
            for j in 0..k {
                let plane = &costs[j * n + start..j * n + start + chunk.len()];
                for (px, &c) in chunk.iter_mut().zip(plane) {
                    px.fold(first + j as u32, c);
                }
            }
        });
        self.next_plane += k;
    }

    /// The winner per pixel; `subpixel` refines the plane index with the parabola.
    pub fn finish(self, subpixel: bool) -> WinnerMaps {
        let last = self.planes.saturating_sub(1) as u32;
        let n = self.pixels.len();
        let mut maps = WinnerMaps {
            plane: vec![f32::NAN; n],
            cost: vec![f32::INFINITY; n],
            confidence: vec![0.0; n],
            distinctiveness: vec![0.0; n],
        };
        for (i, px) in self.pixels.iter().enumerate() {
            if px.best_plane == NONE {
                continue;
            }
            let offset = if subpixel && px.best_plane > 0 && px.best_plane < last {
                parabola_offset(px.before, px.best, px.after)
            } else {
                0.0
            };
            maps.plane[i] = px.best_plane as f32 + offset;
            maps.cost[i] = px.best;
            maps.confidence[i] = peak_ratio(px.best, px.second);
            // The last plane closes against nothing above it.
            let mut px = *px;
            px.close_previous(self.planes as u32, f32::INFINITY);
            debug_assert!(px.minimum == px.best);
            maps.distinctiveness[i] = distinctiveness(px.best, px.second_minimum, px.sum / px.scored as f32);
        }
        // Why not the distinctiveness everywhere: for ZNCC 5×5 the peak ratio ranks pixels
        // better (bad-2 among the 50 % most confident, Middlebury 2006 view 1: Wood1 0.37 vs
        // 1.94 %, Plastic 22.69 vs 31.12, Midd1 14.30 vs 17.60, Cloth1 0.03 vs 0.69; Lampshade2
        // 3.20 vs 2.58). For the learned margin it is the working one (Wood1, box 5: 6.72 % of
        // all pixels → 1.74 among the most distinctive half).
        if maps.cost.iter().any(|&c| c < 0.0) {
            maps.confidence.clone_from(&maps.distinctiveness);
        }
        maps
    }
}

/// 1 − c₁/c₂ clipped to [0, 1] (1 when there is no second score or c₂ = 0 = c₁).
#[inline]
pub fn peak_ratio(best: f32, second: f32) -> f32 {
    if !second.is_finite() {
        return 1.0;
    }
    if second <= 0.0 {
        return if best < second { 1.0 } else { 0.0 };
    }
    (1.0 - best / second).clamp(0.0, 1.0)
}

/// (c₂ₘ − c₁)/(c̄ − c₁) clipped to [0, 1]: 0 when every scored plane costs the same (or
/// only one is scored), else 1 when the curve has no second local minimum.
#[inline]
pub fn distinctiveness(best: f32, second: f32, mean: f32) -> f32 {
    let spread = mean - best;
    // NaN (no scored plane) or ≤ 0 (a flat curve): nothing distinguishes the winner.
    if spread.is_nan() || spread <= 0.0 {
        return 0.0;
    }
    if !second.is_finite() {
        return 1.0;
    }
    ((second - best) / spread).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Brute force over the whole cost curve of one pixel.
    fn reference(curve: &[f32]) -> (usize, f32, f32) {
        let (b, &best) = curve
            .iter()
            .enumerate()
            .filter(|(_, c)| c.is_finite())
            .min_by(|a, b| a.1.total_cmp(b.1).then(a.0.cmp(&b.0)))
            .unwrap();
        let second = curve
            .iter()
            .enumerate()
            .filter(|(i, _)| i.abs_diff(b) > 1)
            .map(|(_, &c)| c)
            .fold(f32::INFINITY, f32::min);
        (b, best, second)
    }

    #[test]
    fn streaming_winner_equals_brute_force_in_any_chunking() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (pixels, planes) = (37, 23);
        let mut vol = vec![0.0f32; pixels * planes];
        for v in vol.iter_mut() {
            *v = if rng.random_bool(0.1) {
                f32::INFINITY
            } else {
                rng.random_range(0.0..1.0)
            };
        }
        for chunk in [1, 2, 5, 23] {
            let mut w = RunningWinner::new(pixels, planes);
            let mut p = 0;
            while p < planes {
                let k = chunk.min(planes - p);
                w.fold(&vol[p * pixels..(p + k) * pixels]);
                p += k;
            }
            let maps = w.finish(true);
            for i in 0..pixels {
                let curve: Vec<f32> = (0..planes).map(|p| vol[p * pixels + i]).collect();
                let (b, best, second) = reference(&curve);
                assert_eq!(maps.cost[i], best);
                let before = if b > 0 { curve[b - 1] } else { f32::INFINITY };
                let after = if b + 1 < planes { curve[b + 1] } else { f32::INFINITY };
                let off = if b > 0 && b + 1 < planes {
                    parabola_offset(before, best, after)
                } else {
                    0.0
                };
                assert!(
                    (maps.plane[i] - (b as f32 + off)).abs() < 1e-6,
                    "pixel {i} chunk {chunk}"
                );
                assert!((maps.confidence[i] - peak_ratio(best, second)).abs() < 1e-6);
                let finite: Vec<f32> = curve.iter().copied().filter(|c| c.is_finite()).collect();
                let mean = finite.iter().sum::<f32>() / finite.len() as f32;
                let at = |q: isize| {
                    if q < 0 {
                        f32::INFINITY
                    } else {
                        curve.get(q as usize).copied().unwrap_or(f32::INFINITY)
                    }
                };
                let mut minima: Vec<f32> = (0..planes as isize)
                    .filter(|&q| at(q).is_finite() && (q == 0 || at(q) < at(q - 1)) && at(q) <= at(q + 1))
                    .map(at)
                    .collect();
                minima.sort_by(f32::total_cmp);
                assert_eq!(minima[0], best);
                let second_minimum = minima.get(1).copied().unwrap_or(f32::INFINITY);
                let expected = distinctiveness(best, second_minimum, mean);
                assert!((maps.distinctiveness[i] - expected).abs() < 1e-5, "pixel {i}");
            }
        }
    }

    #[test]
    fn pixel_without_scores_has_no_plane() {
        let mut w = RunningWinner::new(1, 3);
        w.fold(&[f32::INFINITY, f32::NAN, f32::INFINITY]);
        let m = w.finish(true);
        assert!(m.plane[0].is_nan() && m.confidence[0] == 0.0);
    }

    #[test]
    fn ambiguous_curve_has_low_confidence_and_unique_high() {
        let mut w = RunningWinner::new(2, 6);
        // pixel 0: two equal minima far apart; pixel 1: one sharp minimum.
        let curves = [[0.9, 0.2, 0.9, 0.9, 0.2, 0.9], [0.9, 0.9, 0.1, 0.5, 0.9, 0.9]];
        let vol: Vec<f32> = (0..6).flat_map(|p| [curves[0][p], curves[1][p]]).collect();
        w.fold(&vol);
        let m = w.finish(false);
        assert_eq!(m.plane[0], 1.0);
        assert!(m.confidence[0] < 1e-6);
        assert_eq!(m.plane[1], 2.0);
        assert!((m.confidence[1] - (1.0 - 0.1 / 0.9)).abs() < 1e-6);
    }

    #[test]
    fn distinctiveness_ignores_shift_and_scale_of_the_costs() {
        let curve = [0.9f32, 0.2, 0.3, 0.9, 0.5, 0.8, 0.9];
        let run = |a: f32, b: f32| {
            let mut w = RunningWinner::new(1, curve.len());
            let vol: Vec<f32> = curve.iter().map(|c| a * c + b).collect();
            w.fold(&vol);
            w.finish(false).distinctiveness[0]
        };
        let d = run(1.0, 0.0);
        // c₁ = 0.2 (plane 1), c₂ₘ = 0.5 (plane 4, the other local minimum; plane 2's 0.3 is
        // the winner's slope), c̄ = 4.5/7.
        let expected = (0.5 - 0.2) / (4.5 / 7.0 - 0.2);
        assert!((d - expected).abs() < 1e-5, "{d} vs {expected}");
        assert!((run(3.0, -5.0) - d).abs() < 1e-5);
        // Flat curve: nothing distinguishes the winner.
        let mut w = RunningWinner::new(1, 4);
        w.fold(&[-1.0; 4]);
        assert_eq!(w.finish(false).distinctiveness[0], 0.0);
    }

    #[test]
    fn signed_costs_get_the_distinctiveness_as_confidence() {
        // The same two curves, shifted below zero: the peak ratio would clip to 1 for both.
        let curves = [[0.9f32, 0.2, 0.9, 0.25, 0.9], [0.9, 0.1, 0.9, 0.9, 0.9]];
        let fold = |shift: f32| {
            let mut w = RunningWinner::new(2, 5);
            let vol: Vec<f32> = (0..5).flat_map(|p| curves.iter().map(move |c| c[p] + shift)).collect();
            w.fold(&vol);
            w.finish(false)
        };
        let (plain, signed) = (fold(0.0), fold(-1.0));
        assert_eq!(plain.confidence[0], peak_ratio(0.2, 0.25));
        assert_eq!(signed.confidence, signed.distinctiveness);
        // Pixel 0: runner-up 0.05 above the winner, the mean 0.43 above: 0.116.
        assert!(
            (signed.confidence[0] - 0.05 / 0.43).abs() < 1e-4,
            "{:?}",
            signed.confidence
        );
        assert_eq!(signed.confidence[1], 1.0);
    }

    /// `refine_on` moves a plane to the raw curve's best within the radius, fits the parabola
    /// there, skips unscored planes, and leaves the cost, the confidences and empty pixels.
    #[test]
    fn refine_on_takes_the_raw_best_within_the_radius() {
        let (n, d) = (3, 10);
        // Pixel 0: raw minimum at 6 (two planes from SGM's 4), a lower one at 9 (too far);
        // pixel 1: raw minimum at 4 itself, plane 3 unscored; pixel 2: no winner.
        let mut volume = vec![1.0f32; n * d];
        volume[6 * n] = 0.2;
        volume[5 * n] = 0.5;
        volume[7 * n] = 0.4;
        volume[9 * n] = 0.0;
        volume[4 * n + 1] = 0.3;
        volume[3 * n + 1] = f32::INFINITY;
        let mut maps = WinnerMaps {
            plane: vec![4.0, 4.0, f32::NAN],
            cost: vec![-1.0, -2.0, f32::INFINITY],
            confidence: vec![0.7, 0.8, 0.0],
            distinctiveness: vec![0.6, 0.5, 0.0],
        };
        let mut one = maps.clone();
        one.refine_on(&volume, 1, false);
        assert_eq!(one.plane[0], 5.0);
        maps.refine_on(&volume, 2, true);
        assert!((maps.plane[0] - (6.0 + parabola_offset(0.5, 0.2, 0.4))).abs() < 1e-6);
        assert!(maps.plane[0] > 6.0);
        // Plane 3's +∞ makes the parabola flat: no offset.
        assert_eq!(maps.plane[1], 4.0);
        assert!(maps.plane[2].is_nan());
        assert_eq!(
            (maps.cost[0], maps.confidence[0], maps.distinctiveness[1]),
            (-1.0, 0.7, 0.5)
        );
    }
}
