//! `mpsim reconstruct`: every listed view's depth map, then one fused point cloud (the job is
//! [`crate::reconstruct`]; this file is its arguments).

use crate::depth_job::{DepthJobSpec, Similarity, thread_pool};
use crate::fusion::FusionOptions;
use crate::learned::backend::BackendKind;
use crate::learned::inference::Engine;
use crate::reconstruct::{ReconstructJob, Shard, ViewList};
use crate::scene::DepthRange;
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
    /// Output folder: depth/<view>.{pfm,confidence.pfm,png,json}, fused.ply, reconstruct.json.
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
    #[arg(long, value_enum, default_value_t = Similarity::Zncc)]
    pub similarity: Similarity,
    /// Views per depth map, reference included.
    #[arg(long, default_value_t = 5)]
    pub views: usize,
    #[arg(long, default_value_t = 256)]
    pub planes: usize,
    /// Matching window side (default: the similarity's own, as in `mpsim infer`).
    #[arg(long)]
    pub window: Option<usize>,
    /// Image scale of the depth maps (0.5 = half resolution).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    #[arg(long, default_value = "mean")]
    pub consensus: String,
    #[arg(long, default_value_t = 0)]
    pub box_filter: usize,
    /// Depth range to sweep in the scene's unit (default: each view's own range).
    #[arg(long, num_args = 2, value_names = ["MIN", "MAX"], allow_negative_numbers = true)]
    pub depth_range: Option<Vec<f64>>,
    /// Model for the learned similarities (default: the shipped one).
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = BackendKind::Flex)]
    pub backend: BackendKind,
    #[arg(long, default_value_t = 192)]
    pub tile: usize,
    /// Learned cascade: score only each pixel's K best ZNCC planes (see `mpsim infer --help`).
    #[arg(long, value_name = "K")]
    pub prune: Option<usize>,
    #[arg(long, value_enum, default_value_t = Engine::Auto)]
    pub engine: Engine,
    #[arg(long)]
    pub no_subpixel: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

pub fn run(args: ReconstructArgs) -> anyhow::Result<()> {
    let depth_range = match args.depth_range.as_deref() {
        None => None,
        Some([min, max]) => Some(DepthRange::new(*min, *max).map_err(|m| anyhow::anyhow!("--depth-range: {m}"))?),
        Some(v) => anyhow::bail!("--depth-range takes MIN MAX, got {} values", v.len()),
    };
    let sweep = DepthJobSpec {
        format: args.format.clone(),
        views: args.views,
        planes: args.planes,
        window: args.window,
        scale: args.scale,
        consensus: args.consensus.parse()?,
        box_filter: args.box_filter,
        depth_range,
        model: args.model.clone(),
        backend: args.backend,
        tile: args.tile,
        prune: args.prune,
        engine: args.engine,
        subpixel: !args.no_subpixel,
        ..DepthJobSpec::new(args.scene.clone(), String::new(), args.similarity)
    };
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
    let pool = thread_pool(args.threads)?;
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
    Ok(())
}
