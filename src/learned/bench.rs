//! Throughput of the learned similarity: training samples/s and sweep scores/s (pixel position ×
//! plane) for the paper's network and the tiny one, with the achieved GFLOP/s (FLOPs counted from
//! the layer shapes, see [`MultiPatchNetConfig::tuple_flops`]) beside a matrix-multiply peak
//! measured on the same device in the same run. Inputs are synthetic (the speed of the network
//! does not depend on the pixels); `mpsim bench` wires this in.
//!
//! With the default options the rows are the measurements of the PyTorch peer
//! `../shared/peers/torch_bench.py` (same networks, batch 64 / 256, SGD with momentum 0.9, one
//! 128² tile × 4 planes × 5 views, a 1024³ sgemm), and carry its JSON keys ([`LearnedRow::key`])
//! so that a script can divide one by the other.

use crate::bench::measure;
use crate::error::{Error, Result};
use crate::gray_image::GrayImage;
use crate::learned::backend::{BackendKind, to_vec};
use crate::learned::data::NormalizedImage;
use crate::learned::inference::{LearnedCost, LearnedCostOptions};
use crate::learned::model::{BranchConfig, MultiPatchNetConfig};
use crate::learned::training::train_loss;
use crate::readers::load_scene;
use crate::sweep::consensus::{Consensus, PairwiseConsensus};
use crate::sweep::cost::{PlaneCost, SweepViews};
use crate::sweep::depth_planes::DepthPlanes;
use crate::sweep::plane_sweep::SweepOptions;
use crate::sweep::zncc::Zncc;
use crate::table::Table;
use crate::view_selection::{ViewSelectionOptions, select_sources};
use burn::optim::SgdConfig;
use burn::optim::momentum::MomentumConfig;
use burn::prelude::*;
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct LearnedBenchOptions {
    pub backend: BackendKind,
    /// Timed repetitions after one warm-up (each row reports the median).
    pub repetitions: usize,
    /// Training batch of the paper model (the tiny one uses 4×).
    pub train_batch: usize,
    /// Planes per sweep call (one 128×128 tile, 4 sources).
    pub planes: usize,
    /// Include the paper model (2048-wide head; slow on CPU).
    pub paper_model: bool,
    /// Also time whole depth maps (learned and ZNCC on the same scene, in the same run).
    pub depth_map: Option<DepthMapBench>,
}

/// The whole-depth-map rows: one real sweep per network (the shipped one, the dense geometry,
/// the paper's when [`LearnedBenchOptions::paper_model`]) and a ZNCC 9×9 sweep of the same
/// views and planes, with the host engine's executed FLOPs against the measured peak.
#[derive(Clone, Debug)]
pub struct DepthMapBench {
    pub scene: std::path::PathBuf,
    pub reference: String,
    /// Views per depth map, reference included.
    pub views: usize,
    /// Planes (few by default: the rows time the per-plane rate, not a finished map).
    pub planes: usize,
}

impl Default for DepthMapBench {
    fn default() -> Self {
        DepthMapBench {
            scene: std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/data/sample/Art-third")),
            reference: "1".into(),
            views: 5,
            planes: 16,
        }
    }
}

impl Default for LearnedBenchOptions {
    fn default() -> Self {
        LearnedBenchOptions {
            backend: BackendKind::Flex,
            repetitions: 3,
            train_batch: 64,
            planes: 4,
            paper_model: true,
            depth_map: Some(DepthMapBench::default()),
        }
    }
}

/// The tiny network of `configs/tiny.toml`.
pub fn tiny_model_config() -> MultiPatchNetConfig {
    MultiPatchNetConfig::new()
        .with_branch(BranchConfig::new().with_channels1(8).with_channels2(16))
        .with_head_channels(64)
}

fn median_secs(reps: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?; // warm-up (allocation, kernel selection)
    let mut t: Vec<f64> = Vec::new();
    for _ in 0..reps.max(1) {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64());
    }
    t.sort_by(f64::total_cmp);
    Ok(t[t.len() / 2])
}

