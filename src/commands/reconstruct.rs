//! `mpsim reconstruct`: every listed view's depth map, then one fused point cloud (the job is
//! [`crate::reconstruct`]; this file is its arguments).

use crate::commands::infer::SweepArgs;
use crate::depth_job::thread_pool;
use crate::fusion::FusionOptions;
use crate::reconstruct::{ReconstructJob, Shard, ViewList};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct ReconstructArgs {
    /// Scene folder.
    #[arg(long)]
    pub scene: PathBuf,
    /// Scene layout (default: detected from the folder).
    #[arg(long)]
    pub format: Option<String>,
    /// Views that get a depth map: "all" or a comma-separated list of names.
    #[arg(long, default_value = "all")]
    pub refs: String,
    /// Output folder: depth/<view>.{pfm,confidence.pfm,png,json}, fused.ply, reconstruct.json,
    /// and colmap/ (the depth maps as a COLMAP workspace that `colmap stereo_fusion` fuses).
    #[arg(long)]
    pub out: PathBuf,
    /// Compute only every N-th view, starting at I (0 ≤ I < N), and do not fuse: split the
    /// views over machines that share --out, then run once more with --fuse-only.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Skip the depth maps; fuse what depth/ holds (every listed view must be there).
    #[arg(long)]
    pub fuse_only: bool,
    /// Recompute views whose depth map already exists with the same settings.
    #[arg(long)]
    pub force: bool,
    /// Fusion: other depth maps that must agree with a pixel for it to be kept.
    #[arg(long, default_value_t = 2)]
    pub min_views: usize,
    /// Fusion: largest relative depth difference of an agreeing view.
    #[arg(long, default_value_t = 0.01)]
    pub max_depth_diff: f64,
    /// Fusion: largest reprojection error (pixels) of an agreeing view.
    #[arg(long, default_value_t = 1.0)]
    pub max_reprojection: f64,
    /// Fusion: pixels with a lower sweep confidence take no part.
    #[arg(long, default_value_t = 0.0)]
    pub min_confidence: f32,
    #[command(flatten)]
    pub sweep: SweepArgs,
}

pub fn run(args: ReconstructArgs) -> anyhow::Result<()> {
    let sweep = args
        .sweep
        .spec(args.scene.clone(), String::new(), args.format.clone(), None)?;
    sweep.validate()?;
    let job = ReconstructJob {
        sweep,
        refs: args.refs.parse::<ViewList>()?,
        out: args.out.clone(),
        shard: args.shard.as_deref().map(str::parse::<Shard>).transpose()?,
        fuse_only: args.fuse_only,
        force: args.force,
        fusion: FusionOptions {
            min_views: args.min_views,
            max_depth_diff: args.max_depth_diff,
            max_reprojection: args.max_reprojection,
            min_confidence: args.min_confidence,
        },
    };
    let pool = thread_pool(args.sweep.threads)?;
    let summary = pool.install(|| job.run())?;
    let computed = summary.views.iter().filter(|v| v.get("seconds").is_some()).count();
    eprintln!(
        "reconstruct: {computed} depth maps computed, {} skipped (already done)",
        summary.views.len() - computed
    );
    match summary.fusion {
        Some((f, seconds)) => eprintln!(
            "fused {} points from {} candidate pixels ({} inconsistent, {} merged) in {seconds:.1} s → {}",
            f.points,
            f.candidate_pixels,
            f.inconsistent,
            f.merged,
            args.out.join("fused.ply").display()
        ),
        None => eprintln!("shard done; fuse with --fuse-only once every shard has finished"),
    }
    if let Some(w) = summary.workspace {
        eprintln!(
            "COLMAP workspace: {} images, {} sparse points → {}",
            w.images,
            w.points3d,
            args.out.join(crate::reconstruct::COLMAP_WORKSPACE).display()
        );
    }
    Ok(())
}
