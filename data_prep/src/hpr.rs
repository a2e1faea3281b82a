//! Katz, Tal and Basri, "Direct visibility of point sets" (SIGGRAPH 2007): hidden-point removal
//! without a surface. Points are expressed relative to the viewpoint and spherically flipped,
//! p̂ = p + 2(R − ‖p‖)·p/‖p‖ with R = max‖p‖·10^γ; a point is visible iff its flipped image is a
//! vertex of the convex hull of the flipped points plus the viewpoint. Larger γ marks more
//! points visible (a wider "visibility cone" per point); everything is f64.
//!
//! Cost: the flipped cloud is a thin shell, nearly every point is a hull vertex, and quickhull
//! grows faster than linearly. Measured on Middlebury Art at half resolution (one core of a
//! shared 2-core machine, γ = 4, including ~1 s of loading): 50 k points 2 s, 200 k ≈ 3 s,
//! 400 k 23 s, 733 k 116 s. Hence `max_points` (default 200 k).
//!
//! The hull is parry3d-f64's quickhull, which returns hull vertices as copies of its input
//! points; we map them back to input indices by their exact bit patterns.

use crate::error::{PrepError, PrepResult, invalid};
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[derive(Clone, Debug, PartialEq)]
pub struct HprOptions {
    /// Flip-radius exponent γ: R = max‖p − viewpoint‖ · 10^γ.
    pub gamma: f64,
    /// Clouds larger than this are subsampled (deterministically, from `seed`) before the hull;
    /// only subsampled points can come out visible. 0 = never subsample.
    pub max_points: usize,
    /// Seed of the subsample.
    pub seed: u64,
}

impl Default for HprOptions {
    fn default() -> Self {
        HprOptions {
            gamma: 4.0,
            max_points: 200_000,
            seed: 0,
        }
    }
}

impl HprOptions {
    pub fn validate(&self) -> PrepResult<()> {
        if !(self.gamma.is_finite() && (-1.0..=8.0).contains(&self.gamma)) {
            return invalid(format!("HPR gamma = {} must be finite and in [-1, 8]", self.gamma));
        }
        if self.max_points != 0 && self.max_points < 4 {
            return invalid(format!(
                "HPR max_points = {} must be 0 (no limit) or ≥ 4",
                self.max_points
            ));
        }
        Ok(())
    }
}

/// Indices (ascending) of the points of `points` visible from `viewpoint`.
///
/// Fails on an empty cloud, a non-finite point or viewpoint, or a hull that cannot be built
/// (e.g. fewer than 3 distinct points). Points coinciding with the viewpoint are never visible.
pub fn hidden_point_removal(
    points: &[Point3<f64>],
    viewpoint: &Point3<f64>,
    opts: &HprOptions,
) -> PrepResult<Vec<usize>> {
    opts.validate()?;
    if points.is_empty() {
        return invalid("hidden-point removal: the point cloud is empty");
    }
    if !viewpoint.coords.iter().all(|v| v.is_finite()) {
        return invalid(format!("hidden-point removal: viewpoint {viewpoint} is not finite"));
    }
    if let Some(i) = points.iter().position(|p| !p.coords.iter().all(|v| v.is_finite())) {
        return invalid(format!("hidden-point removal: point {i} ({}) is not finite", points[i]));
    }
    let chosen = subsample(points.len(), opts.max_points, opts.seed);
    // Relative to the viewpoint, dropping points on it (they have no direction to flip along).
    let rel: Vec<(usize, nalgebra::Vector3<f64>)> = chosen
        .into_iter()
        .map(|i| (i, points[i] - viewpoint))
        .filter(|(_, v)| v.norm() > 0.0)
        .collect();
    if rel.len() < 3 {
        return invalid(format!(
            "hidden-point removal needs at least 3 points apart from the viewpoint, got {}",
            rel.len()
        ));
    }
    let max_norm = rel.iter().map(|(_, v)| v.norm()).fold(0.0, f64::max);
    let radius = max_norm * 10f64.powf(opts.gamma);
    // [n + 1] flipped points, the viewpoint (origin) last.
    let mut flipped: Vec<Point3<f64>> = rel
        .iter()
        .map(|(_, v)| {
            let n = v.norm();
            Point3::from(v * ((2.0 * radius - n) / n))
        })
        .collect();
    flipped.push(Point3::origin());
    let (hull_vertices, _faces) =
        parry3d_f64::transformation::try_convex_hull(&flipped).map_err(|e| PrepError::Hull(format!("{e:?}")))?;

    // Map hull vertices back to input indices by exact coordinates (duplicates all count).
    let key = |p: &Point3<f64>| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
    let mut by_key: Vec<([u64; 3], usize)> = flipped[..rel.len()]
        .iter()
        .zip(&rel)
        .map(|(p, (i, _))| (key(p), *i))
        .collect();
    by_key.sort_unstable();
    let mut visible = Vec::with_capacity(hull_vertices.len());
    for v in &hull_vertices {
        let k = key(v);
        let start = by_key.partition_point(|(b, _)| *b < k);
        visible.extend(by_key[start..].iter().take_while(|(b, _)| *b == k).map(|(_, i)| *i));
    }
    visible.sort_unstable();
    visible.dedup();
    Ok(visible)
}

