//! Validation accuracy of a model per scene and per negative offset (planes): where does a
//! model fail? usage: val_breakdown CONFIG MODEL.bpk [INDEX_DIR [train]]
//! With `PAIRS_CSV=FILE` it also writes one row per (positive, negative) pair: the scene, the
//! network's margins (logit 1 − logit 0) and each source's ZNCC with the reference on the raw
//! images (global normalisation, to which ZNCC is invariant), for fitting combinations offline.
use burn::prelude::*;
use mpsim::learned::backend::to_vec;
use mpsim::learned::config::TrainingConfig;
use mpsim::learned::data::{InputNorm, cut_batch};
use mpsim::learned::training::{SampleSet, accuracy, batch_tensors, loss_and_logits};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 3 {
        anyhow::bail!("usage: val_breakdown CONFIG MODEL.bpk [INDEX_DIR [train]]");
    }
    let cfg = TrainingConfig::load(Path::new(&a[1]))?;
    let device = Device::flex();
    let (model, net) = mpsim::learned::checkpoint::load_model(Path::new(&a[2]), &device)?;
    let dir = a.get(3).map(String::as_str).unwrap_or("runs/dense_mix");
    // A 4th argument "train" breaks the training index down instead (seen data: overfitting?).
    let train = a.get(4).map(String::as_str) == Some("train");
    let set = if train {
        SampleSet::open(
            &Path::new(dir).join("train.idx"),
            &cfg.data.expanded_scenes()?,
            net.input_norm(),
        )?
    } else {
        SampleSet::open(&Path::new(dir).join("val.idx"), &cfg.data.validation, net.input_norm())?
    };
    // The same tuples with the paper's global normalisation, for ZNCC on the raw images.
    let raw = if train {
        SampleSet::open(
            &Path::new(dir).join("train.idx"),
            &cfg.data.expanded_scenes()?,
            InputNorm::GLOBAL,
        )?
    } else {
        SampleSet::open(&Path::new(dir).join("val.idx"), &cfg.data.validation, InputNorm::GLOBAL)?
    };
    let mut csv = match std::env::var_os("PAIRS_CSV") {
        Some(p) => {
            let mut f = std::io::BufWriter::new(std::fs::File::create(p)?);
            writeln!(f, "scene,net_pos,net_neg,zp1,zp2,zp3,zp4,zn1,zn2,zn3,zn4")?;
            Some(f)
        }
        None => None,
    };
    let n = set.len().min(if train { 60000 } else { 12000 });
    let ids: Vec<u64> = (0..n).map(|i| i * set.len() / n / 2 * 2).collect();
    let mut per: BTreeMap<String, (f64, f64, f64, f64)> = BTreeMap::new();
    for chunk in ids.chunks(512) {
        // Whole pairs: positive i (even) and its negative i + 1.
        let pairs: Vec<u64> = chunk.iter().flat_map(|&i| [i, i + 1]).collect();
        let specs = set.specs(&pairs)?;
        let b = cut_batch(&set.scenes, &specs, net.patch_size());
        let rb = cut_batch(&raw.scenes, &specs, net.patch_size());
        let (x, t) = batch_tensors(&b, &device);
        let (_, logits) = loss_and_logits(&model, x, t);
        let l = to_vec(logits)?;
        for (k, pair) in specs.chunks(2).enumerate() {
            let scene = &set.scenes[pair[0].scene as usize].scene.name;
            let pos = pair[0].depth as f64;
            let neg = pair[1].depth as f64;
            let off = ((1.0 / pos - 1.0 / neg).abs() * 1e4).round(); // rough key
            let acc = accuracy(&l[4 * k..4 * k + 4], &[1, 0]);
            // Ranking: does the positive score higher than its negative?
            let rank = ((l[4 * k + 1] - l[4 * k]) > (l[4 * k + 3] - l[4 * k + 2])) as u8 as f64;
            let _ = off;
            // ZNCC (mean over sources) on the same windows: the classic score's ranking.
            let zp = zncc_tuple(&b, chunk_base(k, 0));
            let zn = zncc_tuple(&b, chunk_base(k, 1));
            if let Some(f) = csv.as_mut() {
                let zs = |t: usize| -> Vec<String> {
                    let mut z = zncc_sources(&rb, t);
                    z.resize(4, f64::NAN);
                    z.iter().map(|v| format!("{v:.5}")).collect()
                };
                writeln!(
                    f,
                    "{scene},{:.5},{:.5},{},{}",
                    l[4 * k + 1] - l[4 * k],
                    l[4 * k + 3] - l[4 * k + 2],
                    zs(chunk_base(k, 0)).join(","),
                    zs(chunk_base(k, 1)).join(",")
                )?;
            }
            let e = per.entry(scene.clone()).or_insert((0.0, 0.0, 0.0, 0.0));
            e.0 += acc;
            e.1 += rank;
            e.2 += 1.0;
            e.3 += (zp > zn) as u8 as f64;
        }
    }
    for (k, v) in &per {
        println!(
            "{k}: accuracy {:.1} %, positive ranked above its negative {:.1} % (ZNCC {:.1} %) ({} pairs)",
            100.0 * v.0 / v.2,
            100.0 * v.1 / v.2,
            100.0 * v.3 / v.2,
            v.2
        );
    }
    Ok(())
}

/// Index of tuple `which` (0 positive, 1 negative) of pair `k` in the batch.
fn chunk_base(k: usize, which: usize) -> usize {
    2 * k + which
}

/// Mean ZNCC of the reference window against each source window of tuple `t`.
fn zncc_tuple(b: &mpsim::learned::data::PatchBatch, t: usize) -> f64 {
    let z = zncc_sources(b, t);
    z.iter().sum::<f64>() / z.len() as f64
}

/// ZNCC of the reference window against each source window of tuple `t`.
fn zncc_sources(b: &mpsim::learned::data::PatchBatch, t: usize) -> Vec<f64> {
    let a = b.window * b.window;
    let view = |v: usize| &b.patches[(t * b.views + v) * a..(t * b.views + v + 1) * a];
    let stats = |x: &[f32]| {
        let m = x.iter().map(|&v| v as f64).sum::<f64>() / a as f64;
        let s = x.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>().sqrt().max(1e-6);
        (m, s)
    };
    let r = view(0);
    let (mr, sr) = stats(r);
    (1..b.views)
        .map(|v| {
            let x = view(v);
            let (mx, sx) = stats(x);
            let dot: f64 = r.iter().zip(x).map(|(&p, &q)| (p as f64 - mr) * (q as f64 - mx)).sum();
            dot / (sr * sx)
        })
        .collect()
}
