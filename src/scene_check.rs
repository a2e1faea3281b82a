//! Consistency check of a calibrated scene with ground truth: warp a source view onto the
//! reference through the GT depth and compare grey values. A correct calibration gives a much
//! lower error than no warp at all (the shared data README quotes 3–12 vs 25–50 grey levels).

use crate::camera::Camera;
use crate::depth_map::DepthMap;
use crate::gray_image::GrayImage;
use crate::scene::{Scene, View};
use nalgebra::{Point3, Rotation3, Vector3};

#[derive(Clone, Copy, Debug)]
pub struct WarpAgreement {
    /// Mean |I_ref(x) − I_src(π_src(X(x)))| over GT pixels that land inside the source.
    pub mae_warped: f64,
    /// Mean |I_ref(x) − I_src(x)| over the same pixels (the "no warp" baseline).
    pub mae_identity: f64,
    /// `mae_warped` after matching the warped source's mean and spread over these pixels to
    /// the reference's (an exposure change between the frames is not a geometry error).
    pub mae_warped_gain_compensated: f64,
    /// Pixels that entered both means.
    pub pixels: usize,
}

/// Warps view `src` onto view `reference` using `reference`'s GT depth (or `depth` if given).
/// Returns `None` when there is no GT depth or no pixel lands inside the source.
pub fn gt_warp_agreement(
    scene: &Scene,
    reference: usize,
    src: usize,
    depth: Option<&DepthMap>,
) -> Option<WarpAgreement> {
    let r = &scene.views[reference];
    let s = &scene.views[src];
    let gt = depth.or(r.gt_depth.as_ref())?;
    warp_agreement(r, &s.image, &s.camera, gt)
}

/// [`gt_warp_agreement`] of a source `image` seen through `camera` (its own, or a corrected
/// one: [`gt_pose_fit`] tries poses this way) onto `r` through the depth map `gt`.
pub fn warp_agreement(r: &View, image: &GrayImage, camera: &Camera, gt: &DepthMap) -> Option<WarpAgreement> {
    let (mut warped, mut ident, mut n) = (0.0f64, 0.0f64, 0usize);
    let mut pairs: Vec<(f32, f32)> = Vec::new();
    for y in 0..gt.height {
        for x in 0..gt.width {
            let z = gt.get(x, y);
            if !DepthMap::is_valid(z) {
                continue;
            }
            let p = r.camera.unproject(x as f64, y as f64, z as f64);
            let (px, zs) = camera.project(&p);
            if zs <= 0.0 || x >= image.width || y >= image.height {
                continue;
            }
            if let Some(v) = image.sample(px.x, px.y) {
                let i = r.image.get(x, y);
                warped += (i - v).abs() as f64;
                pairs.push((i, v));
                ident += (i - image.get(x, y)).abs() as f64;
                n += 1;
            }
        }
    }
    if n == 0 {
        return None;
    }
    let stats = |f: &dyn Fn(&(f32, f32)) -> f32| {
        let m = pairs.iter().map(|p| f(p) as f64).sum::<f64>() / n as f64;
        let var = pairs.iter().map(|p| (f(p) as f64 - m).powi(2)).sum::<f64>() / n as f64;
        (m, var.sqrt().max(1e-6))
    };
    let ((mr, sr), (ms, ss)) = (stats(&|p| p.0), stats(&|p| p.1));
    let compensated = pairs
        .iter()
        .map(|&(i, v)| (i as f64 - ((v as f64 - ms) * sr / ss + mr)).abs())
        .sum::<f64>()
        / n as f64;
    Some(WarpAgreement {
        mae_warped: warped / n as f64,
        mae_identity: ident / n as f64,
        mae_warped_gain_compensated: compensated,
        pixels: n,
    })
}

/// The GT depth scale that fits a source best: [`gt_warp_agreement`] with the reference's GT
/// depth multiplied by each of [`depth_scales`], the error gain-compensated.
#[derive(Clone, Copy, Debug)]
pub struct DepthScaleFit {
    /// The factor with the lowest warp error (1 when the GT depth and the poses agree).
    pub scale: f64,
    /// Warp error at that factor (grey levels).
    pub error: f64,
    /// The warp at the GT depth itself (factor 1).
    pub at_gt: WarpAgreement,
}

