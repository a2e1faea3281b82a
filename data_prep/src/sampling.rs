//! Training tuples from visible ground-truth points (paper §4, "Training the Network").
//!
//! For one reference view, a candidate is a visible GT point that lies in the depth range, in
//! front of the reference, and projects so that the full patch window fits in the reference
//! image. Candidates are visited in a random order; each yields a **positive** (the point's
//! depth) and a **negative** at the plane `o` steps before or after it (random side; if that
//! side leaves the depth range, the other side), provided the patch window warped at both depths
//! lands inside every source image. Sampling stops after `positives` pairs. The offset `o` is
//! the paper's 15 by default; with several `negative_offsets` each candidate draws one
//! (uniformly, or by `negative_weights`) before its side. A candidate whose drawn offset fits
//! neither side (only possible for offsets ≥ planes/2) or whose windows leave a source is
//! skipped, so large offsets are slightly under-represented next to the weights.
//!
//! Contracts the trainer relies on:
//! - Window: a sample at (x, y) covers the pixel centres x + i − (w−1)/2, y + j − (w−1)/2 for
//!   i, j in 0..w; they all lie in [0, W−1] × [0, H−1] of the reference, and, warped through the
//!   fronto-parallel reference plane at the sample's depth (the sweep's homography), of every
//!   source — at the positive's *and* the negative's depth. Bilinear sampling never leaves an image.
//! - Balance: the output is pairs, positive (label 1) at even positions 2k and its negative
//!   (label 0, same reference pixel and views) at 2k+1. Any batch made of whole pairs is 50/50.
//! - Planes: with Δ = (1/z_min − 1/z_max)/(planes−1) (mpsim's `DepthPlanes::inverse_step`), a
//!   negative satisfies 1/z_neg = 1/z_pos ± o·Δ for one `o` of `negative_offsets` and lies in
//!   [z_min, z_max]. Hard negatives (o = 1) change nothing in the pair structure: every pair is
//!   still one positive and one negative, so any batch of whole pairs stays 50/50.
//! - Determinism: the RNG of a reference depends only on (seed, scene, reference), so the
//!   result is the same for any thread count and order of processing. With a single offset no
//!   offset is drawn, so the paper's setting samples exactly the same pairs as before offsets
//!   became a list.

use crate::camera::PinholeCamera;
use crate::error::{PrepResult, invalid};
use crate::sample::{MAX_SOURCES, SampleSpec};
use nalgebra::Point3;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The sweep's depth planes as far as sampling needs them: uniform in inverse depth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneSpacing {
    pub min_depth: f64,
    pub max_depth: f64,
    pub planes: usize,
}

impl PlaneSpacing {
    pub fn validate(&self) -> PrepResult<()> {
        if !(self.min_depth.is_finite() && self.max_depth.is_finite() && self.min_depth > 0.0)
            || self.max_depth <= self.min_depth
        {
            return invalid(format!(
                "depth range must satisfy 0 < min < max, got {} .. {}",
                self.min_depth, self.max_depth
            ));
        }
        if self.planes < 2 {
            return invalid(format!("need at least 2 depth planes, got {}", self.planes));
        }
        Ok(())
    }

    /// Δ: inverse-depth distance between neighbouring planes.
    pub fn inverse_step(&self) -> f64 {
        (1.0 / self.min_depth - 1.0 / self.max_depth) / (self.planes - 1) as f64
    }

