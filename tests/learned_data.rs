//! Training patches on real data: cut with the sweep's warp at the GT depth, the source patches
//! must match the reference far better than at the negative depth (15 planes off).

mod common;

use data_prep::index::IndexReader;
use mpsim::learned::config::TrainingConfig;
use mpsim::learned::data::{PatchSource, cut_batch};
use mpsim::prep::{TRAIN_INDEX, prepare};
use mpsim::readers::load_scene;

#[test]
fn prep_positives_match_photometrically_and_negatives_do_not() {
    // The real pipeline: `mpsim prep` (lifted GT cloud, Katz visibility, pairs) then the
    // trainer's patch cutter.
    let dir = tempfile::tempdir().unwrap();
    let art = common::shared_data().join("middlebury2005/Art");
    let cfg_path = dir.path().join("c.toml");
    std::fs::write(
        &cfg_path,
        format!(
            "name = \"t\"\n[data]\nscenes = [{{ path = {:?}, scale = 0.5, references = [\"1\"] }}]\nsamples_per_reference = 400\nseed = 7\nmax_hull_points = 50000\n",
            art.display().to_string()
        ),
    )
    .unwrap();
    let cfg = TrainingConfig::load(&cfg_path).unwrap();
    prepare(&cfg, &cfg_path, dir.path()).unwrap();
    let reader = IndexReader::open(&dir.path().join(TRAIN_INDEX)).unwrap();
    let n = reader.len();
    assert_eq!(n, 800, "400 positives, each with one negative");
    let specs = reader.read_range(0, n as usize).unwrap();
    assert!(
        specs
            .chunks(2)
            .all(|p| p[0].label == 1 && p[1].label == 0 && p[0].x == p[1].x)
    );
    assert!(specs.iter().all(|s| s.source_count == 4 && s.reference == 1));
    let scene = load_scene(&art, None).unwrap().scaled(0.5);

    let source = PatchSource::new(scene);
    let batch = cut_batch(std::slice::from_ref(&source), &specs, 32);
    let ww = 32 * 32;
    // Mean |reference − source| of the central 16×16 (normalised grey) per tuple.
    let sad: Vec<f64> = batch
        .patches
        .chunks(5 * ww)
        .map(|t| {
            let mut s = 0.0;
            for k in 1..5 {
                for y in 8..24 {
                    for x in 8..24 {
                        s += (t[y * 32 + x] - t[k * ww + y * 32 + x]).abs() as f64;
                    }
                }
            }
            s / (4.0 * 256.0)
        })
        .collect();
    let pos: Vec<f64> = sad.iter().step_by(2).copied().collect();
    let neg: Vec<f64> = sad.iter().skip(1).step_by(2).copied().collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let better = pos.iter().zip(&neg).filter(|(p, q)| p < q).count();
    eprintln!(
        "mean SAD positive {:.3}, negative {:.3}, positive better in {better}/400",
        mean(&pos),
        mean(&neg)
    );
    assert!(
        mean(&pos) < 0.7 * mean(&neg),
        "positives {} vs negatives {}",
        mean(&pos),
        mean(&neg)
    );
    assert!(better > 300, "positive better in only {better}/400");
}
