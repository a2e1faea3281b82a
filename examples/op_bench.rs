//! Temporary: forward vs backward time of the training step.
use burn::prelude::*;
use mpsim::learned::model::{BranchConfig, MultiPatchNetConfig};
use mpsim::learned::training::loss_and_logits;
use std::time::Instant;

fn main() {
    let net = std::env::var("NET").unwrap_or_else(|_| "tiny".into());
    let (cfg, batch) = match net.as_str() {
        "tiny" => (MultiPatchNetConfig::new().with_branch(BranchConfig::new().with_channels1(8).with_channels2(16)).with_head_channels(64), 256),
        "dense" => (MultiPatchNetConfig::new().with_branch(BranchConfig::new().with_channels1(16).with_channels2(32).with_pool(false)).with_head_channels(128).with_head_kernel(3), 256),
        _ => (MultiPatchNetConfig::new(), 64usize),
    };
    let device = Device::flex().autodiff();
    let model = cfg.init(&device);
    let p = cfg.patch_size();
    let x = Tensor::<4>::random([batch, 5, p, p], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    let onehot: Vec<f32> = (0..batch).flat_map(|i| if i % 2 == 0 { [0.0, 1.0] } else { [1.0, 0.0] }).collect();
    let target = Tensor::<2>::from_data(TensorData::new(onehot, [batch, 2]), &device);
    let (mut f, mut b) = (vec![], vec![]);
    rayon::in_place_scope(|_| {
        for _ in 0..8 {
            let t = Instant::now();
            let (loss, _) = loss_and_logits(&model, x.clone(), target.clone());
            let _ = loss.clone().into_data();
            f.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let _ = loss.backward();
            b.push(t.elapsed().as_secs_f64() * 1e3);
        }
    });
    f.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    println!("{net}: forward {:.1} ms (min {:.1}), backward {:.1} ms (min {:.1})", f[4], f[0], b[4], b[0]);
}
