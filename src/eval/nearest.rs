//! Nearest-neighbour distances between point sets with a k-d tree (kiddo, immutable: it copes
//! with the many equal coordinates of gridded or planar clouds).

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Point3;
use rayon::prelude::*;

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

    /// Distances from every point of `from` to this set, in parallel.
    pub fn distances(&self, from: &[Point3<f64>]) -> Vec<f64> {
        from.par_iter().map(|q| self.distance(q)).collect()
    }
}