/// Ascending indices of a deterministic subset of `max` of `n` items (all when `max` is 0 or ≥ n).
pub fn subsample(n: usize, max: usize, seed: u64) -> Vec<usize> {
    if max == 0 || n <= max {
        return (0..n).collect();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut chosen = rand::seq::index::sample(&mut rng, n, max).into_vec();
    chosen.sort_unstable();
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn convex_cloud_seen_from_outside_shows_its_near_half() {
        // Points on a unit sphere centred 10 units in front of the viewpoint: a point is truly
        // visible iff its outward normal faces the viewpoint (beyond the tangent cone).
        let mut pts = Vec::new();
        let n = 2000;
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        for i in 0..n {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - y * y).sqrt();
            let th = golden * i as f64;
            pts.push(Point3::new(r * th.cos(), y, 10.0 + r * th.sin()));
        }
        let eye = Point3::origin();
        // γ must suit the density: for 2000 points γ = 3 is right; the default γ = 4 (tuned on
        // ~200 k-point clouds) calls almost the whole sphere visible here. Larger γ never
        // marks fewer points visible.
        let with = |gamma| {
            hidden_point_removal(
                &pts,
                &eye,
                &HprOptions {
                    gamma,
                    max_points: 0,
                    seed: 0,
                },
            )
            .unwrap()
        };
        let counts: Vec<usize> = [1.0, 2.0, 3.0, 4.0].map(|g| with(g).len()).to_vec();
        assert!(counts.windows(2).all(|w| w[0] <= w[1]), "{counts:?}");
        let vis = with(3.0);
        let truly = |p: &Point3<f64>| (p - Point3::new(0.0, 0.0, 10.0)).dot(&(eye - p)) > 0.0;
        let mut is_vis = vec![false; n];
        for &i in &vis {
            is_vis[i] = true;
        }
        let false_vis = (0..n).filter(|&i| is_vis[i] && !truly(&pts[i])).count();
        let missed = (0..n).filter(|&i| !is_vis[i] && truly(&pts[i])).count();
        let truly_n = (0..n).filter(|&i| truly(&pts[i])).count();
        eprintln!(
            "sphere: {} visible, {truly_n} truly, {false_vis} false, {missed} missed",
            vis.len()
        );
        assert!(missed == 0, "{missed} truly visible points marked hidden");
        // The hidden points HPR keeps are grazing ones just past the silhouette.
        assert!(false_vis * 10 < truly_n, "{false_vis} hidden points marked visible");
        let cos_to_eye = |p: &Point3<f64>| {
            (p - Point3::new(0.0, 0.0, 10.0))
                .normalize()
                .dot(&(eye - p).normalize())
        };
        let worst = (0..n)
            .filter(|&i| is_vis[i])
            .map(|i| cos_to_eye(&pts[i]))
            .fold(1.0, f64::min);
        assert!(worst > -0.2, "a point facing away (cos {worst:.3}) is marked visible");
    }

    #[test]
    fn bad_clouds_are_rejected_with_the_reason() {
        let o = HprOptions::default();
        let e = hidden_point_removal(&[], &Point3::origin(), &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("empty"), "{e}");
        let pts = vec![
            Point3::new(1.0, 0.0, 5.0),
            Point3::new(f64::NAN, 0.0, 1.0),
            Point3::new(0.0, 1.0, 5.0),
        ];
        let e = hidden_point_removal(&pts, &Point3::origin(), &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("point 1") && e.contains("not finite"), "{e}");
        let bad = HprOptions { gamma: f64::NAN, ..o };
        assert!(hidden_point_removal(&pts[..1], &Point3::origin(), &bad).is_err());
    }

    #[test]
    fn subsample_is_deterministic_sorted_and_seed_dependent() {
        let a = subsample(1000, 100, 7);
        assert_eq!(a, subsample(1000, 100, 7));
        assert_ne!(a, subsample(1000, 100, 8));
        assert!(a.windows(2).all(|w| w[0] < w[1]) && a.len() == 100);
        assert_eq!(subsample(5, 0, 1), vec![0, 1, 2, 3, 4]);
    }
}
