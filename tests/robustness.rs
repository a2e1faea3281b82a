//! Bad input, faults and reruns (issue 11): every case gets a named error and a non-zero exit
//! (or works), and no run loses or mixes a previous result. Each test here failed before the
//! fix it covers (see the comment on each).

mod common;

use mpsim::learned::checkpoint::{
    TrainState, list_checkpoints, load_model, load_newest_valid, save_checkpoint, save_model,
};
use mpsim::learned::config::TrainingConfig;
use mpsim::learned::model::{BranchConfig, MultiPatchNetConfig};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn art() -> PathBuf {
    common::shared_data().join("middlebury2005/Art")
}

/// Runs `mpsim ARGS`, killed after `limit` (a hang fails the test instead of stalling it).
fn mpsim(args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(common::mpsim_bin())
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            child.kill().unwrap();
            let out = child.wait_with_output().unwrap();
            panic!(
                "mpsim {args:?} still running after {limit:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// A small, fast `mpsim infer` on Art (139×111, 8 planes) with `extra` options.
fn infer(out: &Path, extra: &[&str]) -> Output {
    let art = art();
    let mut args = vec![
        "infer",
        "--scene",
        art.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--scale",
        "0.1",
        "--planes",
        "8",
        "--window",
        "5",
    ];
    args.extend_from_slice(extra);
    mpsim(&args, Duration::from_secs(120))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn infer_options_out_of_range_are_refused_before_work() {
    let dir = tempfile::tempdir().unwrap();
    // Before: nan was taken as 0; 100000 planes ran for hours; 100000 threads hung at start.
    let cases: &[(&[&str], &str)] = &[
        (
            &["--ref", "1", "--min-confidence", "nan"],
            "--min-confidence must be in [0, 1]",
        ),
        (
            &["--ref", "1", "--min-confidence", "2"],
            "--min-confidence must be in [0, 1]",
        ),
        (
            &["--ref", "1", "--planes", "100000"],
            "--planes 100000 exceeds the limit of 8192",
        ),
        (
            &["--ref", "1", "--threads", "100000"],
            "--threads 100000 exceeds the limit of 1024",
        ),
        (
            &["--ref", "1", "--box-filter", "9", "--textured-scene-filter", "5g"],
            "cost filter '5g': expected N",
        ),
        (
            &["--ref", "1", "--box-filter", "9", "--textured-scene-filter", "9"],
            "--textured-scene-filter 9 is the sweep's own filter",
        ),
        (
            &[
                "--ref",
                "1",
                "--box-filter",
                "9",
                "--textured-scene-filter",
                "5",
                "--textured-scene-share",
                "150",
            ],
            "--textured-scene-share must be a percentage in [0, 100]",
        ),
    ];
    for (i, (extra, want)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("case{i}"));
        let o = infer(&out, extra);
        let e = stderr(&o);
        assert!(!o.status.success(), "{extra:?} was accepted: {e}");
        assert!(e.contains(want), "{extra:?}: expected '{want}' in: {e}");
        assert!(!e.contains("sweep:"), "{extra:?}: the sweep ran before the error: {e}");
        assert!(!out.exists());
    }
}

#[test]
fn out_that_cannot_be_replaced_is_refused_before_the_sweep() {
    let dir = tempfile::tempdir().unwrap();
    // Before: "File exists (os error 17)", only after the whole sweep.
    let file = dir.path().join("a_file");
    std::fs::write(&file, "keep").unwrap();
    let o = infer(&file, &["--ref", "1"]);
    let e = stderr(&o);
    assert!(!o.status.success());
    assert!(
        e.contains("a_file") && e.contains("--out exists and is not a folder"),
        "{e}"
    );
    assert!(!e.contains("sweep:"), "the sweep ran first: {e}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");

    // A folder with files infer does not write would be swapped away with the old result.
    let mine = dir.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("notes.md"), "mine").unwrap();
    let o = infer(&mine, &["--ref", "1"]);
    let e = stderr(&o);
    assert!(
        !o.status.success() && e.contains("notes.md") && !e.contains("sweep:"),
        "{e}"
    );
    assert!(mine.join("notes.md").is_file());
}

#[test]
fn a_rerun_replaces_the_whole_output_folder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    // View 1 has GT (error.png), view 2 has none.
    let o = infer(&out, &["--ref", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("error.png").is_file());
    let o = infer(&out, &["--ref", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Before: the first run's error.png stayed beside the second run's depth map.
    assert!(!out.join("error.png").exists(), "stale error.png survived the rerun");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(meta["reference"], "2");
    for f in ["depth.pfm", "confidence.pfm", "depth.png", "points.ply"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // Nothing is left beside it (no staging folder, no backup).
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec!["o".to_string()]);
}

#[test]
fn model_paths_name_the_missing_file_and_accept_a_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    // Before: complained about nope/model.json.
    let o = infer(
        &dir.path().join("a"),
        &["--ref", "1", "--similarity", "learned", "--model", "nope/model.bpk"],
    );
    let e = stderr(&o);
    assert!(
        !o.status.success() && e.contains("nope/model.bpk") && !e.contains("model.json"),
        "{e}"
    );
    // Before: `--model DIR` looked for model.json in DIR's parent.
    let run = Path::new(env!("CARGO_MANIFEST_DIR")).join("runs/tiny");
    let o = infer(
        &dir.path().join("b"),
        &[
            "--ref",
            "1",
            "--planes",
            "4",
            "--similarity",
            "learned",
            "--model",
            run.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.path().join("b/depth.pfm").is_file());
    let o = infer(
        &dir.path().join("c"),
        &[
            "--ref",
            "1",
            "--similarity",
            "learned",
            "--model",
            dir.path().to_str().unwrap(),
        ],
    );
    let e = stderr(&o);
    assert!(!o.status.success() && e.contains("holds no model.bpk"), "{e}");
}

fn tiny_net() -> MultiPatchNetConfig {
    MultiPatchNetConfig::new()
        .with_branch(BranchConfig::new().with_channels1(4).with_channels2(8))
        .with_head_channels(16)
}

#[test]
fn corrupt_weights_and_edited_model_json_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let device = burn::tensor::Device::flex();
    let path = dir.path().join("model.bpk");
    let cfg = tiny_net();
    save_model(&path, &cfg.init(&device), &cfg).unwrap();
    load_model(&path, &device).unwrap();
    let json = std::fs::read_to_string(dir.path().join("model.json")).unwrap();
    assert!(json.contains("\"sha256\""), "{json}");

    // Before: 400 flipped bytes loaded and scored 12× worse.
    let good = std::fs::read(&path).unwrap();
    let mut bad = good.clone();
    let n = bad.len();
    for b in &mut bad[n - 400..] {
        *b ^= 0x5a;
    }
    std::fs::write(&path, &bad).unwrap();
    let e = load_model(&path, &device).err().unwrap().to_string();
    assert!(e.contains("model.bpk") && e.contains("checksum mismatch"), "{e}");
    std::fs::write(&path, &good).unwrap();

    // Before: views 3 for a 5-view mean-fusion model was accepted (the shapes cannot show it).
    let edited = json.replace("\"views\": 5", "\"views\": 3");
    assert_ne!(edited, json);
    std::fs::write(dir.path().join("model.json"), &edited).unwrap();
    let e = load_model(&path, &device).err().unwrap().to_string();
    assert!(
        e.contains("checksum mismatch") && e.contains("model.json was edited"),
        "{e}"
    );

    // A model.json from before the checksum loads unchecked, but widths must fit the tensors.
    let mut value: serde_json::Value = serde_json::from_str(&json).unwrap();
    value.as_object_mut().unwrap().remove("sha256");
    std::fs::write(dir.path().join("model.json"), value.to_string()).unwrap();
    load_model(&path, &device).unwrap();
    value["branch"]["channels2"] = 9.into();
    std::fs::write(dir.path().join("model.json"), value.to_string()).unwrap();
    let e = load_model(&path, &device).err().unwrap().to_string();
    assert!(e.contains("do not fit the architecture"), "{e}");
}

#[test]
fn resume_falls_back_to_the_newest_valid_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let device = burn::tensor::Device::flex();
    let cfg = tiny_net();
    let model = cfg.init(&device);
    let optim = burn::optim::SgdConfig::new().init();
    for step in [3, 6] {
        let state = TrainState {
            step,
            order_seed: 1,
            batch_size: 16,
            log: Vec::new(),
        };
        save_checkpoint(dir.path(), &model, &optim, &state, 2).unwrap();
    }
    let cps = list_checkpoints(dir.path()).unwrap();
    assert_eq!(cps.iter().map(|c| c.0).collect::<Vec<_>>(), vec![3, 6]);
    let fresh = || (cfg.init(&device), burn::optim::SgdConfig::new().init());
    assert_eq!(load_newest_valid(&cps, fresh).unwrap().unwrap().state.step, 6);

    // Before: a truncated newest checkpoint stopped --resume with an error.
    let newest = cps[1].1.join("model.bpk");
    let bytes = std::fs::read(&newest).unwrap();
    std::fs::write(&newest, &bytes[..bytes.len() / 2]).unwrap();
    let r = load_newest_valid(&cps, fresh).unwrap().unwrap();
    assert_eq!((r.state.step, r.dir.clone()), (3, cps[0].1.clone()));

    // A flipped byte (same length) is caught by the checksum in state.json.
    let older = cps[0].1.join("model.bpk");
    let mut bytes = std::fs::read(&older).unwrap();
    let n = bytes.len();
    bytes[n - 10] ^= 1;
    std::fs::write(&older, &bytes).unwrap();
    let e = load_newest_valid(&cps, fresh).err().unwrap().to_string();
    assert!(
        e.contains("no usable checkpoint") && e.contains("step-000000006") && e.contains("checksum mismatch"),
        "{e}"
    );
    assert!(load_newest_valid(&[], fresh).unwrap().is_none());
}

/// A training config with `extra` TOML appended to its sections.
fn config(dir: &Path, name: &str, data: &str, model: &str, train: &str) -> Result<TrainingConfig, String> {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!("name = \"x\"\n[data]\nscenes = [{{ path = \"a\" }}]\n{data}\n[model]\n{model}\n[train]\n{train}\n"),
    )
    .unwrap();
    TrainingConfig::load(&p).map_err(|e| e.to_string())
}