/// Factors [`gt_depth_scale_fit`] tries: 0.80 … 1.25 in steps of 2.5 % (1.025^k, |k| ≤ 9).
/// Why a scale: with a correct calibration the GT depth warps a source best unscaled; a pose
/// whose translation is off along the baseline (a drifting SLAM or SfM track) moves the
/// photo-consistent depth by a factor. On SUN3D fragment-1 (`mpsim check-gt`, half resolution,
/// the 5-view selection) 138 of its 200 pairs fit a factor more than 5 % off 1, from 0.84 to
/// the top of the scan: its GT depth and its poses disagree by more than the 5 % an evaluation
/// counts as correct.
pub fn depth_scales() -> impl Iterator<Item = f64> {
    (-9..=9).map(|k| 1.025f64.powi(k))
}

/// The warp error (gain-compensated grey levels) of source `src` at each of [`depth_scales`],
/// in that order, with the warp at factor 1; `f64::INFINITY` where a factor puts no pixel inside
/// the source. `None` when there is no GT depth or no pixel lands inside the source at factor 1.
pub fn gt_depth_scale_errors(scene: &Scene, reference: usize, src: usize) -> Option<(WarpAgreement, Vec<(f64, f64)>)> {
    let gt = scene.views[reference].gt_depth.as_ref()?;
    let at_gt = gt_warp_agreement(scene, reference, src, None)?;
    let errors = depth_scales()
        .map(|f| {
            if f == 1.0 {
                return (f, at_gt.mae_warped_gain_compensated);
            }
            let mut scaled = gt.clone();
            scaled.multiply(f as f32);
            let e = gt_warp_agreement(scene, reference, src, Some(&scaled))
                .map_or(f64::INFINITY, |a| a.mae_warped_gain_compensated);
            (f, e)
        })
        .collect();
    Some((at_gt, errors))
}

/// Fits the reference's GT depth scale to source `src` (see [`DepthScaleFit`]); `None` when
/// there is no GT depth or no pixel lands inside the source at factor 1.
pub fn gt_depth_scale_fit(scene: &Scene, reference: usize, src: usize) -> Option<DepthScaleFit> {
    let (at_gt, errors) = gt_depth_scale_errors(scene, reference, src)?;
    let (scale, error) = lowest_error(&errors);
    Some(DepthScaleFit { scale, error, at_gt })
}

/// The (factor, error) of [`gt_depth_scale_errors`]'s list with the lowest error; factor 1
/// wins a tie with any other.
pub fn lowest_error(errors: &[(f64, f64)]) -> (f64, f64) {
    let at_one = errors
        .iter()
        .find(|(f, _)| *f == 1.0)
        .map_or(f64::INFINITY, |&(_, e)| e);
    errors
        .iter()
        .fold((1.0, at_one), |best, &(f, e)| if e < best.1 { (f, e) } else { best })
}

/// A source's pose corrected to fit the reference's GT depth ([`gt_pose_fit`]).
#[derive(Clone, Copy, Debug)]
pub struct PoseFit {
    /// The GT depth scale of the fit, as [`DepthScaleFit::scale`] (equivalently, the source's
    /// baseline divided by it).
    pub scale: f64,
    /// The turn of the source camera (axis × angle in its own axes, radians: x right, y down,
    /// z the optical axis; R′ = exp(turn)·R).
    pub turn: Vector3<f64>,
    /// Warp error (gain-compensated grey levels) at the fit.
    pub error: f64,
}

/// `camera` with its centre moved along its baseline to `reference_centre` by 1 / `scale` and
/// turned by `turn` (R′ = exp(turn)·R): seeing the GT depth × `scale` through the original pose
/// is seeing the GT depth through this one.
pub fn corrected_camera(camera: &Camera, reference_centre: &Point3<f64>, scale: f64, turn: &Vector3<f64>) -> Camera {
    let mut out = camera.clone();
    let moved: Point3<f64> = reference_centre + (camera.center() - reference_centre) / scale;
    out.r = Rotation3::from_scaled_axis(*turn).into_inner() * camera.r;
    // x_cam = R·X + t, so the centre C = −Rᵀ·t and t = −R·C.
    out.t = -(out.r * moved.coords);
    out
}

