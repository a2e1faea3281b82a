//! `mpsim infer`: one depth map by plane sweep — reference view, its nearest sources, a
//! similarity (SAD, ZNCC, learned), winner-take-all — written as PFM depth and confidence,
//! colourised PNGs, a coloured PLY and `sweep.json` (what the evaluator needs to know); the
//! depth also as COLMAP reads it, `colmap/stereo/depth_maps/IMAGE.photometric.bin`.

use crate::error::{Error, Result};
use crate::eval::sweep_record::SweepRecord;
use crate::io::atomic::write_bytes_atomic;
use crate::io::colmap_array::write_colmap_depth;
use crate::io::pfm::write_pfm;
use crate::learned::backend::BackendKind;
use crate::learned::inference::{Cascade, Engine, LearnedCost, LearnedCostOptions};
use crate::learned::stereo::LearnedStereo;
use crate::output::depth_png::{colorize_depth, encode_png};
use crate::output::error_png::error_image;
use crate::output::point_cloud::{depth_to_cloud, write_cloud};
use crate::readers::load_scene;
use crate::scene::{DepthRange, Scene};
use crate::sweep::consensus::{Consensus, PairwiseConsensus};
use crate::sweep::cost::{PlaneCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;
use crate::sweep::gt_check::gt_summary;
use crate::sweep::pairwise::{check_window, check_window_fits};
use crate::sweep::plane_sweep::{PlaneSweep, SweepOptions, SweepResult};
use crate::sweep::sad::Sad;
use crate::sweep::sift::Sift;
use crate::sweep::zncc::Zncc;
use crate::view_selection::{ViewSelectionOptions, select_sources, sources_by_name};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Similarity {
    /// Mean absolute difference per (reference, source) pair.
    Sad,
    /// 1 − zero-mean normalised cross-correlation per pair.
    Zncc,
    /// Euclidean distance between dense SIFT descriptors of the pair (paper Table 1).
    Sift,
    /// The learned n-view similarity network (--model, default: the shipped model).
    Learned,
    /// The learned network on (reference, source) pairs, combined by --consensus (paper Table 1).
    LearnedStereo,
}

impl Similarity {
    pub fn name(self) -> &'static str {
        match self {
            Similarity::Sad => "sad",
            Similarity::Zncc => "zncc",
            Similarity::Sift => "sift",
            Similarity::Learned => "learned",
            Similarity::LearnedStereo => "learned-stereo",
        }
    }
}

