//! `mpsim figure`: one PNG per scene like the paper's Fig. 4–6 — the reference image and its GT
//! depth, then each run's depth and error maps (`mpsim infer` output folders) side by side, with
//! the error colour legend. The drawing is [`crate::output::figure`].

use crate::depth_job::default_error_threshold;
use crate::error::Error;
use crate::eval::sweep_record::SweepRecord;
use crate::io::pfm::read_pfm;
use crate::output::depth_png::{colorize_depth, write_png};
use crate::output::error_png::error_image;
use crate::output::figure::{ErrorLegend, Panel, compose};
use crate::readers::load_scene;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct FigureArgs {
    /// Scene folder (for the reference image and its GT depth).
    #[arg(long)]
    pub scene: PathBuf,
    #[arg(long)]
    pub format: Option<String>,
    /// Reference view.
    #[arg(long = "ref")]
    pub reference: String,
    /// Scale the runs were made at (the panels are shown at it); default: the one their
    /// sweep.json records (e.g. the video preset's 0.5), else 1.
    #[arg(long)]
    pub scale: Option<f64>,
    /// Runs to show, as LABEL=DIR (an `mpsim infer` output folder), in order.
    #[arg(required = true)]
    pub runs: Vec<String>,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value = "")]
    pub title: String,
    /// The error maps' saturation (default: infer's: on posed video 5 % of the depth range's
    /// middle, else 20 mm / 0.02 m / 1 % of the range).
    #[arg(long)]
    pub error_threshold: Option<f64>,
}

/// The `LABEL=DIR` pairs of `--runs`, in order.
fn parse_runs(runs: &[String]) -> Result<Vec<(&str, PathBuf)>, Error> {
    runs.iter()
        .map(|run| {
            let (label, dir) = run
                .split_once('=')
                .ok_or_else(|| Error::config(format!("'{run}': expected LABEL=DIR")))?;
            Ok((label, PathBuf::from(dir)))
        })
        .collect()
}

/// The scale the runs' sweep.json files record (None: none records one); runs made at
/// different scales cannot share the figure's GT panel, so they are refused by name.
fn recorded_scale(runs: &[(&str, PathBuf)]) -> Result<Option<f64>, Error> {
    let mut found: Option<(f64, PathBuf)> = None;
    for (_, dir) in runs {
        let Some(record) = SweepRecord::beside(&dir.join("depth.pfm"))? else {
            continue;
        };
        let Some(scale) = record.scale else { continue };
        match &found {
            Some((first, path)) if (first - scale).abs() > 1e-9 => {
                return Err(Error::invalid(
                    &record.path,
                    format!(
                        "made at --scale {scale}, but {} at {first}: one figure shows runs of one scale",
                        path.display()
                    ),
                ));
            }
            Some(_) => {}
            None => found = Some((scale, record.path.clone())),
        }
    }
    Ok(found.map(|(s, _)| s))
}

pub fn run(args: FigureArgs) -> anyhow::Result<()> {
    let runs = parse_runs(&args.runs)?;
    let scale = match args.scale {
        Some(s) => s,
        None => recorded_scale(&runs)?.unwrap_or(1.0),
    };
    let scene = load_scene(&args.scene, args.format.as_deref())?.into_scaled(scale);
    let r = scene.view_index(&args.reference).ok_or_else(|| {
        Error::config(format!(
            "--ref: no view named '{}'; views are {}",
            args.reference,
            scene.view_names()
        ))
    })?;
    let view = &scene.views[r];
    let range = view
        .depth_range
        .or(scene.depth_range)
        .ok_or_else(|| Error::config("the scene defines no depth range for the GT panel"))?;
    let mut panels = vec![Panel {
        image: view.rgb.clone(),
        label: format!("reference {}", view.name),
    }];
    panels.push(Panel {
        image: match &view.gt_depth {
            Some(gt) => colorize_depth(gt, range),
            None => image::RgbImage::from_pixel(view.rgb.width(), view.rgb.height(), image::Rgb([255, 255, 255])),
        },
        label: "ground truth".into(),
    });
    let open = |p: &PathBuf| -> anyhow::Result<image::RgbImage> {
        Ok(image::open(p)
            .map_err(|e| Error::invalid(p, format!("not an image: {e}")))?
            .to_rgb8())
    };
    let threshold = args
        .error_threshold
        .unwrap_or_else(|| default_error_threshold(&scene.format, &scene.unit, range));
    for (label, dir) in &runs {
        panels.push(Panel {
            image: open(&dir.join("depth.png"))?,
            label: format!("{label}: depth"),
        });
        // The error map is redrawn from depth.pfm at this figure's threshold, so it matches the
        // legend (a run's own error.png saturates at infer's threshold, e.g. 0.02 m on video).
        let pfm = dir.join("depth.pfm");
        let error = dir.join("error.png");
        let image = match &view.gt_depth {
            Some(gt) if pfm.is_file() => {
                let depth = read_pfm(&pfm)?;
                if (depth.width, depth.height) != (gt.width, gt.height) {
                    return Err(Error::invalid(
                        &pfm,
                        format!(
                            "{}×{} depth map, but the reference's GT at --scale {} is {}×{}: pass the --scale the run was made at",
                            depth.width, depth.height, scale, gt.width, gt.height
                        ),
                    )
                    .into());
                }
                error_image(&depth, gt, threshold)
            }
            _ if error.is_file() => open(&error)?,
            _ => image::RgbImage::new(1, 1),
        };
        panels.push(Panel {
            image,
            label: format!("{label}: error"),
        });
    }
    let legend = ErrorLegend {
        threshold,
        unit: scene.unit.clone(),
    };
    let img = compose(&panels, 2, &args.title, view.gt_depth.as_ref().map(|_| &legend))?;
    write_png(&args.out, &img)?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}
