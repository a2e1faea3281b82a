//! End to end on a synthetic DTU-layout scan: `mpsim synth` → the DTU reader → `mpsim infer`
//! (ZNCC) → `mpsim eval` against the exact GT depth and, with the DTU protocol, against the
//! GT cloud → `mpsim prep` samples it. The generator's exact ground truth bounds every step.

mod common;

use std::process::Command;

fn mpsim(args: &[&str]) -> String {
    let out = Command::new(common::mpsim_bin()).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "mpsim {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn json_rows(path: &std::path::Path) -> Vec<serde_json::Map<String, serde_json::Value>> {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn number(row: &serde_json::Map<String, serde_json::Value>, key_part: &str) -> f64 {
    let (k, v) = row
        .iter()
        .find(|(k, _)| k.contains(key_part))
        .unwrap_or_else(|| panic!("no column containing '{key_part}' in {row:?}"));
    v.as_str()
        .map(|s| s.trim_end_matches('%').trim().parse::<f64>())
        .unwrap_or_else(|| Ok(v.as_f64().unwrap()))
        .unwrap_or_else(|e| panic!("column {k}: {e}"))
}

#[test]
fn synthetic_scan_runs_through_infer_eval_and_prep() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let cfg = root.join("small.toml");
    std::fs::write(
        &cfg,
        // Well-textured surfaces only: weak texture is a hard case for ZNCC (and the default
        // config's plain surfaces fail as expected), not what this pipeline test measures.
        "seed = 5\n[cameras]\nviews = 10\narcs = 2\nwidth = 256\nheight = 208\n[render]\ncloud_spacing_mm = 1.0\n\
         [texture]\npatterns = [\"noise\"]\nwavelength_mm = [2.0, 10.0]\ncontrast = [0.5, 0.9]\n",
    )
    .unwrap();
    let scan = root.join("dtu");
    mpsim(&[
        "synth",
        "--config",
        cfg.to_str().unwrap(),
        "--scenes",
        "1",
        "--out",
        scan.to_str().unwrap(),
    ]);

    let scene = mpsim::readers::load_scene(&scan, None).unwrap();
    assert_eq!(scene.format, "dtu");
    assert_eq!(scene.views.len(), 10);
    assert!(scene.views.iter().all(|v| v.gt_depth.is_some()));
    assert!(scene.gt_files.cloud.as_ref().is_some_and(|p| p.is_file()));

    let out = root.join("zncc");
    let s = scan.to_str().unwrap();
    mpsim(&[
        "infer",
        "--scene",
        s,
        "--ref",
        "3",
        "--similarity",
        "zncc",
        "--window",
        "9",
        "--planes",
        "128",
        "--out",
        out.to_str().unwrap(),
    ]);
    let depth_json = root.join("depth.json");
    mpsim(&[
        "eval",
        "--depth",
        out.join("depth.pfm").to_str().unwrap(),
        "--scene",
        s,
        "--ref",
        "3",
        "--json",
        depth_json.to_str().unwrap(),
    ]);
    let rows = json_rows(&depth_json);
    let within2 = number(&rows[0], "≤2 planes %");
    eprintln!("synthetic scan, ZNCC 9×9: {within2} within 2 planes");
    assert!(within2 > 55.0, "only {within2} % of GT pixels within 2 planes");

    // DTU protocol against the generator's surface samples (no ObsMask here).
    let cloud_json = root.join("cloud.json");
    mpsim(&[
        "eval",
        "--cloud",
        out.join("points.ply").to_str().unwrap(),
        "--scene",
        s,
        "--json",
        cloud_json.to_str().unwrap(),
    ]);
    let rows = json_rows(&cloud_json);
    let acc_median = number(&rows[0], "accuracy median");
    eprintln!("synthetic scan, DTU accuracy median {acc_median} mm");
    assert!(acc_median < 2.0, "median accuracy {acc_median} mm");

    // prep samples the scan from its GT cloud.
    let prep_cfg = root.join("train.toml");
    std::fs::write(
        &prep_cfg,
        format!(
            "name = \"synth\"\n[data]\nscenes = [{{ path = {:?}, references = [\"3\", \"7\"] }}]\nsamples_per_reference = 200\nmax_hull_points = 50000\n",
            s
        ),
    )
    .unwrap();
    let idx_dir = root.join("idx");
    mpsim(&["prep", prep_cfg.to_str().unwrap(), "--out", idx_dir.to_str().unwrap()]);
    let reader = data_prep::index::IndexReader::open(&idx_dir.join("train.idx")).unwrap();
    assert_eq!(reader.len(), 800);
}
