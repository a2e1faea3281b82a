//! Beyond the paper: a two-scale cost, `fine + weight · up(coarse)`, where `coarse` is the same
//! cost on the views resampled by `scale` (0.5: half the resolution of the sweep) and `up`
//! resamples it back to the reference's pixels, bilinearly (`--coarse-weight W`).
//!
//! Why: the network sees an 11×11 window. On low-texture video (SUN3D) that is too little
//! evidence, and a classic ZNCC with a 15×15 window beats it; the same network on a half-size
//! image sees twice as far without retraining, while the fine term keeps the detail. The sum
//! is taken per pixel and plane before the sweep's cost filter, like [`crate::sweep::blend`];
//! `mpsim infer` puts it inside a `--blend-zncc` blend (only the similarity's own cost gets a
//! coarse copy). Measured on the validation frames it did not help (docs/results.md, "A coarser second
//! pass"), so no preset uses it.
//!
//! The coarse volume (planes × W/2 × H/2 costs) is scored whole in [`PlaneCost::prepare`],
//! because the resampled views it is scored on live only there; at 0.5 it is a quarter of the
//! fine sweep's pixels, and a quarter of its memory if it were held whole.

use crate::error::{Error, Result};
use crate::scene::View;
use crate::sweep::cost::{PlaneCost, PreparedCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;
use rayon::prelude::*;
use std::ops::Range;

/// `cost + weight · up(cost on the views resampled by scale)`, plane by plane.
pub struct MultiScaleCost {
    cost: Box<dyn PlaneCost>,
    scale: f64,
    weight: f32,
}

impl MultiScaleCost {
    /// Fails unless `0 < scale < 1` and `weight` is finite and positive ([`check_coarse`]).
    pub fn new(cost: Box<dyn PlaneCost>, scale: f64, weight: f32) -> Result<Self> {
        check_coarse(scale, weight)?;
        Ok(MultiScaleCost { cost, scale, weight })
    }
}

/// `--coarse-scale` and `--coarse-weight` as [`MultiScaleCost::new`] takes them: `0 < scale < 1`
/// (the coarse term is coarser), `weight` finite and positive (0 would be the fine term alone:
/// leave the option out instead).
pub fn check_coarse(scale: f64, weight: f32) -> Result<()> {
    if !(scale.is_finite() && scale > 0.0 && scale < 1.0) {
        return Err(Error::config(format!(
            "--coarse-scale must lie strictly between 0 and 1 (0.5 = half the resolution), got {scale}"
        )));
    }
    if !(weight.is_finite() && weight > 0.0) {
        return Err(Error::config(format!(
            "--coarse-weight must be a positive number, got {weight}"
        )));
    }
    Ok(())
}

/// Every plane's costs of `cost` on `views`, plane-major ([planes, W·H]).
fn score_volume(cost: &dyn PlaneCost, views: &SweepViews, planes: &DepthPlanes) -> Result<Vec<f32>> {
    let reference = &views.reference.image;
    let pixels = reference.width * reference.height;
    let prepared = cost.prepare(views, planes)?;
    let mut volume = vec![0f32; planes.len() * pixels]; // [planes, w·h]
    if pixels == 0 {
        return Ok(volume);
    }
    let per_call = cost.planes_per_call().max(1);
    let calls = volume.chunks_mut(per_call * pixels).enumerate();
    let score = |(i, out): (usize, &mut [f32])| {
        let first = i * per_call;
        prepared.cost_planes(first..first + out.len() / pixels, out)
    };
    if cost.concurrent_calls() {
        calls.par_bridge().try_for_each(score)?;
    } else {
        calls.into_iter().try_for_each(score)?;
    }
    Ok(volume)
}

/// One axis of the bilinear resampling from `coarse` to `fine` samples (pixel-centre
/// convention, as [`crate::camera::Camera::scaled`]): per fine index, the two coarse indices
/// and the second one's weight.
fn taps(fine: usize, coarse: usize) -> Vec<(usize, usize, f32)> {
    let s = coarse as f64 / fine as f64;
    let last = coarse.saturating_sub(1) as f64;
    (0..fine)
        .map(|x| {
            let c = ((x as f64 + 0.5) * s - 0.5).clamp(0.0, last);
            let i0 = c.floor() as usize;
            let i1 = (i0 + 1).min(coarse - 1);
            (i0, i1, (c - i0 as f64) as f32)
        })
        .collect()
}

impl PlaneCost for MultiScaleCost {
    fn name(&self) -> String {
        let cost = self.cost.name();
        format!("{cost}+{}·{}×({cost})", self.weight, self.scale)
    }

    fn planes_per_call(&self) -> usize {
        self.cost.planes_per_call()
    }

    fn concurrent_calls(&self) -> bool {
        self.cost.concurrent_calls()
    }

    fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, planes: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
        let fine = self.cost.prepare(views, planes)?;
        let reference = views.reference.scaled(self.scale);
        let sources: Vec<View> = views.sources.iter().map(|v| v.scaled(self.scale)).collect();
        let (cw, ch) = (reference.image.width, reference.image.height);
        let coarse_views = SweepViews {
            reference: &reference,
            sources: sources.iter().collect(),
        };
        let mut volume = score_volume(self.cost.as_ref(), &coarse_views, planes)?; // [planes, cw·ch]
        // A coarse pixel no plane scored (the network's border band, twice as wide here as at
        // full size) adds nothing, so the fine term decides there alone.
        let coarse_pixels = cw * ch;
        let mut scored = vec![false; coarse_pixels];
        for plane in volume.chunks_exact(coarse_pixels.max(1)) {
            scored.iter_mut().zip(plane).for_each(|(s, c)| *s |= c.is_finite());
        }
        for plane in volume.chunks_exact_mut(coarse_pixels.max(1)) {
            plane
                .iter_mut()
                .zip(&scored)
                .filter(|(_, s)| !**s)
                .for_each(|(c, _)| *c = 0.0);
        }
        let (w, h) = (views.reference.image.width, views.reference.image.height);
        Ok(Box::new(PreparedMultiScale {
            fine,
            volume,
            coarse_width: cw,
            coarse_pixels,
            x_taps: taps(w, cw),
            y_taps: taps(h, ch),
            weight: self.weight,
        }))
    }
}

