//! One file per `mpsim` subcommand: its clap arguments and the function that runs it. `main.rs`
//! only parses and dispatches.

pub mod bench;
pub mod infer;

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
    /// One depth map by plane sweep (SAD, ZNCC or learned similarity) with PFM/PNG/PLY outputs.
    Infer(infer::InferArgs),
    /// Sweep throughput (pixel·plane·view evaluations per second) on a real scene.
    Bench(bench::BenchArgs),
}

impl Cli {
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Infer(args) => infer::run(args),
            Command::Bench(args) => bench::run(args),
        }
    }
}
