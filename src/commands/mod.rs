//! One file per `mpsim` subcommand: its clap arguments and the function that runs it. `main.rs`
//! only parses and dispatches.

pub mod synth;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "mpsim",
    version,
    about = "Learned multi-patch similarity and plane-sweep multi-view stereo"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Render synthetic DTU-layout scans with exact ground-truth depth and point clouds.
    Synth(synth::SynthArgs),
}

impl Cli {
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Synth(args) => synth::run(args),
        }
    }
}
