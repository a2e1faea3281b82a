//! `mpsim bench`: throughput tables. `classic`: the sweep (SAD, ZNCC at several windows) on a
//! real scene, in pixel·plane·view evaluations per second. `learned`: training samples/s and
//! learned-sweep scores/s for the paper and tiny networks, with counted GFLOP/s beside a
//! matrix-multiply peak measured in the same run (`learned::bench`).

use crate::bench::{Throughput, measure, table};
use crate::commands::infer::{InferArgs, Similarity, build_cost, prepare, thread_pool};
use crate::error::{Error, Result};
use crate::learned::backend::BackendKind;
use crate::learned::bench::{LearnedBenchOptions, run_learned_bench};
use crate::sweep::plane_sweep::SweepOptions;
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Scene folder (default: Middlebury 2005 Art from the shared data,
    /// $MPSIM_SHARED_DATA/middlebury2005/Art or ../shared/data/middlebury2005/Art).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Scene layout (default: detected).
    #[arg(long)]
    pub format: Option<String>,
    /// Reference view name.
    #[arg(long = "ref", default_value = "1")]
    pub reference: String,
    /// Source views by name (default: the nearest views, see --views).
    #[arg(long, value_delimiter = ',')]
    pub sources: Option<Vec<String>>,
    /// Views per depth map, reference included.
    #[arg(long, default_value_t = 5)]
    pub views: usize,
    #[arg(long, default_value_t = 0.5)]
    pub scale: f64,
    #[arg(long, default_value_t = 256)]
    pub planes: usize,
    /// Similarities to time.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Similarity::Sad, Similarity::Zncc])]
    pub similarities: Vec<Similarity>,
    /// Window sides to time.
    #[arg(long, value_delimiter = ',', default_values_t = [7, 32])]
    pub windows: Vec<usize>,
    /// Pairwise consensus ("mean" or "bestk:K").
    #[arg(long, default_value = "mean")]
    pub consensus: String,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Runs per configuration; the fastest is reported.
    #[arg(long, default_value_t = 1)]
    pub repeats: usize,
    /// Also write the table as CSV (or JSON for a .json name); the learned table goes to
    /// NAME-learned.EXT beside it.
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// Which benchmarks to run.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Suite::Classic, Suite::Learned])]
    pub suite: Vec<Suite>,
    /// Leave the paper-size network (2048-wide head, slow on CPU) out of the learned benchmark.
    #[arg(long)]
    pub no_paper_model: bool,
    /// Backend for the learned benchmark.
    #[arg(long, value_enum, default_value_t = BackendKind::Flex)]
    pub backend: BackendKind,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    Classic,
    Learned,
}

fn default_scene() -> PathBuf {
    std::env::var_os("MPSIM_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../shared/data"))
        .join("middlebury2005/Art")
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let pool = thread_pool(args.threads)?;
    if args.suite.contains(&Suite::Classic) {
        pool.install(|| bench(&args))?;
    }
    if args.suite.contains(&Suite::Learned) {
        let opts = LearnedBenchOptions {
            backend: args.backend,
            paper_model: !args.no_paper_model,
            ..LearnedBenchOptions::default()
        };
        let t = pool.install(|| run_learned_bench(&opts))?;
        println!(
            "\nLearned similarity on {} ({} threads)\n",
            args.backend,
            rayon::current_num_threads()
        );
        print!("{}", t.to_markdown());
        if let Some(path) = &args.output {
            let stem = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let ext = path
                .extension()
                .map(|e| e.to_string_lossy().into_owned())
                .unwrap_or_else(|| "csv".into());
            t.write(&path.with_file_name(format!("{stem}-learned.{ext}")))?;
        }
    }
    Ok(())
}

fn bench(args: &BenchArgs) -> Result<()> {
    if args.windows.is_empty() || args.similarities.is_empty() {
        return Err(Error::config("--windows and --similarities need at least one value"));
    }
    let infer = |similarity: Similarity, window: usize| InferArgs {
        scene: args.scene.clone().unwrap_or_else(default_scene),
        format: args.format.clone(),
        reference: args.reference.clone(),
        similarity,
        views: args.views,
        planes: args.planes,
        window,
        scale: args.scale,
        out: PathBuf::new(),
        consensus: args.consensus.clone(),
        box_filter: 0,
        depth_range: None,
        sources: args.sources.clone(),
        model: None,
        backend: Default::default(),
        tile: 128,
        planes_per_call: 8,
        no_subpixel: false,
        threads: args.threads,
        error_threshold: None,
        min_confidence: 0.0,
    };
    let max_window = args.windows.iter().copied().max().unwrap_or(1);
    let prep = prepare(&infer(args.similarities[0], max_window))?;
    let views = prep.views();
    let mut rows: Vec<Throughput> = Vec::new();
    for &similarity in &args.similarities {
        for &window in &args.windows {
            let cost = build_cost(&infer(similarity, window), views.sources.len())?;
            let row = measure(
                &views,
                &prep.planes,
                cost.as_ref(),
                &SweepOptions::default(),
                args.repeats,
            )?;
            eprintln!(
                "{}: {:.2} s, {:.1} M pixel·plane·view/s",
                row.cost,
                row.seconds,
                row.mega_evals_per_second()
            );
            rows.push(row);
        }
    }
    let t = table(&rows);
    println!(
        "Scene {} view {} at scale {} ({} threads)\n",
        prep.scene.name,
        views.reference.name,
        args.scale,
        rayon::current_num_threads()
    );
    print!("{}", t.to_markdown());
    if let Some(path) = &args.output {
        t.write(path)?;
    }
    Ok(())
}
