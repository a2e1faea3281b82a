//! Semi-global matching over the sweep's cost volume (Hirschmüller, "Stereo processing by
//! semiglobal matching and mutual information", TPAMI 2008), beyond the paper: each pixel's
//! cost curve is replaced by the sum over 8 image directions r of
//!
//!   L_r(p, d) = C(p, d) + min(L_r(p−r, d), L_r(p−r, d±1) + P1, min_k L_r(p−r, k) + P2) − min_k L_r(p−r, k)
//!
//! so a depth is cheap where its neighbours along every direction agree (±1 plane costs P1, a
//! jump P2). Why: winner-take-all on a filtered cost is only as good as the filter's window
//! lets it be on the walls and floors of indoor video, where no window holds texture; SGM
//! carries the evidence along whole scanlines instead. The planes are uniform in inverse depth,
//! so a slanted plane's neighbour is ±1 plane away where its inverse depth changes by less than
//! a plane per pixel.
//!
//! P1 and P2 are given in units of the volume's contrast: the median over pixels of (mean − min)
//! of the pixel's scored costs. So one setting means the same for 1 − ZNCC and the learned
//! cost, whose scales differ. With an edge scale T > 0, P2 on a step from q to p is
//! max(P1, P2 / (1 + |I(p) − I(q)| / T)) (grey levels of the reference): depth jumps are cheaper
//! across grey-level edges, as in Hirschmüller's intensity-adaptive P2.
//!
//! Unscored costs (+∞: the network's border band, `--prune`'s planes) stay unscored: a pixel
//! with no score restarts every path through it, and an unscored plane of a scored pixel takes
//! the pixel's highest scored cost inside the recursion and +∞ in the result.

use crate::error::{Error, Result};
use rayon::prelude::*;
use std::str::FromStr;

/// The 8 path directions (dx, dy).
const PATHS: [(isize, isize); 8] = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)];

/// `--sgm P1,P2[,T][,refine:R]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sgm {
    /// Penalty of a ±1-plane step, in units of the volume's contrast.
    pub p1: f32,
    /// Penalty of a larger jump, same unit (≥ P1).
    pub p2: f32,
    /// Edge scale of the adaptive P2 in grey levels; 0 = constant P2.
    pub edge: f32,
    /// `refine:R`: SGM picks the basin, the unaggregated costs the depth in it — the pixel's
    /// plane is the best unaggregated cost within R planes of SGM's winner, and the parabola
    /// is fitted to the unaggregated costs. Why: on textured surfaces SGM's sum of paths
    /// flattens the curve's minimum towards the neighbours' planes (Cloth1 at v1: bad-1 4.5 →
    /// 8.7 % with SGM, bad-4 almost unchanged), while the data alone already has it right.
    pub refine: Option<u32>,
}

impl FromStr for Sgm {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let bad = |why: &str| {
            Error::config(format!(
                "--sgm '{s}': {why}; expected P1,P2 or P1,P2,T, optionally followed by ',refine:R' (penalties in units of the cost volume's contrast, 0 ≤ P1 ≤ P2; T ≥ 0 grey levels, 0 = constant P2; refine:R: the depth is the unaggregated costs' best plane within R planes of SGM's winner)"
            ))
        };
        let mut tokens: Vec<&str> = s.split(',').map(str::trim).collect();
        let mut refine = None;
        if let Some(r) = tokens.last().and_then(|t| t.strip_prefix("refine:")) {
            refine = Some(
                r.parse::<u32>()
                    .map_err(|_| bad("refine:R needs a whole number of planes"))?,
            );
            tokens.pop();
        }
        let parts: Vec<f32> = tokens
            .iter()
            .map(|p| p.parse::<f32>().map_err(|_| bad("not a number")))
            .collect::<Result<_>>()?;
        let (p1, p2, edge) = match parts[..] {
            [p1, p2] => (p1, p2, 0.0),
            [p1, p2, t] => (p1, p2, t),
            _ => return Err(bad("two or three numbers needed")),
        };
        if !(p1.is_finite() && p2.is_finite() && edge.is_finite()) || p1 < 0.0 || p2 < p1 || edge < 0.0 {
            return Err(bad("out of range"));
        }
        Ok(Sgm { p1, p2, edge, refine })
    }
}

