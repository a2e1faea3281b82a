//! Temporary: channel-major vs channels-last primitives of the training branch (tiny sizes).
use burn::prelude::*;
use burn::tensor::DType;
use std::time::Instant;

fn cpu() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap();
    let f: Vec<&str> = s.rsplit(')').next().unwrap().split_whitespace().collect();
    (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
}

fn time(name: &str, mut f: impl FnMut()) {
    f();
    let mut t = vec![];
    let c0 = cpu();
    for _ in 0..5 {
        let s = Instant::now();
        f();
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    let c = (cpu() - c0) * 1e3 / 5.0;
    t.sort_by(f64::total_cmp);
    println!("{name:44} {:8.1} ms wall (min {:7.1}), {:7.1} ms cpu", t[2], t[0], c);
}

fn main() {
    let dev = Device::flex().autodiff();
    let normal = burn::tensor::Distribution::Normal(0.0, 1.0);
    let (c1, c2, n, p, k) = (8usize, 16usize, 1280usize, 14usize, 5usize);
    let o = p + 1 - k;
    let m = n * o * o;
    let kk = k * k;
    let i64t = |v: Vec<i64>| { let l = v.len(); Tensor::<1, Int>::from_data(TensorData::new(v, [l]), (&dev, DType::I64)) };
    // channel-major
    let w1 = Tensor::<2>::random([c1, kk], normal, &dev).require_grad();
    let cols1t = Tensor::<2>::random([kk, n * 784], normal, &dev);
    time("A conv1 W@colsT fwd+bwd", || { let _ = w1.clone().matmul(cols1t.clone()).sum().backward(); });
    let cols1 = Tensor::<2>::random([n * 784, kk], normal, &dev);
    time("B conv1 cols@W^T fwd+bwd", || { let _ = cols1.clone().matmul(w1.clone().transpose()).sum().backward(); });
    let ids_a: Vec<i64> = (0..kk * m).map(|i| { let (q, r) = (i / m, i % m); ((r / (o * o)) * p * p + (r % (o * o)) / o * p + r % o + q / k * p + q % k) as i64 }).collect();
    let ids_b: Vec<i64> = (0..m * kk).map(|i| { let (r, q) = (i / kk, i % kk); ((r / (o * o)) * p * p + (r % (o * o)) / o * p + r % o + q / k * p + q % k) as i64 }).collect();
    let ia = i64t(ids_a);
    let ib = i64t(ids_b);
    let ha = Tensor::<2>::random([c1, n * p * p], normal, &dev).require_grad();
    let hb = Tensor::<2>::random([n * p * p, c1], normal, &dev).require_grad();
    time("A select dim1 fwd", || { let _ = ha.clone().select(1, ia.clone()).sum().into_data(); });
    time("A select dim1 fwd+bwd", || { let _ = ha.clone().select(1, ia.clone()).sum().backward(); });
    time("B select dim0 fwd", || { let _ = hb.clone().select(0, ib.clone()).sum().into_data(); });
    time("B select dim0 fwd+bwd", || { let _ = hb.clone().select(0, ib.clone()).sum().backward(); });
    let w2 = Tensor::<2>::random([c2, c1 * kk], normal, &dev).require_grad();
    let c2a = Tensor::<2>::random([c1 * kk, m], normal, &dev).require_grad();
    let c2b = Tensor::<2>::random([m, c1 * kk], normal, &dev).require_grad();
    time("A conv2 W@cols fwd+bwd", || { let _ = w2.clone().matmul(c2a.clone()).sum().backward(); });
    time("B conv2 cols@W^T fwd+bwd", || { let _ = c2b.clone().matmul(w2.clone().transpose()).sum().backward(); });
    time("sum fwd+bwd 25.6M", || { let _ = c2b.clone().sum().backward(); });
}
