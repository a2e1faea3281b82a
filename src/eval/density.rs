//! Point-density reduction of the DTU protocol (`reducePts_haa.m`): visit the points in random
//! order; each point still kept removes every other point within `dst`. Afterwards no two kept
//! points are within `dst` of each other (a kept point would have removed the other), so every
//! surface patch weighs by its area, not by how densely a method sampled it.

use crate::eval::nearest::NearestPoints;
use nalgebra::Point3;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rayon::prelude::*;

/// Points queried in parallel per round; the removal pass over them is sequential.
const CHUNK: usize = 1 << 16;

/// Indices (ascending) of the points kept at minimum spacing `dst` (> `dst` apart). The visiting
/// order is a seeded shuffle, so a run is reproducible; the official code uses `randperm`.
pub fn reduce_density(points: &[Point3<f64>], dst: f64, seed: u64) -> Vec<usize> {
    let n = points.len();
    if n == 0 || dst <= 0.0 {
        return (0..n).collect();
    }
    let tree = NearestPoints::new(points);
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    let mut keep = vec![true; n];
    for chunk in order.chunks(CHUNK) {
        // Neighbour lists of points already removed are not needed; skip them up front.
        let lists: Vec<Option<Vec<usize>>> = chunk
            .par_iter()
            .map(|&i| keep[i].then(|| tree.within(&points[i], dst)))
            .collect();
        for (&i, list) in chunk.iter().zip(lists) {
            if let (true, Some(list)) = (keep[i], list) {
                for j in list {
                    keep[j] = false;
                }
                keep[i] = true;
            }
        }
    }
    (0..n).filter(|&i| keep[i]).collect()
}
