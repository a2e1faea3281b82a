//! `mpsim infer` end to end on real data, and its failure modes.
mod common;

use mpsim::io::pfm::read_pfm;
use std::path::Path;
use std::process::Command;

/// `mpsim infer` on Middlebury Art view 1 with `extra` options (later options override earlier).
fn infer(extra: &[&str], out: &Path) -> std::process::Output {
    infer_on("middlebury2005/Art", "1", extra, out)
}

/// `mpsim infer` on view `reference` of the shared data's `scene` with `extra` options.
fn infer_on(scene: &str, reference: &str, extra: &[&str], out: &Path) -> std::process::Output {
    Command::new(common::mpsim_bin())
        .args(["infer", "--ref", reference, "--scene"])
        .arg(common::shared_data().join(scene))
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

/// A ZNCC 5×5 sweep with the guided 9 ε 16 filter and the textured-scene switch to the 3×3 box
/// (planes and scale left to each test).
const SWITCH_SWEEP: [&str; 10] = [
    "--similarity",
    "zncc",
    "--window",
    "5",
    "--box-filter",
    "9",
    "--guided-eps",
    "16",
    "--textured-scene-filter",
    "3",
];

#[test]
fn infer_on_art_writes_every_output_and_a_valid_sweep_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("art1");
    let o = infer(
        &[
            "--similarity",
            "zncc",
            "--window",
            "8",
            "--planes",
            "64",
            "--scale",
            "0.2",
            "--consensus",
            "bestk:2",
        ],
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "depth.pfm",
        "confidence.pfm",
        "depth.png",
        "error.png",
        "points.ply",
        "sweep.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    let depth = read_pfm(&out.join("depth.pfm")).unwrap();
    assert_eq!(
        (
            meta["width"].as_u64().unwrap() as usize,
            meta["height"].as_u64().unwrap() as usize
        ),
        (depth.width, depth.height)
    );
    assert_eq!((depth.width, depth.height), (278, 222)); // 1390×1110 · 0.2
    assert_eq!(meta["reference"], "1");
    assert_eq!(meta["sources"], serde_json::json!(["0", "2", "3", "4"]));
    assert_eq!(meta["planes"], 64);
    assert_eq!(meta["window"], 8);
    assert_eq!(meta["similarity"], "zncc");
    assert_eq!(meta["consensus"], "bestk:2");
    assert_eq!(meta["format"], "middlebury2005");
    assert_eq!(meta["scale"], 0.2);
    assert_eq!(meta["box_filter"], 0);
    assert!(meta["seconds"].as_f64().unwrap() > 0.0);
    assert!(meta["scene"].as_str().unwrap().ends_with("Art"));
    let (dmin, dmax) = (meta["depth_min"].as_f64().unwrap(), meta["depth_max"].as_f64().unwrap());
    // Middlebury 2005 Art: disparity 255..0 with dmin 200 → 3740·160/(d + 200) mm.
    assert!((dmin - 3740.0 * 160.0 / 455.0).abs() < 1e-6 && (dmax - 3740.0 * 160.0 / 200.0).abs() < 1e-6);
    let valid: Vec<f32> = depth.data.iter().copied().filter(|d| *d > 0.0).collect();
    assert!(valid.len() > depth.data.len() * 95 / 100, "{} valid", valid.len());
    assert!(
        valid
            .iter()
            .all(|&d| d as f64 >= dmin - 1e-3 && d as f64 <= dmax + 1e-3)
    );
    let conf = read_pfm(&out.join("confidence.pfm")).unwrap();
    assert!(conf.data.iter().all(|c| (0.0..=1.0).contains(c)));
    let ply = std::fs::read(out.join("points.ply")).unwrap();
    let header = String::from_utf8_lossy(&ply[..200.min(ply.len())]);
    assert!(header.starts_with("ply\nformat binary_little_endian"), "{header}");
    assert!(header.contains(&format!("element vertex {}", valid.len())), "{header}");
    let png = image::open(out.join("error.png")).unwrap();
    assert_eq!((png.width(), png.height()), (278, 222));
}

#[test]
fn explicit_depth_range_and_sources_are_used() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = infer(
        &[
            "--similarity",
            "sad",
            "--window",
            "5",
            "--planes",
            "16",
            "--scale",
            "0.1",
            "--depth-range",
            "1500",
            "2500",
            "--sources",
            "2,0",
            "--box-filter",
            "3",
        ],
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(meta["sources"], serde_json::json!(["2", "0"]));
    assert_eq!(
        (meta["depth_min"].as_f64(), meta["depth_max"].as_f64()),
        (Some(1500.0), Some(2500.0))
    );
    assert_eq!(meta["box_filter"], 3);
    let depth = read_pfm(&out.join("depth.pfm")).unwrap();
    assert!(
        depth
            .data
            .iter()
            .filter(|d| **d > 0.0)
            .all(|&d| (1500.0 - 1e-2..=2500.0 + 1e-2).contains(&d))
    );
}

#[test]
fn bad_input_fails_with_a_message_and_leaves_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--ref", "9"], "no view named '9'"),
        (&["--window", "0"], "window must be at least 1"),
        (&["--window", "500"], "larger than the 278×222 reference"),
        (&["--planes", "1"], "--planes must be at least 2"),
        (&["--depth-range", "5", "2"], "--depth-range"),
        (&["--depth-range", "-1", "2"], "0 < min < max"),
        (&["--consensus", "bestk:5"], "bestk:5 needs at least 5 source views"),
        (&["--consensus", "median"], "unknown consensus 'median'"),
        (
            &["--group-consensus", "median"],
            "--group-consensus: unknown consensus 'median'",
        ),
        (
            &["--similarity", "learned", "--model", "missing/model.bpk"],
            "missing/model",
        ),
        (&["--sources", "1,2"], "is the reference"),
        (&["--sources", "0,x"], "no view named 'x'"),
        (&["--sources", "0,2,0"], "names view '0' twice"),
        (&["--views", "9"], "usable source views"),
        (&["--scale", "0"], "--scale"),
        (&["--box-filter", "400"], "box filter"),
    ];
    for (i, (extra, want)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("case{i}"));
        let mut args: Vec<&str> = vec!["--scale", "0.2", "--planes", "8", "--window", "5"];
        args.extend_from_slice(extra);
        let o = infer(&args, &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{extra:?} should fail");
        assert!(err.contains(want), "{extra:?}: expected '{want}' in: {err}");
        assert!(!out.exists(), "{extra:?}: output folder must not be created");
    }
    // Missing scene folder.
    let out = dir.path().join("missing");
    let o = Command::new(common::mpsim_bin())
        .args(["infer", "--scene", "/nonexistent/scene", "--ref", "1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("/nonexistent/scene"), "{err}");
    assert!(!out.exists());
}

#[test]
fn learned_cost_one_minus_gives_bounded_costs_and_is_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let run = |cost: &str| {
        let out = dir.path().join(cost);
        let o = infer(
            &[
                "--similarity",
                "learned",
                "--preset",
                "paper",
                "--planes",
                "8",
                "--scale",
                "0.15",
                "--no-subpixel",
                "--learned-cost",
                cost,
            ],
            &out,
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let record: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
        (
            record["cost"].as_str().unwrap().to_string(),
            read_pfm(&out.join("depth.pfm")).unwrap(),
        )
    };
    let (neglog, d_neglog) = run("neg-log");
    let (one_minus, d_one_minus) = run("one-minus");
    assert!(!neglog.contains("one-minus"), "{neglog}");
    assert!(one_minus.contains("one-minus"), "{one_minus}");
    // Both costs are monotone in p(similar): without a box filter or sub-pixel refinement the
    // winners are the same planes.
    assert_eq!(d_neglog.data.len(), d_one_minus.data.len());
    let same = d_neglog
        .data
        .iter()
        .zip(&d_one_minus.data)
        .filter(|(a, b)| (a.is_nan() && b.is_nan()) || (*a - *b).abs() < 1e-3 * a.abs().max(1.0))
        .count();
    assert!(
        same * 100 >= d_neglog.data.len() * 95,
        "{same} of {} depths agree",
        d_neglog.data.len()
    );
}

/// `mpsim figure` redraws each run's error map from its depth.pfm at the figure's threshold
/// (the legend's), not infer's error.png; a run made at another --scale is refused by name.
#[test]
fn figure_error_maps_follow_the_figure_threshold() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let o = infer(
        &[
            "--similarity",
            "zncc",
            "--window",
            "8",
            "--planes",
            "32",
            "--scale",
            "0.2",
        ],
        &run,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let figure = |threshold: &str, scale: &str, out: &Path| {
        Command::new(common::mpsim_bin())
            .args([
                "figure",
                "--ref",
                "1",
                "--scale",
                scale,
                "--error-threshold",
                threshold,
                "--scene",
            ])
            .arg(common::shared_data().join("middlebury2005/Art"))
            .arg("--out")
            .arg(out)
            .arg(format!("zncc={}", run.display()))
            .output()
            .unwrap()
    };
    let (tight, loose) = (dir.path().join("tight.png"), dir.path().join("loose.png"));
    for (t, out) in [("1", &tight), ("10000", &loose)] {
        let o = figure(t, "0.2", out);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (a, b) = (
        image::open(&tight).unwrap().to_rgb8(),
        image::open(&loose).unwrap().to_rgb8(),
    );
    assert_eq!(a.dimensions(), b.dimensions());
    assert_ne!(a.as_raw(), b.as_raw(), "the error panels ignored --error-threshold");
    let o = figure("1", "0.4", &dir.path().join("wrong.png"));
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("depth.pfm") && e.contains("--scale"), "{e}");
}

/// `--textured-scene-filter`: the sweep reports the share of distinctive pixels and which
/// filter the depth map is from, on stderr and in sweep.json.
#[test]
fn textured_scene_switch_is_recorded_in_sweep_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("switch");
    let o = infer(
        &[&SWITCH_SWEEP[..], &["--planes", "64", "--scale", "0.2"]].concat(),
        &out,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("scene texture:"), "{err}");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(meta["textured_scene"], serde_json::json!(["3", 79.0]));
    let share = meta["distinct_share"].as_f64().unwrap();
    assert!((0.0..=100.0).contains(&share), "{share}");
    let used = meta["filter_used"].as_str().unwrap();
    assert_eq!(used, if share >= 79.0 { "textured_scene" } else { "box_filter" });
}

