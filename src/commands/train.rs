//! `mpsim train CONFIG [--run-dir DIR] [--resume]`: trains the multi-patch similarity network
//! of a training config; samples the index first when it is missing.

use crate::learned::backend::BackendKind;
use crate::learned::config::TrainingConfig;
use crate::learned::training::{TrainOptions, train};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Training config (TOML), e.g. configs/middlebury.toml.
    pub config: PathBuf,
    /// Run folder for checkpoints, log.csv, curves.png and the final model.bpk
    /// (default: `runs/<config name>`).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Continue from the newest checkpoint in the run folder.
    #[arg(long)]
    pub resume: bool,
    /// Override the config's [train] backend.
    #[arg(long, value_enum)]
    pub backend: Option<BackendKind>,
    /// Override the config's [train] iterations.
    #[arg(long)]
    pub iterations: Option<u64>,
    /// No progress bar (validation lines are still printed).
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let mut cfg = TrainingConfig::load(&args.config)?;
    if let Some(b) = args.backend {
        cfg.train.backend = b;
    }
    if let Some(n) = args.iterations {
        anyhow::ensure!(n > 0, "--iterations must be > 0");
        cfg.train.iterations = n;
    }
    let run_dir = args.run_dir.unwrap_or_else(|| cfg.default_run_dir());
    let report = train(
        &cfg,
        &TrainOptions {
            run_dir: run_dir.clone(),
            resume: args.resume,
            progress: !args.quiet,
            stop_after: None,
        },
    )?;
    if let Some((step, loss, acc)) = report.validations().last() {
        eprintln!(
            "final validation (iteration {step}): loss {loss:.4}, accuracy {:.1} %",
            100.0 * acc
        );
    }
    println!("{}", report.model_path.display());
    Ok(())
}