#[test]
fn training_configs_past_the_limits_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Before: memory allocation of 800000000000 bytes failed (exit 134).
    let e = config(d, "head.toml", "", "head_channels = 1000000000", "").unwrap_err();
    assert!(
        e.contains("head.toml") && e.contains("head_channels = 1000000000 must be in 1..=16384"),
        "{e}"
    );
    // Before: memory grew without a message.
    let e = config(d, "batch.toml", "", "", "batch_size = 1000000000").unwrap_err();
    assert!(
        e.contains("batch.toml") && e.contains("batch_size = 1000000000 exceeds the limit"),
        "{e}"
    );
    if mpsim::limits::total_memory_bytes().is_some() {
        let e = config(d, "mem.toml", "", "", "batch_size = 1048576").unwrap_err();
        assert!(e.contains("batch_size = 1048576") && e.contains("needs about"), "{e}");
    }
    // Before: "kernel = 31 must be odd and head_kernel = 0 > 0".
    let e = config(d, "kernel.toml", "", "kernel = 31", "").unwrap_err();
    assert!(
        e.contains("kernel = 31 does not fit the window = 32") && !e.contains("must be odd"),
        "{e}"
    );
    let e = config(d, "even.toml", "", "kernel = 4", "").unwrap_err();
    assert!(e.contains("kernel = 4 must be odd"), "{e}");
    // Before: "accuracy 100.0 %" from no samples.
    let e = config(d, "val.toml", "", "", "validation_samples = 0").unwrap_err();
    assert!(e.contains("validation_samples must be ≥ 1"), "{e}");
    // Before: negatives 15 planes of 10⁹ away sat at the positive's depth.
    let e = config(d, "planes.toml", "planes = 1000000000", "", "").unwrap_err();
    assert!(e.contains("planes = 1000000000 exceeds the limit of 8192"), "{e}");
    // The paper's network and batch still load.
    config(d, "paper.toml", "", "", "").unwrap();
}

