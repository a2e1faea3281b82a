//! `mpsim infer --also-filters`: one sweep, one depth map per cost filter, each exactly what a
//! sweep with that filter alone writes.
mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn art_sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third")
}

/// `mpsim infer` on the bundled Art sample, view 1, into `out`.
fn infer(out: &Path, extra: &[&str]) -> Output {
    Command::new(common::mpsim_bin())
        .args(["infer", "--ref", "1", "--scale", "0.4", "--planes", "32", "--scene"])
        .arg(art_sample())
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn ok(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{err}");
    err
}

fn record(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("sweep.json")).unwrap()).unwrap()
}

fn same_file(a: &Path, b: &Path) -> bool {
    std::fs::read(a).unwrap() == std::fs::read(b).unwrap()
}

#[test]
fn each_filter_of_one_sweep_is_the_sweep_with_that_filter_alone() {
    let dir = tempfile::tempdir().unwrap();
    let zncc = ["--similarity", "zncc", "--window", "5", "--consensus", "bestk:2"];
    let main = dir.path().join("box0");
    let pattern = format!("{}/box{{filter}}", dir.path().display());
    let mut args = zncc.to_vec();
    args.extend_from_slice(&["--also-filters", "5,9g64,15g16", "--also-out", &pattern]);
    let err = ok(&infer(&main, &args));
    for f in ["5", "9g64", "15g16"] {
        assert!(err.contains(&format!("(filter {f})")), "{err}");
    }
    for (f, filter) in [
        ("5", &["--box-filter", "5"][..]),
        ("9g64", &["--box-filter", "9", "--guided-eps", "64"]),
    ] {
        let alone = dir.path().join(format!("alone{f}"));
        let mut args = zncc.to_vec();
        args.extend_from_slice(filter);
        ok(&infer(&alone, &args));
        let also = dir.path().join(format!("box{f}"));
        for file in ["depth.pfm", "confidence.pfm", "depth.png", "error.png", "points.ply"] {
            assert!(same_file(&also.join(file), &alone.join(file)), "{f}: {file} differs");
        }
        let (a, b) = (record(&also), record(&alone));
        for key in [
            "box_filter",
            "guided_eps",
            "cost",
            "sources",
            "planes",
            "depth_min",
            "depth_max",
        ] {
            assert_eq!(a[key], b[key], "{f}: {key}");
        }
    }
    assert_eq!(record(&dir.path().join("box15g16"))["guided_eps"], 16.0);
    // The main map is the sweep's own (no filter here), untouched by the others.
    let plain = dir.path().join("plain");
    ok(&infer(&plain, &zncc));
    assert!(same_file(&main.join("depth.pfm"), &plain.join("depth.pfm")));
}

#[test]
fn the_learned_preset_with_more_filters_keeps_its_switch_on_the_main_map() {
    let dir = tempfile::tempdir().unwrap();
    let main = dir.path().join("preset");
    // Default pattern: OUT-f{filter} beside --out.
    ok(&infer(&main, &["--similarity", "learned", "--also-filters", "15g16"]));
    let also = dir.path().join("preset-f15g16");
    let r = record(&also);
    assert_eq!(
        (r["box_filter"].as_u64(), r["guided_eps"].as_f64()),
        (Some(15), Some(16.0))
    );
    assert!(
        r.get("textured_scene").is_none() && r.get("filter_used").is_none(),
        "{r}"
    );
    assert_eq!(r["preset"], "stills");
    assert!(record(&main).get("textured_scene").is_some());
    // The preset's other groups with the filter group replaced by 15g16 alone.
    let alone = dir.path().join("alone");
    ok(&infer(
        &alone,
        &["--similarity", "learned", "--box-filter", "15", "--guided-eps", "16"],
    ));
    assert!(same_file(&also.join("depth.pfm"), &alone.join("depth.pfm")));
}

#[test]
fn also_filters_refuses_what_would_differ_or_collide_before_sweeping() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let out_s = out.to_str().unwrap().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--also-filters", "5", "--also-out", "/tmp/x"],
            "must contain {filter}",
        ),
        (vec!["--also-filters", "5,9,5"], "names 5 twice"),
        (vec!["--also-filters", "5x"], "cost filter '5x'"),
        (vec!["--also-filters", "900"], "larger than the"),
        (
            vec!["--also-filters", "5", "--also-out", &out_s],
            "must contain {filter}",
        ),
        (
            vec!["--similarity", "learned", "--prune", "8", "--also-filters", "5"],
            "--prune",
        ),
        (
            vec![
                "--similarity",
                "learned",
                "--blend-zncc",
                "2",
                "--blend-box",
                "5",
                "--also-filters",
                "9",
            ],
            "--blend-box",
        ),
        (vec!["--also-out", "/tmp/{filter}"], "--also-filters"),
    ];
    for (args, want) in cases {
        let o = infer(&out, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} should fail");
        assert!(err.contains(want), "{args:?}: expected '{want}' in: {err}");
        assert!(!out.exists(), "{args:?}: nothing may be written");
    }
    // A pattern that names --out itself for a filter.
    let o = infer(
        &dir.path().join("box5"),
        &[
            "--also-filters",
            "5",
            "--also-out",
            &format!("{}/box{{filter}}", dir.path().display()),
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("the folder of --out"), "{err}");
}

#[test]
fn bench_times_one_sweep_with_every_filter_against_one_sweep_per_filter() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let o = Command::new(common::mpsim_bin())
        .args([
            "bench",
            "--suite",
            "filters",
            "--similarities",
            "zncc",
            "--windows",
            "5",
        ])
        .args(["--planes", "8", "--scale", "0.3", "--filters", "0,5,9g64", "--scene"])
        .arg(art_sample())
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    ok(&o);
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("| zncc-5-mean") && table.contains("| 3 "), "{table}");
    let rows: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = rows["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{rows:?}");
    assert!(
        rows.iter()
            .all(|r| r["suite"] == "filters" && r["seconds"].as_f64().is_some_and(|s| s > 0.0))
    );
    // A filter that does not parse is refused by name.
    let o = Command::new(common::mpsim_bin())
        .args(["bench", "--suite", "filters", "--filters", "5,x"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("cost filter 'x'"), "{err}");
}
