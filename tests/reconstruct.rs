//! `mpsim reconstruct` on a synthetic DTU-layout scan (exact GT cloud from `mpsim synth`):
//! the fused cloud against one view's, restart and shard/fuse-only giving the same bytes, the
//! COLMAP workspace beside it (read back as a COLMAP scene with the same cameras, depth maps equal
//! to the PFMs, unit normals facing the camera), bad settings named.

mod common;

use mpsim::depth_map::DepthMap;
use mpsim::io::colmap_array::{read_colmap_array, read_colmap_depth};
use mpsim::io::pfm::read_pfm;
use mpsim::readers::load_scene;
use nalgebra::Vector3;
use std::path::Path;
use std::process::Command;

/// 12 views on 2 arcs, 160×128: a scan small enough for a test, textured board included.
const SCAN: &str = "seed = 31
[cameras]
views = 12
arcs = 2
width = 160
height = 128
[render]
cloud_spacing_mm = 2.0
[texture]
patterns = [\"noise\", \"checker\"]
contrast = [0.4, 0.9]
";

fn mpsim(args: &[&str]) -> std::process::Output {
    let out = Command::new(common::mpsim_bin()).args(args).output().unwrap();
    if !out.status.success() {
        eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    }
    out
}

fn render(dir: &Path) -> std::path::PathBuf {
    let cfg = dir.join("scan.toml");
    std::fs::write(&cfg, SCAN).unwrap();
    let scan = dir.join("scan");
    let o = mpsim(&[
        "synth",
        "--config",
        cfg.to_str().unwrap(),
        "--first-scan",
        "3",
        "--out",
        scan.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    scan
}

const SWEEP: [&str; 6] = ["--similarity", "zncc", "--window", "7", "--planes", "96"];

fn reconstruct(scene: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "reconstruct",
        "--scene",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(SWEEP);
    args.extend(extra);
    mpsim(&args)
}

/// `OUT/colmap` is a COLMAP workspace of the scan's depth maps: it loads as a COLMAP scene with
/// the scan's cameras (the +0.5 pixel shift undone), its depth maps are the PFMs (invalid → 0),
/// its normals unit vectors facing the camera, its sparse points tie every view to another, and
/// `stereo/fusion.cfg` lists every image.
fn check_colmap_workspace(scene: &Path, out: &Path) {
    let ws = out.join("colmap");
    let scan = load_scene(scene, None).unwrap();
    let colmap = load_scene(&ws, Some("colmap")).unwrap();
    assert_eq!(colmap.views.len(), scan.views.len());
    let cfg = std::fs::read_to_string(ws.join("stereo/fusion.cfg")).unwrap();
    let listed: Vec<&str> = cfg.lines().collect();
    assert_eq!(listed.len(), scan.views.len());
    let points = std::fs::read_to_string(ws.join("sparse/points3D.txt")).unwrap();
    assert!(points.lines().filter(|l| !l.starts_with('#')).count() > 100);
    for (v, image) in scan.views.iter().zip(&listed) {
        let file = v.path.file_name().unwrap().to_str().unwrap();
        assert_eq!(*image, file, "fusion.cfg lists the image files in view order");
        let stem = file.trim_end_matches(".png");
        let c = colmap.views.iter().find(|c| c.name == stem).unwrap();
        let (a, b) = (&v.camera, &c.camera);
        assert_eq!((a.width, a.height), (b.width, b.height));
        assert!((a.k - b.k).abs().max() < 1e-9, "{stem}: K {} vs {}", a.k, b.k);
        assert!((a.r - b.r).abs().max() < 1e-9 && (a.t - b.t).abs().max() < 1e-9 * (1.0 + a.t.norm()));
        assert_eq!((c.rgb.width(), c.rgb.height()), (v.rgb.width(), v.rgb.height()));

        let pfm = read_pfm(&out.join(format!("depth/{}.pfm", v.name))).unwrap();
        let depth = read_colmap_depth(&ws.join(format!("stereo/depth_maps/{file}.photometric.bin"))).unwrap();
        let want: Vec<f32> = pfm
            .data
            .iter()
            .map(|d| if DepthMap::is_valid(*d) { *d } else { 0.0 })
            .collect();
        assert!(depth.data == want, "{file}: COLMAP depth map differs from the PFM");
        let n = read_colmap_array(&ws.join(format!("stereo/normal_maps/{file}.photometric.bin"))).unwrap();
        assert_eq!((n.width, n.height, n.channels), (pfm.width, pfm.height, 3));
        let (w, h) = (n.width, n.height);
        let k_inv = a.k.try_inverse().unwrap();
        for y in 0..h {
            for x in 0..w {
                let nv = Vector3::from_fn(|ch, _| n.data[ch * w * h + y * w + x] as f64);
                if want[y * w + x] == 0.0 {
                    assert_eq!(nv, Vector3::zeros());
                    continue;
                }
                let ray = k_inv * Vector3::new(x as f64, y as f64, 1.0);
                assert!(
                    (nv.norm() - 1.0).abs() < 1e-5 && nv.dot(&ray) <= 0.0,
                    "{file} ({x}, {y}): {nv}"
                );
            }
        }
    }
}

/// (accuracy mean, completeness mean, share of points within 20 mm, share of GT within 20 mm)
/// of a cloud, by `mpsim eval`.
fn cloud_metrics(cloud: &Path, scene: &Path, json: &Path) -> (f64, f64, f64, f64) {
    let o = mpsim(&[
        "eval",
        "--cloud",
        cloud.to_str().unwrap(),
        "--scene",
        scene.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let get = |k: &str| v[0][k].as_str().unwrap().parse::<f64>().unwrap();
    (
        get("accuracy mean [mm]"),
        get("completeness mean [mm]"),
        get("acc <20 %"),
        get("comp <20 %"),
    )
}

#[test]
fn fused_cloud_is_more_complete_and_no_less_accurate_than_one_view_and_restarts_and_shards() {
    let dir = tempfile::tempdir().unwrap();
    let scene = render(dir.path());
    let out = dir.path().join("rec");
    let o = reconstruct(&scene, &out, &[]);
    assert!(o.status.success());
    let fused = out.join("fused.ply");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("reconstruct.json")).unwrap()).unwrap();
    assert_eq!(record["views"].as_array().unwrap().len(), 12);
    assert!(out.join("depth/5.pfm").is_file() && out.join("depth/5.png").is_file());
    // PLY layout Open3D and MeshLab read.
    let bytes = std::fs::read(&fused).unwrap();
    let header = String::from_utf8_lossy(&bytes[..400.min(bytes.len())]).to_string();
    assert!(header.contains("binary_little_endian"), "{header}");
    for p in ["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"] {
        assert!(header.contains(&format!(" {p}\n")), "no {p} in {header}");
    }
    check_colmap_workspace(&scene, &out);
    let sparse_points = std::fs::read(out.join("colmap/sparse/points3D.txt")).unwrap();

    // One view's own cloud (infer's points.ply) against the fused one, same sweep settings.
    let single = dir.path().join("single");
    let mut args = vec![
        "infer",
        "--scene",
        scene.to_str().unwrap(),
        "--ref",
        "5",
        "--out",
        single.to_str().unwrap(),
    ];
    args.extend(SWEEP);
    assert!(mpsim(&args).status.success());
    let (acc_f, comp_f, in20_f, cov_f) = cloud_metrics(&fused, &scene, &dir.path().join("f.json"));
    let (acc_s, comp_s, in20_s, cov_s) = cloud_metrics(&single.join("points.ply"), &scene, &dir.path().join("s.json"));
    eprintln!(
        "fused: accuracy {acc_f:.2} mm ({in20_f:.1} % < 20 mm), completeness {comp_f:.2} mm ({cov_f:.1} % of GT < 20 mm); \
         one view: {acc_s:.2} mm ({in20_s:.1} %), {comp_s:.2} mm ({cov_s:.1} %)"
    );
    assert!(
        comp_f < 0.8 * comp_s && cov_f > cov_s,
        "completeness {comp_f} ({cov_f} %) vs one view's {comp_s} ({cov_s} %)"
    );
    assert!(
        acc_f <= acc_s * 1.05 && in20_f >= in20_s,
        "accuracy {acc_f} ({in20_f} %) vs {acc_s} ({in20_s} %)"
    );

    // A rerun skips every view and rewrites the same cloud; --force recomputes.
    let o = reconstruct(&scene, &out, &[]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("0 depth maps computed, 12 skipped"));
    assert_eq!(std::fs::read(&fused).unwrap(), bytes);

    // Two shards and a fuse-only pass give the same bytes as the single run.
    let sharded = dir.path().join("sharded");
    let o = reconstruct(&scene, &sharded, &["--shard", "0/2"]);
    assert!(o.status.success() && !sharded.join("fused.ply").exists());
    // Fusing before every shard is done names what is missing.
    let o = reconstruct(&scene, &sharded, &["--fuse-only"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("6 of 12 views have no depth map"),
        "{e}"
    );
    assert!(reconstruct(&scene, &sharded, &["--shard", "1/2"]).status.success());
    assert!(reconstruct(&scene, &sharded, &["--fuse-only"]).status.success());
    assert_eq!(std::fs::read(sharded.join("fused.ply")).unwrap(), bytes);
    assert_eq!(
        std::fs::read(sharded.join("colmap/sparse/points3D.txt")).unwrap(),
        sparse_points
    );

    // Changed settings are not "done": the views are recomputed.
    let o = reconstruct(&scene, &out, &["--box-filter", "3", "--refs", "1,2,3"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("3 depth maps computed, 0 skipped"));
    // --working-side picks one scale for every view (160×128 → 80×64), which fusion then uses.
    let o = reconstruct(&scene, &out, &["--working-side", "100", "--refs", "1,2,3"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && e.contains("3 depth maps computed, 0 skipped"),
        "{e}"
    );
    let depth = read_pfm(&out.join("depth/2.pfm")).unwrap();
    assert_eq!((depth.width, depth.height), (80, 64));
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("reconstruct.json")).unwrap()).unwrap();
    assert_eq!(record["settings"]["scale"], 0.5, "{record}");
}

#[test]
fn bad_reconstruct_settings_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let scene = render(dir.path());
    let out = dir.path().join("rec");
    for (extra, want) in [
        (vec!["--shard", "2/2"], "--shard '2/2'"),
        (vec!["--refs", "1,nope"], "no view named 'nope'"),
        (vec!["--min-views", "0"], "--min-views 0"),
        (vec!["--max-depth-diff", "nan"], "--max-depth-diff"),
    ] {
        let o = reconstruct(&scene, &out, &extra);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(want), "{extra:?}: {e}");
    }
    std::fs::write(dir.path().join("file"), "x").unwrap();
    let o = reconstruct(&scene, &dir.path().join("file"), &[]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--out is a file"));
}
