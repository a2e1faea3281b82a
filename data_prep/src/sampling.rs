//! Training tuples from visible ground-truth points (paper §4, "Training the Network").
//!
//! For one reference view, a candidate is a visible GT point that lies in the depth range, in
//! front of the reference, and projects so that the full patch window fits in the reference
//! image. Candidates are visited in a random order; each yields a **positive** (the point's
//! depth) and a **negative** at the plane `negative_offset` steps before or after it (random side;
//! if that side leaves the depth range, the other side), provided the patch window warped at
//! both depths lands inside every source image. Sampling stops after `positives` pairs.
//!
//! Contracts the trainer relies on:
//! - Window: a sample at (x, y) covers the pixel centres x + i − (w−1)/2, y + j − (w−1)/2 for
//!   i, j in 0..w; they all lie in [0, W−1] × [0, H−1] of the reference, and, warped through the
//!   fronto-parallel reference plane at the sample's depth (the sweep's homography), of every
//!   source — at the positive's *and* the negative's depth. Bilinear sampling never leaves an image.
//! - Balance: the output is pairs, positive (label 1) at even positions 2k and its negative
//!   (label 0, same reference pixel and views) at 2k+1. Any batch made of whole pairs is 50/50.
//! - Planes: with Δ = (1/z_min − 1/z_max)/(planes−1) (mpsim's `DepthPlanes::inverse_step`), a
//!   negative satisfies 1/z_neg = 1/z_pos ± negative_offset·Δ and lies in [z_min, z_max].
//! - Determinism: the RNG of a reference depends only on (seed, scene, reference), so the
//!   result is the same for any thread count and order of processing.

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
    /// Planes between a positive and its negative (the paper: 15).
    pub negative_offset: usize,
    pub seed: u64,
}

impl SamplingOptions {
    pub fn validate(&self) -> PrepResult<()> {
        if self.window == 0 {
            return invalid("window must be ≥ 1 pixel");
        }
        if self.positives == 0 {
            return invalid("positives per reference must be > 0");
        }
        if self.negative_offset == 0 {
            return invalid("negative_offset must be > 0");
        }
        Ok(())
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
    let step = input.planes.inverse_step() * opts.negative_offset as f64;
    let (inv_lo, inv_hi) = (1.0 / zmax, 1.0 / zmin);
    for (x, y, z) in candidates {
        if out.pairs() == opts.positives {
            break;
        }
        // Round through f32 first: the stored depth is what the trainer sees, so the
        // negative is exactly `negative_offset` planes from the *stored* positive.
        let z = z as f32 as f64;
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

    fn opts(positives: usize) -> SamplingOptions {
        SamplingOptions {
            window: 16,
            positives,
            negative_offset: 15,
            seed: 3,
        }
    }

    #[test]
    fn negatives_switch_side_at_the_range_ends_and_windows_fit() {
        let (r, s) = (camera(0.0), camera(0.5));
        let planes = PlaneSpacing {
            min_depth: 5.0,
            max_depth: 20.0,
            planes: 256,
        };
        let input = ReferenceInput {
            scene: 1,
            reference: 0,
            camera: &r,
            sources: vec![(1, &s)],
            planes,
        };
        // A plane 5 planes behind the nearest one: only the farther side is in range.
        let z = 1.0 / (1.0 / 5.0 - 5.0 * planes.inverse_step());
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
            let steps = planes.index_of(n.depth as f64) - planes.index_of(p.depth as f64);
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

    #[test]
    fn no_samples_outside_the_depth_range_or_with_a_bad_source_list() {
        let (r, s) = (camera(0.0), camera(0.5));
        let planes = PlaneSpacing {
            min_depth: 5.0,
            max_depth: 20.0,
            planes: 256,
        };
        let far = plane_points(&r, 25.0);
        let all: Vec<usize> = (0..far.len()).collect();
        let input = ReferenceInput {
            scene: 0,
            reference: 0,
            camera: &r,
            sources: vec![(1, &s)],
            planes,
        };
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
}
