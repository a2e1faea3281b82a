//! `mpsim check-gt`: do a scene's GT depth and its cameras agree? For each reference view with
//! GT depth and each of its sources (the sweep's own view selection, or `--sources`), the
//! source is warped onto the reference through the GT depth and compared in grey levels, unscaled
//! and with the depth scale that fits best ([`crate::scene_check::gt_depth_scale_fit`]). A
//! depth-map evaluation at "within 5 % of the depth" is only as good as this agreement: where
//! the best factor is 0.9 or 1.1, a perfect matcher scores poorly against the GT.

use crate::error::Error;
use crate::readers::load_scene;
use crate::scene_check::{gt_depth_scale_fit, gt_pose_fit};
use crate::table::Table;
use crate::view_selection::{ViewSelectionOptions, select_sources, sources_by_name};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct CheckGtArgs {
    /// Scene folder with GT depth maps.
    #[arg(long, value_name = "DIR")]
    pub scene: PathBuf,
    /// Scene layout (detected when left out).
    #[arg(long)]
    pub format: Option<String>,
    /// Reference views, comma-separated (default: every view with GT depth).
    #[arg(long = "ref", value_delimiter = ',', value_name = "VIEW,..")]
    pub references: Vec<String>,
    /// Views per sweep, reference included: the sources are the sweep's view selection.
    #[arg(long, default_value_t = 5)]
    pub views: usize,
    /// Sources instead of the view selection (the same for every reference).
    #[arg(long, value_delimiter = ',', value_name = "VIEW,..")]
    pub sources: Vec<String>,
    /// Image scale of the check (0.5: half resolution, faster).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Also fit each source's orientation with its scale (three small turns, by coordinate
    /// descent on the warp error): the turn and the warp error after it, per pair. About a
    /// second per pair at half resolution.
    #[arg(long)]
    pub turns: bool,
    /// Also write the table as CSV (or JSON, by the extension).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

pub fn run(args: CheckGtArgs) -> anyhow::Result<()> {
    if !(args.scale.is_finite() && args.scale > 0.0 && args.scale <= 1.0) {
        return Err(Error::config(format!("--scale {}: must be in (0, 1]", args.scale)).into());
    }
    if args.views < 2 && args.sources.is_empty() {
        return Err(Error::config("--views: needs at least 2 (the reference and a source)").into());
    }
    let full = load_scene(&args.scene, args.format.as_deref())?;
    let references: Vec<usize> = if args.references.is_empty() {
        (0..full.views.len())
            .filter(|&i| full.views[i].gt_depth.is_some())
            .collect()
    } else {
        args.references
            .iter()
            .map(|n| {
                let i = full.view_index(n).ok_or_else(|| {
                    Error::config(format!("--ref: no view named '{n}'; views are {}", full.view_names()))
                })?;
                if full.views[i].gt_depth.is_none() {
                    return Err(Error::invalid(
                        &args.scene,
                        format!("view '{n}' has no GT depth; views with GT: {}", full.views_with_gt()),
                    ));
                }
                Ok(i)
            })
            .collect::<crate::Result<_>>()?
    };
    if references.is_empty() {
        return Err(Error::invalid(&args.scene, "no view has GT depth: nothing to check").into());
    }
    let scaled;
    let scene = if (args.scale - 1.0).abs() < 1e-12 {
        &full
    } else {
        scaled = full.scaled(args.scale);
        &scaled
    };
    let mut columns = vec![
        "reference",
        "source",
        "baseline",
        "no warp",
        "warp at GT",
        "best depth scale",
        "warp at best",
    ];
    if args.turns {
        columns.extend(["turned: scale", "turn x / y / z (°)", "warp turned"]);
    }
    let mut table = Table::new(columns);
    let mut turned = Vec::new();
    let mut off = Vec::new();
    for &r in &references {
        let sources = if args.sources.is_empty() {
            select_sources(&full, r, args.views - 1, &ViewSelectionOptions::default())?
        } else {
            sources_by_name(&full, r, &args.sources)?
        };
        let centre = scene.views[r].camera.center();
        for s in sources {
            let (name, src) = (&scene.views[r].name, &scene.views[s].name);
            let baseline = (scene.views[s].camera.center() - centre).norm();
            let Some(fit) = gt_depth_scale_fit(scene, r, s) else {
                let mut row: Vec<String> = [name.as_str(), src.as_str(), "", "", "no overlap", "", ""]
                    .map(String::from)
                    .into();
                if args.turns {
                    row.extend([String::new(), String::new(), String::new()]);
                }
                table.push(row);
                continue;
            };
            if (fit.scale - 1.0).abs() > 0.05 {
                off.push(format!("{name}←{src} ({:.3})", fit.scale));
            }
            let mut row = vec![
                name.clone(),
                src.clone(),
                format!("{baseline:.4} {}", scene.unit),
                format!("{:.2}", fit.at_gt.mae_identity),
                format!("{:.2}", fit.at_gt.mae_warped_gain_compensated),
                format!("{:.3}", fit.scale),
                format!("{:.2}", fit.error),
            ];
            if args.turns {
                match gt_pose_fit(scene, r, s, &fit) {
                    Some(pose) => {
                        let d = pose.turn.map(f64::to_degrees);
                        if pose.turn.norm().to_degrees() > 0.1 && pose.error < 0.9 * fit.error {
                            turned.push(format!("{name}←{src} ({:.2}°)", pose.turn.norm().to_degrees()));
                        }
                        row.extend([
                            format!("{:.3}", pose.scale),
                            format!("{:.2} / {:.2} / {:.2}", d.x, d.y, d.z),
                            format!("{:.2}", pose.error),
                        ]);
                    }
                    None => row.extend([String::new(), String::new(), String::new()]),
                }
            }
            table.push(row);
        }
    }
    print!("{}", table.to_markdown());
    println!(
        "\nGrey-level mean absolute errors (0–255) over the GT pixels that land in the source; the warps are \
         gain-compensated (source mean and spread matched to the reference's). Best depth scale: the factor \
         in 0.80–1.25 (2.5 % steps) on the GT depth that warps the source best; 1 when GT and cameras agree."
    );
    if off.is_empty() {
        println!("Every pair fits its GT depth within 5 %.");
    } else {
        println!(
            "{} of {} pairs fit a depth more than 5 % off the GT: {}",
            off.len(),
            table.rows.len(),
            off.join(", ")
        );
    }
    if args.turns {
        println!(
            "Turned: the scale and the turn of the source camera (about its x, y and optical z axis) that warp it \
             best, fitted together from the best scale. {} of {} pairs fit better by more than 10 % after a turn \
             of more than 0.1°{}{}",
            turned.len(),
            table.rows.len(),
            if turned.is_empty() { "." } else { ": " },
            turned.join(", ")
        );
    }
    if let Some(path) = &args.out {
        table.write(path)?;
    }
    Ok(())
}
