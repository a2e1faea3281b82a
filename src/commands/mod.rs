//! One file per `mpsim` subcommand: its clap arguments and the function that runs it. `main.rs`
//! only parses and dispatches.

pub mod bench;
pub mod check_gt;
pub mod eval;
pub mod figure;
pub mod infer;
pub mod plot;
pub mod prep;
pub mod reconstruct;
pub mod synth;
pub mod train;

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
    /// Sample training/validation tuples from ground truth into train.idx / val.idx.
    Prep(prep::PrepArgs),
    /// Compare a depth map with GT depth, or a point cloud with a GT cloud (DTU protocol).
    Eval(eval::EvalArgs),
    /// Train the multi-patch similarity network from a training config.
    Train(train::TrainArgs),
    /// One depth map by plane sweep (SAD, ZNCC or learned similarity) with PFM/PNG/PLY outputs.
    Infer(infer::InferArgs),
    /// Sweep throughput (pixel·plane·view evaluations per second) on a real scene.
    Bench(bench::BenchArgs),
    /// Re-render a run's curves.png (loss and accuracy) from its log.csv.
    Plot(plot::PlotArgs),
    /// One PNG like the paper's Fig. 4–6: reference, GT, and each run's depth and error maps.
    Figure(figure::FigureArgs),
    /// Every view's depth map of a scene, fused into one point cloud (restartable, shardable).
    Reconstruct(reconstruct::ReconstructArgs),
    /// Render synthetic DTU-layout scans with exact ground-truth depth and point clouds.
    Synth(synth::SynthArgs),
    /// Whether a scene's GT depth and cameras agree: GT warps of each reference's sources, and
    /// the depth scale that fits them best.
    CheckGt(check_gt::CheckGtArgs),
}

impl Cli {
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Prep(args) => prep::run(args),
            Command::Eval(args) => eval::run(args),
            Command::Train(args) => train::run(args),
            Command::Infer(args) => infer::run(args),
            Command::Bench(args) => bench::run(args),
            Command::Synth(args) => synth::run(args),
            Command::Reconstruct(args) => reconstruct::run(args),
            Command::Figure(args) => figure::run(args),
            Command::Plot(args) => plot::run(args),
            Command::CheckGt(args) => check_gt::run(args),
        }
    }
}