struct PreparedMultiScale<'a> {
    fine: Box<dyn PreparedCost + 'a>,
    /// The coarse costs of every plane.  // [planes, cw·ch]
    volume: Vec<f32>,
    coarse_width: usize,
    coarse_pixels: usize,
    x_taps: Vec<(usize, usize, f32)>,
    y_taps: Vec<(usize, usize, f32)>,
    weight: f32,
}

impl PreparedMultiScale<'_> {
    /// The coarse cost of `plane` at fine pixel (x, y): bilinear, or the nearest coarse
    /// sample where one of the four is unscored (+∞), so an unscored coarse sample removes
    /// the plane only where it is the nearest.
    fn coarse_at(&self, plane: &[f32], x: usize, y: usize) -> f32 {
        let (x0, x1, fx) = self.x_taps[x];
        let (y0, y1, fy) = self.y_taps[y];
        let cw = self.coarse_width;
        let (a, b, c, d) = (
            plane[y0 * cw + x0],
            plane[y0 * cw + x1],
            plane[y1 * cw + x0],
            plane[y1 * cw + x1],
        );
        if a.is_finite() && b.is_finite() && c.is_finite() && d.is_finite() {
            let top = a + fx * (b - a);
            let bottom = c + fx * (d - c);
            top + fy * (bottom - top)
        } else {
            let xn = if fx < 0.5 { x0 } else { x1 };
            let yn = if fy < 0.5 { y0 } else { y1 };
            plane[yn * cw + xn]
        }
    }
}

