//! `scripts/eval_learned.sh` end to end on the bundled sample, as a user runs it on a scene of
//! their own (`PARTS=custom SCENES=DIR:REFS:METRIC`): the classic grid (one sweep per
//! similarity × window × consensus, every filter from it) and the learned run with its default
//! preset, one table.
mod common;

use std::path::Path;
use std::process::Command;

fn script(out: &Path, envs: &[(&str, &str)]) -> std::process::Output {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut c = Command::new("bash");
    c.arg(root.join("scripts/eval_learned.sh"))
        .arg(out)
        .env("MPSIM", common::mpsim_bin())
        .env("PARTS", "custom")
        .env("VIEWS", "3")
        .env("SIMS", "zncc")
        .env("WINDOWS", "5")
        .env("CONSENSUS", "mean")
        .env("BOXES", "0 5 9g64")
        .env("PLANES", "16")
        .env("SCALE", "0.25");
    for (k, v) in envs {
        c.env(k, v);
    }
    c.output().unwrap()
}

#[test]
fn eval_learned_on_a_scene_of_your_own_prints_one_table() {
    // The script builds its table with python3 (as the README says); without one there is
    // nothing to run.
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("skipped: scripts/eval_learned.sh needs python3, and there is none on PATH");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third");
    let scenes = format!("{}:1:bad2", sample.display());
    let out = dir.path().join("eval");
    let o = script(&out, &[("SCENES", &scenes)]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    // One row: the scene, 3 views, its best classic configuration and the learned cost.
    let row = stdout
        .lines()
        .find(|l| l.starts_with("| Art-third"))
        .unwrap_or_else(|| panic!("no Art-third row in:\n{stdout}"));
    assert!(
        row.contains("| 3 ") && row.contains("bad-2 %") && row.contains("zncc-w5-mean-box"),
        "{row}"
    );
    // The per-frame lead over the best classic configuration: one frame, so no interval.
    let lead = row.trim_end_matches('|').rsplit('|').next().unwrap_or("").trim();
    assert!(lead.ends_with("/1") && !lead.contains('['), "{row}");
    assert!(
        stderr.contains("(3 filters)"),
        "one sweep for the three filters: {stderr}"
    );
    for box_ in ["0", "5", "9g64"] {
        let run = out.join(format!("runs/Art-third-1-n3-zncc-w5-mean-box{box_}"));
        assert!(run.join("depth.pfm").is_file(), "{}", run.display());
    }
    let learned = std::fs::read_to_string(out.join("runs/Art-third-1-n3-learned/sweep.json")).unwrap();
    assert!(learned.contains("\"preset\": \"stills\""), "{learned}");
    assert!(out.join("summary.md").is_file() && out.join("summary.csv").is_file());

    // A malformed entry is refused before anything runs.
    let o = script(&dir.path().join("bad"), &[("SCENES", "nowhere:1:bad3")]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("METRIC bad2 or rel5"),
        "{stderr}"
    );
    let o = script(&dir.path().join("bad"), &[("SCENES", "/nonexistent/scene:1:rel5")]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("is not a folder"), "{stderr}");
}