/// GFLOP/s of an n×n×n f32 matrix multiply on `device` (the reference peak).
pub fn matmul_gflops(device: &Device, n: usize, reps: usize) -> Result<f64> {
    let a = Tensor::<2>::random([n, n], burn::tensor::Distribution::Uniform(-1.0, 1.0), device);
    let b = Tensor::<2>::random([n, n], burn::tensor::Distribution::Uniform(-1.0, 1.0), device);
    let secs = median_secs(reps, || {
        to_vec(a.clone().matmul(b.clone()).slice([0..1, 0..1]))?;
        Ok(())
    })?;
    Ok(2.0 * (n as f64).powi(3) / secs / 1e9)
}

/// One measurement.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LearnedRow {
    pub model: String,
    pub measurement: String,
    /// The key of the same measurement in `torch_bench.py`'s JSON, when the shapes match it.
    pub key: Option<String>,
    pub throughput: f64,
    /// "samples/s", "scores/s" or "GFLOP/s".
    pub unit: String,
    /// Achieved GFLOP/s (counted from the layer shapes).
    pub gflops: f64,
    /// The matmul peak measured in the same run.
    pub peak_gflops: f64,
    /// 100 · gflops / peak_gflops.
    pub percent_of_peak: f64,
    /// Seconds of one run (whole-depth-map rows).
    pub seconds: Option<f64>,
}

/// Every row of one learned benchmark run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct LearnedBench {
    pub backend: String,
    pub rows: Vec<LearnedRow>,
}

impl LearnedBench {
    /// The Markdown/CSV table `mpsim bench` prints.
    pub fn table(&self) -> Table {
        let mut table = Table::new([
            "model",
            "measurement",
            "throughput",
            "GFLOP/s",
            "matmul peak GFLOP/s",
            "of peak",
        ]);
        for r in &self.rows {
            table.push([
                r.model.clone(),
                r.measurement.clone(),
                match r.throughput < 10.0 {
                    true => format!("{:.2} {}", r.throughput, r.unit),
                    false => format!("{:.0} {}", r.throughput, r.unit),
                },
                format!("{:.1}", r.gflops),
                format!("{:.1}", r.peak_gflops),
                format!("{:.0} %", r.percent_of_peak),
            ]);
        }
        table
    }

    /// Throughput by peer key (`paper_train_sps`, …, `sgemm_gflops`), for rows that have one.
    pub fn keyed(&self) -> std::collections::BTreeMap<String, f64> {
        self.rows
            .iter()
            .filter_map(|r| r.key.clone().map(|k| (k, r.throughput)))
            .collect()
    }
}

/// SGD with momentum 0.9 and no dampening, as the PyTorch peers step (the momentum update is
/// part of a training step's cost).
pub fn peer_sgd() -> burn::optim::ModuleOptimizer {
    SgdConfig::new()
        .with_momentum(Some(MomentumConfig {
            momentum: 0.9,
            dampening: 0.0,
            nesterov: false,
        }))
        .init()
}

/// A random training batch for `cfg`: patches [B, views, S, S] ~ N(0, 1) and alternating
/// one-hot targets [B, 2] (half positives, as prep's pairs), the peers' benchmark input.
pub fn random_training_batch(
    cfg: &MultiPatchNetConfig,
    batch: usize,
    views: usize,
    device: &Device,
) -> (Tensor<4>, Tensor<2>) {
    let p = cfg.patch_size();
    let x = Tensor::<4>::random(
        [batch, views, p, p],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        device,
    );
    let onehot: Vec<f32> = (0..batch)
        .flat_map(|i| if i % 2 == 0 { [0.0, 1.0] } else { [1.0, 0.0] })
        .collect();
    (x, Tensor::<2>::from_data(TensorData::new(onehot, [batch, 2]), device))
}