impl PreparedCost for PreparedMultiScale<'_> {
    fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()> {
        self.fine.cost_planes(planes.clone(), out)?;
        let (w, h) = (self.x_taps.len(), self.y_taps.len());
        let coarse_pixels = self.coarse_pixels;
        for (p, slice) in planes.zip(out.chunks_exact_mut(w * h)) {
            let plane = &self.volume[p * coarse_pixels..(p + 1) * coarse_pixels];
            slice.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
                for (x, o) in row.iter_mut().enumerate() {
                    // +∞ + finite stays +∞: a plane the fine term did not score stays unscored.
                    *o += self.weight * self.coarse_at(plane, x, y);
                }
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::DepthRange;

    /// A cost that is the reference's width plus the plane index at every pixel, +∞ on the
    /// planes from `unscored_from` on.
    struct WidthCost {
        unscored_from: usize,
    }
    impl PlaneCost for WidthCost {
        fn name(&self) -> String {
            "width".into()
        }
        fn prepare<'a>(&'a self, views: &'a SweepViews<'a>, _: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
            Ok(Box::new(PreparedWidth(views.reference.image.width, self.unscored_from)))
        }
    }
    struct PreparedWidth(usize, usize);
    impl PreparedCost for PreparedWidth {
        fn cost_planes(&self, planes: Range<usize>, out: &mut [f32]) -> Result<()> {
            let per = out.len() / planes.len();
            for (i, p) in planes.enumerate() {
                let v = if p >= self.1 {
                    f32::INFINITY
                } else {
                    (self.0 + p) as f32
                };
                out[i * per..(i + 1) * per].fill(v);
            }
            Ok(())
        }
    }

    #[test]
    fn adds_the_weighted_cost_of_the_resampled_views() {
        let reference = View::blank(8, 6);
        let views = SweepViews {
            reference: &reference,
            sources: vec![&reference],
        };
        let planes = DepthPlanes::new(DepthRange::new(1.0, 2.0).unwrap(), 4).unwrap();
        let cost = MultiScaleCost::new(Box::new(WidthCost { unscored_from: 3 }), 0.5, 0.5).unwrap();
        let mut out = vec![0f32; 4 * 48];
        cost.cost_planes(&views, &planes, 0..4, &mut out).unwrap();
        // plane p: (8 + p) + 0.5·(4 + p) on the 4×3 coarse views; plane 3 is unscored.
        for p in 0..3 {
            let want = (8 + p) as f32 + 0.5 * (4 + p) as f32;
            assert!(
                out[p * 48..(p + 1) * 48].iter().all(|&v| v == want),
                "plane {p}: {out:?}"
            );
        }
        assert!(out[3 * 48..].iter().all(|v| *v == f32::INFINITY));
        assert_eq!(cost.name(), "width+0.5·0.5×(width)");
    }

    #[test]
    fn a_coarse_pixel_no_plane_scored_adds_nothing() {
        struct Unscored;
        impl PlaneCost for Unscored {
            fn name(&self) -> String {
                "u".into()
            }
            fn prepare<'a>(&'a self, v: &'a SweepViews<'a>, _: &'a DepthPlanes) -> Result<Box<dyn PreparedCost + 'a>> {
                // Scored at full size only: the coarse views are narrower.
                Ok(Box::new(PreparedWidth(
                    v.reference.image.width,
                    if v.reference.image.width == 8 { 9 } else { 0 },
                )))
            }
        }
        let reference = View::blank(8, 6);
        let views = SweepViews {
            reference: &reference,
            sources: vec![&reference],
        };
        let planes = DepthPlanes::new(DepthRange::new(1.0, 2.0).unwrap(), 2).unwrap();
        let cost = MultiScaleCost::new(Box::new(Unscored), 0.5, 2.0).unwrap();
        let mut out = vec![0f32; 2 * 48];
        cost.cost_planes(&views, &planes, 0..2, &mut out).unwrap();
        assert!(
            out[..48].iter().all(|&v| v == 8.0) && out[48..].iter().all(|&v| v == 9.0),
            "{out:?}"
        );
    }

    #[test]
    fn resamples_bilinearly_with_pixel_centres() {
        // 4 fine samples from 2 coarse: centres at −0.25, 0.25, 0.75, 1.25 (clamped).
        assert_eq!(taps(4, 2), vec![(0, 1, 0.0), (0, 1, 0.25), (0, 1, 0.75), (1, 1, 0.0)]);
        assert_eq!(taps(3, 3), vec![(0, 1, 0.0), (1, 2, 0.0), (2, 2, 0.0)]);
    }

    #[test]
    fn refuses_a_scale_or_weight_out_of_range() {
        let cost = || Box::new(WidthCost { unscored_from: 9 }) as Box<dyn PlaneCost>;
        for s in [0.0, 1.0, 1.5, -0.5, f64::NAN] {
            let err = MultiScaleCost::new(cost(), s, 1.0).err().unwrap();
            assert!(err.to_string().contains("--coarse-scale"), "{err}");
        }
        for w in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            let err = MultiScaleCost::new(cost(), 0.5, w).err().unwrap();
            assert!(err.to_string().contains("--coarse-weight"), "{err}");
        }
    }
}
