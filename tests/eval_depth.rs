//! Depth-map evaluation on real data: Middlebury 2005 Art, whose GT disparity steps are exactly
//! the planes of a 256-plane sweep over its disparity range 0–255, so "within 2 plane steps" is
//! the classic 1 − bad-2 and perturbed GT gives known shares. Also: resolution matching, the
//! sweep record, and the failure messages of the command line.

mod common;

use mpsim::depth_map::DepthMap;
use mpsim::eval::depth_eval::{DepthEvalRequest, evaluate_depth_file};
use mpsim::eval::sweep_record::SweepRecord;
use mpsim::io::pfm::write_pfm;
use mpsim::readers::load_scene;
use mpsim::readers::middlebury2005::depth_from_disparity;
use mpsim::scene::Scene;
use mpsim::sweep::depth_planes::DepthPlanes;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn art_dir() -> PathBuf {
    common::shared_data().join("middlebury2005/Art")
}

fn art() -> &'static Scene {
    static SCENE: OnceLock<Scene> = OnceLock::new();
    SCENE.get_or_init(|| load_scene(&art_dir(), None).unwrap())
}

/// Disparity offset (in px = plane steps) given to the i-th GT-valid pixel; None = no prediction.
const OFFSETS: [Option<f64>; 8] = [
    Some(0.0),
    Some(1.0),
    Some(-2.0),
    Some(3.0),
    Some(5.0),
    None,
    Some(0.0),
    Some(-1.0),
];

/// View 1's GT disparity perturbed by OFFSETS, as depth; plus the expected within-k shares
/// counted directly on disparities (k = 1, 2, 4), the coverage and the bad-2 rate.
struct Perturbed {
    depth: DepthMap,
    within: [f64; 3],
    coverage: f64,
    bad2: f64,
}

fn perturbed_art() -> Perturbed {
    let disp = image::open(art_dir().join("disp1.png")).unwrap().to_luma8();
    let dmin: f64 = std::fs::read_to_string(art_dir().join("dmin.txt"))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let (w, h) = (disp.width() as usize, disp.height() as usize);
    let mut data = Vec::with_capacity(w * h);
    let (mut valid, mut hits, mut predicted, mut bad2) = (0usize, [0usize; 3], 0usize, 0usize);
    for p in disp.pixels() {
        let d = p[0] as f64;
        if d == 0.0 {
            data.push(1234.0); // no GT here: must be ignored
            continue;
        }
        let offset = OFFSETS[valid % OFFSETS.len()];
        valid += 1;
        match offset {
            Some(k) => {
                predicted += 1;
                for (hit, limit) in hits.iter_mut().zip([1.0, 2.0, 4.0]) {
                    *hit += (k.abs() <= limit) as usize;
                }
                bad2 += (k.abs() > 2.0) as usize;
                data.push(depth_from_disparity(d + k, dmin, 1.0) as f32);
            }
            None => {
                bad2 += 1; // Middlebury counts a missing disparity as bad
                data.push(f32::NAN);
            }
        }
    }
    let n = valid as f64;
    Perturbed {
        depth: DepthMap::from_vec(w, h, data),
        within: hits.map(|c| c as f64 / n),
        coverage: predicted as f64 / n,
        bad2: bad2 as f64 / n,
    }
}

fn request(depth: &Path) -> DepthEvalRequest {
    DepthEvalRequest {
        depth: depth.to_path_buf(),
        reference: Some("1".into()),
        ..Default::default()
    }
}