#[test]
fn train_with_a_huge_head_exits_with_a_message_not_an_abort() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("huge.toml");
    std::fs::write(
        &p,
        "name = \"x\"\n[data]\nscenes = [{ path = \"a\" }]\n[model]\nhead_channels = 1000000000\n",
    )
    .unwrap();
    let o = mpsim(&["train", p.to_str().unwrap()], Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("head_channels"), "{}", stderr(&o));
}

#[test]
fn prep_keeps_the_previous_index_pair_when_validation_fails() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.toml");
    std::fs::write(
        &path,
        format!(
            "name = \"e\"\n[data]\nsamples_per_reference = 50\nmax_hull_points = 5000\n\
             scenes = [{{ path = {:?}, scale = 0.25, references = [\"1\"] }}]\n\
             validation = [{{ path = {:?}, scale = 0.25, references = [\"9\"] }}]\n",
            art(),
            art()
        ),
    )
    .unwrap();
    let cfg = TrainingConfig::load(&path).unwrap();
    let out = dir.path().join("idx");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("train.idx"), "previous").unwrap();
    std::fs::write(out.join("val.idx"), "previous").unwrap();
    let e = mpsim::prep::prepare(&cfg, &path, &out).unwrap_err().to_string();
    assert!(e.contains("no view named '9'"), "{e}");
    // Before: train.idx was already replaced when the validation reference failed.
    for f in ["train.idx", "val.idx"] {
        assert_eq!(
            std::fs::read_to_string(out.join(f)).unwrap(),
            "previous",
            "{f} replaced"
        );
    }
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2, "staging files left behind");
}

