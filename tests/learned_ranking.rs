//! `[train.ranking]`: a group's depths sit at the configured parallax offsets on real data, a
//! group's augmentation is drawn once, the loss is its definition, the tiny config trains with
//! it, and bad offsets fail clearly.

mod common;

use burn::prelude::*;
use data_prep::sample::{MAX_SOURCES, SampleSpec};
use mpsim::learned::augment::Augmenter;
use mpsim::learned::backend::to_vec;
use mpsim::learned::config::{AugmentSection, RankingSection};
use mpsim::learned::data::{PatchSource, cut_training_groups, ranking_group};
use mpsim::learned::training::{TrainOptions, balanced_accuracy, ranking_loss, train};
use mpsim::sweep::homography::{PlaneHomography, apply};
use std::sync::OnceLock;

const W: usize = 11;
const OFFSETS: [f64; 6] = [-9.0, -2.0, -1.0, 1.0, 3.0, 25.0];

/// Middlebury Art at quarter resolution (real images and calibration).
fn art() -> &'static PatchSource {
    static SOURCE: OnceLock<PatchSource> = OnceLock::new();
    SOURCE.get_or_init(|| {
        let scene = mpsim::readers::load_scene(&common::shared_data().join("middlebury2005/Art"), None)
            .unwrap()
            .scaled(0.25);
        PatchSource::new(scene)
    })
}

/// Positives (reference view 1, sources 0, 2, 3, 4) spread over the image and the depth range.
fn positives(n: usize) -> Vec<SampleSpec> {
    let source = art();
    let view = &source.scene.views[1];
    let range = source.scene.depth_range.unwrap();
    let mut sources = [0u16; MAX_SOURCES];
    sources[..4].copy_from_slice(&[0, 2, 3, 4]);
    (0..n)
        .map(|i| SampleSpec {
            scene: 0,
            reference: 1,
            source_count: 4,
            sources,
            x: (20 + (i % 4) * (view.image.width - 40) / 4) as f32,
            y: (20 + (i / 4 % 4) * (view.image.height - 40) / 4) as f32,
            depth: (range.min + (range.max - range.min) * (0.2 + 0.6 * i as f64 / n as f64)) as f32,
            label: 1,
        })
        .collect()
}

#[test]
fn a_group_sits_at_its_parallax_offsets_in_the_source_that_moves_most() {
    let source = art();
    let views = &source.scene.views;
    for spec in positives(8) {
        let mut group = Vec::new();
        ranking_group(source, &spec, &OFFSETS, &mut group);
        assert_eq!(group.len(), 1 + OFFSETS.len());
        assert_eq!(group[0], spec, "the positive comes first, unchanged");
        let (x, y) = (spec.x as f64, spec.y as f64);
        let at = |s: u16, depth: f32| {
            let plane = PlaneHomography::new(&views[1].camera, &views[s as usize].camera);
            apply(&plane.at_depth(depth as f64), x, y)
        };
        for (neg, &d) in group[1..].iter().zip(&OFFSETS) {
            assert_eq!(neg.label, 0);
            assert_eq!(
                (neg.x, neg.y, neg.sources, neg.reference),
                (spec.x, spec.y, spec.sources, 1)
            );
            // − is nearer.
            assert_eq!(
                neg.depth < spec.depth,
                d < 0.0,
                "offset {d}: depth {} vs {}",
                neg.depth,
                spec.depth
            );
            let moved = spec
                .sources()
                .iter()
                .map(|&s| {
                    let ((u0, v0), (u1, v1)) = (at(s, spec.depth), at(s, neg.depth));
                    (u1 - u0).hypot(v1 - v0)
                })
                .fold(0.0, f64::max);
            // Exact to first order; a rectified rig (Art) is exactly linear in inverse depth.
            assert!(
                (moved - d.abs()).abs() < 0.01 * d.abs() + 1e-3,
                "offset {d} px moved the most-moving source {moved} px"
            );
        }
    }
}