#[derive(clap::Args, Debug, Clone)]
#[command(args_override_self = true)]
pub struct InferArgs {
    /// Scene folder.
    #[arg(long)]
    pub scene: PathBuf,
    /// Scene layout (default: detected from the folder).
    #[arg(long)]
    pub format: Option<String>,
    /// Reference view, by its name in the reader's order (Middlebury 2005: 0..6).
    #[arg(long = "ref")]
    pub reference: String,
    #[arg(long, value_enum, default_value_t = Similarity::Zncc)]
    pub similarity: Similarity,
    /// Views per depth map, reference included (the reference's nearest views are the sources).
    #[arg(long, default_value_t = 5)]
    pub views: usize,
    /// Depth planes, uniform in inverse depth over the depth range.
    #[arg(long, default_value_t = 256)]
    pub planes: usize,
    /// Matching window side in pixels (even sizes: the pixel is right-below the centre);
    /// default 32, for sift 64 (the SIFT patch, as in the paper).
    #[arg(long)]
    pub window: Option<usize>,
    /// Image scale (0.5 = half resolution); depth.pfm is at this resolution.
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Output folder (created if missing; an existing one is replaced as a whole once the new
    /// result is complete, so it may hold only infer's own files).
    #[arg(long)]
    pub out: PathBuf,
    /// Pairwise consensus: "mean" or "bestk:K" (mean of the K best pairs).
    #[arg(long, default_value = "mean")]
    pub consensus: String,
    /// Box filter side on each plane's costs (0 = off).
    #[arg(long, default_value_t = 0)]
    pub box_filter: usize,
    /// Depth range to sweep, in the scene's unit (default: the scene's own range).
    #[arg(long, num_args = 2, value_names = ["MIN", "MAX"], allow_negative_numbers = true)]
    pub depth_range: Option<Vec<f64>>,
    /// Source views by name, overriding the automatic selection (and --views).
    #[arg(long, value_delimiter = ',')]
    pub sources: Option<Vec<String>>,
    /// Trained model for --similarity learned / learned-stereo: a model.bpk (model.json beside
    /// it) or a run folder holding one; default: the shipped model compiled into mpsim (see the
    /// README).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Backend that runs the learned network (wgpu needs the `wgpu` cargo feature).
    #[arg(long, value_enum, default_value_t = BackendKind::Flex)]
    pub backend: BackendKind,
    /// Largest input tile side of the fully convolutional learned sweep (paper: 128 → 25×25
    /// scores; larger tiles recompute less of the overlap between neighbouring tiles).
    #[arg(long, default_value_t = 192)]
    pub tile: usize,
    /// Planes the learned cost scores per call (the reference features are shared by all).
    #[arg(long, default_value_t = 8)]
    pub planes_per_call: usize,
    /// Learned cascade: a ZNCC 9×9 sweep nominates each pixel's K best planes and the network
    /// scores, per tile, only the planes its pixels nominated (±1); the others cost +∞.
    #[arg(long, value_name = "K")]
    pub prune: Option<usize>,
    /// What computes the learned scores: host GEMMs (auto on CPU) or burn's own forward.
    #[arg(long, value_enum, default_value_t = Engine::Auto)]
    pub engine: Engine,
    /// Keep the integer winning plane (no parabola refinement).
    #[arg(long)]
    pub no_subpixel: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Error at which error.png saturates (dark red), in the scene's unit
    /// (default: 20 mm as in the paper, i.e. 20 for mm scenes, 0.02 for m; 1 % of the range otherwise).
    #[arg(long)]
    pub error_threshold: Option<f64>,
    /// Leave pixels with confidence below this out of points.ply.
    #[arg(long, default_value_t = 0.0)]
    pub min_confidence: f32,
}

impl InferArgs {
    /// `--window`, or the similarity's default (64 for sift, 32 otherwise).
    pub fn window(&self) -> usize {
        self.window
            .unwrap_or(if self.similarity == Similarity::Sift { 64 } else { 32 })
    }
}

/// Builds the similarity the sweep runs. The one place that maps `--similarity` to a cost.
pub fn build_cost(args: &InferArgs, sources: usize) -> Result<Box<dyn PlaneCost>> {
    let consensus: Consensus = args.consensus.parse()?;
    if let Consensus::BestK(k) = consensus
        && k > sources
    {
        return Err(Error::config(format!(
            "consensus bestk:{k} needs at least {k} source views, the sweep has {sources}"
        )));
    }
    if args.prune.is_some() && matches!(args.similarity, Similarity::Sad | Similarity::Zncc | Similarity::Sift) {
        return Err(Error::config(format!(
            "--prune is a cascade for the learned similarities; --similarity {} scores every plane anyway",
            args.similarity.name()
        )));
    }
    Ok(match args.similarity {
        Similarity::Sad => Box::new(PairwiseConsensus::new(Sad::new(args.window())?, consensus)),
        Similarity::Zncc => Box::new(PairwiseConsensus::new(Zncc::new(args.window())?, consensus)),
        Similarity::Sift => Box::new(PairwiseConsensus::new(Sift::new(args.window())?, consensus)),
        Similarity::Learned | Similarity::LearnedStereo => {
            let opts = LearnedCostOptions {
                tile: args.tile,
                planes_per_call: args.planes_per_call,
                backend: args.backend,
                engine: args.engine,
                cascade: args.prune.map(Cascade::new),
                ..LearnedCostOptions::default()
            };
            let cost = match &args.model {
                Some(model) => LearnedCost::load(model, opts)?,
                None => LearnedCost::load_shipped(opts)?,
            };
            if args.similarity == Similarity::LearnedStereo {
                Box::new(LearnedStereo::new(cost, consensus)?)
            } else {
                Box::new(cost)
            }
        }
    })
}

pub fn run(args: InferArgs) -> anyhow::Result<()> {
    let pool = thread_pool(args.threads)?;
    pool.install(|| infer(&args))?;
    Ok(())
}

/// A rayon pool with `threads` workers (all cores when None or 0).
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    if let Some(n) = threads
        && n > crate::limits::MAX_THREADS
    {
        return Err(Error::config(format!(
            "--threads {n} exceeds the limit of {} (this machine has {} cores; leave --threads out to use them all)",
            crate::limits::MAX_THREADS,
            std::thread::available_parallelism().map_or(1, |n| n.get())
        )));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| Error::config(format!("cannot start worker threads: {e}")))
}