/// The rows: the matmul peak, then training and sweep throughput per model.
pub fn run_learned_bench(opts: &LearnedBenchOptions) -> Result<LearnedBench> {
    let device = opts.backend.device()?;
    let mut rows = Vec::new();
    let peak = matmul_gflops(&device, 1024, opts.repetitions)?;
    let row =
        |model: &str, measurement: String, key: Option<String>, throughput: f64, unit: &str, gflops: f64| LearnedRow {
            model: model.to_string(),
            measurement,
            key,
            throughput,
            unit: unit.to_string(),
            gflops,
            peak_gflops: peak,
            percent_of_peak: 100.0 * gflops / peak,
            seconds: None,
        };
    rows.push(row(
        "matmul",
        "1024×1024 · 1024×1024 f32".into(),
        Some("sgemm_gflops".into()),
        peak,
        "GFLOP/s",
        peak,
    ));
    // (label, peer key prefix, config, batch, the peer's batch).
    // The shipped net's geometry (random weights): its tile row's peer is
    // scripts/torch_dense_tile.py (`dense_sweep_sps`); no peer trains it (peer batch 0).
    let shipped = LearnedCost::load_shipped(LearnedCostOptions::default())?
        .config()
        .clone();
    let mut models = vec![
        ("tiny (8/16/64)", "tiny", tiny_model_config(), opts.train_batch * 4, 256),
        (
            "shipped geometry (dense 16/32/128, mean-var)",
            "dense",
            shipped,
            opts.train_batch * 4,
            0,
        ),
    ];
    if opts.paper_model {
        models.insert(
            0,
            (
                "paper (32/64/2048)",
                "paper",
                MultiPatchNetConfig::new(),
                opts.train_batch,
                64,
            ),
        );
    }
    let views = 5;
    let tile = LearnedCostOptions::default().tile;
    for (name, prefix, cfg, batch, peer_batch) in models {
        // Training: forward, backward and an SGD step on a [B, 5, 32, 32] batch.
        let train_device = device.clone().autodiff();
        let mut model = cfg.init(&train_device);
        // As the peer: SGD with momentum 0.9 (the momentum update is part of the step's cost).
        let mut optim = peer_sgd();
        let (x, target) = random_training_batch(&cfg, batch, views, &train_device);
        let secs = median_secs(opts.repetitions, || {
            let (loss, _, backward) = train_loss(&model, x.clone(), target.clone());
            let grads = backward.gradients(loss, &model);
            model = optim.step(1e-4, model.clone(), grads);
            to_vec(model.forward(x.clone().narrow(0, 0, 1)))?; // sync
            Ok(())
        })?;
        // Backward ≈ 2× forward (input and weight gradients).
        let flops = 3.0 * cfg.tuple_flops(views) * batch as f64;
        let g = flops / secs / 1e9;
        rows.push(row(
            name,
            format!("training, batch {batch}"),
            (batch == peer_batch).then(|| format!("{prefix}_train_sps")),
            batch as f64 / secs,
            "samples/s",
            g,
        ));

        // Sweep: one 128×128 tile, 4 sources, `planes` planes, reference features shared.
        let cost = LearnedCost::new(
            cfg.init(&device),
            cfg.clone(),
            LearnedCostOptions::default(),
            device.clone(),
        )?;
        let img = |seed: usize| {
            let g = GrayImage::from_vec(
                256,
                256,
                (0..256 * 256)
                    .map(|i| ((i * 7919 + seed * 104_729) % 251) as f32)
                    .collect(),
            );
            NormalizedImage::new(&g)
        };
        let reference = img(0);
        let sources: Vec<NormalizedImage> = (1..views).map(img).collect();
        let homs: Vec<Vec<nalgebra::Matrix3<f64>>> = (0..opts.planes)
            .map(|pl| {
                (1..views)
                    .map(|k| nalgebra::Matrix3::new(1.0, 0.0, (k * pl) as f64 * 0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0))
                    .collect()
            })
            .collect();
        let secs = median_secs(opts.repetitions, || {
            cost.score_tile(&reference, &sources, &homs, (16.0, 16.0)).map(|_| ())
        })?;
        let s = cfg.output_size(tile);
        let scores = (s * s * opts.planes) as f64;
        let flops = cfg.branch_flops(tile) * (1 + opts.planes * (views - 1)) as f64
            + cfg.head_flops(s, views) * opts.planes as f64;
        let g = flops / secs / 1e9;
        rows.push(row(
            name,
            format!("sweep, {tile}² tile × {} planes, {views} views", opts.planes),
            (opts.planes == 4 && tile == 128).then(|| format!("{prefix}_sweep_sps")),
            scores / secs,
            "scores/s",
            g,
        ));
    }
    if let Some(dm) = &opts.depth_map {
        rows.extend(depth_map_rows(dm, opts, &device, peak)?);
    }
    Ok(LearnedBench {
        backend: opts.backend.to_string(),
        rows,
    })
}

