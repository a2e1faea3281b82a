//! A/B of the training step: convolutional forward vs the matmul formulation (same parameters).
use burn::optim::{GradientsParams, Optimizer, SgdConfig};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use mpsim::learned::model::{BranchConfig, MultiPatchNetConfig};
use std::time::Instant;

fn main() {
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
            "dense16/32/128",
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
        (
            "dense32/64/256",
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
    ];
    for (name, cfg, batch) in cfgs {
        for variant in ["conv", "matmul"] {
            let mut model = cfg.init(&device);
            let mut optim = SgdConfig::new().init();
            let p = cfg.patch_size();
            let x = Tensor::<4>::random([batch, 5, p, p], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
            let onehot: Vec<f32> = (0..batch)
                .flat_map(|i| if i % 2 == 0 { [0.0, 1.0] } else { [1.0, 0.0] })
                .collect();
            let target = Tensor::<2>::from_data(TensorData::new(onehot, [batch, 2]), &device);
            let mut times = vec![];
            for _ in 0..4 {
                let t = Instant::now();
                let logits = if variant == "conv" {
                    model.forward(x.clone()).reshape([batch, 2])
                } else {
                    model.forward_train(x.clone())
                };
                let loss = (log_softmax(logits, 1) * target.clone()).sum_dim(1).mean().neg();
                let grads = GradientsParams::from_grads(loss.backward(), &model);
                model = optim.step(1e-4, model.clone(), grads);
                let _ = model.forward(x.clone().narrow(0, 0, 1)).into_data();
                times.push(t.elapsed().as_secs_f64());
            }
            times.sort_by(f64::total_cmp);
            println!("{name} {variant}: {:.0} samples/s", batch as f64 / times[1]);
        }
    }
}
