//! `mpsim prep CONFIG [--out DIR]`: sample the training and validation indices of a config.

use crate::learned::config::TrainingConfig;
use crate::prep::{default_index_dir, prepare};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct PrepArgs {
    /// Training config (TOML) whose [data] section says what to sample.
    pub config: PathBuf,
    /// Output folder for train.idx / val.idx (default: data.index_dir, else runs/<name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write the summary as JSON to this file.
    #[arg(long)]
    pub summary_json: Option<PathBuf>,
}

pub fn run(args: PrepArgs) -> anyhow::Result<()> {
    let config = TrainingConfig::load(&args.config)?;
    let out = args.out.clone().unwrap_or_else(|| default_index_dir(&config));
    let summary = prepare(&config, &args.config, &out)?;
    print!("{}", summary.table().to_markdown());
    for split in &summary.splits {
        let refs: usize = split.scenes.iter().map(|s| s.references.len()).sum();
        let points: usize = split.scenes.iter().map(|s| s.cloud_points).sum();
        let visible: usize = split.scenes.iter().flat_map(|s| &s.references).map(|r| r.visible).sum();
        println!(
            "{}: {} scenes, {refs} references, {points} GT points, {visible} visible, {} positives + {} negatives → {}",
            split.split,
            split.scenes.len(),
            split.positives,
            split.negatives,
            split.index.display()
        );
    }
    println!("prep took {:.1} s", summary.seconds);
    if let Some(path) = &args.summary_json {
        let text = serde_json::to_string_pretty(&summary)?;
        crate::io::atomic::write_bytes_atomic(path, text.as_bytes())?;
    }
    Ok(())
}