#[test]
fn bad_records_and_scene_files_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = infer(&out, &["--ref", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Before: sweep.json's scale 0 was reported as a problem of depth.pfm.
    let record = out.join("sweep.json");
    let mut meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&record).unwrap()).unwrap();
    meta["scale"] = 0.into();
    std::fs::write(&record, meta.to_string()).unwrap();
    let depth = out.join("depth.pfm");
    let o = mpsim(
        &[
            "eval",
            "--depth",
            depth.to_str().unwrap(),
            "--scene",
            art().to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    let e = stderr(&o);
    assert!(
        !o.status.success() && e.contains("sweep.json") && e.contains("\"scale\": 0"),
        "{e}"
    );

    // Before: dmin = 1e300 printed a depth range of 300 digits.
    let scene = dir.path().join("art");
    std::fs::create_dir(&scene).unwrap();
    for f in std::fs::read_dir(art()).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, scene.join(f.file_name().unwrap())).unwrap();
    }
    std::fs::write(scene.join("dmin.txt"), "1e300\n").unwrap();
    let o = mpsim(
        &[
            "infer",
            "--scene",
            scene.to_str().unwrap(),
            "--ref",
            "1",
            "--out",
            dir.path().join("x").to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    let e = stderr(&o);
    assert!(
        !o.status.success() && e.contains("dmin.txt") && e.contains("1e300"),
        "{e}"
    );
    assert!(e.len() < 400, "{} characters: {e}", e.len());
}

#[test]
fn a_truncated_jpeg_is_refused() {
    let jpg = common::shared_data().join("strecha/fountain-P11/images/0004.jpg");
    let bytes = std::fs::read(&jpg).unwrap();
    mpsim::gray_image::GrayImage::load(&jpg).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // Before: the first 2 000 bytes (of 3 MB) decoded "fine", grey below the cut.
    for keep in [2000, bytes.len() / 2, bytes.len() - 3] {
        let cut = dir.path().join(format!("cut{keep}.jpg"));
        std::fs::write(&cut, &bytes[..keep]).unwrap();
        let e = match mpsim::gray_image::GrayImage::load(&cut) {
            Ok(_) => panic!("{keep} of {} bytes accepted", bytes.len()),
            Err(e) => e.to_string(),
        };
        assert!(
            e.contains(&format!("cut{keep}.jpg")) && e.contains("JPEG"),
            "{keep}: {e}"
        );
    }
    // A truncated PNG fails in the decoder itself (its chunks are length-prefixed).
    let png = std::fs::read(art().join("view1.png")).unwrap();
    let cut = dir.path().join("cut.png");
    std::fs::write(&cut, &png[..png.len() / 2]).unwrap();
    let e = mpsim::gray_image::GrayImage::load(&cut).err().unwrap().to_string();
    assert!(e.contains("cut.png"), "{e}");
    // Padding after the end-of-image marker is fine.
    let padded = dir.path().join("padded.jpg");
    std::fs::write(&padded, [bytes.as_slice(), &[0u8; 16]].concat()).unwrap();
    mpsim::gray_image::GrayImage::load(&padded).unwrap();
}

#[test]
#[should_panic(expected = "GrayImage of 10×10 pixels holds 4 values")]
fn warping_an_inconsistent_image_panics_instead_of_reading_out_of_bounds() {
    // Before: the unchecked reads went past the 4 values (undefined behaviour, no panic in
    // release builds).
    let src = mpsim::gray_image::GrayImage {
        width: 10,
        height: 10,
        data: vec![1.0; 4],
    };
    let h = nalgebra::Matrix3::new(0.5, 0.01, 2.0, 0.02, 0.5, 2.0, 0.0, 0.0, 1.0);
    let mut row = vec![0.0; 10];
    mpsim::sweep::warp::warp_row(&src, &h, 9, &mut row);
}

#[test]
fn bench_runs_the_shipped_learned_model_and_refuses_zero_repeats() {
    let art = art();
    let o = mpsim(
        &[
            "bench",
            "--scene",
            art.to_str().unwrap(),
            "--suite",
            "classic",
            "--similarities",
            "learned",
            "--planes",
            "4",
            "--scale",
            "0.1",
        ],
        Duration::from_secs(300),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        table.matches("| learned").count(),
        1,
        "one row for the learned cost: {table}"
    );
    let o = mpsim(&["bench", "--repeats", "0"], Duration::from_secs(30));
    assert!(!o.status.success() && stderr(&o).contains("--repeats must be ≥ 1"));
}

// ---- Resource guards (issue 11 item 3): memory and time estimated from the sizes ----

fn art_sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third")
}

