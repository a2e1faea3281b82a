//! Profiling and timing target: training steps of one network (env NET = paper | tiny | dense | wide,
//! STEPS = timed steps after one warm-up step). A step is what the trainer does per batch:
//! forward, softmax loss, backward, SGD with momentum 0.9 (as the PyTorch peers count it).
//! The step runs on the calling thread inside `rayon::in_place_scope`, as the trainer runs it.
//! Prints the median and the best step as samples/s (on a shared machine the best step is the
//! least disturbed one) and the process CPU time per step.
use burn::prelude::*;
use mpsim::learned::bench::{peer_sgd, random_training_batch};
use mpsim::learned::model::{BranchConfig, MultiPatchNetConfig};
use mpsim::learned::training::train_loss;
use std::time::Instant;

/// CPU seconds used by this process so far (all threads), from /proc (0 elsewhere).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0 // utime + stime in clock ticks (USER_HZ = 100)
}

fn main() {
    let net = std::env::var("NET").unwrap_or_else(|_| "paper".into());
    let (cfg, batch) = match net.as_str() {
        "tiny" => (
            MultiPatchNetConfig::new()
                .with_branch(BranchConfig::new().with_channels1(8).with_channels2(16))
                .with_head_channels(64),
            256,
        ),
        "dense" => (
            MultiPatchNetConfig::new()
                .with_branch(
                    BranchConfig::new()
                        .with_channels1(16)
                        .with_channels2(32)
                        .with_pool(false),
                )
                .with_head_channels(128)
                .with_head_kernel(3),
            256,
        ),
        // The width-table candidate: dense, 32/64 branch, head 256.
        "wide" => (
            MultiPatchNetConfig::new()
                .with_branch(
                    BranchConfig::new()
                        .with_channels1(32)
                        .with_channels2(64)
                        .with_pool(false),
                )
                .with_head_channels(256)
                .with_head_kernel(3),
            256,
        ),
        _ => (MultiPatchNetConfig::new(), 64usize),
    };
    let steps: usize = std::env::var("STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10)
        .max(1);
    let device = Device::flex().autodiff();
    let mut model = cfg.init(&device);
    let mut optim = peer_sgd();
    let (x, target) = random_training_batch(&cfg, batch, 5, &device);
    let mut times = Vec::with_capacity(steps);
    let mut cpu_start = 0.0;
    for i in 0..=steps {
        if i == 1 {
            cpu_start = cpu_seconds();
        }
        let t = Instant::now();
        let step = || {
            let (loss, _, backward) = train_loss(&model, x.clone(), target.clone());
            let _ = loss.clone().into_data(); // the trainer reads the loss every step
            backward.gradients(loss, &model)
        };
        let grads = rayon::in_place_scope(|s| {
            s.spawn(|_| ()); // the trainer cuts the next batch here
            step()
        });
        model = optim.step(1e-4, model.clone(), grads);
        if i > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    let cpu_ms = (cpu_seconds() - cpu_start) * 1e3 / steps as f64;
    times.sort_by(f64::total_cmp);
    let sps = |t: f64| batch as f64 / t;
    println!(
        "{net}: {:.0} samples/s median, {:.0} best ({} steps of {batch}, {cpu_ms:.0} ms CPU per step)",
        sps(times[times.len() / 2]),
        sps(times[0]),
        times.len()
    );
}
