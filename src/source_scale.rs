//! Source baseline alignment for posed video whose poses drift (`--align-sources`, beyond the
//! paper).
//!
//! On a drifting video the sources of one reference disagree about the scene's depth: each
//! (reference, source) pair is photo-consistent at its own depth scale. On SUN3D fragment-1
//! `mpsim check-gt` finds, for the sweep's own sources, factors like 1.08, 0.93, 1.25 and 0.93
//! for one reference (docs/results.md, "How far SUN3D's GT can be trusted"). A multi-view cost then has
//! no plane where all sources match. The pairwise mean of ZNCC still finds a blurred minimum
//! between them; the learned network, which fuses the sources' features before it scores, loses
//! more (docs/results.md, "Sources aligned to each other").
//!
//! The fix here needs no ground truth. One ZNCC sweep with every source (15×15, guided filter
//! 21×21 ε 256, the sweep's own planes) gives the reference a depth map D at the sources'
//! common scale. Each source's factor is the scale of D that warps it onto the reference best
//! (grey levels, gain-compensated, as `mpsim check-gt` fits the GT depth; a 1.25 % grid over
//! 1/1.6 … 1.6 with a parabola through the best three). The factors are normalised so that the
//! sources' median is 1, and each source's camera centre is moved along its baseline,
//! C′ = C_ref + (C − C_ref) / factor. A pair's depth scales with its baseline when the error is
//! in the translation's length, so after the move the sources agree with their median. The
//! orientations and intrinsics stay as they are, and so does the scene's depth scale (the
//! sources' median): nothing without ground truth can know it.
//!
//! Factors within ±3 % of 1 are left alone. On HoloLens, where `check-gt` finds the poses
//! agreeing within its 2.5 % step, the fits spread about ±2 % (validation frames 00180–00198),
//! and moving a source by that much is noise. Per-pixel 2-view depth maps were tried first as
//! the estimate (each source's median log ratio to the pixels' median over the pairs). On SUN3D
//! they agreed with `check-gt`, but on HoloLens they doubled its factors, e.g. 1.04 against
//! 1.00, and the moves cost 3.4 points on the HoloLens validation frames.

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::eval::depth_metrics::median;
use crate::scene::{Scene, View};
use crate::sweep::consensus::{Consensus, PairwiseConsensus};
use crate::sweep::cost::SweepViews;
use crate::sweep::depth_planes::DepthPlanes;
use crate::sweep::plane_sweep::{PlaneSweep, SweepOptions};
use crate::sweep::subpixel::parabola_offset_f64;
use crate::sweep::zncc::Zncc;

/// How the consensus sweep runs and which corrections are made.
#[derive(Clone, Debug)]
pub struct SourceScaleOptions {
    /// ZNCC window side of the consensus sweep.
    pub window: usize,
    /// Guided filter side and ε (grey levels²) on its costs.
    pub filter: usize,
    pub guided_eps: f32,
    /// The scan of each source's factor covers [1 / max_factor, max_factor]; a best factor at
    /// either end is implausible and the source keeps its pose.
    pub max_factor: f64,
    /// Factors within this of 1 (1.03: ±3 %) are left alone: that close, the fit is noise, not
    /// drift (module docs).
    pub min_correction: f64,
    /// Fewest pixels a source's best warp must rest on; with fewer it keeps its pose.
    pub min_pixels: usize,
}

impl Default for SourceScaleOptions {
    /// Window and filter: the classic configuration that the SUN3D validation frames
    /// (000955–000963) rank first (docs/results.md, "Sources aligned to each other").
    fn default() -> Self {
        SourceScaleOptions {
            window: 15,
            filter: 21,
            guided_eps: 256.0,
            max_factor: 1.6,
            min_correction: 1.03,
            min_pixels: 200,
        }
    }
}

impl SourceScaleOptions {
    pub fn validate(&self) -> Result<()> {
        if !(self.max_factor > 1.0125 && self.min_correction >= 1.0 && self.min_correction < self.max_factor) {
            return Err(Error::config(format!(
                "source alignment: need 1.0125 < max_factor and 1 ≤ min_correction < max_factor, got {} and {}",
                self.max_factor, self.min_correction
            )));
        }
        if self.window < 3 || self.filter < 1 || !(self.guided_eps.is_finite() && self.guided_eps > 0.0) {
            return Err(Error::config(
                "source alignment: window ≥ 3, filter ≥ 1 and ε > 0 needed",
            ));
        }
        Ok(())
    }
}

/// What [`estimate_source_scales`] found, per source in the sweep's order.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceScales {
    /// The factor each source's photo-consistent depth is off the sources' median (1: agrees,
    /// or no fit).
    pub factors: Vec<f64>,
    /// Pixels each source's best warp rests on.
    pub pixels: Vec<usize>,
    /// Whether the source's pose is moved by its factor ([`apply_source_scales`]): a fit, and
    /// further from 1 than `min_correction`.
    pub applied: Vec<bool>,
}

impl SourceScales {
    /// The factor source `k`'s baseline is divided by: its factor where applied, else 1.
    pub fn moved_by(&self, k: usize) -> f64 {
        if self.applied[k] { self.factors[k] } else { 1.0 }
    }
}