    /// Fractional plane index of `depth` (0 = nearest plane), as mpsim's `DepthPlanes::index_of`.
    pub fn index_of(&self, depth: f64) -> f64 {
        (1.0 / self.min_depth - 1.0 / depth) / self.inverse_step()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct SamplingOptions {
    /// Patch side in pixels (the paper: 32).
    pub window: usize,
    /// Positive samples per reference (each comes with one negative).
    pub positives: usize,
    /// Planes between a positive and its negative; each negative draws one of these (the
    /// paper: `[15]`).
    pub negative_offsets: Vec<usize>,
    /// Relative probabilities of `negative_offsets` (same length, all > 0); empty = uniform.
    pub negative_weights: Vec<f64>,
    /// What `negative_offsets` count: depth planes (the paper) or pixels of parallax.
    pub negative_unit: OffsetUnit,
    pub seed: u64,
}

/// The unit of a negative's offset from its positive.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OffsetUnit {
    /// Depth planes of the sweep (the paper: 15). How far that moves a patch depends on the
    /// resolution, the baseline and the depth range: 2 planes are 0.7 px on a ThirdSize
    /// Middlebury scene but 0.1–0.4 px on a posed video, below its sensor GT's noise.
    #[default]
    Planes,
    /// Pixels by which the negative's depth moves the reference pixel in the source it moves
    /// most (the widest baseline at that pixel): the same difficulty on every data set.
    Pixels,
}

impl SamplingOptions {
    pub fn validate(&self) -> PrepResult<()> {
        if self.window == 0 {
            return invalid("window must be ≥ 1 pixel");
        }
        if self.positives == 0 {
            return invalid("positives per reference must be > 0");
        }
        let offsets = &self.negative_offsets;
        if offsets.is_empty() {
            return invalid("negative_offsets is empty (need at least one plane offset)");
        }
        if offsets.contains(&0) {
            return invalid(format!("negative_offsets {offsets:?}: every offset must be > 0"));
        }
        if let Some(d) = offsets.iter().enumerate().find(|(i, o)| offsets[..*i].contains(o)) {
            return invalid(format!("negative_offsets {offsets:?}: {} is listed twice", d.1));
        }
        let weights = &self.negative_weights;
        if !weights.is_empty() {
            if weights.len() != offsets.len() {
                return invalid(format!(
                    "negative_weights has {} entries but negative_offsets has {}",
                    weights.len(),
                    offsets.len()
                ));
            }
            if !weights.iter().all(|w| w.is_finite() && *w > 0.0) {
                return invalid(format!(
                    "negative_weights {weights:?}: every weight must be finite and > 0"
                ));
            }
        }
        Ok(())
    }

    /// Draws the plane offset of one negative. A single offset draws nothing (the RNG stream,
    /// and so the samples, are those of the one-offset sampler).
    pub fn draw_offset(&self, rng: &mut impl Rng) -> usize {
        let offsets = &self.negative_offsets;
        if offsets.len() == 1 {
            return offsets[0];
        }
        if self.negative_weights.is_empty() {
            return offsets[rng.random_range(0..offsets.len())];
        }
        let total: f64 = self.negative_weights.iter().sum();
        let mut u = rng.random::<f64>() * total;
        for (o, w) in offsets.iter().zip(&self.negative_weights) {
            if u < *w {
                return *o;
            }
            u -= w;
        }
        // Rounding left u at (or a hair above) the total: the last offset.
        offsets[offsets.len() - 1]
    }

