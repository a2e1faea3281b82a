//! `mpsim eval`: compares a depth map with the reference view's GT depth, and/or a point cloud
//! with a GT cloud (DTU protocol); prints a Markdown table and optionally writes CSV/JSON.

use crate::eval::cloud_metrics::{CloudEvalOptions, NamedCloud, Outliers, evaluate_cloud, load_cloud};
use crate::eval::depth_eval::{DepthEvalRequest, evaluate_depth_file};
use crate::eval::ground_plane::GroundPlane;
use crate::eval::gt_cloud_files::GtCloudFiles;
use crate::eval::obs_mask::ObsMask;
use crate::eval::report::{cloud_notes, cloud_table, depth_notes, depth_table, write_table};
use crate::eval::sweep_record::SweepRecord;
use crate::readers::load_scene;
use crate::scene::{DepthRange, Scene};
use crate::table::Table;
use anyhow::{Context, bail};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Predicted depth map (PFM, or a COLMAP dense array `*.bin` such as infer's
    /// `colmap/stereo/depth_maps/IMAGE.photometric.bin`) to compare with the reference view's GT
    /// depth (needs --scene).
    #[arg(long, value_name = "FILE")]
    pub depth: Option<PathBuf>,
    /// Reconstructed point cloud (PLY) to compare with a GT cloud by the DTU protocol.
    #[arg(long, value_name = "FILE")]
    pub cloud: Option<PathBuf>,
    /// Scene folder: GT depth maps, and for DTU the GT cloud, ObsMask and ground plane.
    #[arg(long, value_name = "DIR")]
    pub scene: Option<PathBuf>,
    /// Scene layout (detected when left out).
    #[arg(long)]
    pub format: Option<String>,
    /// Reference view the depth map is of (default: the one in sweep.json, or the only view with GT).
    #[arg(long = "ref", value_name = "VIEW")]
    pub reference: Option<String>,
    /// Number of sweep planes for plane-step shares (default: sweep.json's, else 256).
    #[arg(long)]
    pub planes: Option<usize>,
    /// Depth range of the sweep planes (default: sweep.json's, else the scene's).
    #[arg(long, num_args = 2, value_names = ["MIN", "MAX"], allow_negative_numbers = true)]
    pub depth_range: Option<Vec<f64>>,
    /// GT → depth-map resolution scale (default: sweep.json's, else found from the sizes).
    #[arg(long)]
    pub scale: Option<f64>,
    /// Absolute error thresholds in the scene unit, comma-separated, or "none"
    /// (default: mm 1,2,5,10,20; m 0.01,0.02,0.05,0.1; arbitrary units none).
    #[arg(long, value_name = "A,B,..")]
    pub thresholds: Option<String>,
    /// Relative thresholds in % of the GT depth (|d − d_gt| ≤ P/100 · d_gt), comma-separated,
    /// or "none" (default 5).
    #[arg(long, value_name = "P,..")]
    pub relative: Option<String>,
    /// Scale the depth map by the median of GT / predicted depth (over the pixels with both)
    /// before measuring: scale-invariant metrics, for cameras whose translation scale is not to
    /// be trusted (a drifting video track; see `mpsim check-gt`). The factor is printed.
    #[arg(long)]
    pub align_scale: bool,
    /// k of the "within k plane steps" shares.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4", value_name = "K,..")]
    pub plane_steps: Vec<f64>,
    /// Sweep record to read instead of the sweep.json beside --depth.
    #[arg(long, value_name = "FILE", conflicts_with = "no_sweep_record")]
    pub sweep_record: Option<PathBuf>,
    /// Ignore the sweep.json beside --depth.
    #[arg(long)]
    pub no_sweep_record: bool,
    /// GT point cloud (PLY) instead of the scene's.
    #[arg(long, value_name = "FILE")]
    pub gt_cloud: Option<PathBuf>,
    /// Observability mask (MAT-file with ObsMask, BB, Res) instead of the scene's.
    #[arg(long, value_name = "FILE")]
    pub obs_mask: Option<PathBuf>,
    /// Ground plane (MAT-file with P) instead of the scene's.
    #[arg(long, value_name = "FILE")]
    pub plane: Option<PathBuf>,
    /// Minimum point spacing the reconstruction is reduced to (scene unit; 0 = keep all).
    #[arg(long, default_value_t = 0.2)]
    pub density: f64,
    /// Outlier distance of accuracy and completeness (scene unit).
    #[arg(long, default_value_t = 20.0)]
    pub max_dist: f64,
    /// How distances ≥ --max-dist count: left out (official DTU) or clamped.
    #[arg(long, value_enum, default_value = "discard")]
    pub outliers: Outliers,
    /// Also reduce the GT cloud to --density (DTU's STL clouds already are).
    #[arg(long)]
    pub reduce_gt: bool,
    /// Seed of the random order of the density reduction.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Name of this run's row (default: the evaluated file).
    #[arg(long)]
    pub label: Option<String>,
    /// Write the table as CSV.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Write the table as JSON (an array of row objects).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Add the row to an existing --csv/--json file (same columns) instead of replacing it.
    #[arg(long)]
    pub append: bool,
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    if args.depth.is_none() && args.cloud.is_none() {
        bail!("nothing to evaluate: give --depth FILE (with --scene DIR) and/or --cloud FILE");
    }
    if args.depth.is_some() && args.cloud.is_some() && (args.csv.is_some() || args.json.is_some()) {
        bail!("--csv/--json hold one table: evaluate --depth and --cloud in separate calls to write files");
    }
    let thresholds = parse_thresholds(args.thresholds.as_deref(), "--thresholds")?;
    let scene = match &args.scene {
        Some(dir) => Some(load_scene(dir, args.format.as_deref())?),
        None => None,
    };
    let mut tables = Vec::new();
    if let Some(depth) = &args.depth {
        let scene = scene
            .as_ref()
            .context("--depth needs --scene DIR (the scene whose GT depth it is compared with)")?;
        tables.push(eval_depth(&args, depth, scene, thresholds.clone())?);
    }
    if let Some(cloud) = &args.cloud {
        tables.push(eval_cloud(&args, cloud, scene.as_ref())?);
    }
    for (i, (table, notes)) in tables.iter().enumerate() {
        if i > 0 {
            println!();
        }
        print!("{}", table.to_markdown());
        for n in notes {
            println!("\n{n}");
        }
    }
    if let Some((table, _)) = tables.first() {
        for path in [&args.csv, &args.json].into_iter().flatten() {
            write_table(path, table, args.append)?;
        }
    }
    Ok(())
}

