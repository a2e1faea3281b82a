//! Sweep throughput: pixel·plane·view evaluations per second of a whole depth map (cost,
//! consensus and winner-take-all together), the unit the bar is stated in.

use crate::error::Result;
use crate::sweep::cost::{PlaneCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;
use crate::sweep::homography::PlaneHomography;
use crate::sweep::plane_sweep::{PlaneSweep, SweepOptions};
use crate::sweep::warp::WarpPath;
use crate::table::Table;
use std::time::Instant;

/// One timed configuration.
#[derive(Clone, Debug)]
pub struct Throughput {
    pub cost: String,
    pub width: usize,
    pub height: usize,
    pub planes: usize,
    pub sources: usize,
    pub threads: usize,
    /// Fastest of the repetitions (seconds for one depth map).
    pub seconds: f64,
    /// The most general warp path any source takes at the middle plane (rectified sets:
    /// translation; posed video, DTU, COLMAP: projective).
    pub warp: WarpPath,
}

impl Throughput {
    /// W·H·planes·sources.
    pub fn evaluations(&self) -> f64 {
        (self.width * self.height * self.planes * self.sources) as f64
    }

    /// Millions of pixel·plane·view evaluations per second.
    pub fn mega_evals_per_second(&self) -> f64 {
        self.evaluations() / self.seconds / 1e6
    }
}

/// Times `repeats` (≥ 1) full sweeps of `views` with `cost` in the current rayon pool and
/// keeps the fastest.
pub fn measure(
    views: &SweepViews,
    planes: &DepthPlanes,
    cost: &dyn PlaneCost,
    options: &SweepOptions,
    repeats: usize,
) -> Result<Throughput> {
    let sweep = PlaneSweep::new(options.clone());
    let mut best = f64::INFINITY;
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        let result = sweep.run(views, planes, cost)?;
        best = best.min(t.elapsed().as_secs_f64());
        std::hint::black_box(&result);
    }
    let r = &views.reference.image;
    Ok(Throughput {
        cost: cost.name(),
        width: r.width,
        height: r.height,
        planes: planes.len(),
        sources: views.sources.len(),
        threads: rayon::current_num_threads(),
        seconds: best,
        warp: warp_path(views, planes),
    })
}

/// The most general [`WarpPath`] of the sources at the middle plane. (For the rigid cameras
/// here a plane's homography is projective for one plane exactly when it is for all.)
pub fn warp_path(views: &SweepViews, planes: &DepthPlanes) -> WarpPath {
    let depth = planes.depth(planes.len() / 2);
    views
        .sources
        .iter()
        .map(|s| WarpPath::of(&PlaneHomography::new(&views.reference.camera, &s.camera).at_depth(depth)))
        .max()
        .unwrap_or(WarpPath::Translation)
}

/// The Markdown/CSV table of a benchmark run.
pub fn table(rows: &[Throughput]) -> Table {
    let mut t = Table::new([
        "similarity",
        "image",
        "planes",
        "sources",
        "threads",
        "warp",
        "seconds",
        "M pixel·plane·view/s",
    ]);
    for r in rows {
        t.push([
            r.cost.clone(),
            format!("{}×{}", r.width, r.height),
            r.planes.to_string(),
            r.sources.to_string(),
            r.threads.to_string(),
            r.warp.name().to_string(),
            format!("{:.2}", r.seconds),
            format!("{:.1}", r.mega_evals_per_second()),
        ]);
    }
    t
}
