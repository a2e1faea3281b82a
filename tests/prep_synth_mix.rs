//! `[data] synth`: synthetic scans rendered on demand into a cache by `mpsim prep`, reused when
//! they match, re-rendered when the generator's seed changes, and mixed with real scenes in
//! the proportions the `weight`s ask for.

mod common;

use data_prep::index::IndexReader;
use data_prep::sample::SampleSpec;
use mpsim::learned::config::TrainingConfig;
use mpsim::prep::{IndexMetadata, IndexStatus, ensure_index, prepare};
use std::path::{Path, PathBuf};
use std::time::SystemTime;

const PAIRS: usize = 40;

/// A small generator: 8 views of 160×128 on 2 arcs, well-textured, coarse GT cloud.
const GENERATOR: &str = "seed = 5\n[cameras]\nviews = 8\narcs = 2\nwidth = 160\nheight = 128\n\
    [render]\ncloud_spacing_mm = 2.0\n[texture]\npatterns = [\"noise\"]\nwavelength_mm = [2.0, 10.0]\n\
    contrast = [0.5, 0.9]\n";

fn write_generator(dir: &Path) -> PathBuf {
    let path = dir.join("tiny_synth.toml");
    std::fs::write(&path, GENERATOR).unwrap();
    path
}

/// A config with Art (real, one reference, weight 2) and `synth` (a TOML inline table body).
fn write_config(dir: &Path, file: &str, synth: &str) -> PathBuf {
    let art = common::shared_data().join("middlebury2005/Art");
    let path = dir.join(file);
    std::fs::write(
        &path,
        format!(
            "name = \"synth-mix\"\n[data]\nscenes = [{{ path = {art:?}, scale = 0.25, references = [\"1\"], weight = 2.0 }}]\n\
             synth = {{ {synth} }}\nsamples_per_reference = {PAIRS}\nmax_hull_points = 5000\nseed = 3\n"
        ),
    )
    .unwrap();
    path
}

fn synth_entry(generator: &Path, cache: &Path, seed: u64) -> String {
    format!(
        "config = {generator:?}, scans = 2, first_scan = 1, seed = {seed}, cache = {cache:?}, \
         references_per_scan = 2, scale = 1.0, weight = 0.5"
    )
}

fn read_all(path: &Path) -> (IndexMetadata, Vec<SampleSpec>) {
    let reader = IndexReader::open(path).unwrap();
    let meta = IndexMetadata::from_index(path, &reader).unwrap();
    let samples = reader.read_range(0, reader.len() as usize).unwrap();
    (meta, samples)
}

fn modified(path: &Path) -> SystemTime {
    std::fs::metadata(path).unwrap().modified().unwrap()
}

/// Every file under `root`, relative to it, sorted.
fn files(root: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out.sort();
    out
}

#[test]
fn prep_renders_the_synth_scans_once_mixes_them_by_weight_and_rerenders_on_a_new_seed() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let generator = write_generator(root);
    let cache = root.join("cache");
    let out = root.join("index");
    let path = write_config(root, "mix.toml", &synth_entry(&generator, &cache, 11));
    let config = TrainingConfig::load(&path).unwrap();

    // First prep: both scans rendered into the cache.
    let t0 = std::time::Instant::now();
    let summary = prepare(&config, &path, &out).unwrap();
    let first_seconds = t0.elapsed().as_secs_f64();
    let report = summary.synth.as_ref().unwrap();
    assert_eq!(report.rendered, [1, 2]);
    assert!(report.reused.is_empty());
    eprintln!(
        "first prep {first_seconds:.1} s, of which rendering 2 scans {:.1} s",
        report.seconds
    );
    let leftovers: Vec<String> = std::fs::read_dir(&cache)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(
        leftovers.is_empty(),
        "temporary folders left in the cache: {leftovers:?}"
    );

    // The cached scan is byte for byte what `mpsim synth` writes for that config, seed and scan.
    let cli = root.join("cli");
    let status = std::process::Command::new(common::mpsim_bin())
        .args(["synth", "--config", generator.to_str().unwrap(), "--seed", "11"])
        .args(["--first-scan", "2", "--scenes", "1", "--out", cli.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let scan2 = cache.join("scan2");
    assert_eq!(files(&scan2), files(&cli));
    for f in files(&cli) {
        assert!(
            std::fs::read(scan2.join(&f)).unwrap() == std::fs::read(cli.join(&f)).unwrap(),
            "{} differs from mpsim synth's",
            f.display()
        );
    }

    // The index lists Art and the two cached scans as ordinary scenes, with pairs in the
    // proportions of the weights: Art 1 reference × 2.0, each scan 2 references × 0.5.
    let (meta, samples) = read_all(&out.join("train.idx"));
    let listed: Vec<(PathBuf, String, f64)> = meta
        .scenes
        .iter()
        .map(|s| (s.path.clone(), s.format.clone(), s.scale))
        .collect();
    assert_eq!(
        listed[1..],
        [
            (cache.join("scan1"), "dtu".into(), 1.0),
            (cache.join("scan2"), "dtu".into(), 1.0)
        ]
    );
    assert_eq!(listed[0].1, "middlebury2005");
    let pairs_of = |scene: u16| samples.iter().filter(|s| s.scene == scene && s.label == 1).count();
    assert_eq!(pairs_of(0), 2 * PAIRS, "Art: 1 reference × {PAIRS} × 2.0");
    assert_eq!(pairs_of(1), PAIRS, "scan1: 2 references × {PAIRS} × 0.5");
    assert_eq!(pairs_of(2), PAIRS, "scan2: 2 references × {PAIRS} × 0.5");
    for scene in [1u16, 2] {
        let mut refs: Vec<u16> = samples
            .iter()
            .filter(|s| s.scene == scene)
            .map(|s| s.reference)
            .collect();
        refs.dedup();
        assert_eq!(refs.len(), 2, "scan{scene}: references_per_scan = 2");
    }
    // The trainer reopens it with the same expansion of the config.
    let set = mpsim::learned::training::SampleSet::open(
        &out.join("train.idx"),
        &config.data.expanded_scenes().unwrap(),
        mpsim::learned::data::InputNorm::GLOBAL,
    )
    .unwrap();
    assert_eq!(set.scenes.len(), 3);

    // Second prep: nothing re-rendered, the cached files untouched, the index identical.
    let stamp = modified(&scan2.join("Synth/scan2.json"));
    let before = std::fs::read(out.join("train.idx")).unwrap();
    assert!(matches!(
        ensure_index(&config, &path, &out).unwrap(),
        IndexStatus::UpToDate
    ));
    let again = prepare(&config, &path, &out).unwrap();
    let report = again.synth.as_ref().unwrap();
    assert!(report.rendered.is_empty(), "re-rendered {:?}", report.rendered);
    assert_eq!(report.reused, [1, 2]);
    assert_eq!(modified(&scan2.join("Synth/scan2.json")), stamp);
    assert!(std::fs::read(out.join("train.idx")).unwrap() == before);

    // A scan folder that is not a complete matching scan (here: no manifest) is re-rendered.
    std::fs::remove_file(cache.join("scan1/Synth/scan1.json")).unwrap();
    match ensure_index(&config, &path, &out).unwrap() {
        IndexStatus::Prepared(s) => assert_eq!(s.synth.unwrap().rendered, [1]),
        IndexStatus::UpToDate => panic!("a cache missing scan1's manifest is not up to date"),
    }

    // A new seed: both scans re-rendered in place, with the new seed in their manifests.
    let reseeded = write_config(root, "mix-seed12.toml", &synth_entry(&generator, &cache, 12));
    let config12 = TrainingConfig::load(&reseeded).unwrap();
    match ensure_index(&config12, &reseeded, &out).unwrap() {
        IndexStatus::Prepared(s) => assert_eq!(s.synth.unwrap().rendered, [1, 2]),
        IndexStatus::UpToDate => panic!("an index made with synth seed 11 is stale for seed 12"),
    }
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scan2.join("Synth/scan2.json")).unwrap()).unwrap();
    assert_eq!(manifest["config"]["seed"], 12);
    let (_, reseeded_samples) = read_all(&out.join("train.idx"));
    assert_ne!(reseeded_samples, samples);
}

