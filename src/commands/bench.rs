//! `mpsim bench`: throughput tables. `classic`: the sweep (SAD, ZNCC at several windows) on a
//! real scene, in pixel·plane·view evaluations per second. `learned`: training samples/s and
//! learned-sweep scores/s for the paper and tiny networks, with counted GFLOP/s beside a
//! matrix-multiply peak measured in the same run (`learned::bench`). `filters`: one sweep with
//! every `--filters` map (`infer --also-filters`) against one sweep per filter, same costs and
//! same run. `--json FILE` writes every measured row of the suites (and the learned rows by
//! `torch_bench.py` key) to one file.

use crate::bench::{Throughput, measure, table};
use crate::depth_job::{DepthJobSpec, Similarity, build_cost, prepare, thread_pool};
use crate::error::{Error, Result};
use crate::learned::backend::BackendKind;
use crate::learned::bench::{DepthMapBench, LearnedBench, LearnedBenchOptions, run_learned_bench};
use crate::sweep::cost_filter::CostFilter;
use crate::sweep::plane_sweep::SweepOptions;
use crate::table::Table;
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
    /// Runs per configuration: classic keeps the fastest (default 1), learned the median after
    /// a warm-up (default 3).
    #[arg(long)]
    pub repeats: Option<usize>,
    /// Also write the table as CSV (or JSON for a .json name); the learned table goes to
    /// NAME-learned.EXT beside it.
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// Write every measured row of the suites that ran as JSON: the thread count, one object
    /// per row, and the learned rates under torch_bench.py's keys.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Which benchmarks to run.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Suite::Classic, Suite::Learned])]
    pub suite: Vec<Suite>,
    /// Leave the paper-size network (2048-wide head, slow on CPU) out of the learned benchmark.
    #[arg(long)]
    pub no_paper_model: bool,
    /// Planes of the learned suite's whole-depth-map rows (bundled Art sample, learned and
    /// ZNCC 9×9 in the same run); 0 leaves them out.
    #[arg(long, default_value_t = 16)]
    pub map_planes: usize,
    /// Backend for the learned benchmark.
    #[arg(long, value_enum, default_value_t = BackendKind::Flex)]
    pub backend: BackendKind,
    /// Cost filters of the filters suite ("N": N×N box, "NgE": guided; the first
    /// --similarities and --windows entry is the cost; default: the video grid's 16).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0,5,7,9,11,15,21,31,9g64,15g16,15g64,15g256,21g64,21g256,31g16,31g64"
    )]
    pub filters: Vec<CostFilter>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    Classic,
    Learned,
    /// One sweep with every --filters map against one sweep per filter.
    Filters,
}

fn default_scene() -> PathBuf {
    std::env::var_os("MPSIM_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../shared/data"))
        .join("middlebury2005/Art")
}

/// One measured row of `--json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BenchRow {
    /// "classic" or "learned".
    pub suite: String,
    /// The similarity (classic) or network (learned).
    pub model: String,
    pub measurement: String,
    /// `torch_bench.py`'s key for this measurement, when the shapes are the peer's.
    pub key: Option<String>,
    pub throughput: f64,
    pub unit: String,
    /// Achieved GFLOP/s, matmul peak and their ratio in %: learned rows only.
    pub gflops: Option<f64>,
    pub percent_of_peak: Option<f64>,
    pub peak_gflops: Option<f64>,
    /// Seconds of one run (classic rows: one whole depth map).
    pub seconds: Option<f64>,
}

/// The `--json` file.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchJson {
    pub threads: usize,
    pub rows: Vec<BenchRow>,
    /// Learned throughput by `torch_bench.py` key (paper_train_sps, …, sgemm_gflops).
    pub keys: std::collections::BTreeMap<String, f64>,
}

fn classic_rows(rows: &[Throughput]) -> Vec<BenchRow> {
    rows.iter()
        .map(|r| BenchRow {
            suite: "classic".into(),
            model: r.cost.clone(),
            measurement: format!(
                "sweep, {}×{} × {} planes, {} sources, {} warp",
                r.width,
                r.height,
                r.planes,
                r.sources,
                r.warp.name()
            ),
            key: None,
            throughput: r.mega_evals_per_second(),
            unit: "M pixel·plane·view/s".into(),
            gflops: None,
            percent_of_peak: None,
            peak_gflops: None,
            seconds: Some(r.seconds),
        })
        .collect()
}

fn learned_rows(b: &LearnedBench) -> Vec<BenchRow> {
    b.rows
        .iter()
        .map(|r| BenchRow {
            suite: "learned".into(),
            model: r.model.clone(),
            measurement: r.measurement.clone(),
            key: r.key.clone(),
            throughput: r.throughput,
            unit: r.unit.clone(),
            gflops: Some(r.gflops),
            percent_of_peak: Some(r.percent_of_peak),
            peak_gflops: Some(r.peak_gflops),
            seconds: r.seconds,
        })
        .collect()
}