/// The GT depth scale and the small turn of source `src` that warp it onto `reference` best:
/// coordinate descent on the gain-compensated warp error over the three turns and the scale,
/// from `start`, [`gt_depth_scale_fit`]'s fit of the same pair, in steps from 0.23° down to 0.03° (the scale's steps
/// 5× as large in ln). Why: a drifting track's poses are off in orientation as well as in
/// baseline length. On SUN3D fragment-1 most sources want a roll of 0.2–0.75° about the optical
/// axis, common to a reference's sources, and tilts of up to 1.5°, and the warp error then drops
/// by 14–72 % below the best scale alone (docs/results.md, "Sources picked by their fit, turned
/// as well as scaled …"). `None` when the reference has no GT depth.
pub fn gt_pose_fit(scene: &Scene, reference: usize, src: usize, start: &DepthScaleFit) -> Option<PoseFit> {
    let r = &scene.views[reference];
    let s = &scene.views[src];
    let gt = r.gt_depth.as_ref()?;
    let c_ref = r.camera.center();
    let error = |ln_scale: f64, turn: &Vector3<f64>| {
        let camera = corrected_camera(&s.camera, &c_ref, ln_scale.exp(), turn);
        warp_agreement(r, &s.image, &camera, gt).map_or(f64::INFINITY, |a| a.mae_warped_gain_compensated)
    };
    let (mut f, mut w) = (start.scale.ln(), Vector3::zeros());
    let mut best = start.error;
    for step in [0.004, 0.002, 0.001, 0.0005] {
        // At most 50 rounds per step (11° of turn at the largest): a bound, not a tolerance.
        for _ in 0..50 {
            let mut improved = false;
            for axis in 0..4 {
                for sign in [-1.0, 1.0] {
                    let (mut f2, mut w2) = (f, w);
                    if axis == 3 {
                        f2 += sign * step * 5.0;
                    } else {
                        w2[axis] += sign * step;
                    }
                    let e = error(f2, &w2);
                    if e < best - 1e-4 {
                        (best, f, w, improved) = (e, f2, w2, true);
                    }
                }
            }
            if !improved {
                break;
            }
        }
    }
    Some(PoseFit {
        scale: f.exp(),
        turn: w,
        error: best,
    })
}

/// Settings of [`epipolar_agreement`].
#[derive(Clone, Debug)]
pub struct EpipolarCheckOptions {
    /// Candidate patch centres per image axis (a regular grid over the reference).
    pub grid: usize,
    /// Half the patch side (3 → 7×7 patches).
    pub half_window: usize,
    /// Depth hypotheses along each reference ray (uniform in inverse depth).
    pub planes: usize,
    /// Minimum grey-value standard deviation of a reference patch (texture) to be tested.
    pub min_std: f32,
    /// A patch is consistent when its ZNCC in the third view reaches this.
    pub min_zncc: f32,
}

impl Default for EpipolarCheckOptions {
    fn default() -> Self {
        EpipolarCheckOptions {
            grid: 24,
            half_window: 4,
            planes: 384,
            min_std: 10.0,
            min_zncc: 0.6,
        }
    }
}

impl EpipolarCheckOptions {
    pub fn validate(&self) -> crate::Result<()> {
        if self.grid < 2 || self.planes < 2 || self.half_window == 0 {
            return Err(crate::Error::config(
                "epipolar check: grid and planes must be ≥ 2, half_window ≥ 1",
            ));
        }
        let zncc_ok = self.min_zncc > -1.0 && self.min_zncc <= 1.0;
        if !zncc_ok || self.min_std.is_nan() || self.min_std < 0.0 {
            return Err(crate::Error::config(
                "epipolar check: min_zncc must be in (−1, 1], min_std ≥ 0",
            ));
        }
        Ok(())
    }
}

/// Outcome of [`epipolar_agreement`].
#[derive(Clone, Debug)]
pub struct EpipolarAgreement {
    /// Textured reference patches whose best match in `src` was inside both other views.
    pub patches: usize,
    /// Of those, how many reproject onto a matching patch (ZNCC ≥ `min_zncc`) in the third view.
    pub consistent: usize,
    /// Median ZNCC of the best `src` matches.
    pub median_zncc_src: f32,
    /// Median ZNCC at the reprojection into the third view.
    pub median_zncc_third: f32,
}

impl EpipolarAgreement {
    pub fn consistent_fraction(&self) -> f64 {
        self.consistent as f64 / self.patches.max(1) as f64
    }
}