#[test]
fn art_gt_shifted_by_known_plane_steps_gives_exact_shares() {
    let dir = tempfile::tempdir().unwrap();
    let p = perturbed_art();
    let file = dir.path().join("depth.pfm");
    write_pfm(&file, &p.depth).unwrap();
    let e = evaluate_depth_file(art(), &request(&file)).unwrap();
    let m = &e.metrics;
    assert_eq!(e.scale, 1.0);
    assert_eq!(e.planes.as_ref().map(DepthPlanes::len), Some(256));
    assert_eq!(m.gt_pixels, art().views[1].gt_depth.as_ref().unwrap().valid_count());
    assert!(m.gt_pixels > 500_000, "{}", m.gt_pixels);
    assert_eq!(m.coverage, p.coverage);
    let shares: Vec<f64> = m.within_planes.iter().map(|(_, s)| *s).collect();
    assert_eq!(shares, p.within.to_vec());
    // 1 plane = 1 px disparity: within 2 planes is exactly 1 − bad-2.
    assert!((m.within_planes[1].1 - (1.0 - p.bad2)).abs() < 1e-15);
    // Mean |Δplane| over predicted pixels = mean |offset| of the 7 predicted categories.
    let mean_offset = (0.0 + 1.0 + 2.0 + 3.0 + 5.0 + 0.0 + 1.0) / 7.0;
    assert!(
        (m.mean_plane_error.unwrap() - mean_offset).abs() < 0.01,
        "{:?}",
        m.mean_plane_error
    );
    // mm thresholds of the scene unit are there, and shares grow with the threshold.
    let abs: Vec<f64> = m.within_abs.iter().map(|(t, _)| *t).collect();
    assert_eq!(abs, vec![1.0, 2.0, 5.0, 10.0, 20.0]);
    assert!(m.within_abs.windows(2).all(|w| w[0].1 <= w[1].1));
    assert!(m.mae > 0.0 && m.rmse >= m.mae && m.median_abs <= m.rmse);
}

#[test]
fn unperturbed_gt_scores_perfectly_at_half_scale_with_inferred_scale() {
    let dir = tempfile::tempdir().unwrap();
    let gt_half = art().views[1].gt_depth.as_ref().unwrap().scaled(0.5);
    let file = dir.path().join("depth.pfm");
    write_pfm(&file, &gt_half).unwrap();
    let e = evaluate_depth_file(art(), &request(&file)).unwrap();
    assert_eq!(e.scale, 0.5);
    assert_eq!((e.metrics.width, e.metrics.height), (695, 555));
    assert_eq!(e.metrics.coverage, 1.0);
    assert_eq!((e.metrics.mae, e.metrics.median_abs), (0.0, 0.0));
    assert!(
        e.metrics
            .within_planes
            .iter()
            .chain(&e.metrics.within_abs)
            .all(|(_, s)| *s == 1.0)
    );
}

#[test]
fn align_scale_removes_a_global_depth_scale_error() {
    // GT depth × 1.12 (a camera translation 12 % too long): nothing is within 5 % of the
    // depth, until --align-scale rescales by the median ratio 1/1.12.
    let dir = tempfile::tempdir().unwrap();
    let gt_half = art().views[1].gt_depth.as_ref().unwrap().scaled(0.5);
    let mut far = gt_half.clone();
    far.multiply(1.12);
    let file = dir.path().join("depth.pfm");
    write_pfm(&file, &far).unwrap();
    let raw = evaluate_depth_file(art(), &request(&file)).unwrap();
    assert_eq!(raw.aligned_by, None);
    assert_eq!(raw.metrics.within_rel, vec![(5.0, 0.0)]);
    let aligned = evaluate_depth_file(
        art(),
        &DepthEvalRequest {
            align_scale: true,
            ..request(&file)
        },
    )
    .unwrap();
    let f = aligned.aligned_by.unwrap();
    assert!((f * 1.12 - 1.0).abs() < 1e-6, "{f}");
    assert_eq!(aligned.metrics.within_rel, vec![(5.0, 1.0)]);
    assert!(
        aligned.notes.iter().any(|n| n.contains("median GT / predicted depth")),
        "{:?}",
        aligned.notes
    );
    // A depth map with no valid pixel cannot be aligned: an error naming the file.
    let empty = DepthMap::from_vec(far.width, far.height, vec![f32::NAN; far.data.len()]);
    write_pfm(&file, &empty).unwrap();
    let err = evaluate_depth_file(
        art(),
        &DepthEvalRequest {
            align_scale: true,
            ..request(&file)
        },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("depth.pfm") && err.contains("--align-scale"), "{err}");
}