/// `--textured-scene-skip-clipped` on DTU scan 24 (real images; 40 % of view 12 is the white
/// backdrop at 255): the share counts only the unclipped pixels, so it rises, and the message
/// says so. The depth maps differ only through the filter the share picks.
#[test]
fn textured_scene_share_skips_a_clipped_backdrop() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let args = [&SWITCH_SWEEP[..], &["--planes", "32", "--scale", "0.125"], extra].concat();
        let o = infer_on("dtu", "12", &args, &out);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(o.status.success(), "{err}");
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
        let skipped = meta.get("textured_scene_skip_clipped").cloned();
        (meta["distinct_share"].as_f64().unwrap(), skipped, err)
    };
    let (all, skipped, err) = run("all", &[]);
    assert!(err.contains("% of pixels distinctive"), "{err}");
    assert_eq!(skipped, None);
    let (unclipped, skipped, err) = run("unclipped", &["--textured-scene-skip-clipped"]);
    assert!(err.contains("% of the unclipped pixels distinctive"), "{err}");
    assert_eq!(skipped, Some(serde_json::Value::Bool(true)));
    assert!(unclipped > all + 5.0, "{unclipped} vs {all}");
}

/// `--working-side N` on SUN3D's 640×480 frames: the views are halved to 320×240 (the longer
/// side at most 400), depth.pfm and sweep.json say so, and a side the reference already fits
/// leaves the files' resolution.
#[test]
fn working_side_halves_video_frames_until_they_fit() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = |name: &str, side: &str| {
        let out = dir.path().join(name);
        let o = infer_on(
            "sun3d/fragment-1",
            "000959",
            &[
                "--similarity",
                "zncc",
                "--window",
                "5",
                "--views",
                "3",
                "--planes",
                "8",
                "--working-side",
                side,
            ],
            &out,
        );
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(o.status.success(), "{err}");
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
        let depth = read_pfm(&out.join("depth.pfm")).unwrap();
        ((depth.width, depth.height), meta["scale"].as_f64(), err)
    };
    let (size, scale, err) = sweep("half", "400");
    assert_eq!((size, scale), ((320, 240), Some(0.5)));
    assert!(
        err.contains("working side 400: --scale 0.5 (640×480 → 320×240"),
        "{err}"
    );
    let (size, scale, _) = sweep("full", "640");
    assert_eq!((size, scale), ((640, 480), Some(1.0)));
    // `mpsim figure` shows the runs at the scale their sweep.json records, and refuses a mix.
    let figure = |runs: &[&str]| {
        Command::new(common::mpsim_bin())
            .args(["figure", "--ref", "000959", "--scene"])
            .arg(common::shared_data().join("sun3d/fragment-1"))
            .arg("--out")
            .arg(dir.path().join("figure.png"))
            .args(runs.iter().map(|r| format!("{r}={}", dir.path().join(r).display())))
            .output()
            .unwrap()
    };
    let o = figure(&["half"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = figure(&["half", "full"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("made at --scale 1, but"), "{err}");
    let out = dir.path().join("tiny");
    let o = infer_on(
        "sun3d/fragment-1",
        "000959",
        &["--similarity", "zncc", "--working-side", "8"],
        &out,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("--working-side must be at least 32"),
        "{err}"
    );
    assert!(!out.exists());
}
