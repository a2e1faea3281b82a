//! Nearest-neighbour distances between point sets with a k-d tree (kiddo, immutable: it copes
//! with the many equal coordinates of gridded or planar clouds).

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Point3;
use rayon::prelude::*;
use std::num::NonZero;

/// A k-d tree over a point set, queried for the distance to the nearest point.
pub struct NearestPoints {
    tree: ImmutableKdTree<f64, 3>,
    len: usize,
}

impl NearestPoints {
    /// `points` must not be empty (callers check, with the file name at hand).
    pub fn new(points: &[Point3<f64>]) -> Self {
        let coords: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        NearestPoints {
            tree: ImmutableKdTree::new_from_slice(&coords),
            len: points.len(),
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Euclidean distance from `q` to the nearest point of the set.
    pub fn distance(&self, q: &Point3<f64>) -> f64 {
        self.tree
            .nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z])
            .distance
            .sqrt()
    }

    /// Indices of the points within `radius` of `q` (inclusive, like MATLAB's `rangesearch`).
    pub fn within(&self, q: &Point3<f64>, radius: f64) -> Vec<usize> {
        self.tree
            .within_unsorted::<SquaredEuclidean>(&[q.x, q.y, q.z], radius * radius)
            .into_iter()
            .map(|n| n.item as usize)
            .collect()
    }

    /// Distance from `q` to the nearest point if it is ≤ `bound`, else infinity. Far queries
    /// stay cheap: an unbounded search from far away visits most of the tree (the official
    /// `MaxDistCP.m` likewise only searches within MaxDist).
    pub fn distance_within(&self, q: &Point3<f64>, bound: f64) -> f64 {
        let one = NonZero::<usize>::MIN;
        let p = [q.x, q.y, q.z];
        let ball = |r: f64| {
            self.tree
                .nearest_n_within::<SquaredEuclidean>(&p, r * r, one, true)
                .first()
                .map(|n| n.distance.sqrt())
        };
        // Growing balls: kiddo's bounded search does not shrink its radius as it finds closer
        // points, so a ball much larger than the answer visits every point inside it.
        for f in [64.0, 16.0, 4.0, 1.0] {
            if let Some(d) = ball(bound / f) {
                return d;
            }
        }
        f64::INFINITY
    }

    /// Distances from every point of `from` to this set, in parallel; exact up to `bound`,
    /// infinity beyond (pass infinity for exact distances everywhere).
    pub fn distances(&self, from: &[Point3<f64>], bound: f64) -> Vec<f64> {
        if bound.is_finite() {
            from.par_iter().map(|q| self.distance_within(q, bound)).collect()
        } else {
            from.par_iter().map(|q| self.distance(q)).collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn bounded_distances_match_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut pt = |s: f64| {
            Point3::new(
                rng.random::<f64>() * s,
                rng.random::<f64>() * s,
                rng.random::<f64>() * s,
            )
        };
        let set: Vec<Point3<f64>> = (0..3000).map(|_| pt(10.0)).collect();
        let queries: Vec<Point3<f64>> = (0..500).map(|_| pt(30.0)).collect();
        let tree = NearestPoints::new(&set);
        let exact: Vec<f64> = queries
            .iter()
            .map(|q| set.iter().map(|p| (p - q).norm()).fold(f64::INFINITY, f64::min))
            .collect();
        let bounded = tree.distances(&queries, 2.0);
        let unbounded = tree.distances(&queries, f64::INFINITY);
        let mut beyond = 0;
        for ((e, b), u) in exact.iter().zip(&bounded).zip(&unbounded) {
            assert!((e - u).abs() < 1e-12);
            if *e <= 2.0 {
                assert!((e - b).abs() < 1e-12, "{e} vs {b}");
            } else {
                assert_eq!(*b, f64::INFINITY);
                beyond += 1;
            }
        }
        assert!(beyond > 100 && beyond < 490, "{beyond}");
        let near = tree.within(&set[0], 1.0);
        let brute = set.iter().filter(|p| (*p - set[0]).norm() <= 1.0).count();
        assert!(near.contains(&0) && near.len() == brute);
    }
}
