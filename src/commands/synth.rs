//! `mpsim synth`: render synthetic DTU-layout scans with exact ground truth.

use crate::synth::{SynthConfig, write_scan};
use anyhow::Context;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct SynthArgs {
    /// Generator config (TOML); see configs/synth.toml. Without it, the built-in defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Number of scans to render.
    #[arg(long, default_value_t = 1)]
    pub scenes: u32,
    /// Scan number of the first scan (files scanN, stlNNN); later scans count up.
    #[arg(long, default_value_t = 1)]
    pub first_scan: u32,
    /// Output folder (DTU layout: Rectified/, Calibration/cal18/, Points/stl/, Depths/).
    #[arg(long)]
    pub out: PathBuf,
    /// Overrides the config's seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(path) => SynthConfig::load(path)?,
        None => SynthConfig::default(),
    };
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    if args.scenes == 0 {
        anyhow::bail!("--scenes must be at least 1");
    }
    let last = args
        .first_scan
        .checked_add(args.scenes - 1)
        .context("--first-scan + --scenes overflows the scan number")?;
    let start = Instant::now();
    for scan in args.first_scan..=last {
        let s = write_scan(&config, &args.out, scan).with_context(|| format!("synthesising scan {scan}"))?;
        let depth = match s.depth_range {
            Some((lo, hi)) => format!("GT depth {lo:.0}–{hi:.0} mm on {:.0} % of pixels", 100.0 * s.coverage),
            None => "no surface in view".to_string(),
        };
        eprintln!(
            "synth: scan{}: {} views {}×{} rendered in {:.2} s ({} threads), {}/{} objects, {} lights, \
             {}, GT cloud {} points at {:.2} mm in {:.2} s",
            s.scan,
            s.views,
            s.width,
            s.height,
            s.render_seconds,
            rayon::current_num_threads(),
            s.objects_placed,
            s.objects_requested,
            s.lights,
            depth,
            s.cloud_points,
            s.cloud_spacing_mm,
            s.cloud_seconds,
        );
        if let Some((lo, hi)) = s.depth_range
            && (lo < 400.0 || hi > 1100.0)
        {
            eprintln!(
                "synth: warning: scan{} has GT depths {lo:.0}–{hi:.0} mm, outside DTU's 450–1000 mm \
                 sweep range (the board seen from low cameras is nearest); adjust cameras.radius_mm, \
                 cameras.elevation_deg or ground.size_mm",
                s.scan
            );
        }
    }
    eprintln!(
        "synth: {} scan(s) written to {} in {:.1} s",
        args.scenes,
        args.out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
