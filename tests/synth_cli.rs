//! `mpsim synth` from the command line: determinism (same seed → identical bytes, for any
//! thread count; another seed → other images), scans independent of how they are batched,
//! and bad configs rejected with the file named.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const TINY: &str = "seed = 5
[cameras]
views = 3
arcs = 1
width = 64
height = 48
[render]
cloud_spacing_mm = 3.0
";

/// Every file under `dir`, relative path → bytes.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn synth(config: &Path, out: &Path, extra: &[&str], threads: Option<&str>) -> std::process::Output {
    let mut cmd = Command::new(common::mpsim_bin());
    cmd.arg("synth")
        .arg("--config")
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(extra);
    if let Some(t) = threads {
        cmd.env("RAYON_NUM_THREADS", t);
    }
    cmd.output().unwrap()
}

fn write_config(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn same_seed_gives_identical_files_and_another_seed_differs() {
    let tmp = tempfile::tempdir().unwrap();
    let config = write_config(tmp.path(), "tiny.toml", TINY);
    let (a, b, c) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("c"));
    let run = synth(&config, &a, &["--scenes", "2"], Some("1"));
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let log = String::from_utf8_lossy(&run.stderr);
    assert!(log.contains("scan1: 3 views 64×48 rendered in"), "{log}");
    assert!(synth(&config, &b, &["--scenes", "2"], Some("2")).status.success());
    let (ta, tb) = (tree(&a), tree(&b));
    let expected = [
        "Rectified/scan1/rect_001_3_r5000.png",
        "Rectified/scan2/rect_003_3_r5000.png",
        "Calibration/cal18/pos_003.txt",
        "Points/stl/stl001_total.ply",
        "Points/stl/stl002_total.ply",
        "Depths/scan2/depth_002.pfm",
        "Synth/scan1.json",
    ];
    for f in expected {
        assert!(
            ta.contains_key(Path::new(f)),
            "missing {f}; have {:?}",
            ta.keys().collect::<Vec<_>>()
        );
    }
    assert!(!ta.keys().any(|k| k.to_string_lossy().ends_with(".tmp")));
    assert_eq!(ta.len(), tb.len());
    for (k, v) in &ta {
        assert!(
            tb.get(k) == Some(v),
            "{} differs between two runs with the same seed",
            k.display()
        );
    }
    // Scan 1 and scan 2 are different scenes.
    assert_ne!(
        ta[Path::new("Rectified/scan1/rect_001_3_r5000.png")],
        ta[Path::new("Rectified/scan2/rect_001_3_r5000.png")]
    );

    let run = synth(&config, &c, &["--scenes", "2", "--seed", "6"], None);
    assert!(run.status.success());
    let tc = tree(&c);
    for scan in 1..=2 {
        let img = PathBuf::from(format!("Rectified/scan{scan}/rect_002_3_r5000.png"));
        assert_ne!(ta[&img], tc[&img], "another seed gave the same {}", img.display());
    }
    // The rig does not depend on the seed: one shared calibration, as in DTU.
    assert_eq!(
        ta[Path::new("Calibration/cal18/pos_001.txt")],
        tc[Path::new("Calibration/cal18/pos_001.txt")]
    );
}

#[test]
fn a_scan_is_the_same_alone_or_in_a_batch_and_other_rigs_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let config = write_config(tmp.path(), "tiny.toml", TINY);
    let (batch, alone) = (tmp.path().join("batch"), tmp.path().join("alone"));
    assert!(synth(&config, &batch, &["--scenes", "2"], None).status.success());
    assert!(synth(&config, &alone, &["--first-scan", "2"], None).status.success());
    let (tb, ta) = (tree(&batch), tree(&alone));
    for (k, v) in &ta {
        assert_eq!(tb.get(k), Some(v), "{} differs", k.display());
    }
    assert!(!ta.keys().any(|k| k.starts_with("Rectified/scan1")));

    // Another rig into the same folder would silently break scan 2's calibration.
    let other = write_config(tmp.path(), "other.toml", &TINY.replace("width = 64", "width = 80"));
    let run = synth(&other, &alone, &["--first-scan", "3"], None);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("pos_001.txt") && err.contains("different camera"), "{err}");
}

#[test]
fn bad_configs_are_rejected_naming_the_file_and_the_problem() {
    let tmp = tempfile::tempdir().unwrap();
    let cases = [
        (
            "nan_radius.toml",
            "[cameras]\nradius_mm = nan\n",
            "cameras.radius_mm must be a finite number > 0, got NaN",
        ),
        (
            "zero_views.toml",
            "[cameras]\nviews = 0\n",
            "cameras.views must be in 1..=1000, got 0",
        ),
        // Once an allocation abort (exit 134) before any check ran.
        (
            "huge_views.toml",
            "[cameras]\nviews = 1000000000\n",
            "cameras.views must be in 1..=1000, got 1000000000",
        ),
        ("cone.toml", "[[object]]\nkind = \"cone\"\n", "unknown variant `cone`"),
        (
            "bad_range.toml",
            "[exposure]\ngain = [1.5, 0.5]\n",
            "exposure.gain must be [min, max]",
        ),
        ("no_lights.toml", "[lights]\ncount = [0, 0]\n", "lights.count"),
    ];
    for (name, text, message) in cases {
        let config = write_config(tmp.path(), name, text);
        let out = tmp.path().join(name.replace(".toml", ""));
        let run = synth(&config, &out, &[], None);
        assert!(!run.status.success(), "{name} was accepted");
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(err.contains(name) && err.contains(message), "{name}: {err}");
        assert!(!out.exists(), "{name}: output written despite the bad config");
    }
    // The unknown primitive's error lists the known ones and points at the line.
    let err = String::from_utf8_lossy(&synth(&tmp.path().join("cone.toml"), &tmp.path().join("x"), &[], None).stderr)
        .to_string();
    assert!(err.contains("cone.toml:2") && err.contains("height_field"), "{err}");
    // A missing config file is named too.
    let run = synth(&tmp.path().join("absent.toml"), &tmp.path().join("y"), &[], None);
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("absent.toml"));
}
