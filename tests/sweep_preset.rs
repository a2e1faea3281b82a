//! `--preset`: `--similarity learned` with the shipped model starts from the setting validated
//! for the kind of scene (stills or video), a flag given replaces its group, and the sweep is
//! exactly the one the explicit flags give.
mod common;

use clap::Parser;
use mpsim::commands::infer::InferArgs;
use mpsim::depth_job::DepthJobSpec;
use mpsim::io::pfm::read_pfm;
use mpsim::learned::inference::ScoreCost;
use mpsim::sweep::consensus::Consensus;
use mpsim::sweep_preset::SweepPreset;
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Parser)]
struct Wrap {
    #[command(flatten)]
    args: InferArgs,
}

fn art_sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third")
}

/// The job `mpsim infer` builds on `scene` (reference `r`) from `extra`.
fn spec(scene: &Path, r: &str, extra: &[&str]) -> mpsim::error::Result<DepthJobSpec> {
    let mut v = vec!["mpsim", "--scene", scene.to_str().unwrap(), "--ref", r, "--out", "/o"];
    v.extend_from_slice(extra);
    Wrap::try_parse_from(v).unwrap().args.spec()
}

fn art(extra: &[&str]) -> DepthJobSpec {
    spec(&art_sample(), "1", extra).unwrap()
}

#[test]
fn the_shipped_model_starts_from_the_layouts_preset_and_a_given_flag_replaces_its_group() {
    // Middlebury 2005 (the bundled sample): stills.
    let s = art(&["--similarity", "learned"]);
    assert_eq!(s.preset, Some(SweepPreset::Stills));
    assert_eq!(
        (s.working_side, s.scale),
        (None, 1.0),
        "stills keep the files' resolution"
    );
    assert_eq!(s.learned_cost, ScoreCost::Margin);
    assert_eq!((s.box_filter, s.guided_eps), (15, Some(16.0)));
    let t = s.textured_scene.expect("textured-scene switch");
    assert_eq!((t.filter.size, t.filter.guided_eps, t.min_share), (5, None, 78.0));
    assert!(t.skip_clipped);
    assert_eq!((s.blend_zncc, s.blend_window), (Some(8.0), 5));
    assert_eq!(s.consensus, Consensus::BestK(2));
    assert_eq!(s.feature_warp, Some(1));
    assert_eq!(s.sgm.map(|g| g.to_string()).as_deref(), Some("0.3,3,16,refine:1"));
    assert!(s.sgm_from_preset);
    assert_eq!(
        s.learned_options(),
        "--learned-cost margin --box-filter 15 --guided-eps 16 --textured-scene-filter 5 --textured-scene-share 78 --textured-scene-skip-clipped --sgm 0.3,3,16,refine:1 --blend-zncc 8 --blend-window 5 --consensus bestk:2 --feature-warp 1"
    );

    // A filter flag replaces the whole filter group: a plain 9×9 box, no guided ε, no switch.
    let s = art(&["--similarity", "learned", "--box-filter", "9"]);
    assert_eq!((s.box_filter, s.guided_eps, s.textured_scene), (9, None, None));
    assert_eq!((s.learned_cost, s.blend_zncc), (ScoreCost::Margin, Some(8.0)));
    // The other groups, one at a time.
    let s = art(&["--similarity", "learned", "--learned-cost", "one-minus"]);
    assert_eq!((s.learned_cost, s.box_filter), (ScoreCost::OneMinus, 15));
    let s = art(&["--similarity", "learned", "--blend-zncc", "2", "--blend-window", "9"]);
    assert_eq!((s.blend_zncc, s.blend_window, s.box_filter), (Some(2.0), 9, 15));
    let s = art(&["--similarity", "learned", "--consensus", "mean"]);
    assert_eq!((s.consensus, s.feature_warp), (Consensus::Mean, Some(1)));
    let s = art(&["--similarity", "learned", "--feature-warp", "2"]);
    assert_eq!((s.feature_warp, s.consensus), (Some(2), Consensus::BestK(2)));
    // The aggregation group: `--sgm off` keeps the other groups; a setting replaces the preset's.
    let s = art(&["--similarity", "learned", "--sgm", "off"]);
    assert!(
        s.sgm.is_none() && !s.sgm_from_preset && s.box_filter == 15,
        "{}",
        s.learned_options()
    );
    let s = art(&["--similarity", "learned", "--sgm", "1,10"]);
    assert_eq!(s.sgm.map(|g| g.to_string()).as_deref(), Some("1,10"));
    assert!(!s.sgm_from_preset && s.textured_scene.is_some());

    // Two sources: best-2 would be their mean, so the preset leaves the mean.
    let s = art(&["--similarity", "learned", "--views", "3"]);
    assert_eq!(s.consensus, Consensus::Mean);
    let s = art(&["--similarity", "learned", "--sources", "0,2"]);
    assert_eq!(s.consensus, Consensus::Mean);
    // Feature warping runs on the host engine only: the image warp elsewhere.
    let s = art(&["--similarity", "learned", "--engine", "burn"]);
    assert_eq!((s.feature_warp, s.box_filter), (None, 15));
    let s = art(&["--similarity", "learned", "--backend", "wgpu"]);
    assert_eq!(s.feature_warp, None);

    // An explicit preset, on any layout.
    let s = art(&["--similarity", "learned", "--preset", "video"]);
    assert_eq!(s.preset, Some(SweepPreset::Video));
    assert_eq!(
        (s.box_filter, s.guided_eps, s.blend_zncc, s.sgm),
        (31, Some(4096.0), Some(8.0), None)
    );
    assert_eq!(s.consensus, Consensus::Mean);
    // Video keeps the switch's default share (it has no SGM); stills moved to 78 % with SGM.
    assert_eq!(
        s.textured_scene.map(|t| (t.min_share, t.skip_clipped)),
        Some((79.0, false))
    );
    let s = art(&["--similarity", "learned", "--preset", "paper"]);
    let bare = DepthJobSpec::new(art_sample(), "1", mpsim::depth_job::Similarity::Learned);
    assert_eq!(s.preset, Some(SweepPreset::Paper));
    assert_eq!(
        (
            s.learned_cost,
            s.box_filter,
            s.guided_eps,
            s.blend_zncc,
            s.consensus,
            s.feature_warp
        ),
        (
            bare.learned_cost,
            bare.box_filter,
            bare.guided_eps,
            bare.blend_zncc,
            bare.consensus,
            bare.feature_warp
        )
    );
}