fn parse_thresholds(text: Option<&str>, flag: &str) -> anyhow::Result<Option<Vec<f64>>> {
    let Some(text) = text else { return Ok(None) };
    let text = text.trim();
    if text.is_empty() || text == "none" {
        return Ok(Some(Vec::new()));
    }
    text.split(',')
        .map(|t| {
            let t = t.trim();
            match t.parse::<f64>() {
                Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
                _ => bail!("{flag}: '{t}' is not a positive number"),
            }
        })
        .collect::<anyhow::Result<Vec<f64>>>()
        .map(Some)
}

fn eval_depth(
    args: &EvalArgs,
    depth: &std::path::Path,
    scene: &Scene,
    thresholds: Option<Vec<f64>>,
) -> anyhow::Result<(Table, Vec<String>)> {
    let sweep = match (&args.sweep_record, args.no_sweep_record) {
        (Some(p), _) => Some(SweepRecord::load(p)?),
        (None, true) => None,
        (None, false) => SweepRecord::beside(depth)?,
    };
    let depth_range = match args.depth_range.as_deref() {
        Some([min, max]) => Some(DepthRange::new(*min, *max).map_err(|m| anyhow::anyhow!("--depth-range: {m}"))?),
        Some(_) => bail!("--depth-range takes two numbers, MIN MAX"),
        None => None,
    };
    let req = DepthEvalRequest {
        depth: depth.to_path_buf(),
        reference: args.reference.clone(),
        planes: args.planes,
        depth_range,
        scale: args.scale,
        thresholds,
        plane_steps: args.plane_steps.clone(),
        relative: parse_thresholds(args.relative.as_deref(), "--relative")?,
        sweep,
        align_scale: args.align_scale,
    };
    let e = evaluate_depth_file(scene, &req)?;
    let label = args.label.clone().unwrap_or_else(|| depth.display().to_string());
    Ok((depth_table(&[(&label, &e)]), depth_notes(&e)))
}

fn eval_cloud(args: &EvalArgs, cloud: &std::path::Path, scene: Option<&Scene>) -> anyhow::Result<(Table, Vec<String>)> {
    let files = GtCloudFiles::resolve(
        scene,
        args.gt_cloud.as_deref(),
        args.obs_mask.as_deref(),
        args.plane.as_deref(),
    )?;
    let (gt_path, mask_path, plane_path) = (files.cloud, files.obs_mask, files.plane);
    let opts = CloudEvalOptions {
        density: args.density,
        max_dist: args.max_dist,
        outliers: args.outliers,
        reduce_gt: args.reduce_gt,
        seed: args.seed,
    };
    opts.validate()?;
    let data = load_cloud(cloud)?;
    let gt = load_cloud(&gt_path)?;
    let mask = mask_path.as_deref().map(ObsMask::load).transpose()?;
    let plane = plane_path.as_deref().map(GroundPlane::load).transpose()?;
    let m = evaluate_cloud(
        NamedCloud {
            path: cloud,
            points: &data,
        },
        NamedCloud {
            path: &gt_path,
            points: &gt,
        },
        mask.as_ref(),
        plane.as_ref(),
        &opts,
    )?;
    let label = args.label.clone().unwrap_or_else(|| cloud.display().to_string());
    let unit = scene.map(|s| s.unit.as_str()).unwrap_or("");
    let mut notes = cloud_notes(&m, opts.density, mask.is_some(), plane.is_some());
    notes.push(format!("GT cloud: {}", gt_path.display()));
    Ok((cloud_table(&[(&label, &m)], unit), notes))
}
