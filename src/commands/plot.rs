//! `mpsim plot RUN_DIR`: re-renders a run's `curves.png` from its `log.csv` (batch size and
//! title from the run's `config.json`), e.g. after a change of the plot or for a run copied
//! without its image.

use crate::learned::curves::replot;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct PlotArgs {
    /// Run folder holding log.csv (and config.json, written by `mpsim train`).
    pub run_dir: PathBuf,
    /// Batch size of the run (default: config.json's train.batch_size; needed without it).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Title of the image (default: config.json's name, else the folder name).
    #[arg(long)]
    pub title: Option<String>,
    /// Image to write (default: RUN_DIR/curves.png).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    let out = replot(
        &args.run_dir,
        args.batch_size,
        args.title.as_deref(),
        args.out.as_deref(),
    )?;
    println!("{}", out.display());
    Ok(())
}