/// The depth-scale factor of each source against the others (module docs): `scene`'s view
/// `reference` and its `sources` (indices into `scene.views`). With fewer than two sources there
/// is nothing to compare: every factor is 1.
pub fn estimate_source_scales(
    scene: &Scene,
    reference: usize,
    sources: &[usize],
    planes: &DepthPlanes,
    options: &SourceScaleOptions,
) -> Result<SourceScales> {
    options.validate()?;
    let n = sources.len();
    let unchanged = SourceScales {
        factors: vec![1.0; n],
        pixels: vec![0; n],
        applied: vec![false; n],
    };
    if n < 2 {
        return Ok(unchanged);
    }
    let views = SweepViews {
        reference: &scene.views[reference],
        sources: sources.iter().map(|&i| &scene.views[i]).collect(),
    };
    let sweep = PlaneSweep::new(SweepOptions {
        box_filter: options.filter,
        guided_eps: Some(options.guided_eps),
        ..SweepOptions::default()
    })
    .quiet();
    let cost = PairwiseConsensus::new(Zncc::new(options.window)?, Consensus::Mean);
    let depth = sweep.run(&views, planes, &cost)?.depth;
    let step = 1.0125f64.ln();
    let steps = (options.max_factor.ln() / step).floor() as i32;
    // errors[k][j]: source j's warp error and pixels with D scaled by 1.0125^(k − steps). The
    // scaled map is the same for every source, so it is made once per factor.
    let errors: Vec<Vec<(f64, usize)>> = (-steps..=steps)
        .map(|k| {
            let mut scaled = depth.clone();
            scaled.multiply((k as f64 * step).exp() as f32);
            sources
                .iter()
                .map(|&src| {
                    crate::scene_check::gt_warp_agreement(scene, reference, src, Some(&scaled))
                        .map_or((f64::INFINITY, 0), |a| (a.mae_warped_gain_compensated, a.pixels))
                })
                .collect()
        })
        .collect();
    let mut log_factors = Vec::with_capacity(n);
    let mut pixels = Vec::with_capacity(n);
    for j in 0..n {
        let error = |k: usize| errors[k][j].0;
        let best = (0..errors.len())
            .min_by(|&a, &b| error(a).total_cmp(&error(b)))
            .unwrap_or(0);
        pixels.push(errors[best][j].1);
        if !error(best).is_finite() || errors[best][j].1 < options.min_pixels || best == 0 || best + 1 == errors.len() {
            // No fit, or the best factor at the end of the scan: implausible, the pose stays.
            log_factors.push(None);
            continue;
        }
        // In f64: the errors are f64 means and the measured maps (docs/results.md) came from this precision.
        let offset = parabola_offset_f64(error(best - 1), error(best), error(best + 1));
        log_factors.push(Some(((best as i32 - steps) as f64 + offset) * step));
    }
    let mut known: Vec<f64> = log_factors.iter().flatten().copied().collect();
    if known.len() < 2 {
        return Ok(SourceScales { pixels, ..unchanged });
    }
    let centre = median(&mut known);
    let dead = options.min_correction.ln();
    let factors: Vec<Option<f64>> = log_factors.iter().map(|f| f.map(|f| (f - centre).exp())).collect();
    let applied: Vec<bool> = factors.iter().map(|f| f.is_some_and(|f| f.ln().abs() > dead)).collect();
    Ok(SourceScales {
        factors: factors.iter().map(|f| f.unwrap_or(1.0)).collect(),
        pixels,
        applied,
    })
}

/// Moves each source's camera centre along its baseline to the reference by 1 / factor
/// (module docs) where `scales.applied` says so; the orientation and intrinsics stay.
pub fn apply_source_scales(reference: &Camera, sources: &mut [&mut View], scales: &SourceScales) {
    let c_ref = reference.center();
    for (k, view) in sources.iter_mut().enumerate() {
        let factor = scales.moved_by(k);
        if factor == 1.0 {
            continue;
        }
        view.camera = crate::scene_check::corrected_camera(&view.camera, &c_ref, factor, &nalgebra::Vector3::zeros());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Point3, Vector3};

    #[test]
    fn a_source_moves_along_its_baseline_by_the_inverse_factor() {
        let k = Matrix3::new(100.0, 0.0, 50.0, 0.0, 100.0, 40.0, 0.0, 0.0, 1.0);
        let reference = Camera::new(k, Matrix3::identity(), Vector3::new(-1.0, 0.0, 0.0), 100, 80);
        // A source rotated a little about y, centre at (1.2, 0.1, 0).
        let r = nalgebra::Rotation3::from_euler_angles(0.0, 0.1, 0.0).into_inner();
        let centre = Vector3::new(1.2, 0.1, 0.0);
        let camera = Camera::new(k, r, -(r * centre), 100, 80);
        let mut view = View {
            name: "s".into(),
            path: "s.png".into(),
            image: crate::gray_image::GrayImage::new(100, 80),
            rgb: image::RgbImage::new(100, 80),
            camera,
            gt_depth: None,
            depth_range: None,
        };
        let scales = SourceScales {
            factors: vec![1.25],
            pixels: vec![1000],
            applied: vec![true],
        };
        apply_source_scales(&reference, &mut [&mut view], &scales);
        // The reference centre is (1, 0, 0): the baseline (0.2, 0.1, 0) shrinks to (0.16, 0.08, 0).
        let moved = view.camera.center();
        assert!((moved - Point3::new(1.16, 0.08, 0.0)).norm() < 1e-12, "{moved}");
        assert!((view.camera.r - r).norm() < 1e-15, "the orientation stays");
    }

    #[test]
    fn options_validate_themselves() {
        assert!(SourceScaleOptions::default().validate().is_ok());
        for bad in [
            SourceScaleOptions {
                max_factor: 1.0,
                ..SourceScaleOptions::default()
            },
            SourceScaleOptions {
                min_correction: 0.9,
                ..SourceScaleOptions::default()
            },
            SourceScaleOptions {
                guided_eps: f32::NAN,
                ..SourceScaleOptions::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
