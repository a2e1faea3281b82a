//! Temporary: native conv vs im2col matmul per chunk size (CPU time), forward+backward.
use burn::nn::conv::Conv2dConfig;
use burn::prelude::*;
use burn::tensor::DType;
use std::time::Instant;

#[repr(C)]
struct Ts {
    s: i64,
    ns: i64,
}
unsafe extern "C" {
    fn clock_gettime(c: i32, t: *mut Ts) -> i32;
}
fn cpu() -> f64 {
    let mut t = Ts { s: 0, ns: 0 };
    unsafe { clock_gettime(2, &mut t) };
    t.s as f64 + t.ns as f64 * 1e-9
}

fn time(name: &str, per: usize, mut f: impl FnMut()) {
    f();
    let mut c = vec![];
    for _ in 0..7 {
        let c0 = cpu();
        f();
        c.push((cpu() - c0) * 1e6 / per as f64);
    }
    c.sort_by(f64::total_cmp);
    println!("{name:40} cpu {:7.2} us/patch (min {:7.2})", c[3], c[0]);
}

fn main() {
    let dev = Device::flex().autodiff();
    let normal = burn::tensor::Distribution::Normal(0.0, 1.0);
    let c1: usize = std::env::var("C1").ok().and_then(|v| v.parse().ok()).unwrap_or(8);
    let c2 = 2 * c1;
    let p: usize = std::env::var("P").ok().and_then(|v| v.parse().ok()).unwrap_or(14);
    let (k, s) = (5usize, p * 2 + 4);
    let o = p + 1 - k;
    for n in [128usize, 512] {
        let i64t = |v: Vec<i64>| {
            let l = v.len();
            Tensor::<1, Int>::from_data(TensorData::new(v, [l]), (&dev, DType::I64))
        };
        let mut one = vec![];
        for nn in 0..n {
            for y in 0..o {
                for x in 0..o {
                    for ky in 0..k {
                        for kx in 0..k {
                            one.push(((nn * p + y + ky) * p + x + kx) as i64);
                        }
                    }
                }
            }
        }
        let one = i64t(one);
        let h = Tensor::<2>::random([n * p * p, c1], normal, &dev).require_grad();
        let w = Tensor::<2>::random([k * k * c1, c2], normal, &dev).require_grad();
        time(&format!("n={n} select fwd"), n, || {
            let _ = h.clone().select(0, one.clone()).into_data();
        });
        time(&format!("n={n} select fwd+bwd"), n, || {
            let _ = h.clone().select(0, one.clone()).sum().backward();
        });
        let colsg = Tensor::<2>::random([n * o * o, k * k * c1], normal, &dev).require_grad();
        time(&format!("n={n} matmul fwd+bwd"), n, || {
            let _ = colsg.clone().matmul(w.clone()).sum().backward();
        });
        time(&format!("n={n} sum fwd+bwd (cols size)"), n, || {
            let _ = colsg.clone().sum().backward();
        });
        time(&format!("n={n} conv2 select+matmul"), n, || {
            let _ = h.clone().select(0, one.clone()).reshape([n * o * o, k * k * c1]).matmul(w.clone()).sum().backward();
        });
        let conv = Conv2dConfig::new([c1, c2], [k, k]).init(&dev);
        let hc = Tensor::<4>::random([n, c1, p, p], normal, &dev).require_grad();
        time(&format!("n={n} conv2 native"), n, || {
            let _ = conv.forward(hc.clone()).sum().backward();
        });
        let conv1 = Conv2dConfig::new([1, c1], [k, k]).init(&dev);
        let x = Tensor::<4>::random([n, 1, s, s], normal, &dev);
        time(&format!("n={n} conv1 native"), n, || {
            let _ = conv1.forward(x.clone()).sum().backward();
        });
        let o1 = s + 1 - k;
        let cols = Tensor::<2>::random([n * o1 * o1, k * k], normal, &dev);
        let w1 = Tensor::<2>::random([k * k, c1], normal, &dev).require_grad();
        time(&format!("n={n} conv1 matmul (cols given)"), n, || {
            let _ = cols.clone().matmul(w1.clone()).sum().backward();
        });
    }
}