/// A job on the bundled Art sample (463×370, 7 views) with these options.
fn sample_spec(similarity: mpsim::depth_job::Similarity) -> mpsim::depth_job::DepthJobSpec {
    mpsim::depth_job::DepthJobSpec::new(art_sample(), "1", similarity)
}

#[test]
fn a_job_past_the_memory_is_refused_before_any_work_naming_its_options() {
    use mpsim::depth_job::{Similarity, job_sizes};
    // --planes 8192 passes the plane limit; at --scale 4 (1852×1480) the cascade alone keeps
    // 8192 candidates × 8 bytes per pixel: ~180 GB. Before: accepted, then an allocation abort.
    let spec = mpsim::depth_job::DepthJobSpec {
        scale: 4.0,
        planes: 8192,
        prune: Some(8192),
        ..sample_spec(Similarity::Learned)
    };
    let sizes = job_sizes(&spec, (463, 370), 7, 5, 0.0).unwrap();
    let need = mpsim::resources::estimate_memory(&sizes).total();
    assert!(need > 150e9, "{need}");
    if mpsim::limits::total_memory_bytes().is_some_and(|m| m as f64 > need) {
        eprintln!("skipped: this machine has more than {need} bytes");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let sample = art_sample();
    let t = Instant::now();
    let o = mpsim(
        &[
            "infer",
            "--scene",
            sample.to_str().unwrap(),
            "--ref",
            "1",
            "--similarity",
            "learned",
            "--scale",
            "4",
            "--planes",
            "8192",
            "--prune",
            "8192",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    let e = stderr(&o);
    assert!(!o.status.success(), "{e}");
    assert!(
        e.contains("of memory") && e.contains("--prune") && e.contains("--scale") && e.contains("this machine has"),
        "{e}"
    );
    assert!(e.contains("GiB") && e.contains("cascade candidate lists"), "{e}");
    // Before any work: no sweep, no cascade pass, no output.
    assert!(!e.contains("cascade: ZNCC") && !e.contains("evaluations"), "{e}");
    assert!(!out.exists());
    assert!(t.elapsed() < Duration::from_secs(30), "{:?}", t.elapsed());
}

#[test]
fn the_refusal_names_the_option_that_drives_the_estimate() {
    use mpsim::depth_job::{Similarity, check_resources, job_sizes};
    const GIB: u64 = 1 << 30;
    // ZNCC at full Art size ×4 (5560×4440) on 1024 threads: a cost slice and pair buffers per
    // thread, ~350 GB.
    let spec = mpsim::depth_job::DepthJobSpec {
        scale: 4.0,
        ..sample_spec(Similarity::Zncc)
    };
    let mut sizes = job_sizes(&spec, (1390, 1110), 7, 5, 0.0).unwrap();
    sizes.threads = 1024;
    let e = check_resources(&spec, &sizes, Some(16 * GIB)).unwrap_err().to_string();
    assert!(
        e.contains("--threads 1024") && e.contains("lower --threads or --scale"),
        "{e}"
    );
    assert!(e.contains("16.0 GiB") && e.contains("per-thread cost slices"), "{e}");
    // SIFT's descriptor planes: 513 bytes per pixel of the reference.
    let spec = mpsim::depth_job::DepthJobSpec {
        scale: 4.0,
        ..sample_spec(Similarity::Sift)
    };
    let sizes = job_sizes(&spec, (1390, 1110), 7, 5, 0.0).unwrap();
    let e = check_resources(&spec, &sizes, Some(4 * GIB)).unwrap_err().to_string();
    assert!(e.contains("SIFT reference descriptors") && e.contains("--scale"), "{e}");
    // The same jobs with the memory they need pass (and report their time).
    let t = check_resources(&spec, &sizes, Some(1 << 50)).unwrap();
    assert_eq!(t.evaluations, 5560.0 * 4440.0 * 256.0 * 4.0);
    assert!(
        check_resources(&spec, &sizes, None).is_ok(),
        "unknown memory: never refused"
    );
}

#[test]
fn the_learned_flop_count_from_the_sizes_equals_the_engines() {
    use mpsim::depth_job::{Similarity, job_sizes};
    use mpsim::learned::inference::{LearnedCost, LearnedCostOptions};
    let tiny = Path::new(env!("CARGO_MANIFEST_DIR")).join("runs/tiny/model.bpk");
    // The shipped dense net (stride 1) and the tiny pooled one (stride 4), two tile sizes.
    for (model, tile) in [(None, 192), (None, 64), (Some(tiny.clone()), 128), (Some(tiny), 64)] {
        let opts = LearnedCostOptions {
            tile,
            ..LearnedCostOptions::default()
        };
        let cost = match &model {
            Some(m) => LearnedCost::load(m, opts).unwrap(),
            None => LearnedCost::load_shipped(opts).unwrap(),
        };
        for (w, h) in [(463, 370), (139, 111), (40, 33)] {
            let spec = mpsim::depth_job::DepthJobSpec {
                model: model.clone(),
                tile,
                planes: 24,
                ..sample_spec(Similarity::Learned)
            };
            let sizes = job_sizes(&spec, (w, h), 7, 5, 0.0).unwrap();
            let mpsim::resources::CostShape::Learned { net, .. } = sizes.cost else {
                panic!("not learned")
            };
            let ours = mpsim::resources::learned_sweep_flops(&net, tile, &sizes, false, None);
            let engine = cost.sweep_flops(w, h, 4, 24).unwrap();
            assert!(
                (ours / engine - 1.0).abs() < 1e-12,
                "{model:?} tile {tile} {w}×{h}: {ours} vs {engine}"
            );
            // `--feature-warp S` (dense nets only): the same count both ways.
            if model.is_none() {
                for sub in [1, 2] {
                    let warped = LearnedCost::load_shipped(LearnedCostOptions {
                        tile,
                        feature_warp: Some(sub),
                        ..LearnedCostOptions::default()
                    })
                    .unwrap();
                    let ours = mpsim::resources::learned_sweep_flops(&net, tile, &sizes, false, Some(sub));
                    let engine = warped.sweep_flops(w, h, 4, 24).unwrap();
                    assert!(
                        (ours / engine - 1.0).abs() < 1e-12,
                        "feature warp {sub}, tile {tile} {w}×{h}: {ours} vs {engine}"
                    );
                }
            }
        }
    }
}

#[test]
fn a_long_sweep_prints_its_estimate_before_it_starts() {
    // SIFT 64×64 on the sample over 8192 planes: ~5.6 G evaluations at ~0.8 M/s per thread.
    // --consensus bestk:9 (4 sources) then fails when the cost is built, after the estimate:
    // nothing is swept.
    let dir = tempfile::tempdir().unwrap();
    let sample = art_sample();
    let out = dir.path().join("o");
    let o = mpsim(
        &[
            "infer",
            "--scene",
            sample.to_str().unwrap(),
            "--ref",
            "1",
            "--similarity",
            "sift",
            "--planes",
            "8192",
            "--consensus",
            "bestk:9",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    let e = stderr(&o);
    assert!(!o.status.success() && e.contains("bestk:9"), "{e}");
    let line = e
        .lines()
        .find(|l| l.starts_with("sweep: estimated "))
        .unwrap_or_else(|| panic!("{e}"));
    assert!(
        line.contains("5613 M pixel·plane·view at ~") && line.contains("peak memory ~"),
        "{line}"
    );
}

#[test]
fn a_reconstruction_is_estimated_per_view_and_in_total() {
    use mpsim::depth_job::{Similarity, check_reconstruction, job_sizes};
    let scene = mpsim::readers::load_scene(&art_sample(), None).unwrap();
    let spec = mpsim::depth_job::DepthJobSpec {
        planes: 64,
        ..sample_spec(Similarity::Zncc)
    };
    let views = ["0", "1", "2", "3"];
    let total = check_reconstruction(&spec, &scene, &views, Some(1 << 40)).unwrap();
    let one = mpsim::resources::estimate_time(&job_sizes(&spec, (463, 370), 7, 5, 0.0).unwrap()).seconds;
    assert!((total - 4.0 * one).abs() < 1e-9 * total, "{total} vs 4 × {one}");
    // The loaded scene (7 views at 463×370) stays resident beside the largest depth map: with
    // memory between the two, one view alone fits and the reconstruction does not.
    let resident = scene.resident_bytes();
    let sizes = job_sizes(&spec, (463, 370), 7, 5, 0.0).unwrap();
    let alone = mpsim::resources::estimate_memory(&sizes).total();
    let memory = (alone + resident / 2.0) as u64;
    assert!(mpsim::depth_job::check_resources(&spec, &sizes, Some(memory)).is_ok());
    let e = check_reconstruction(&spec, &scene, &views, Some(memory))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("reconstruct: the largest depth map") && e.contains("of memory"),
        "{e}"
    );
    // A preset's SGM whose volumes do not fit beside the scene is left out (the job then runs);
    // with room for them, or the user's own SGM, it stays.
    use mpsim::depth_job::reconstruction_sgm_refused;
    let sgm = mpsim::depth_job::DepthJobSpec {
        sgm: Some("0.3,3".parse().unwrap()),
        sgm_from_preset: true,
        ..spec.clone()
    };
    let with = job_sizes(&sgm, (463, 370), 7, 5, resident).unwrap();
    let between = (mpsim::resources::estimate_memory(&with).total() + resident + alone) as u64 / 2;
    assert!(check_reconstruction(&spec, &scene, &views, Some(between)).is_ok());
    assert!(check_reconstruction(&sgm, &scene, &views, Some(between)).is_err());
    let why = reconstruction_sgm_refused(&sgm, &scene, &views, Some(between)).unwrap();
    assert!(why.is_some_and(|w| w.contains("--sgm")));
    assert!(
        reconstruction_sgm_refused(&sgm, &scene, &views, Some(1 << 40))
            .unwrap()
            .is_none()
    );
    let given = mpsim::depth_job::DepthJobSpec {
        sgm_from_preset: false,
        ..sgm
    };
    assert!(
        reconstruction_sgm_refused(&given, &scene, &views, Some(between))
            .unwrap()
            .is_none()
    );
}