/// The scene cut down to the reference and its sources (scaled), with everything the sweep needs.
pub struct PreparedSweep {
    pub scene: Scene,
    /// Index of the reference in `scene.views`; the sources are all the others, in order.
    pub reference: usize,
    pub sources: Vec<usize>,
    pub range: DepthRange,
    pub planes: DepthPlanes,
}

impl PreparedSweep {
    pub fn views(&self) -> SweepViews<'_> {
        SweepViews {
            reference: &self.scene.views[self.reference],
            sources: self.sources.iter().map(|&i| &self.scene.views[i]).collect(),
        }
    }
}

/// Checks the numeric options that do not need the scene, so a typo fails before loading.
fn check_args(args: &InferArgs) -> Result<()> {
    if args.planes < 2 {
        return Err(Error::config(format!(
            "--planes must be at least 2, got {}",
            args.planes
        )));
    }
    if args.planes > crate::limits::MAX_PLANES {
        return Err(Error::config(format!(
            "--planes {} exceeds the limit of {} planes",
            args.planes,
            crate::limits::MAX_PLANES
        )));
    }
    if !(args.min_confidence.is_finite() && (0.0..=1.0).contains(&args.min_confidence)) {
        return Err(Error::config(format!(
            "--min-confidence must be in [0, 1] (the confidence's range), got {}",
            args.min_confidence
        )));
    }
    // The outputs replace --out as a whole at the end; refuse a target that cannot be replaced
    // now, not after the sweep.
    if !args.out.as_os_str().is_empty() {
        crate::io::output_dir::check_replaceable(&args.out, OUTPUT_FILES, "--out")?;
    }
    check_window(args.window())?;
    if !(args.scale.is_finite() && args.scale > 0.0 && args.scale <= 4.0) {
        return Err(Error::config(format!("--scale must be in (0, 4], got {}", args.scale)));
    }
    if args.sources.is_none() && args.views < 2 {
        return Err(Error::config(format!(
            "--views counts the reference too and must be at least 2, got {}",
            args.views
        )));
    }
    if let Some(t) = args.error_threshold
        && !(t.is_finite() && t > 0.0)
    {
        return Err(Error::config(format!("--error-threshold must be > 0, got {t}")));
    }
    args.consensus.parse::<Consensus>()?;
    explicit_range(args)?;
    Ok(())
}

fn explicit_range(args: &InferArgs) -> Result<Option<DepthRange>> {
    match args.depth_range.as_deref() {
        None => Ok(None),
        Some([min, max]) => DepthRange::new(*min, *max)
            .map(Some)
            .map_err(|m| Error::config(format!("--depth-range: {m}"))),
        Some(v) => Err(Error::config(format!(
            "--depth-range takes MIN MAX, got {} values",
            v.len()
        ))),
    }
}

/// Loads the scene, picks the sources, scales the views that take part and fixes the planes.
pub fn prepare(args: &InferArgs) -> Result<PreparedSweep> {
    check_args(args)?;
    prepare_scene(args, load_scene(&args.scene, args.format.as_deref())?)
}

/// [`prepare`] for a scene already in memory.
pub fn prepare_scene(args: &InferArgs, full: Scene) -> Result<PreparedSweep> {
    check_args(args)?;
    let r = full.view_index(&args.reference).ok_or_else(|| {
        Error::config(format!(
            "--ref: no view named '{}' in {}; views are {}",
            args.reference,
            args.scene.display(),
            full.view_names()
        ))
    })?;
    let sources = match &args.sources {
        Some(names) => {
            let s = sources_by_name(&full, r, names)?;
            if s.is_empty() {
                return Err(Error::config("--sources names no view"));
            }
            if let Some((i, _)) = s.iter().enumerate().find(|(i, v)| s[..*i].contains(v)) {
                return Err(Error::config(format!("--sources names view '{}' twice", names[i])));
            }
            s
        }
        None => select_sources(&full, r, args.views - 1, &ViewSelectionOptions::default())?,
    };
    let range = match explicit_range(args)? {
        Some(range) => range,
        None => full.views[r].depth_range.or(full.depth_range).ok_or_else(|| {
            Error::config(format!(
                "scene {} ({}) defines no depth range; pass --depth-range MIN MAX (in {})",
                args.scene.display(),
                full.format,
                full.unit
            ))
        })?,
    };
    let planes = DepthPlanes::new(range, args.planes).map_err(Error::config)?;
    // Only the views that take part are scaled (a DTU scan has 49).
    let mut full = full;
    let mut all: Vec<Option<crate::scene::View>> = std::mem::take(&mut full.views).into_iter().map(Some).collect();
    let views: Vec<crate::scene::View> = std::iter::once(r)
        .chain(sources.iter().copied())
        .filter_map(|i| all[i].take())
        .collect();
    drop(all);
    let n = views.len();
    let scene = Scene { views, ..full };
    let scene = if (args.scale - 1.0).abs() < 1e-12 {
        scene
    } else {
        scene.scaled(args.scale)
    };
    let reference = &scene.views[0].image;
    check_window_fits(args.window(), reference.width, reference.height)?;
    SweepOptions {
        box_filter: args.box_filter,
        subpixel: !args.no_subpixel,
    }
    .validate_for(reference.width, reference.height)?;
    Ok(PreparedSweep {
        scene,
        reference: 0,
        sources: (1..n).collect(),
        range,
        planes,
    })
}