/// `--sgm`'s value: a setting, or `off` (no SGM, e.g. to turn off a preset's).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SgmFlag(pub Option<Sgm>);

impl FromStr for SgmFlag {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        if s.eq_ignore_ascii_case("off") {
            return Ok(SgmFlag(None));
        }
        s.parse().map(|sgm| SgmFlag(Some(sgm)))
    }
}

impl std::fmt::Display for Sgm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // f32's Display is the shortest text that reads back the same (0.3, not 0.30000001…).
        write!(f, "{},{}", self.p1, self.p2)?;
        if self.edge > 0.0 {
            write!(f, ",{}", self.edge)?;
        }
        if let Some(r) = self.refine {
            write!(f, ",refine:{r}")?;
        }
        Ok(())
    }
}

/// Bytes [`Sgm::aggregate`] holds beside its input for a `pixels` × `planes` volume on `threads`
/// rayon threads: the pixel-major copy (which then takes the output) and a sum per worker (one
/// worker per group of paths: at most 8; each also holds two image rows of its path, not
/// counted).
pub fn working_bytes(pixels: usize, planes: usize, threads: usize) -> u64 {
    let workers = threads.clamp(1, PATHS.len()) as u64;
    (pixels as u64) * (planes as u64) * 4 * (1 + workers)
}

impl Sgm {
    /// The aggregated volume of `volume` (plane-major, [planes][W·H]), same layout; `guide` is
    /// the reference's grey image (W·H).
    pub fn aggregate(&self, volume: &[f32], guide: &[f32], width: usize, height: usize) -> Vec<f32> {
        let pixels = width * height;
        if pixels == 0 || volume.is_empty() {
            return volume.to_vec();
        }
        let planes = volume.len() / pixels;
        // Pixel-major copy, +∞ replaced by the pixel's highest scored cost.  // [W·H, D]
        let mut costs = vec![0f32; pixels * planes];
        let mut scored = vec![false; pixels];
        let mut contrasts = Vec::with_capacity(pixels);
        costs
            .par_chunks_mut(planes)
            .zip(scored.par_iter_mut())
            .enumerate()
            .map(|(p, (curve, ok))| {
                let (mut lo, mut hi, mut sum, mut n) = (f32::INFINITY, f32::NEG_INFINITY, 0f64, 0usize);
                for (k, c) in curve.iter_mut().enumerate() {
                    *c = volume[k * pixels + p];
                    if c.is_finite() {
                        lo = lo.min(*c);
                        hi = hi.max(*c);
                        sum += *c as f64;
                        n += 1;
                    }
                }
                if n == 0 {
                    return None;
                }
                *ok = true;
                for c in curve.iter_mut().filter(|c| !c.is_finite()) {
                    *c = hi;
                }
                Some((sum / n as f64) as f32 - lo)
            })
            .collect_into_vec(&mut contrasts);
        let mut contrasts: Vec<f32> = contrasts.into_iter().flatten().collect();
        if contrasts.is_empty() {
            return volume.to_vec();
        }
        let mid = contrasts.len() / 2;
        let contrast = *contrasts.select_nth_unstable_by(mid, f32::total_cmp).1;
        if !(contrast.is_finite() && contrast > 0.0) {
            // Flat costs: nothing to regularise.
            return volume.to_vec();
        }
        let penalties = Penalties {
            p1: self.p1 * contrast,
            p2: self.p2 * contrast,
            edge: self.edge,
        };
        // The 8 paths in as many groups as there are workers, each group summed on its own.
        let workers = rayon::current_num_threads().clamp(1, PATHS.len());
        let groups: Vec<Vec<(isize, isize)>> = (0..workers)
            .map(|g| PATHS.iter().copied().skip(g).step_by(workers).collect())
            .collect();
        let sums: Vec<Vec<f32>> = groups
            .par_iter()
            .map(|paths| {
                let mut sum = vec![0f32; pixels * planes];
                let mut rows = [vec![0f32; width * planes], vec![0f32; width * planes]];
                let grid = Grid { width, height, planes };
                for &direction in paths {
                    grid.add_path(direction, &costs, &scored, guide, penalties, &mut rows, &mut sum);
                }
                sum
            })
            .collect();
        // The pixel-major copy is read no more: its memory takes the result.  // [D, W·H]
        let mut out = costs;
        out.par_chunks_mut(pixels).enumerate().for_each(|(k, plane)| {
            for (p, o) in plane.iter_mut().enumerate() {
                *o = if volume[k * pixels + p].is_finite() {
                    sums.iter().map(|s| s[p * planes + k]).sum()
                } else {
                    f32::INFINITY
                };
            }
        });
        out
    }
}