#[test]
fn a_groups_augmentation_is_drawn_once() {
    let scenes = std::slice::from_ref(art());
    let mut specs = Vec::new();
    for spec in positives(3) {
        ranking_group(art(), &spec, &OFFSETS, &mut specs);
    }
    let p = 1 + OFFSETS.len();
    let config = AugmentSection {
        enabled: true,
        gain_probability: 1.0,
        offset_probability: 1.0,
        noise_probability: 1.0,
        blur_probability: 1.0,
        ..Default::default()
    };
    let aug = Augmenter::new(&config, 5).unwrap();
    let grouped = cut_training_groups(scenes, &specs, W, &aug, 7, p);
    let single = cut_training_groups(scenes, &specs, W, &aug, 7, 1);
    let ww = W * W;
    let per = 5 * ww;
    let reference = |b: &[f32], i: usize| b[i * per..i * per + ww].to_vec();
    for g in 0..3 {
        let first = reference(&grouped.patches, g * p);
        for k in 1..p {
            assert_eq!(reference(&grouped.patches, g * p + k), first, "group {g}, tuple {k}");
        }
        // Without groups every tuple draws its own.
        assert_ne!(reference(&single.patches, g * p + 1), reference(&single.patches, g * p));
    }
    assert_ne!(reference(&grouped.patches, 0), reference(&grouped.patches, p));
    assert_eq!(grouped.labels, specs.iter().map(|s| s.label).collect::<Vec<_>>());
}

#[test]
fn ranking_loss_is_its_definition() {
    let device = Device::flex();
    // Two groups of three tuples, positive first.
    let logits = [
        [0.0f32, 2.0],
        [0.5, 0.0],
        [1.0, 1.5],
        [0.0, -1.0],
        [0.2, 0.4],
        [-0.3, 0.9],
    ];
    let labels = [1u8, 0, 0, 1, 0, 0];
    let flat: Vec<f32> = logits.iter().flatten().copied().collect();
    let onehot: Vec<f32> = labels
        .iter()
        .flat_map(|&l| if l == 1 { [0.0, 1.0] } else { [1.0, 0.0] })
        .collect();
    let x = Tensor::<2>::from_data(TensorData::new(flat.clone(), [6, 2]), &device);
    let t = Tensor::<2>::from_data(TensorData::new(onehot, [6, 2]), &device);
    let got = to_vec(ranking_loss(x, t, 3, 0.5)).unwrap()[0] as f64;

    let lse = |v: &[f64]| v.iter().map(|a| a.exp()).sum::<f64>().ln();
    let margin: Vec<f64> = logits.iter().map(|l| (l[1] - l[0]) as f64).collect();
    let log_p = |i: usize| {
        let l = [logits[i][0] as f64, logits[i][1] as f64];
        l[labels[i] as usize] - lse(&l)
    };
    let rank = -(0..2)
        .map(|g| margin[3 * g] - lse(&margin[3 * g..3 * g + 3]))
        .sum::<f64>()
        / 2.0;
    let pos = (log_p(0) + log_p(3)) / 2.0;
    let neg = (log_p(1) + log_p(2) + log_p(4) + log_p(5)) / 4.0;
    let want = rank - 0.5 * 0.5 * (pos + neg);
    assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    // Positives 1/2 right (tuple 0), negatives 1/4 (tuple 1): (0.5 + 0.25) / 2.
    assert!((balanced_accuracy(&flat, &labels) - 0.375).abs() < 1e-12);
}

#[test]
fn the_tiny_config_trains_with_the_ranking_loss() {
    let mut cfg = common::tiny_config();
    cfg.train.iterations = 40;
    cfg.train.validate_every = 40;
    cfg.train.ranking = Some(RankingSection {
        offsets: OFFSETS.to_vec(),
        binary_weight: 1.0,
    });
    let dir = tempfile::tempdir().unwrap();
    let report = train(
        &cfg,
        &TrainOptions {
            run_dir: dir.path().to_path_buf(),
            resume: false,
            progress: false,
            stop_after: None,
        },
    )
    .unwrap();
    assert_eq!(report.steps, 40);
    let rows: Vec<_> = report.log.iter().filter(|r| r.train_loss.is_finite()).collect();
    let (first, last) = (rows[0].train_loss, rows.last().unwrap().train_loss);
    // Chance is ln 7 for the ranking part.
    assert!(first > 1.5 && last < first, "training loss {first} → {last}");
    assert!(dir.path().join("model.bpk").is_file());
}

#[test]
fn bad_ranking_sections_name_the_file_and_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let base = "name = \"x\"\n[data]\nscenes = [{ path = \"a\" }]\n[train]\nbatch_size = 8\n[train.ranking]\n";
    common::assert_config_errors(
        dir.path(),
        base,
        &[
            ("zero.toml", "offsets = [1, 0]\n", "offsets[1] = 0"),
            ("twice.toml", "offsets = [2, -1, 2]\n", "lists 2 twice"),
            ("empty.toml", "offsets = []\n", "at least one offset"),
            ("far.toml", "offsets = [100]\n", "|δ| ≤ 64"),
            ("big.toml", "offsets = [1, 2, 3, 4, 5, 6, 7, 8]\n", "batch_size = 8"),
            ("weight.toml", "offsets = [1]\nbinary_weight = -1\n", "binary_weight"),
        ],
    );
}