    /// Distance from a sample's centre to its window's outermost pixel centres.
    pub fn half_window(&self) -> f64 {
        (self.window as f64 - 1.0) / 2.0
    }
}

/// One reference view to sample, with its selected sources (indices within the scene).
#[derive(Clone, Debug)]
pub struct ReferenceInput<'a> {
    pub scene: u16,
    pub reference: u16,
    pub camera: &'a PinholeCamera,
    pub sources: Vec<(u16, &'a PinholeCamera)>,
    /// The depth planes of this reference (its own range where the format gives one).
    pub planes: PlaneSpacing,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReferenceSamples {
    /// Pairs: positive at 2k, its negative at 2k+1.
    pub samples: Vec<SampleSpec>,
    /// Visible points in the depth range whose window fits the reference image.
    pub candidates: usize,
    /// Candidates rejected because a warped window left a source image (or went behind it).
    pub rejected_by_sources: usize,
    /// Candidates with no negative inside the depth range on either side.
    pub rejected_by_range: usize,
}

impl ReferenceSamples {
    pub fn pairs(&self) -> usize {
        self.samples.len() / 2
    }
}

/// The seed of one (scene, reference)'s RNG, a SplitMix64 mix of all three.
pub fn reference_seed(seed: u64, scene: u16, reference: u16) -> u64 {
    let mut z = seed ^ ((scene as u64) << 32 | reference as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Draws up to `opts.positives` positive/negative pairs for `input` from the points of `cloud`
/// listed in `visible` (the reference's visible points). Fewer pairs come out when there are
/// not enough usable candidates.
pub fn sample_reference(
    input: &ReferenceInput,
    cloud: &[Point3<f64>],
    visible: &[usize],
    opts: &SamplingOptions,
) -> PrepResult<ReferenceSamples> {
    opts.validate()?;
    input.planes.validate()?;
    if opts.negative_unit == OffsetUnit::Planes
        && let Some(o) = opts.negative_offsets.iter().find(|&&o| o >= input.planes.planes)
    {
        return invalid(format!(
            "negative offset {o} is not below the {} depth planes",
            input.planes.planes
        ));
    }
    input.camera.validate()?;
    if input.sources.is_empty() || input.sources.len() > MAX_SOURCES {
        return invalid(format!(
            "a sample needs 1..={MAX_SOURCES} source views, got {}",
            input.sources.len()
        ));
    }
    for (i, cam) in &input.sources {
        if *i == input.reference {
            return invalid(format!("source view {i} is the reference"));
        }
        cam.validate()?;
    }
    let cam = input.camera;
    let half = opts.half_window();
    let (zmin, zmax) = (input.planes.min_depth, input.planes.max_depth);
    let mut candidates: Vec<(f64, f64, f64)> = Vec::new(); // (x, y, z)
    for &i in visible {
        let p = cloud.get(i).ok_or_else(|| {
            crate::error::PrepError::Invalid(format!("visible index {i} beyond the cloud's {} points", cloud.len()))
        })?;
        let (px, z) = cam.project(p);
        if z >= zmin && z <= zmax && cam.contains(px.x, px.y, half) {
            candidates.push((px.x, px.y, z));
        }
    }
    let mut out = ReferenceSamples {
        candidates: candidates.len(),
        ..Default::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(reference_seed(opts.seed, input.scene, input.reference));
    candidates.shuffle(&mut rng);

    let mut sources = [0u16; MAX_SOURCES];
    for (slot, (i, _)) in sources.iter_mut().zip(&input.sources) {
        *slot = *i;
    }
    let spec = |x: f64, y: f64, depth: f64, label: u8| SampleSpec {
        scene: input.scene,
        reference: input.reference,
        source_count: input.sources.len() as u8,
        sources,
        x: x as f32,
        y: y as f32,
        depth: depth as f32,
        label,
    };
    let delta = input.planes.inverse_step();
    let (inv_lo, inv_hi) = (1.0 / zmax, 1.0 / zmin);
    for (x, y, z) in candidates {
        if out.pairs() == opts.positives {
            break;
        }
        // Round through f32 first: the stored depth is what the trainer sees, so the
        // negative is exactly its offset in planes from the *stored* positive.
        let z = z as f32 as f64;
        let offset = opts.draw_offset(&mut rng) as f64;
        let step = match opts.negative_unit {
            OffsetUnit::Planes => delta * offset,
            OffsetUnit::Pixels => {
                let moved = parallax_per_plane(cam, &input.sources, x, y, z, delta);
                if moved.is_nan() || moved <= 1e-9 {
                    out.rejected_by_range += 1;
                    continue;
                }
                delta * offset / moved
            }
        };
        let nearer_first: bool = rng.random();
        let inv = 1.0 / z;
        let sides = if nearer_first {
            [inv + step, inv - step]
        } else {
            [inv - step, inv + step]
        };
        let Some(inv_neg) = sides.into_iter().find(|v| *v >= inv_lo && *v <= inv_hi) else {
            out.rejected_by_range += 1;
            continue;
        };
        let z_neg = 1.0 / inv_neg;
        let fits = input
            .sources
            .iter()
            .all(|(_, src)| window_in_view(cam, src, x, y, half, z) && window_in_view(cam, src, x, y, half, z_neg));
        if !fits {
            out.rejected_by_sources += 1;
            continue;
        }
        out.samples.push(spec(x, y, z, 1));
        out.samples.push(spec(x, y, z_neg, 0));
    }
    Ok(out)
}

/// How far (pixels) one plane step `delta` of inverse depth at `depth` moves reference pixel
/// (x, y) in the source it moves most.
fn parallax_per_plane(
    reference: &PinholeCamera,
    sources: &[(u16, &PinholeCamera)],
    x: f64,
    y: f64,
    depth: f64,
    delta: f64,
) -> f64 {
    let near = reference.unproject(x, y, depth);
    let far = reference.unproject(x, y, 1.0 / (1.0 / depth - delta));
    sources
        .iter()
        .map(|(_, s)| (s.project(&near).0 - s.project(&far).0).norm())
        .fold(0.0, f64::max)
}

/// Whether the window around reference pixel (x, y), on the fronto-parallel reference plane at
/// `depth`, lands inside `source` (all four corners in front of it and inside its pixel-centre
/// rectangle; a plane in front of both cameras maps the square to a convex quadrilateral, so
/// the corners decide).
pub fn window_in_view(
    reference: &PinholeCamera,
    source: &PinholeCamera,
    x: f64,
    y: f64,
    half: f64,
    depth: f64,
) -> bool {
    [(-half, -half), (half, -half), (-half, half), (half, half)]
        .iter()
        .all(|(dx, dy)| {
            let p = reference.unproject(x + dx, y + dy, depth);
            let (q, z) = source.project(&p);
            z > 0.0 && source.contains(q.x, q.y, 0.0)
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    fn camera(x: f64) -> PinholeCamera {
        let k = Matrix3::new(200.0, 0.0, 99.5, 0.0, 200.0, 79.5, 0.0, 0.0, 1.0);
        PinholeCamera {
            k,
            r: Matrix3::identity(),
            t: Vector3::new(-x, 0.0, 0.0),
            width: 200,
            height: 160,
        }
    }

    fn plane_points(cam: &PinholeCamera, depth: f64) -> Vec<Point3<f64>> {
        let mut pts = Vec::new();
        for y in (0..160).step_by(4) {
            for x in (0..200).step_by(4) {
                pts.push(cam.unproject(x as f64, y as f64, depth));
            }
        }
        pts
    }

    /// The test references' depth planes: 256 over 5–20 units.
    const RANGE: PlaneSpacing = PlaneSpacing {
        min_depth: 5.0,
        max_depth: 20.0,
        planes: 256,
    };

    /// Reference 0 of scene 0 at `r` with these sources, over [`RANGE`].
    fn reference_input<'a>(r: &'a PinholeCamera, sources: Vec<(u16, &'a PinholeCamera)>) -> ReferenceInput<'a> {
        ReferenceInput {
            scene: 0,
            reference: 0,
            camera: r,
            sources,
            planes: RANGE,
        }
    }

    /// Reference `r` with the one source `s` (view 1).
    fn two_views<'a>(r: &'a PinholeCamera, s: &'a PinholeCamera) -> ReferenceInput<'a> {
        reference_input(r, vec![(1, s)])
    }

    fn opts(positives: usize) -> SamplingOptions {
        SamplingOptions {
            window: 16,
            positives,
            negative_offsets: vec![15],
            negative_weights: vec![],
            negative_unit: OffsetUnit::Planes,
            seed: 3,
        }
    }

    #[test]
    fn negatives_switch_side_at_the_range_ends_and_windows_fit() {
        let (r, s) = (camera(0.0), camera(0.5));
        let input = ReferenceInput {
            scene: 1,
            ..two_views(&r, &s)
        };
        // A plane 5 planes behind the nearest one: only the farther side is in range.
        let z = 1.0 / (1.0 / 5.0 - 5.0 * RANGE.inverse_step());
        let cloud = plane_points(&r, z);
        let all: Vec<usize> = (0..cloud.len()).collect();
        let out = sample_reference(&input, &cloud, &all, &opts(10_000)).unwrap();
        assert!(out.pairs() > 100 && out.pairs() < out.candidates, "{out:?}");
        assert!(
            out.rejected_by_sources > 0,
            "the source's shifted view must cut some windows"
        );
        for pair in out.samples.chunks_exact(2) {
            let (p, n) = (pair[0], pair[1]);
            assert_eq!((p.label, n.label, p.x, p.y), (1, 0, n.x, n.y));
            let steps = RANGE.index_of(n.depth as f64) - RANGE.index_of(p.depth as f64);
            assert!((steps - 15.0).abs() < 1e-3, "{steps}");
            assert!(r.contains(p.x as f64, p.y as f64, 7.5));
            assert!(window_in_view(&r, &s, p.x as f64, p.y as f64, 7.5, n.depth as f64));
        }
        // Same seed ⇒ same draw regardless of which other references exist.
        assert_eq!(
            sample_reference(&input, &cloud, &all, &opts(50)).unwrap().samples,
            out.samples[..100]
        );
    }

    /// A fronto-parallel plane `index` planes of [`RANGE`] behind the nearest one, seen by `r`
    /// and `s`.
    fn mid_plane_cloud(index: f64) -> Vec<Point3<f64>> {
        let z = 1.0 / (1.0 / 5.0 - index * RANGE.inverse_step());
        plane_points(&camera(0.0), z)
    }

    fn offsets_opts(offsets: &[usize], weights: &[f64], seed: u64) -> SamplingOptions {
        SamplingOptions {
            negative_offsets: offsets.to_vec(),
            negative_weights: weights.to_vec(),
            seed,
            ..opts(10_000)
        }
    }

    /// Offset (in planes, signed: + = farther) of every pair's negative from its positive.
    fn drawn_offsets(samples: &[SampleSpec]) -> Vec<f64> {
        samples
            .chunks_exact(2)
            .map(|p| RANGE.index_of(p[1].depth as f64) - RANGE.index_of(p[0].depth as f64))
            .collect()
    }

    #[test]
    fn each_negative_is_one_of_the_listed_offsets_away_and_every_offset_appears() {
        let (r, s) = (camera(0.0), camera(0.5));
        let cloud = mid_plane_cloud(100.0);
        let all: Vec<usize> = (0..cloud.len()).collect();
        let input = two_views(&r, &s);
        let list = [1, 2, 3, 5, 8, 15];
        let out = sample_reference(&input, &cloud, &all, &offsets_opts(&list, &[], 11)).unwrap();
        assert!(out.pairs() > 300, "{out:?}");
        let mut counts = [0usize; 6];
        let (mut nearer, mut farther) = (0, 0);
        for (pair, steps) in out.samples.chunks_exact(2).zip(drawn_offsets(&out.samples)) {
            assert_eq!(
                (pair[0].label, pair[1].label, pair[0].x, pair[0].y),
                (1, 0, pair[1].x, pair[1].y)
            );
            let k = list
                .iter()
                .position(|&o| (steps.abs() - o as f64).abs() < 1e-3)
                .unwrap_or_else(|| panic!("negative {steps} planes off is none of {list:?}"));
            counts[k] += 1;
            if steps < 0.0 { nearer += 1 } else { farther += 1 }
        }
        // Uniform over 6 offsets: each near 1/6 of the pairs, both sides used.
        let n = out.pairs() as f64;
        for (o, c) in list.iter().zip(counts) {
            assert!((c as f64 / n - 1.0 / 6.0).abs() < 0.06, "offset {o}: {c} of {n}");
        }
        assert!(
            nearer > out.pairs() / 3 && farther > out.pairs() / 3,
            "{nearer} / {farther}"
        );
        // Deterministic for a seed; another seed draws other offsets.
        let again = sample_reference(&input, &cloud, &all, &offsets_opts(&list, &[], 11)).unwrap();
        assert_eq!(again.samples, out.samples);
        let other = sample_reference(&input, &cloud, &all, &offsets_opts(&list, &[], 12)).unwrap();
        assert_ne!(drawn_offsets(&other.samples), drawn_offsets(&out.samples));
    }

    #[test]
    fn weights_set_the_offset_frequencies() {
        let (r, s) = (camera(0.0), camera(0.5));
        let cloud = mid_plane_cloud(100.0);
        let all: Vec<usize> = (0..cloud.len()).collect();
        let input = two_views(&r, &s);
        let out = sample_reference(&input, &cloud, &all, &offsets_opts(&[1, 15], &[1.0, 3.0], 5)).unwrap();
        let steps = drawn_offsets(&out.samples);
        let hard = steps.iter().filter(|s| (s.abs() - 1.0).abs() < 1e-3).count();
        let far = steps.iter().filter(|s| (s.abs() - 15.0).abs() < 1e-3).count();
        assert_eq!(hard + far, steps.len());
        let share = hard as f64 / steps.len() as f64;
        assert!((share - 0.25).abs() < 0.06, "{hard} of {} at 1 plane", steps.len());
    }

    #[test]
    fn one_offset_draws_nothing_so_the_paper_setting_is_unchanged() {
        let mut a = ChaCha8Rng::seed_from_u64(9);
        let mut b = a.clone();
        assert_eq!(opts(1).draw_offset(&mut a), 15);
        assert_eq!(a.random::<u64>(), b.random::<u64>());
    }

    #[test]
    fn bad_offset_lists_are_rejected_with_the_reason() {
        let (r, s) = (camera(0.0), camera(0.5));
        let cloud = mid_plane_cloud(100.0);
        let all: Vec<usize> = (0..cloud.len()).collect();
        let input = two_views(&r, &s);
        let err = |offsets: &[usize], weights: &[f64]| {
            sample_reference(&input, &cloud, &all, &offsets_opts(offsets, weights, 0))
                .unwrap_err()
                .to_string()
        };
        assert!(err(&[], &[]).contains("empty"));
        assert!(err(&[0, 3], &[]).contains("> 0"));
        assert!(err(&[3, 5, 3], &[]).contains("3 is listed twice"));
        assert!(err(&[3, 5], &[1.0]).contains("1 entries"));
        assert!(err(&[3, 5], &[1.0, 0.0]).contains("weight"));
        assert!(err(&[3, 256], &[]).contains("256"));
    }

    #[test]
    fn no_samples_outside_the_depth_range_or_with_a_bad_source_list() {
        let (r, s) = (camera(0.0), camera(0.5));
        let far = plane_points(&r, 25.0);
        let all: Vec<usize> = (0..far.len()).collect();
        let input = two_views(&r, &s);
        let out = sample_reference(&input, &far, &all, &opts(10)).unwrap();
        assert_eq!((out.candidates, out.pairs()), (0, 0));
        let own = ReferenceInput {
            sources: vec![(0, &s)],
            ..input.clone()
        };
        assert!(
            sample_reference(&own, &far, &all, &opts(10))
                .unwrap_err()
                .to_string()
                .contains("is the reference")
        );
        let none = ReferenceInput {
            sources: vec![],
            ..input
        };
        assert!(sample_reference(&none, &far, &all, &opts(10)).is_err());
    }

    #[test]
    fn pixel_offsets_move_the_widest_source_by_that_many_pixels() {
        let (r, near, far) = (camera(0.0), camera(0.2), camera(0.5));
        let input = reference_input(&r, vec![(1, &near), (2, &far)]);
        let cloud = plane_points(&r, 9.0);
        let all: Vec<usize> = (0..cloud.len()).collect();
        let opts = SamplingOptions {
            negative_offsets: vec![1, 3],
            negative_unit: OffsetUnit::Pixels,
            ..opts(500)
        };
        let out = sample_reference(&input, &cloud, &all, &opts).unwrap();
        assert!(out.pairs() > 50, "{out:?}");
        let mut seen = [false; 2];
        for pair in out.samples.chunks_exact(2) {
            let (p, n) = (pair[0], pair[1]);
            let a = r.unproject(p.x as f64, p.y as f64, p.depth as f64);
            let b = r.unproject(n.x as f64, n.y as f64, n.depth as f64);
            // The far source (baseline 0.5) moves most; its shift is the drawn pixel offset.
            let moved = (far.project(&a).0 - far.project(&b).0).norm();
            let k = [1.0, 3.0]
                .iter()
                .position(|o| (moved - o).abs() < 0.02)
                .expect("an offset");
            seen[k] = true;
            assert!((near.project(&a).0 - near.project(&b).0).norm() < moved);
        }
        assert_eq!(seen, [true, true]);
    }
}