fn infer(args: &InferArgs) -> Result<()> {
    let prep = prepare(args)?;
    let cost = build_cost(args, prep.sources.len())?;
    let options = SweepOptions {
        box_filter: args.box_filter,
        subpixel: !args.no_subpixel,
    };
    let views = prep.views();
    let (w, h) = (views.reference.image.width, views.reference.image.height);
    let source_names: Vec<String> = views.sources.iter().map(|v| v.name.clone()).collect();
    // The workload up front (planes are limited to MAX_PLANES), so a long sweep says so.
    let workload = (w * h) as f64 * prep.planes.len() as f64 * views.sources.len() as f64;
    eprintln!(
        "sweep: {} ref {} sources [{}], {w}×{h}, {} planes {:.4}..{:.4} {}, {}: {:.3} G pixel·plane·view evaluations",
        prep.scene.name,
        views.reference.name,
        source_names.join(", "),
        prep.planes.len(),
        prep.range.min,
        prep.range.max,
        prep.scene.unit,
        cost.name(),
        workload / 1e9
    );
    let t = Instant::now();
    let result = PlaneSweep::new(options).run(&views, &prep.planes, cost.as_ref())?;
    let seconds = t.elapsed().as_secs_f64();
    let evals = (w * h * prep.planes.len() * views.sources.len()) as f64;
    eprintln!(
        "sweep: {seconds:.2} s ({:.1} M pixel·plane·view/s, {} threads)",
        evals / seconds / 1e6,
        rayon::current_num_threads()
    );
    if let Some(gt) = &views.reference.gt_depth {
        let s = gt_summary(&result.depth, gt, &prep.planes);
        eprintln!(
            "ground truth: {} px, bad-1 {:.2} %, bad-2 {:.2} %, bad-4 {:.2} % (planes), no estimate {:.2} %",
            s.pixels,
            100.0 * s.bad1,
            100.0 * s.bad2,
            100.0 * s.bad4,
            100.0 * s.missing
        );
    }
    let meta = SweepRecord {
        path: args.out.join("sweep.json"),
        scene: Some(args.scene.display().to_string()),
        format: Some(prep.scene.format.clone()),
        unit: Some(prep.scene.unit.clone()),
        reference: Some(serde_json::Value::String(views.reference.name.clone())),
        sources: Some(source_names),
        scale: Some(args.scale),
        planes: Some(prep.planes.len()),
        depth_min: Some(prep.range.min),
        depth_max: Some(prep.range.max),
        similarity: Some(args.similarity.name().into()),
        cost: Some(cost.name()),
        window: Some(args.window()),
        consensus: Some(args.consensus.parse::<Consensus>()?.to_string()),
        box_filter: Some(args.box_filter),
        subpixel: Some(!args.no_subpixel),
        seconds: Some(seconds),
        width: Some(w),
        height: Some(h),
    };
    let threshold = args
        .error_threshold
        .unwrap_or_else(|| default_error_threshold(&prep.scene.unit, prep.range));
    write_outputs(&args.out, &prep, &result, &meta, threshold, args.min_confidence)?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

/// The paper's 20 mm in the scene's unit, or 1 % of the depth range when the unit is unknown.
pub fn default_error_threshold(unit: &str, range: DepthRange) -> f64 {
    match unit {
        "mm" => 20.0,
        "cm" => 2.0,
        "m" => 0.02,
        _ => (range.max - range.min) / 100.0,
    }
}

/// Every file `mpsim infer` writes into `--out` (error.png only with GT).
pub const OUTPUT_FILES: &[&str] = &[
    "depth.pfm",
    "confidence.pfm",
    "depth.png",
    "error.png",
    "points.ply",
    "sweep.json",
    COLMAP_DEPTH,
];

/// The depth map again in COLMAP's dense array format ([`crate::io::colmap_array`]), where
/// COLMAP's workspace keeps it: `*` is the reference image's name (with its extension, as
/// COLMAP names depth maps: `view1.png.photometric.bin`).
pub const COLMAP_DEPTH: &str = "colmap/stereo/depth_maps/*.photometric.bin";

/// The image name COLMAP would use for `view`: its path under the scene's `images/` folder, or
/// its file name.
fn colmap_image_name(scene: &Scene, view: &crate::scene::View) -> String {
    let name = view
        .path
        .strip_prefix(scene.root.join("images"))
        .ok()
        .filter(|p| !p.as_os_str().is_empty())
        .or_else(|| view.path.file_name().map(Path::new))
        .map(|p| p.to_string_lossy().into_owned());
    name.unwrap_or_else(|| view.name.clone())
}

/// Writes every output as one transaction ([`crate::io::output_dir`]): into a staging folder
/// beside OUT, then swapped in, so OUT holds either the previous complete result or the new one,
/// never a mix, and never loses the previous one on failure.
fn write_outputs(
    out: &Path,
    prep: &PreparedSweep,
    result: &SweepResult,
    meta: &SweepRecord,
    error_threshold: f64,
    min_confidence: f32,
) -> Result<()> {
    let reference = &prep.scene.views[prep.reference];
    // Everything that can fail without touching the disk happens first.
    let depth_png = encode_png(&out.join("depth.png"), &colorize_depth(&result.depth, prep.range))?;
    let error_png = match &reference.gt_depth {
        Some(gt) => Some(encode_png(
            &out.join("error.png"),
            &error_image(&result.depth, gt, error_threshold),
        )?),
        None => None,
    };
    let cloud = depth_to_cloud(
        &result.depth,
        &reference.camera,
        &reference.rgb,
        Some(&result.confidence),
        min_confidence,
    );
    let json = meta.to_json()?;
    let colmap_depth = COLMAP_DEPTH.replace('*', &colmap_image_name(&prep.scene, reference));
    let mut files: Vec<(&str, Writer)> = vec![
        ("depth.pfm", Box::new(|p| write_pfm(p, &result.depth))),
        ("confidence.pfm", Box::new(|p| write_pfm(p, &result.confidence))),
        ("depth.png", Box::new(|p| write_bytes_atomic(p, &depth_png))),
    ];
    files.push((&colmap_depth, Box::new(|p| write_colmap_depth(p, &result.depth))));
    if let Some(bytes) = &error_png {
        files.push(("error.png", Box::new(move |p| write_bytes_atomic(p, bytes))));
    }
    files.push(("points.ply", Box::new(|p| write_cloud(p, &cloud))));
    // Last: its presence says the rest is complete.
    files.push(("sweep.json", Box::new(|p| write_bytes_atomic(p, json.as_bytes()))));
    write_all_or_nothing(out, &files)
}

/// Writes one output file at the path it is given.
type Writer<'a> = Box<dyn Fn(&Path) -> Result<()> + 'a>;

/// Writes each (name, writer) into a staging folder and swaps it in as `out`; on the first
/// failure the staging folder is dropped and `out` keeps what it held.
fn write_all_or_nothing(out: &Path, files: &[(&str, Writer)]) -> Result<()> {
    let staged = crate::io::output_dir::StagedDir::begin(out, OUTPUT_FILES, "--out")?;
    for (name, write) in files {
        write(&staged.path().join(name))?;
    }
    staged.commit()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::gray_image::GrayImage;
    use crate::scene::{GroundTruthFiles, View};
    use clap::Parser;
    use nalgebra::{Matrix3, Vector3};

    #[derive(Parser)]
    struct Wrap {
        #[command(flatten)]
        args: InferArgs,
    }

    fn args(extra: &[&str]) -> InferArgs {
        let mut v = vec!["mpsim", "--scene", "/s", "--ref", "a", "--out", "/o", "--window", "3"];
        v.extend_from_slice(extra);
        Wrap::parse_from(v).args
    }

    /// Two 16×12 views 1 unit apart, without a depth range (like Strecha's fountain).
    fn rangeless_scene() -> Scene {
        let k = Matrix3::new(20.0, 0.0, 7.5, 0.0, 20.0, 5.5, 0.0, 0.0, 1.0);
        let view = |name: &str, x: f64| View {
            name: name.into(),
            path: name.into(),
            image: GrayImage::new(16, 12),
            rgb: image::RgbImage::new(16, 12),
            camera: Camera::new(k, Matrix3::identity(), Vector3::new(-x, 0.0, 0.0), 16, 12),
            gt_depth: None,
            depth_range: None,
        };
        Scene {
            name: "fountain".into(),
            root: "/s".into(),
            format: "strecha".into(),
            unit: "m".into(),
            views: vec![view("a", 0.0), view("b", 1.0)],
            depth_range: None,
            gt_files: GroundTruthFiles::default(),
            pairs: Vec::new(),
        }
    }

    #[test]
    fn a_failing_write_keeps_the_previous_result_whole() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("o");
        let ok: Writer = Box::new(|p: &Path| write_bytes_atomic(p, b"old"));
        write_all_or_nothing(
            &out,
            &[
                ("depth.pfm", ok),
                ("sweep.json", Box::new(|p: &Path| write_bytes_atomic(p, b"{}"))),
            ],
        )
        .unwrap();
        let new: Writer = Box::new(|p: &Path| write_bytes_atomic(p, b"new"));
        let fail: Writer = Box::new(|p: &Path| Err(Error::io(p, std::io::Error::other("no space left on device"))));
        let e = write_all_or_nothing(&out, &[("depth.pfm", new), ("points.ply", fail)]).unwrap_err();
        assert!(e.to_string().contains("no space left"), "{e}");
        assert_eq!(std::fs::read(out.join("depth.pfm")).unwrap(), b"old");
        assert!(out.join("sweep.json").is_file() && !out.join("points.ply").exists());
        assert_eq!(
            std::fs::read_dir(tmp.path()).unwrap().count(),
            1,
            "staging folder left behind"
        );
    }

    #[test]
    fn missing_depth_range_asks_for_the_flag() {
        let e = prepare_scene(&args(&["--views", "2"]), rangeless_scene())
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("defines no depth range") && e.contains("--depth-range MIN MAX"),
            "{e}"
        );
        let p = prepare_scene(&args(&["--views", "2", "--depth-range", "2", "9"]), rangeless_scene()).unwrap();
        assert_eq!(p.range, DepthRange::new(2.0, 9.0).unwrap());
        assert_eq!(p.planes.len(), 256);
        assert_eq!(p.scene.views.len(), 2);
    }

    #[test]
    fn learned_defaults_to_the_shipped_model_and_names_a_missing_one() {
        let cost = build_cost(&args(&["--similarity", "learned"]), 4).unwrap();
        assert!(cost.name().starts_with("learned"), "{}", cost.name());
        let e = build_cost(
            &args(&["--similarity", "learned-stereo", "--model", "missing/m.bpk"]),
            4,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("missing/m"), "{e}");
        let model = concat!(env!("CARGO_MANIFEST_DIR"), "/runs/tiny/model.bpk");
        let cost = build_cost(&args(&["--similarity", "learned", "--model", model]), 4).unwrap();
        assert!(cost.name().starts_with("learned"), "{}", cost.name());
        let cost = build_cost(
            &args(&[
                "--similarity",
                "learned-stereo",
                "--model",
                model,
                "--consensus",
                "bestk:2",
            ]),
            4,
        )
        .unwrap();
        assert_eq!(cost.name(), "learned-stereo-bestk:2");
        assert_eq!(
            build_cost(&args(&["--similarity", "sad"]), 4).unwrap().name(),
            "sad-3-mean"
        );
        let sift = |extra: &[&str]| {
            let mut v = vec!["mpsim", "--scene", "/s", "--ref", "a", "--out", "/o"];
            v.extend_from_slice(&["--similarity", "sift"]);
            v.extend_from_slice(extra);
            build_cost(&Wrap::parse_from(v).args, 4).unwrap().name()
        };
        assert_eq!(sift(&[]), "sift-64-mean");
        assert_eq!(sift(&["--window", "32", "--consensus", "bestk:2"]), "sift-32-bestk:2");
    }
}