#[derive(Clone, Copy)]
struct Penalties {
    p1: f32,
    p2: f32,
    edge: f32,
}

impl Penalties {
    /// P2 on a step between grey levels `a` and `b`.
    #[inline]
    fn p2(&self, a: f32, b: f32) -> f32 {
        if self.edge > 0.0 {
            (self.p2 / (1.0 + (a - b).abs() / self.edge)).max(self.p1)
        } else {
            self.p2
        }
    }
}

struct Grid {
    width: usize,
    height: usize,
    planes: usize,
}

impl Grid {
    /// Adds L_r for the direction (dx, dy) into `sum` (pixel-major, as `costs`): rows in the
    /// direction's y order, pixels in its x order, so every predecessor p − r comes first. Only
    /// two rows of L_r are held: a predecessor lies in the row before (dy ≠ 0) or earlier in the
    /// same row (dy = 0).
    #[allow(clippy::too_many_arguments)]
    fn add_path(
        &self,
        (dx, dy): (isize, isize),
        costs: &[f32],
        scored: &[bool],
        guide: &[f32],
        penalties: Penalties,
        rows: &mut [Vec<f32>; 2],
        sum: &mut [f32],
    ) {
        let (w, h, d) = (self.width as isize, self.height as isize, self.planes);
        let ys: Vec<isize> = if dy >= 0 {
            (0..h).collect()
        } else {
            (0..h).rev().collect()
        };
        let xs: Vec<isize> = if dx >= 0 {
            (0..w).collect()
        } else {
            (0..w).rev().collect()
        };
        for &y in &ys {
            let [before, current] = rows;
            for &x in &xs {
                let p = (y * w + x) as usize;
                let (qx, qy) = (x - dx, y - dy);
                let q = (qx >= 0 && qx < w && qy >= 0 && qy < h)
                    .then(|| (qy * w + qx) as usize)
                    .filter(|&q| scored[q] && scored[p]);
                let c = &costs[p * d..(p + 1) * d];
                let at = x as usize * d;
                let Some(q) = q else {
                    // No predecessor (the image border, an unscored pixel): the path starts here.
                    current[at..at + d].copy_from_slice(c);
                    sum[p * d..(p + 1) * d].iter_mut().zip(c).for_each(|(s, l)| *s += l);
                    continue;
                };
                let from = qx as usize * d;
                // The predecessor's curve: the row before, or this row (split off this pixel's).
                let (prev, here): (&[f32], &mut [f32]) = if dy != 0 {
                    (&before[from..from + d], &mut current[at..at + d])
                } else if from < at {
                    let (a, b) = current.split_at_mut(at);
                    (&a[from..from + d], &mut b[..d])
                } else {
                    let (a, b) = current.split_at_mut(from);
                    (&b[..d], &mut a[at..at + d])
                };
                let m = prev.iter().copied().fold(f32::INFINITY, f32::min);
                let jump = m + penalties.p2(guide[p], guide[q]);
                let p1 = penalties.p1;
                for k in 0..d {
                    let mut v = prev[k].min(jump);
                    if k > 0 {
                        v = v.min(prev[k - 1] + p1);
                    }
                    if k + 1 < d {
                        v = v.min(prev[k + 1] + p1);
                    }
                    here[k] = c[k] + v - m;
                }
                sum[p * d..(p + 1) * d]
                    .iter_mut()
                    .zip(&*here)
                    .for_each(|(s, l)| *s += l);
            }
            rows.swap(0, 1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints() {
        let s: Sgm = "0.5,4".parse().unwrap();
        assert_eq!((s.p1, s.p2, s.edge), (0.5, 4.0, 0.0));
        assert_eq!(s.to_string(), "0.5,4");
        let s: Sgm = "0.5,4,8".parse().unwrap();
        assert_eq!(s.to_string(), "0.5,4,8");
        assert_eq!("0.3,3".parse::<Sgm>().unwrap().to_string(), "0.3,3");
        let s: Sgm = "0.3,3,16,refine:2".parse().unwrap();
        assert_eq!((s.edge, s.refine), (16.0, Some(2)));
        assert_eq!(s.to_string(), "0.3,3,16,refine:2");
        assert_eq!("0.3,3,refine:0".parse::<Sgm>().unwrap().to_string(), "0.3,3,refine:0");
        assert!("0.3,3,16".parse::<Sgm>().unwrap().refine.is_none());
        for bad in [
            "",
            "1",
            "2,1",
            "1,2,3,4",
            "a,b",
            "-1,2",
            "1,inf",
            "refine:1",
            "1,refine:1",
            "1,2,refine:",
            "1,2,refine:-1",
            "1,2,refine:1.5",
            "1,2,refine:1,refine:2",
            "1,2,refine:1,3",
        ] {
            assert!(bad.parse::<Sgm>().is_err(), "{bad}");
        }
        assert_eq!("off".parse::<SgmFlag>().unwrap(), SgmFlag(None));
        assert_eq!("1,10".parse::<SgmFlag>().unwrap().0.unwrap().to_string(), "1,10");
        assert!("of".parse::<SgmFlag>().is_err());
    }

    /// The aggregation against the recursion written out naively, per path, on random costs
    /// with an unscored pixel and an unscored plane.
    #[test]
    fn matches_the_recursion_written_out() {
        let (w, h, d) = (7usize, 5usize, 6usize);
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f32) / (1u64 << 31) as f32
        };
        let n = w * h;
        let mut volume: Vec<f32> = (0..n * d).map(|_| rnd()).collect();
        let guide: Vec<f32> = (0..n).map(|_| 255.0 * rnd()).collect();
        for k in 0..d {
            volume[k * n + 8] = f32::INFINITY; // pixel 8 unscored
        }
        volume[3 * n + 20] = f32::INFINITY; // one plane of pixel 20
        let sgm = Sgm {
            p1: 0.1,
            p2: 0.4,
            edge: 16.0,
            refine: None,
        };
        let out = sgm.aggregate(&volume, &guide, w, h);
        // The contrast as aggregate defines it.
        let mut contrasts: Vec<f32> = (0..n)
            .filter_map(|p| {
                let c: Vec<f32> = (0..d).map(|k| volume[k * n + p]).filter(|c| c.is_finite()).collect();
                (!c.is_empty())
                    .then(|| c.iter().sum::<f32>() / c.len() as f32 - c.iter().copied().fold(f32::INFINITY, f32::min))
            })
            .collect();
        contrasts.sort_by(f32::total_cmp);
        let contrast = contrasts[contrasts.len() / 2];
        let (p1, p2) = (sgm.p1 * contrast, sgm.p2 * contrast);
        let cost = |p: usize, k: usize| {
            let c = volume[k * n + p];
            if c.is_finite() {
                c
            } else {
                (0..d)
                    .map(|j| volume[j * n + p])
                    .filter(|c| c.is_finite())
                    .fold(f32::NEG_INFINITY, f32::max)
            }
        };
        let scored = |p: usize| (0..d).any(|k| volume[k * n + p].is_finite());
        let mut expected = vec![0f32; n * d];
        for &(dx, dy) in &PATHS {
            // L by memoised recursion from each pixel back along -r.
            let mut l: Vec<Option<Vec<f32>>> = vec![None; n];
            #[allow(clippy::too_many_arguments)] // the recursion's whole state, spelled out
            fn walk(
                x: isize,
                y: isize,
                dx: isize,
                dy: isize,
                w: isize,
                h: isize,
                d: usize,
                l: &mut Vec<Option<Vec<f32>>>,
                cost: &dyn Fn(usize, usize) -> f32,
                scored: &dyn Fn(usize) -> bool,
                guide: &[f32],
                p1: f32,
                p2: f32,
                edge: f32,
            ) -> Vec<f32> {
                let p = (y * w + x) as usize;
                if let Some(v) = &l[p] {
                    return v.clone();
                }
                let (qx, qy) = (x - dx, y - dy);
                let c: Vec<f32> = (0..d).map(|k| cost(p, k)).collect();
                let inside = qx >= 0 && qx < w && qy >= 0 && qy < h;
                let v = if !inside || !scored(p) || !scored((qy * w + qx) as usize) {
                    c
                } else {
                    let q = (qy * w + qx) as usize;
                    let prev = walk(qx, qy, dx, dy, w, h, d, l, cost, scored, guide, p1, p2, edge);
                    let m = prev.iter().copied().fold(f32::INFINITY, f32::min);
                    let big = (p2 / (1.0 + (guide[p] - guide[q]).abs() / edge)).max(p1);
                    (0..d)
                        .map(|k| {
                            let mut v = prev[k].min(m + big);
                            if k > 0 {
                                v = v.min(prev[k - 1] + p1);
                            }
                            if k + 1 < d {
                                v = v.min(prev[k + 1] + p1);
                            }
                            c[k] + v - m
                        })
                        .collect()
                };
                l[p] = Some(v.clone());
                v
            }
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let v = walk(
                        x, y, dx, dy, w as isize, h as isize, d, &mut l, &cost, &scored, &guide, p1, p2, sgm.edge,
                    );
                    let p = (y * w as isize + x) as usize;
                    for k in 0..d {
                        expected[k * n + p] += v[k];
                    }
                }
            }
        }
        for i in 0..n * d {
            if volume[i].is_finite() {
                assert!(
                    (out[i] - expected[i]).abs() < 1e-4,
                    "{i}: {} against {}",
                    out[i],
                    expected[i]
                );
            } else {
                assert!(out[i].is_infinite(), "{i}");
            }
        }
    }

    /// A row of pixels that all prefer plane 2, but one noisy pixel prefers plane 6 slightly:
    /// the aggregation pulls it back, and unscored entries stay +∞.
    #[test]
    fn a_noisy_pixel_follows_its_neighbours() {
        let (w, h, d) = (9, 5, 8);
        let mut volume = vec![1.0f32; w * h * d];
        for p in 0..w * h {
            volume[2 * w * h + p] = 0.0;
        }
        let noisy = 2 * w + 4;
        volume[2 * w * h + noisy] = 1.0;
        volume[6 * w * h + noisy] = 0.5;
        volume[7 * w * h] = f32::INFINITY;
        let guide = vec![100.0f32; w * h];
        let out = Sgm {
            p1: 0.2,
            p2: 1.0,
            edge: 0.0,
            refine: None,
        }
        .aggregate(&volume, &guide, w, h);
        let best = |v: &[f32], p: usize| {
            (0..d)
                .min_by(|&a, &b| v[a * w * h + p].total_cmp(&v[b * w * h + p]))
                .unwrap()
        };
        assert_eq!(best(&volume, noisy), 6);
        assert_eq!(best(&out, noisy), 2);
        assert!(out[7 * w * h].is_infinite());
        assert!(out.iter().filter(|v| v.is_finite()).count() == w * h * d - 1);
    }
}