#[test]
fn posed_video_gets_the_video_preset_and_other_models_or_similarities_none() {
    let sun3d = common::shared_data().join("sun3d/fragment-1");
    let s = spec(&sun3d, "000959", &["--similarity", "learned"]).unwrap();
    assert_eq!(s.preset, Some(SweepPreset::Video));
    assert_eq!(
        s.learned_options(),
        "--learned-cost margin --box-filter 31 --guided-eps 4096 --textured-scene-filter 5 --blend-zncc 8 --blend-window 5 --consensus mean --feature-warp 1 --align-sources --working-side 400"
    );
    // The resolution group: SUN3D's 640×480 is swept at half resolution unless told otherwise.
    assert_eq!((s.working_side, s.scale_for((640, 480))), (Some(400), 0.5));
    let s = spec(&sun3d, "000959", &["--similarity", "learned", "--scale", "1"]).unwrap();
    assert_eq!((s.working_side, s.scale_for((640, 480))), (None, 1.0));
    assert_eq!(s.box_filter, 31, "{}", s.learned_options());
    let s = spec(&sun3d, "000959", &["--similarity", "learned", "--working-side", "200"]).unwrap();
    assert_eq!((s.working_side, s.scale_for((640, 480))), (Some(200), 0.25));
    let e = Wrap::try_parse_from([
        "mpsim",
        "--scene",
        "s",
        "--ref",
        "r",
        "--out",
        "/o",
        "--scale",
        "1",
        "--working-side",
        "400",
    ]);
    assert!(e.is_err(), "--scale and --working-side both given");
    // The video preset has no SGM; given, it keeps every other group of the preset.
    assert!(s.sgm.is_none());
    let s = spec(&sun3d, "000959", &["--similarity", "learned", "--sgm", "0.3,3"]).unwrap();
    assert_eq!(s.sgm.map(|g| g.to_string()).as_deref(), Some("0.3,3"));
    assert_eq!(s.box_filter, 31, "{}", s.learned_options());
    // The poses group: `--align-sources false` keeps the video preset's other groups.
    let s = spec(
        &sun3d,
        "000959",
        &["--similarity", "learned", "--align-sources", "false"],
    )
    .unwrap();
    assert!(!s.align_sources && s.box_filter == 31, "{}", s.learned_options());
    let s = spec(&sun3d, "000959", &["--similarity", "zncc", "--align-sources"]).unwrap();
    assert!(s.align_sources, "any similarity may align its sources");
    // --format names the layout instead of detecting it.
    let s = spec(
        &sun3d,
        "000959",
        &["--similarity", "learned", "--format", "middlebury2005"],
    )
    .unwrap();
    assert_eq!(s.preset, Some(SweepPreset::Stills));

    // A model of your own: the options as given (the presets were chosen for the shipped one),
    // unless a preset is asked for.
    let tiny = concat!(env!("CARGO_MANIFEST_DIR"), "/runs/tiny");
    let s = art(&["--similarity", "learned", "--model", tiny]);
    assert_eq!((s.preset, s.box_filter, s.blend_zncc), (None, 0, None));
    let s = art(&["--similarity", "learned", "--model", tiny, "--preset", "auto"]);
    assert_eq!((s.preset, s.box_filter), (Some(SweepPreset::Stills), 15));
    // The classic costs: no preset; asking for one is an error that says why.
    let s = art(&["--similarity", "zncc"]);
    assert_eq!((s.preset, s.box_filter, s.consensus), (None, 0, Consensus::Mean));
    assert!(art(&["--similarity", "zncc", "--preset", "paper"]).preset.is_none());
    let e = spec(&art_sample(), "1", &["--similarity", "zncc", "--preset", "stills"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("--preset stills") && e.contains("--similarity zncc"), "{e}");
    // A folder that is no scene fails on its layout, naming it.
    let e = spec(Path::new("/nonexistent/scene"), "1", &["--similarity", "learned"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/scene"), "{e}");
}

#[test]
fn the_default_learned_sweep_is_the_one_its_flags_give_and_records_its_preset() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let o = Command::new(common::mpsim_bin())
            .args([
                "infer",
                "--ref",
                "1",
                "--similarity",
                "learned",
                "--scale",
                "0.35",
                "--planes",
                "24",
            ])
            .arg("--scene")
            .arg(art_sample())
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(o.status.success(), "{err}");
        let record: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
        (read_pfm(&out.join("depth.pfm")).unwrap(), record, err)
    };
    let (preset, record, err) = run("preset", &[]);
    assert_eq!(record["preset"], "stills");
    assert!(err.contains("preset stills: --learned-cost margin"), "{err}");
    let flags: Vec<&str> = "--preset paper --learned-cost margin --box-filter 15 --guided-eps 16 --textured-scene-filter 5 --textured-scene-share 78 --textured-scene-skip-clipped --sgm 0.3,3,16,refine:1 --blend-zncc 8 --blend-window 5 --consensus bestk:2 --feature-warp 1"
        .split(' ')
        .collect();
    let (explicit, record, _) = run("explicit", &flags);
    assert_eq!(record["preset"], "paper");
    assert_eq!(preset.data.len(), explicit.data.len());
    assert!(
        preset
            .data
            .iter()
            .zip(&explicit.data)
            .all(|(a, b)| a == b || (a.is_nan() && b.is_nan())),
        "the preset's sweep differs from its flags'"
    );
}
