//! One file per `mpsim` subcommand: its clap arguments and the function that runs it. `main.rs`
//! only parses and dispatches.

use clap::{Parser, Subcommand};

pub mod train;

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
    /// Train the multi-patch similarity network from a training config.
    Train(train::TrainArgs),
}

impl Cli {
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Train(args) => train::run(args),
        }
    }
}