/// Calibration check without ground truth: for textured patches of `reference`, the best ZNCC
/// match along the epipolar line in `src` (a fronto-parallel plane sweep over `range`) gives a
/// depth; the patch warped with that depth into `third` must match there too. With a correct
/// calibration most patches agree; a wrong camera breaks the agreement, since the depth found
/// through `src` then points to the wrong place in `third`.
pub fn epipolar_agreement(
    scene: &Scene,
    reference: usize,
    src: usize,
    third: usize,
    range: crate::scene::DepthRange,
    opts: &EpipolarCheckOptions,
) -> crate::Result<Option<EpipolarAgreement>> {
    use crate::sweep::depth_planes::DepthPlanes;
    use crate::sweep::homography::PlaneHomography;
    opts.validate()?;
    let planes = DepthPlanes::new(range, opts.planes).map_err(crate::Error::config)?;
    let r = &scene.views[reference];
    let h_src = PlaneHomography::new(&r.camera, &scene.views[src].camera);
    let h_third = PlaneHomography::new(&r.camera, &scene.views[third].camera);
    let hw = opts.half_window as i64;
    let (w, h) = (r.image.width as i64, r.image.height as i64);
    let mut src_scores = Vec::new();
    let mut third_scores = Vec::new();
    for gy in 0..opts.grid {
        for gx in 0..opts.grid {
            let cx = hw + (gx as i64 * (w - 2 * hw - 1)) / (opts.grid as i64 - 1);
            let cy = hw + (gy as i64 * (h - 2 * hw - 1)) / (opts.grid as i64 - 1);
            let offsets: Vec<(f64, f64)> = (-hw..=hw)
                .flat_map(|dy| (-hw..=hw).map(move |dx| ((cx + dx) as f64, (cy + dy) as f64)))
                .collect();
            let ref_patch: Vec<f32> = offsets
                .iter()
                .map(|&(x, y)| r.image.get(x as usize, y as usize))
                .collect();
            if std_dev(&ref_patch) < opts.min_std {
                continue;
            }
            let warp = |hom: &PlaneHomography, view: usize, d: f64| -> Option<f32> {
                let m = hom.at_depth(d);
                let img = &scene.views[view].image;
                let patch: Option<Vec<f32>> = offsets
                    .iter()
                    .map(|&(x, y)| {
                        let (u, v) = crate::sweep::homography::apply(&m, x, y);
                        img.sample(u, v)
                    })
                    .collect();
                patch.map(|p| zncc(&ref_patch, &p))
            };
            let best = (0..planes.len())
                .filter_map(|i| warp(&h_src, src, planes.depth(i)).map(|s| (i, s)))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let Some((i, s)) = best else { continue };
            let Some(t) = warp(&h_third, third, planes.depth(i)) else {
                continue;
            };
            src_scores.push(s);
            third_scores.push(t);
        }
    }
    if third_scores.is_empty() {
        return Ok(None);
    }
    let consistent = third_scores.iter().filter(|&&t| t >= opts.min_zncc).count();
    Ok(Some(EpipolarAgreement {
        patches: third_scores.len(),
        consistent,
        median_zncc_src: median(&mut src_scores),
        median_zncc_third: median(&mut third_scores),
    }))
}

fn std_dev(v: &[f32]) -> f32 {
    let n = v.len() as f32;
    let mean = v.iter().sum::<f32>() / n;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n).sqrt()
}

/// Zero-mean normalised cross-correlation; 0 when either patch is flat.
fn zncc(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len() as f32;
    let (ma, mb) = (a.iter().sum::<f32>() / n, b.iter().sum::<f32>() / n);
    let (mut ab, mut aa, mut bb) = (0.0f32, 0.0f32, 0.0f32);
    for (x, y) in a.iter().zip(b) {
        let (x, y) = (x - ma, y - mb);
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    if aa <= 1e-6 || bb <= 1e-6 {
        0.0
    } else {
        ab / (aa * bb).sqrt()
    }
}

fn median(v: &mut [f32]) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::depth_scales;

    #[test]
    fn depth_scales_span_0_80_to_1_25_around_one() {
        let s: Vec<f64> = depth_scales().collect();
        assert_eq!((s.len(), s[9]), (19, 1.0));
        assert!((s[0] - 0.8007).abs() < 1e-4 && (s[18] - 1.2489).abs() < 1e-4, "{s:?}");
        assert!(s.windows(2).all(|w| w[0] < w[1]));
    }
}