/// The rows of [`DepthMapBench`] (see there).
fn depth_map_rows(
    dm: &DepthMapBench,
    opts: &LearnedBenchOptions,
    device: &Device,
    peak: f64,
) -> Result<Vec<LearnedRow>> {
    let scene = load_scene(&dm.scene, None)?;
    let r = scene.view_index(&dm.reference).ok_or_else(|| {
        Error::config(format!(
            "bench: no view '{}' in {}; views are {}",
            dm.reference,
            dm.scene.display(),
            scene.view_names()
        ))
    })?;
    let sources = select_sources(
        &scene,
        r,
        dm.views.saturating_sub(1).max(1),
        &ViewSelectionOptions::default(),
    )?;
    let range = scene.views[r]
        .depth_range
        .or(scene.depth_range)
        .ok_or_else(|| Error::invalid(&dm.scene, "the scene defines no depth range"))?;
    let planes = DepthPlanes::new(range, dm.planes.max(2)).map_err(Error::config)?;
    let views = SweepViews {
        reference: &scene.views[r],
        sources: sources.iter().map(|&i| &scene.views[i]).collect(),
    };
    let (w, h, m) = (views.reference.image.width, views.reference.image.height, sources.len());
    let what = |name: &str| {
        format!(
            "whole depth map, {} {w}×{h} × {} planes, {m} sources, {name}",
            scene.name,
            planes.len()
        )
    };
    let pixel_planes = (w * h * planes.len()) as f64;
    let sweep = |cost: &dyn PlaneCost| -> Result<f64> {
        Ok(measure(&views, &planes, cost, &SweepOptions::default(), 1)?.seconds)
    };
    let zncc = PairwiseConsensus::new(Zncc::new(9)?, Consensus::Mean);
    let zncc_s = sweep(&zncc)?;
    let mut rows = vec![LearnedRow {
        model: "zncc 9×9".into(),
        measurement: what("mean consensus"),
        key: None,
        throughput: pixel_planes / zncc_s / 1e6,
        unit: "M pixel·plane/s".into(),
        gflops: 0.0,
        peak_gflops: peak,
        percent_of_peak: 0.0,
        seconds: Some(zncc_s),
    }];
    let opts_cost = LearnedCostOptions {
        backend: opts.backend,
        tile: 192,
        ..LearnedCostOptions::default()
    };
    let mut nets: Vec<(String, LearnedCost)> = vec![
        (
            format!("shipped ({})", crate::learned::shipped::SHIPPED_RUN),
            LearnedCost::load_shipped(opts_cost.clone())?,
        ),
        (
            format!("shipped ({}), --feature-warp 1", crate::learned::shipped::SHIPPED_RUN),
            LearnedCost::load_shipped(LearnedCostOptions {
                feature_warp: Some(1),
                ..opts_cost.clone()
            })?,
        ),
        // The head's 3×3 convolution by im2col instead of Winograd: the speed-up in this run.
        (
            format!(
                "shipped ({}), --feature-warp 1, head 1 by im2col",
                crate::learned::shipped::SHIPPED_RUN
            ),
            LearnedCost::load_shipped(LearnedCostOptions {
                feature_warp: Some(1),
                winograd: false,
                ..opts_cost.clone()
            })?,
        ),
    ];
    let dense = MultiPatchNetConfig::new()
        .with_branch(
            BranchConfig::new()
                .with_channels1(16)
                .with_channels2(32)
                .with_pool(false),
        )
        .with_head_channels(128)
        .with_head_kernel(3);
    let mut configs = vec![("dense (16/32/128, 11×11)", dense)];
    if opts.paper_model {
        configs.push(("paper (32/64/2048)", MultiPatchNetConfig::new()));
    }
    for (name, cfg) in configs {
        let cost = LearnedCost::new(cfg.init(device), cfg.clone(), opts_cost.clone(), device.clone())?;
        nets.push((name.to_string(), cost));
    }
    for (name, cost) in nets {
        let secs = sweep(&cost)?;
        // FLOPs are counted for the host engine; a burn-engine run reports none.
        let gflops = cost.sweep_flops(w, h, m, planes.len()).map_or(0.0, |f| f / secs / 1e9);
        rows.push(LearnedRow {
            model: name,
            measurement: format!("{}: {:.1}× ZNCC 9×9", what(&cost.name()), secs / zncc_s),
            key: None,
            throughput: pixel_planes / secs / 1e6,
            unit: "M pixel·plane/s".into(),
            gflops,
            peak_gflops: peak,
            percent_of_peak: 100.0 * gflops / peak,
            seconds: Some(secs),
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flop_counts_match_the_layer_shapes() {
        let cfg = MultiPatchNetConfig::new();
        // conv1: 28²·32·25 MACs, conv2: 10²·64·32·25 MACs on one 32×32 patch.
        assert_eq!(
            cfg.branch_flops(32),
            2.0 * (28.0 * 28.0 * 32.0 * 25.0 + 100.0 * 64.0 * 32.0 * 25.0)
        );
        // head: 64·25·2048 + 2048² + 2048·2 MACs per score.
        assert_eq!(
            cfg.head_flops(1, 5),
            2.0 * (64.0 * 25.0 * 2048.0 + 2048.0 * 2048.0 + 4096.0)
        );
    }

    #[test]
    fn bench_reports_every_row_with_positive_throughput() {
        let t = run_learned_bench(&LearnedBenchOptions {
            repetitions: 1,
            train_batch: 4,
            planes: 1,
            paper_model: false,
            depth_map: None,
            ..Default::default()
        })
        .unwrap();
        assert_eq!(t.rows.len(), 5);
        for r in &t.rows {
            assert!(r.throughput > 0.0 && r.gflops > 0.0, "{r:?}");
        }
        // Batch 16 and 1 plane are not the peer's shapes: only the sgemm row has a key.
        assert_eq!(t.keyed().keys().collect::<Vec<_>>(), ["sgemm_gflops"]);
        assert_eq!(t.table().rows.len(), 5);
    }

    #[test]
    fn default_shapes_carry_the_peer_keys() {
        // The tiny model only (the paper one is slow on CPU); one repetition.
        let t = run_learned_bench(&LearnedBenchOptions {
            repetitions: 1,
            paper_model: false,
            depth_map: None,
            ..Default::default()
        })
        .unwrap();
        let keys: Vec<String> = t.keyed().into_keys().collect();
        assert_eq!(
            keys,
            ["dense_sweep_sps", "sgemm_gflops", "tiny_sweep_sps", "tiny_train_sps"]
        );
    }

    #[test]
    fn whole_depth_map_rows_time_zncc_and_the_networks_with_counted_flops() {
        let t = run_learned_bench(&LearnedBenchOptions {
            repetitions: 1,
            train_batch: 4,
            planes: 1,
            paper_model: false,
            depth_map: Some(DepthMapBench {
                planes: 2,
                ..Default::default()
            }),
            ..Default::default()
        })
        .unwrap();
        let maps: Vec<&LearnedRow> = t.rows.iter().filter(|r| r.seconds.is_some()).collect();
        assert_eq!(
            maps.len(),
            5,
            "zncc, shipped, shipped with feature warping (Winograd and im2col), dense"
        );
        assert!(maps[0].model.starts_with("zncc") && maps[0].gflops == 0.0);
        for r in &maps[1..] {
            assert!(
                r.throughput > 0.0 && r.gflops > 0.0 && r.measurement.contains("× ZNCC"),
                "{r:?}"
            );
        }
    }
}
