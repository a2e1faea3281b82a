//! Profiling target: N training steps of one network (env NET = paper | tiny | dense).
use burn::optim::{GradientsParams, Optimizer, SgdConfig};
use burn::prelude::*;
use mpsim::learned::model::{BranchConfig, MultiPatchNetConfig};
use mpsim::learned::training::loss_and_logits;

fn main() {
    let net = std::env::var("NET").unwrap_or_else(|_| "paper".into());
    let (cfg, batch) = match net.as_str() {
        "tiny" => (MultiPatchNetConfig::new().with_branch(BranchConfig::new().with_channels1(8).with_channels2(16)).with_head_channels(64), 256),
        "dense" => (MultiPatchNetConfig::new().with_branch(BranchConfig::new().with_channels1(16).with_channels2(32).with_pool(false)).with_head_channels(128).with_head_kernel(3), 256),
        _ => (MultiPatchNetConfig::new(), 64usize),
    };
    let device = Device::flex().autodiff();
    let mut model = cfg.init(&device);
    let mut optim = SgdConfig::new().init();
    let p = cfg.patch_size();
    let x = Tensor::<4>::random([batch, 5, p, p], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    let onehot: Vec<f32> = (0..batch).flat_map(|i| if i % 2 == 0 { [0.0, 1.0] } else { [1.0, 0.0] }).collect();
    let target = Tensor::<2>::from_data(TensorData::new(onehot, [batch, 2]), &device);
    let steps: usize = std::env::var("STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(10);
    let t = std::time::Instant::now();
    for _ in 0..steps {
        let (loss, _) = loss_and_logits(&model, x.clone(), target.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-4, model.clone(), grads);
    }
    let _ = model.forward(x.narrow(0, 0, 1)).into_data();
    println!("{net}: {:.0} samples/s", (steps * batch) as f64 / t.elapsed().as_secs_f64());
}
