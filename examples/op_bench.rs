//! Micro-benchmark of the branch's pieces (forward + backward) on the autodiff Flex device.
use burn::nn::conv::Conv2dConfig;
use burn::nn::pool::MaxPool2dConfig;
use burn::prelude::*;
use burn::tensor::activation::tanh;
use std::time::Instant;

fn time(name: &str, mut f: impl FnMut()) {
    f();
    let mut t = vec![];
    for _ in 0..3 {
        let s = Instant::now();
        f();
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    println!("{name:40} {:8.1} ms", t[1]);
}

fn main() {
    let dev = Device::flex().autodiff();
    let net = std::env::var("NET").unwrap_or_else(|_| "tiny".into());
    let (n, c1, c2, s, pool) = match net.as_str() {
        "paper" => (320, 32, 64, 32, true),
        "dense" => (1280, 16, 32, 11, false),
        _ => (1280, 8, 16, 32, true),
    };
    let normal = burn::tensor::Distribution::Normal(0.0, 1.0);
    let x = Tensor::<4>::random([n, 1, s, s], normal, &dev);
    let conv1 = Conv2dConfig::new([1, c1], [5, 5]).init(&dev);
    let conv2 = Conv2dConfig::new([c1, c2], [5, 5]).init(&dev);
    let mp = MaxPool2dConfig::new([2, 2]).init();
    let s1 = s - 4;
    let s1p = if pool { s1 / 2 } else { s1 };
    let h = Tensor::<4>::random([n, c1, s1p, s1p], normal, &dev).require_grad();
    let big = Tensor::<4>::random([n, c1, s1, s1], normal, &dev).require_grad();
    time("conv1 fwd", || {
        let _ = conv1.forward(x.clone()).sum().into_data();
    });
    time("conv1 fwd+bwd", || {
        let _ = conv1.forward(x.clone()).sum().backward();
    });
    time("tanh fwd+bwd (conv1 out size)", || {
        let _ = tanh(big.clone()).sum().backward();
    });
    if pool {
        time("pool fwd+bwd (conv1 out size)", || {
            let _ = mp.forward(big.clone()).sum().backward();
        });
    }
    time("conv2 fwd", || {
        let _ = conv2.forward(h.clone()).sum().into_data();
    });
    time("conv2 fwd+bwd", || {
        let _ = conv2.forward(h.clone()).sum().backward();
    });
    time("sum fwd+bwd (conv1 out size)", || {
        let _ = big.clone().sum().backward();
    });
}
