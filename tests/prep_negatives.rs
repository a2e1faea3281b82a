//! Negatives drawn from a list of plane offsets (`[data] negative_offsets`, `negative_weights`)
//! on real data (Middlebury 2005 Art, quarter resolution): every negative is one listed offset
//! from its positive, the pairs stay 50/50, the index goes stale when the list changes, and
//! bad lists fail with the file and the reason.

mod common;

use data_prep::index::IndexReader;
use mpsim::learned::config::TrainingConfig;
use mpsim::prep::{IndexStatus, TRAIN_INDEX, ensure_index, prepare};
use mpsim::sweep::depth_planes::DepthPlanes;
use std::path::{Path, PathBuf};

const LIST: [usize; 6] = [1, 2, 3, 5, 8, 15];

fn write_config(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let art = common::shared_data().join("middlebury2005/Art");
    let path = dir.join(name);
    std::fs::write(
        &path,
        format!(
            "name = \"neg\"\n[data]\nscenes = [{{ path = {art:?}, scale = 0.25, references = [\"1\"] }}]\n\
             samples_per_reference = 1200\nmax_hull_points = 30000\nseed = 3\n{extra}"
        ),
    )
    .unwrap();
    path
}

#[test]
fn negatives_are_listed_offsets_away_and_every_offset_appears() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_config(dir.path(), "list.toml", "negative_offsets = [1, 2, 3, 5, 8, 15]\n");
    let cfg = TrainingConfig::load(&path).unwrap();
    let out = dir.path().join("out");
    prepare(&cfg, &path, &out).unwrap();
    let reader = IndexReader::open(&out.join(TRAIN_INDEX)).unwrap();
    let samples = reader.read_range(0, reader.len() as usize).unwrap();
    assert_eq!(samples.len(), 2 * 1200);

    let scene = mpsim::readers::load_scene(&common::shared_data().join("middlebury2005/Art"), None)
        .unwrap()
        .scaled(0.25);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let mut counts = [0usize; LIST.len()];
    let (mut nearer, mut farther) = (0, 0);
    for pair in samples.chunks_exact(2) {
        let (pos, neg) = (pair[0], pair[1]);
        // Pair structure unchanged, hard negatives included: positive, then its negative.
        assert_eq!((pos.label, neg.label), (1, 0));
        assert_eq!((pos.x, pos.y, pos.sources()), (neg.x, neg.y, neg.sources()));
        let steps = planes.index_of(neg.depth as f64) - planes.index_of(pos.depth as f64);
        let k = LIST
            .iter()
            .position(|&o| (steps.abs() - o as f64).abs() < 1e-2)
            .unwrap_or_else(|| panic!("negative {steps} planes off is none of {LIST:?}"));
        counts[k] += 1;
        if steps < 0.0 { nearer += 1 } else { farther += 1 }
    }
    eprintln!("offset counts {counts:?}, {nearer} nearer / {farther} farther");
    for (o, c) in LIST.iter().zip(counts) {
        assert!(c > 1200 / 12, "offset {o} drawn only {c} times of 1200");
    }
    assert!(nearer > 300 && farther > 300);

    // Same config, same bytes; the index is fresh for it.
    prepare(&cfg, &path, &dir.path().join("again")).unwrap();
    assert_eq!(
        std::fs::read(out.join(TRAIN_INDEX)).unwrap(),
        std::fs::read(dir.path().join("again").join(TRAIN_INDEX)).unwrap()
    );
    assert!(matches!(
        ensure_index(&cfg, &path, &out).unwrap(),
        IndexStatus::UpToDate
    ));

    // Other weights or the single paper offset: stale.
    let weighted = write_config(
        dir.path(),
        "weighted.toml",
        "negative_offsets = [1, 2, 3, 5, 8, 15]\nnegative_weights = [1.0, 1.0, 1.0, 1.0, 1.0, 5.0]\n",
    );
    let paper = write_config(dir.path(), "paper.toml", "");
    for p in [weighted, paper] {
        let other = TrainingConfig::load(&p).unwrap();
        let copy = dir.path().join(p.file_stem().unwrap());
        std::fs::create_dir_all(&copy).unwrap();
        for name in ["train.idx", "val.idx"] {
            std::fs::copy(out.join(name), copy.join(name)).unwrap();
        }
        assert!(
            matches!(ensure_index(&other, &p, &copy).unwrap(), IndexStatus::Prepared(_)),
            "{} must find the list's index stale",
            p.display()
        );
    }
}

#[test]
fn the_single_offset_keeps_the_old_index_metadata() {
    // Indices made before offsets became a list stay fresh: the new keys are absent when unused.
    let dir = tempfile::tempdir().unwrap();
    let cfg = TrainingConfig::load(&write_config(dir.path(), "paper.toml", "")).unwrap();
    let json = serde_json::to_value(&cfg.data).unwrap();
    assert!(json.get("negative_offsets").is_none() && json.get("negative_weights").is_none());
    assert_eq!(json["negative_offset"], 15);
    assert_eq!(cfg.data.negative_offsets(), vec![15]);
    let list = TrainingConfig::load(&write_config(dir.path(), "list.toml", "negative_offsets = [1, 15]\n")).unwrap();
    assert_eq!(list.data.negative_offsets(), vec![1, 15]);
    assert_eq!(
        serde_json::to_value(&list.data).unwrap()["negative_offsets"],
        serde_json::json!([1, 15])
    );
}

#[test]
fn bad_offset_lists_name_the_file_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    for (name, extra, want) in [
        ("zero.toml", "negative_offsets = [0, 3]\n", "0 is not in 1..256"),
        ("big.toml", "negative_offsets = [3, 256]\n", "256 is not in 1..256"),
        ("twice.toml", "negative_offsets = [3, 5, 3]\n", "3 is listed twice"),
        (
            "length.toml",
            "negative_offsets = [3, 5]\nnegative_weights = [1.0]\n",
            "negative_weights has 1 entries",
        ),
        (
            "weight.toml",
            "negative_offsets = [3, 5]\nnegative_weights = [1.0, 0.0]\n",
            "not a positive number",
        ),
        (
            "alone.toml",
            "negative_weights = [1.0]\n",
            "needs a negative_offsets list",
        ),
        (
            "both.toml",
            "negative_offset = 10\nnegative_offsets = [3, 5]\n",
            "not both",
        ),
    ] {
        let p = write_config(dir.path(), name, extra);
        let e = TrainingConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains(want), "{name}: {e}");
    }
}