#[test]
fn sweep_record_supplies_planes_scale_and_reference() {
    let dir = tempfile::tempdir().unwrap();
    let range = art().depth_range.unwrap();
    let planes128 = DepthPlanes::new(range, 128).unwrap();
    // Half-scale GT moved exactly one plane of a 128-plane sweep (≈ 2.008 steps of 256).
    let mut pred = art().views[1].gt_depth.as_ref().unwrap().scaled(0.5);
    for v in pred.data.iter_mut().filter(|v| DepthMap::is_valid(**v)) {
        *v = planes128.depth_at(planes128.index_of(*v as f64) + 1.0) as f32;
    }
    let file = dir.path().join("depth.pfm");
    write_pfm(&file, &pred).unwrap();
    std::fs::write(
        dir.path().join("sweep.json"),
        format!(
            r#"{{"scene":"Art","format":"middlebury2005","reference":"1","sources":["0","2"],"scale":0.5,
                "planes":128,"depth_min":{},"depth_max":{},"similarity":"zncc","width":695,"height":555}}"#,
            range.min, range.max
        ),
    )
    .unwrap();
    let sweep = SweepRecord::beside(&file).unwrap();
    assert!(sweep.is_some());
    // The record names the reference: no --ref needed.
    let with = evaluate_depth_file(
        art(),
        &DepthEvalRequest {
            depth: file.clone(),
            sweep,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!((with.reference.as_str(), with.scale), ("1", 0.5));
    assert_eq!(with.planes.as_ref().map(DepthPlanes::len), Some(128));
    assert!(with.planes_source.contains("sweep.json"), "{}", with.planes_source);
    let shares: Vec<f64> = with.metrics.within_planes.iter().map(|(_, s)| *s).collect();
    assert_eq!(shares, vec![1.0, 1.0, 1.0]);
    // Ignoring the record: 256 default planes, so the same map is > 2 and ≤ 4 steps off.
    let without = evaluate_depth_file(art(), &request(&file)).unwrap();
    let shares: Vec<f64> = without.metrics.within_planes.iter().map(|(_, s)| *s).collect();
    assert_eq!(shares, vec![0.0, 0.0, 1.0]);
    // The scene as infer records it (the folder path) is the same scene; another one is noted.
    for (recorded, noted) in [
        ("Art", false),
        ("../shared/data/middlebury2005/Art", false),
        ("Dolls", true),
    ] {
        let mut rec = SweepRecord::beside(&file).unwrap().unwrap();
        rec.scene = Some(recorded.into());
        let e = evaluate_depth_file(
            art(),
            &DepthEvalRequest {
                depth: file.clone(),
                sweep: Some(rec),
                ..Default::default()
            },
        )
        .unwrap();
        let note = e.notes.iter().any(|n| n.contains("was written for scene"));
        assert_eq!(note, noted, "{recorded}: {:?}", e.notes);
    }
}

fn mpsim(args: &[&str]) -> std::process::Output {
    Command::new(common::mpsim_bin())
        .arg("eval")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn cli_prints_the_table_and_writes_json_rows() {
    let dir = tempfile::tempdir().unwrap();
    let p = perturbed_art();
    let file = dir.path().join("depth.pfm");
    write_pfm(&file, &p.depth).unwrap();
    let json = dir.path().join("m.json");
    let art = art_dir();
    let out = mpsim(&[
        "--depth",
        file.to_str().unwrap(),
        "--scene",
        art.to_str().unwrap(),
        "--ref",
        "1",
        "--label",
        "perturbed",
        "--thresholds",
        "5,50",
        "--json",
        json.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}{stdout}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.starts_with("| label"), "{stdout}");
    assert!(
        stdout.contains("perturbed") && stdout.contains("count as misses"),
        "{stdout}"
    );
    let rows: Vec<serde_json::Map<String, serde_json::Value>> =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let r = &rows[0];
    let pct = |s: f64| format!("{:.3}", 100.0 * s);
    assert_eq!(r["label"], "perturbed");
    assert_eq!(r["ref"], "1");
    assert_eq!(r["planes"], "256");
    assert_eq!(r["coverage %"], pct(p.coverage).as_str());
    assert_eq!(r["≤1 plane %"], pct(p.within[0]).as_str());
    assert_eq!(r["≤2 planes %"], pct(p.within[1]).as_str());
    assert_eq!(r["≤4 planes %"], pct(p.within[2]).as_str());
    assert!(r.contains_key("≤5 mm %") && r.contains_key("≤50 mm %") && !r.contains_key("≤1 mm %"));
    assert!(r.contains_key("MAE [mm]"));
}

#[test]
fn cli_refuses_bad_input_with_precise_messages() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    let art = art_dir().to_string_lossy().into_owned();
    let gt = art_sized_gt();
    write_pfm(Path::new(&d("good.pfm")), &gt).unwrap();
    write_pfm(
        Path::new(&d("wide.pfm")),
        &DepthMap::from_vec(700, 555, vec![1000.0; 700 * 555]),
    )
    .unwrap();
    write_pfm(
        Path::new(&d("nan.pfm")),
        &DepthMap::from_vec(gt.width, gt.height, vec![f32::NAN; gt.data.len()]),
    )
    .unwrap();
    std::fs::write(d("cut.pfm"), b"Pf\n1390 1110\n-1.0\n\0\0\0\0").unwrap();
    let err = |args: &[&str]| {
        let out = mpsim(args);
        assert!(!out.status.success(), "{args:?} should fail");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let depth_case = |file: &str, extra: &[&str]| {
        let path = d(file);
        let mut args = vec!["--depth", path.as_str(), "--scene", art.as_str()];
        args.extend_from_slice(extra);
        err(&args)
    };

    let e = depth_case("wide.pfm", &["--ref", "1"]);
    assert!(
        e.contains("wide.pfm") && e.contains("700×555") && e.contains("no scale"),
        "{e}"
    );
    let e = depth_case("missing.pfm", &["--ref", "1"]);
    assert!(e.contains("missing.pfm") && e.contains("No such file"), "{e}");
    let e = depth_case("cut.pfm", &["--ref", "1"]);
    assert!(e.contains("cut.pfm") && e.contains("needs 6171600 data bytes"), "{e}");
    let e = depth_case("nan.pfm", &["--ref", "1"]);
    assert!(e.contains("nan.pfm") && e.contains("no valid pixel"), "{e}");
    let e = depth_case("good.pfm", &["--ref", "9"]);
    assert!(e.contains("no view named '9'") && e.contains("0, 1, 2"), "{e}");
    let e = depth_case("good.pfm", &["--ref", "3"]);
    assert!(e.contains("view '3'") && e.contains("views with GT: 1, 5"), "{e}");
    let e = depth_case("good.pfm", &[]);
    assert!(e.contains("--ref"), "{e}");
    let e = depth_case("good.pfm", &["--ref", "1", "--thresholds", "1,x"]);
    assert!(e.contains("--thresholds") && e.contains("'x'"), "{e}");
    let e = err(&["--depth", &d("good.pfm")]);
    assert!(e.contains("--scene"), "{e}");

    // A sweep record that contradicts the command line or the depth map.
    std::fs::write(d("sweep.json"), r#"{"reference": "5", "width": 1390, "height": 1110}"#).unwrap();
    let e = depth_case("good.pfm", &["--ref", "1"]);
    assert!(
        e.contains("--ref 1 disagrees") && e.contains("sweep.json") && e.contains("'5'"),
        "{e}"
    );
    std::fs::write(d("sweep.json"), r#"{"reference": "1", "width": 695, "height": 555}"#).unwrap();
    let e = depth_case("good.pfm", &[]);
    assert!(
        e.contains("sweep.json") && e.contains("695×555") && e.contains("stale"),
        "{e}"
    );
    // ... and is ignored on request.
    let out = mpsim(&[
        "--depth",
        &d("good.pfm"),
        "--scene",
        &art,
        "--ref",
        "1",
        "--no-sweep-record",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

fn art_sized_gt() -> DepthMap {
    art().views[1].gt_depth.clone().unwrap()
}
