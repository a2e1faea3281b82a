//! Times the source warp alone (`warp::warp_row`, single thread, the AVX2 build the costs use)
//! over every row, plane and source of a real sweep, and counts the invalid (NaN) samples:
//!
//!     cargo run --release --example warp_micro -- SCENE REF SCALE [REPEATS]
//!
//! e.g. `../shared/data/hololens/000 00120 1` (projective) or
//! `../shared/data/middlebury2005/Art 1 0.39` (translation): the two scenes of
//! `scripts/bench_warp_paths.sh`.

use mpsim::depth_job::{DepthJobSpec, Similarity, prepare};
use mpsim::gray_image::GrayImage;
use mpsim::sweep::homography::PlaneHomography;
use mpsim::sweep::warp::{WarpPath, warp_row};
use nalgebra::Matrix3;
use std::time::Instant;

/// Warps every row of every job (`stats`: also sums the valid samples and counts the NaNs,
/// outside the timed runs).
#[inline(always)]
fn warp_all(jobs: &[(&GrayImage, Matrix3<f64>)], w: usize, h: usize, row: &mut [f32], stats: bool) -> (f64, usize) {
    let (mut sum, mut nan) = (0.0f64, 0usize);
    for (img, hom) in jobs {
        for y in 0..h {
            warp_row(img, hom, y, &mut row[..w]);
            std::hint::black_box(&mut *row);
            if stats {
                for &v in &row[..w] {
                    if v.is_nan() {
                        nan += 1;
                    } else {
                        sum += v as f64;
                    }
                }
            }
        }
    }
    (sum, nan)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn warp_all_avx2(
    jobs: &[(&GrayImage, Matrix3<f64>)],
    w: usize,
    h: usize,
    row: &mut [f32],
    stats: bool,
) -> (f64, usize) {
    warp_all(jobs, w, h, row, stats)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(args.len() >= 3, "usage: warp_micro SCENE REF SCALE [REPEATS]");
    let repeats: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(3);
    let spec = DepthJobSpec {
        scale: args[2].parse()?,
        ..DepthJobSpec::new(&args[0], &args[1], Similarity::Zncc)
    };
    let prep = prepare(&spec)?;
    let views = prep.views();
    let r = &views.reference;
    let (w, h) = (r.image.width, r.image.height);
    let mut jobs = Vec::new();
    for s in &views.sources {
        let ph = PlaneHomography::new(&r.camera, &s.camera);
        for p in 0..prep.planes.len() {
            jobs.push((&s.image, ph.at_depth(prep.planes.depth(p))));
        }
    }
    let path = jobs.iter().map(|(_, h)| WarpPath::of(h)).max().unwrap();
    let mut row = vec![0.0f32; w];
    let mut best = f64::INFINITY;
    let mut stats = (0.0, 0);
    for run in 0..=repeats.max(1) {
        let count = run == 0;
        let t = Instant::now();
        #[cfg(target_arch = "x86_64")]
        let s = if mpsim::sweep::simd::has_avx2_fma() {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            unsafe { warp_all_avx2(&jobs, w, h, &mut row, count) }
        } else {
            warp_all(&jobs, w, h, &mut row, count)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let s = warp_all(&jobs, w, h, &mut row, count);
        if count {
            stats = s;
        } else {
            best = best.min(t.elapsed().as_secs_f64());
        }
    }
    let samples = (jobs.len() * w * h) as f64;
    println!(
        "{} {w}×{h}, {} planes × {} sources, {} path: {:.2} ns/sample ({:.0} M samples/s), {:.1} % invalid, checksum {:.6e}",
        args[0],
        prep.planes.len(),
        views.sources.len(),
        path.name(),
        best / samples * 1e9,
        samples / best / 1e6,
        100.0 * stats.1 as f64 / samples,
        stats.0
    );
    Ok(())
}
