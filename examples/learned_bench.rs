//! Prints the learned-similarity throughput table until `mpsim bench` wires it in:
//! `cargo run --release --example learned_bench [--no-paper]`.

fn main() -> anyhow::Result<()> {
    let paper_model = !std::env::args().any(|a| a == "--no-paper");
    let opts = mpsim::learned::bench::LearnedBenchOptions {
        paper_model,
        ..Default::default()
    };
    print!("{}", mpsim::learned::bench::run_learned_bench(&opts)?.to_markdown());
    Ok(())
}