/// Writes `report` to `path` atomically; JSON has no NaN or infinity, so those become null.
pub fn write_bench_json(path: &std::path::Path, report: &BenchJson) -> Result<()> {
    let text = serde_json::to_string_pretty(report)
        .map_err(|e| Error::invalid(path, format!("serialising the benchmark rows: {e}")))?;
    crate::io::atomic::write_bytes_atomic(path, format!("{text}\n").as_bytes())
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    if args.repeats == Some(0) {
        anyhow::bail!("--repeats must be ≥ 1");
    }
    let pool = thread_pool(args.threads)?;
    let mut json = BenchJson {
        threads: pool.current_num_threads(),
        rows: Vec::new(),
        keys: Default::default(),
    };
    if args.suite.contains(&Suite::Classic) {
        let rows = pool.install(|| bench(&args))?;
        json.rows.extend(classic_rows(&rows));
    }
    if args.suite.contains(&Suite::Filters) {
        json.rows.extend(pool.install(|| bench_filters(&args))?);
    }
    if args.suite.contains(&Suite::Learned) {
        let opts = LearnedBenchOptions {
            backend: args.backend,
            paper_model: !args.no_paper_model,
            repetitions: args.repeats.unwrap_or(LearnedBenchOptions::default().repetitions),
            depth_map: (args.map_planes > 0).then(|| DepthMapBench {
                planes: args.map_planes,
                ..DepthMapBench::default()
            }),
            ..LearnedBenchOptions::default()
        };
        let b = pool.install(|| run_learned_bench(&opts))?;
        json.rows.extend(learned_rows(&b));
        json.keys = b.keyed();
        let t = b.table();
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
    if let Some(path) = &args.json {
        write_bench_json(path, &json)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// The first --similarities and --windows entries (the filters suite's cost, the classic
/// suite's scene preparation); refused when either list is empty.
fn first_cost(args: &BenchArgs) -> Result<(Similarity, usize)> {
    match (args.similarities.first(), args.windows.first()) {
        (Some(s), Some(w)) => Ok((*s, *w)),
        _ => Err(Error::config("--windows and --similarities need at least one value")),
    }
}

/// The job of a classic row: `similarity` with `window` on the benchmark's scene and view.
fn bench_spec(args: &BenchArgs, similarity: Similarity, window: usize) -> Result<DepthJobSpec> {
    Ok(DepthJobSpec {
        format: args.format.clone(),
        views: args.views,
        planes: args.planes,
        window: Some(window),
        scale: args.scale,
        consensus: args.consensus.parse()?,
        sources: args.sources.clone(),
        tile: 128,
        ..DepthJobSpec::new(
            args.scene.clone().unwrap_or_else(default_scene),
            args.reference.clone(),
            similarity,
        )
    })
}

/// The filters suite: the first similarity and window, swept once with every `--filters` map
/// and once per filter (each the fastest of `--repeats`); prints its table, returns the rows.
fn bench_filters(args: &BenchArgs) -> Result<Vec<BenchRow>> {
    let (similarity, window) = first_cost(args)?;
    let Some((first, rest)) = args.filters.split_first() else {
        return Err(Error::config("--filters needs at least one filter"));
    };
    let spec = bench_spec(args, similarity, window)?;
    let prep = prepare(&spec)?;
    let views = prep.views();
    let cost = build_cost(&spec, views.sources.len())?;
    let repeats = args.repeats.unwrap_or(1);
    let alone = |f: &CostFilter| SweepOptions {
        box_filter: f.size,
        guided_eps: f.guided_eps,
        ..SweepOptions::default()
    };
    let together = SweepOptions {
        extra_filters: rest.to_vec(),
        ..alone(first)
    };
    let one = measure(&views, &prep.planes, cost.as_ref(), &together, repeats)?;
    let mut each = 0.0;
    for f in &args.filters {
        each += measure(&views, &prep.planes, cost.as_ref(), &alone(f), repeats)?.seconds;
    }
    let n = args.filters.len();
    let mut t = Table::new([
        "similarity",
        "image",
        "planes",
        "filters",
        "one sweep, every filter (s)",
        "one sweep per filter (s)",
        "ratio",
    ]);
    t.push([
        one.cost.clone(),
        format!("{}×{}", one.width, one.height),
        one.planes.to_string(),
        n.to_string(),
        format!("{:.2}", one.seconds),
        format!("{each:.2}"),
        format!("{:.2}×", each / one.seconds),
    ]);
    println!(
        "\nCost filters from one sweep (--also-filters) on {} view {} at scale {} ({} threads)\n",
        prep.scene.name,
        views.reference.name,
        args.scale,
        rayon::current_num_threads()
    );
    print!("{}", t.to_markdown());
    let row = |measurement: String, seconds: f64| BenchRow {
        suite: "filters".into(),
        model: one.cost.clone(),
        measurement,
        key: None,
        throughput: n as f64 / seconds,
        unit: "depth maps/s".into(),
        gflops: None,
        percent_of_peak: None,
        peak_gflops: None,
        seconds: Some(seconds),
    };
    Ok(vec![
        row(
            format!(
                "one sweep with {n} filters (--also-filters), {}×{}",
                one.width, one.height
            ),
            one.seconds,
        ),
        row(
            format!("{n} sweeps, one per filter, {}×{}", one.width, one.height),
            each,
        ),
    ])
}

/// The classic suite: prints its table and returns the rows.
fn bench(args: &BenchArgs) -> Result<Vec<Throughput>> {
    let (first, _) = first_cost(args)?;
    let infer = |similarity: Similarity, window: usize| bench_spec(args, similarity, window);
    let max_window = args.windows.iter().copied().max().unwrap_or(1);
    let prep = prepare(&infer(first, max_window)?)?;
    let views = prep.views();
    let mut rows: Vec<Throughput> = Vec::new();
    for &similarity in &args.similarities {
        // The learned costs have no window (the network fixes its own): time them once.
        let learned = matches!(similarity, Similarity::Learned | Similarity::LearnedStereo);
        let windows = if learned { &args.windows[..1] } else { &args.windows[..] };
        for &window in windows {
            let cost = build_cost(&infer(similarity, window)?, views.sources.len())?;
            let row = measure(
                &views,
                &prep.planes,
                cost.as_ref(),
                &SweepOptions::default(),
                args.repeats.unwrap_or(1),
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
    Ok(rows)
}
