//! A/B of the training step: the convolutional `forward` vs `forward_train` (the path the
//! trainer uses), on the same parameters, for the three benchmark networks. Each variant runs
//! one warm-up step and STEPS (default 6) timed steps (forward, softmax loss, backward, SGD with
//! momentum) on the calling thread inside `rayon::in_place_scope`, as the trainer does; prints
//! median and best samples/s. Run the variants back to back: the machine is shared.
use burn::optim::momentum::MomentumConfig;
use burn::optim::{GradientsParams, SgdConfig};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use mpsim::learned::model::{BranchConfig, MultiPatchNetConfig};
use std::time::Instant;

fn main() {
    let steps: usize = std::env::var("STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(6);
    let device = Device::flex().autodiff();
    let cfgs = vec![
        ("paper", MultiPatchNetConfig::new(), 64usize),
        (
            "tiny",
            MultiPatchNetConfig::new()
                .with_branch(BranchConfig::new().with_channels1(8).with_channels2(16))
                .with_head_channels(64),
            256,
        ),
        (
            "dense",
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
    ];
    for (name, cfg, batch) in cfgs {
        for variant in ["forward", "forward_train"] {
            let mut model = cfg.init(&device);
            let mut optim = SgdConfig::new()
                .with_momentum(Some(MomentumConfig {
                    momentum: 0.9,
                    dampening: 0.0,
                    nesterov: false,
                }))
                .init();
            let p = cfg.patch_size();
            let x = Tensor::<4>::random([batch, 5, p, p], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
            let onehot: Vec<f32> = (0..batch)
                .flat_map(|i| if i % 2 == 0 { [0.0, 1.0] } else { [1.0, 0.0] })
                .collect();
            let target = Tensor::<2>::from_data(TensorData::new(onehot, [batch, 2]), &device);
            let mut times = vec![];
            for i in 0..=steps {
                let t = Instant::now();
                let grads = rayon::in_place_scope(|_| {
                    let logits = if variant == "forward" {
                        model.forward(x.clone()).reshape([batch, 2])
                    } else {
                        model.forward_train(x.clone())
                    };
                    let loss = (log_softmax(logits, 1) * target.clone()).sum_dim(1).mean().neg();
                    let _ = loss.clone().into_data();
                    GradientsParams::from_grads(loss.backward(), &model)
                });
                model = optim.step(1e-4, model.clone(), grads);
                if i > 0 {
                    times.push(t.elapsed().as_secs_f64());
                }
            }
            times.sort_by(f64::total_cmp);
            println!(
                "{name} {variant}: {:.0} samples/s median, {:.0} best",
                batch as f64 / times[times.len() / 2],
                batch as f64 / times[0]
            );
        }
    }
}