#[test]
fn reference_views_are_evenly_spread_and_seeded() {
    let dir = tempfile::tempdir().unwrap();
    let generator = mpsim::synth::SynthConfig::load(&write_generator(dir.path())).unwrap();
    let names = |scan, count| mpsim::synth::cache::reference_names(&generator, scan, count);
    let positions = |scan| -> Vec<usize> { names(scan, Some(4)).iter().map(|n| n.parse().unwrap()).collect() };
    for scan in 1..=6 {
        let p = positions(scan);
        assert_eq!(p.len(), 4);
        // 4 of 8 views evenly spread: every other position.
        assert!(p.windows(2).all(|w| w[1] - w[0] == 2), "scan {scan}: {p:?}");
        assert_eq!(positions(scan), p, "deterministic");
    }
    assert!(
        (1..=6).any(|s| positions(s) != positions(1)),
        "the offset depends on the scan"
    );
    assert_eq!(names(1, None).len(), 8);
    assert_eq!(names(1, Some(8)), names(1, None));
}

#[test]
fn bad_synth_keys_are_named_with_the_config_file() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let generator = write_generator(root);
    let cache = root.join("cache");
    let cases = [
        (
            format!("config = {generator:?}, scans = 0, cache = {cache:?}"),
            "synth.scans",
        ),
        (
            format!("config = {generator:?}, scans = 2, cache = {cache:?}, scan = 3"),
            "unknown field `scan`",
        ),
        (
            format!("config = {generator:?}, scans = 2, cache = {cache:?}, references_per_scan = 9"),
            "synth.references_per_scan",
        ),
        (
            format!("config = {generator:?}, scans = 2, cache = {cache:?}, weight = 0.0"),
            "synth.weight",
        ),
        (
            format!("config = {generator:?}, scans = 2, cache = {cache:?}, scale = 8.0"),
            "synth.scale",
        ),
        (
            format!("config = {generator:?}, scans = 2, first_scan = 4294967295, cache = {cache:?}"),
            "synth.first_scan",
        ),
        (
            format!("config = {:?}, scans = 2, cache = {cache:?}", root.join("missing.toml")),
            "synth.config",
        ),
        (format!("config = {generator:?}, scans = 2"), "missing field `cache`"),
    ];
    for (i, (entry, key)) in cases.iter().enumerate() {
        let path = write_config(root, &format!("bad{i}.toml"), entry);
        let err = TrainingConfig::load(&path).unwrap_err().to_string();
        assert!(
            err.contains(path.to_str().unwrap()) && err.contains(key),
            "case {i}: error should name {} and '{key}': {err}",
            path.display()
        );
    }
    // A scene's weight is checked too.
    let path = root.join("badweight.toml");
    std::fs::write(
        &path,
        "name = \"w\"\n[data]\nscenes = [{ path = \"x\", weight = -1.0 }]\n",
    )
    .unwrap();
    let err = TrainingConfig::load(&path).unwrap_err().to_string();
    assert!(err.contains(path.to_str().unwrap()) && err.contains("weight"), "{err}");
    // Nothing was rendered by loading configs.
    assert!(!cache.exists());
}
