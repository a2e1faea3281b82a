//! `mpsim prep` on real data (Middlebury 2005 Art at quarter resolution): the samples' geometry,
//! balance, determinism, the index round trip and stale-index detection.

mod common;

use data_prep::index::IndexReader;
use data_prep::sample::SampleSpec;
use mpsim::learned::config::TrainingConfig;
use mpsim::prep::{IndexMetadata, IndexStatus, ensure_index, prepare};
use mpsim::sweep::depth_planes::DepthPlanes;
use mpsim::sweep::homography::{PlaneHomography, apply};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const PAIRS: usize = 600;

fn config_text(seed: u64, extra: &str) -> String {
    let art = common::shared_data().join("middlebury2005/Art");
    let dolls = common::shared_data().join("middlebury2005/Dolls");
    format!(
        "name = \"prep-test\"\n[data]\nscenes = [{{ path = {art:?}, scale = 0.25 }}]\n\
         validation = [{{ path = {dolls:?}, scale = 0.25, references = [\"5\"] }}]\n\
         samples_per_reference = {PAIRS}\nmax_hull_points = 30000\nseed = {seed}\n{extra}"
    )
}

fn write_config(dir: &Path, seed: u64, extra: &str) -> (TrainingConfig, PathBuf) {
    let path = dir.join(format!("prep-{seed}.toml"));
    std::fs::write(&path, config_text(seed, extra)).unwrap();
    (TrainingConfig::load(&path).unwrap(), path)
}

/// One prep run (seed 7) shared by the tests of this file.
fn prepared() -> &'static (tempfile::TempDir, TrainingConfig, PathBuf) {
    static RUN: OnceLock<(tempfile::TempDir, TrainingConfig, PathBuf)> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (config, path) = write_config(dir.path(), 7, "");
        let out = dir.path().join("out");
        let summary = prepare(&config, &path, &out).unwrap();
        assert_eq!(summary.splits.len(), 2);
        (dir, config, out)
    })
}

fn read_all(path: &Path) -> (IndexMetadata, Vec<SampleSpec>) {
    let reader = IndexReader::open(path).unwrap();
    let meta = IndexMetadata::from_index(path, &reader).unwrap();
    let samples = reader.read_range(0, reader.len() as usize).unwrap();
    (meta, samples)
}

#[test]
fn samples_are_balanced_pairs_at_gt_depth_and_fifteen_planes_off() {
    let (_dir, config, out) = prepared();
    let (meta, samples) = read_all(&out.join("train.idx"));
    assert_eq!(meta.scenes.len(), 1);
    assert_eq!(meta.scenes[0].format, "middlebury2005");
    assert_eq!(meta.scenes[0].views, ["0", "1", "2", "3", "4", "5", "6"]);
    // Art's GT views 1 and 5 are the references, PAIRS pairs each.
    assert_eq!(samples.len(), 2 * 2 * PAIRS);

    let scene = mpsim::readers::load_scene(&meta.scenes[0].path, Some(&meta.scenes[0].format))
        .unwrap()
        .scaled(meta.scenes[0].scale);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), config.data.planes).unwrap();
    let half = (config.data.window as f64 - 1.0) / 2.0;
    let (mut nearer, mut farther) = (0, 0);
    for pair in samples.chunks_exact(2) {
        let (pos, neg) = (pair[0], pair[1]);
        assert_eq!((pos.label, neg.label), (1, 0), "positive then negative");
        assert_eq!(
            (pos.scene, pos.reference, pos.sources(), pos.x, pos.y),
            (neg.scene, neg.reference, neg.sources(), neg.x, neg.y)
        );
        let view = &scene.views[pos.reference as usize];
        assert!(view.name == "1" || view.name == "5");
        let expected_sources =
            mpsim::view_selection::select_sources(&scene, pos.reference as usize, 4, &Default::default()).unwrap();
        let got: Vec<usize> = pos.sources().iter().map(|&s| s as usize).collect();
        assert_eq!(got, expected_sources);

        // Full window inside the reference.
        let (x, y) = (pos.x as f64, pos.y as f64);
        let (w, h) = (view.image.width as f64, view.image.height as f64);
        assert!(
            x - half >= 0.0 && y - half >= 0.0 && x + half <= w - 1.0 && y + half <= h - 1.0,
            "({x}, {y})"
        );

        // Positive depth = the GT depth at its pixel (2 % = the depth check's tolerance).
        let gt = view.gt_depth.as_ref().unwrap();
        let g = gt.get(x.round() as usize, y.round() as usize) as f64;
        assert!(
            g > 0.0 && (pos.depth as f64 - g).abs() <= 0.02 * g,
            "positive {} vs GT {g}",
            pos.depth
        );

        // Negative exactly 15 planes off, inside the depth range.
        let steps = planes.index_of(neg.depth as f64) - planes.index_of(pos.depth as f64);
        assert!((steps.abs() - 15.0).abs() < 1e-2, "negative is {steps} planes off");
        assert!(planes.index_of(neg.depth as f64) > -1e-3 && planes.index_of(neg.depth as f64) < 255.0 + 1e-3);
        if steps < 0.0 {
            nearer += 1
        } else {
            farther += 1
        }

        // The window warped by the sweep's homography lands inside every source, at both depths.
        for &s in pos.sources() {
            let src = &scene.views[s as usize];
            let hom = PlaneHomography::new(&view.camera, &src.camera);
            for depth in [pos.depth, neg.depth] {
                let hd = hom.at_depth(depth as f64);
                for (dx, dy) in [(-half, -half), (half, -half), (-half, half), (half, half)] {
                    let (u, v) = apply(&hd, x + dx, y + dy);
                    let (sw, sh) = (src.image.width as f64, src.image.height as f64);
                    assert!(
                        u >= -1e-6 && v >= -1e-6 && u <= sw - 1.0 + 1e-6 && v <= sh - 1.0 + 1e-6,
                        "({u}, {v}) outside source {}",
                        src.name
                    );
                }
            }
        }
    }
    // Random side: both occur, roughly evenly.
    let n = (nearer + farther) as f64;
    assert!(
        nearer as f64 > 0.35 * n && farther as f64 > 0.35 * n,
        "{nearer} nearer / {farther} farther"
    );

    // The validation index: Dolls view 5 only, resolved by its own scene list.
    let (vmeta, val) = read_all(&out.join("val.idx"));
    assert_eq!(vmeta.split, "val");
    assert!(vmeta.scenes[0].path.ends_with("Dolls"));
    assert_eq!(val.len(), 2 * PAIRS);
    assert!(val.iter().all(|s| s.scene == 0 && s.reference == 5));
}

#[test]
fn same_seed_gives_a_byte_identical_index_and_another_seed_does_not() {
    let (_dir, _config, out) = prepared();
    let first = std::fs::read(out.join("train.idx")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (config, path) = write_config(dir.path(), 7, "");
    prepare(&config, &path, &dir.path().join("again")).unwrap();
    assert!(
        std::fs::read(dir.path().join("again/train.idx")).unwrap() == first,
        "same seed, different bytes"
    );
    let (other, other_path) = write_config(dir.path(), 8, "");
    prepare(&other, &other_path, &dir.path().join("other")).unwrap();
    let second = std::fs::read(dir.path().join("other/train.idx")).unwrap();
    assert_eq!(second.len(), first.len());
    assert!(second != first, "a different seed must draw different samples");
}

#[test]
fn ensure_index_keeps_a_matching_index_and_redoes_a_stale_one() {
    let (_dir, config, out) = prepared();
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("idx");
    std::fs::create_dir_all(&copy).unwrap();
    for name in ["train.idx", "val.idx"] {
        std::fs::copy(out.join(name), copy.join(name)).unwrap();
    }
    let path = dir.path().join("c.toml");
    assert!(matches!(
        ensure_index(config, &path, &copy).unwrap(),
        IndexStatus::UpToDate
    ));

    let (stale, stale_path) = write_config(dir.path(), 7, "negative_offset = 10\n");
    match ensure_index(&stale, &stale_path, &copy).unwrap() {
        IndexStatus::Prepared(summary) => assert_eq!(summary.splits[0].positives, 2 * PAIRS as u64),
        IndexStatus::UpToDate => panic!("an index made with negative_offset 15 is stale for 10"),
    }
    let (meta, _) = read_all(&copy.join("train.idx"));
    assert_eq!(meta.data["negative_offset"], 10);
    // A missing val index also triggers prep.
    std::fs::remove_file(copy.join("val.idx")).unwrap();
    assert!(matches!(
        ensure_index(&stale, &stale_path, &copy).unwrap(),
        IndexStatus::Prepared(_)
    ));
}

#[test]
fn a_ply_cloud_makes_any_view_a_reference_and_positives_lie_on_it() {
    // Lift Art's GT (views 1 and 5, quarter resolution) into a PLY, then sample view 3 from it.
    let dir = tempfile::tempdir().unwrap();
    let scene = mpsim::readers::load_scene(&common::shared_data().join("middlebury2005/Art"), None)
        .unwrap()
        .scaled(0.25);
    let mut points = Vec::new();
    for name in ["1", "5"] {
        let v = &scene.views[scene.view_index(name).unwrap()];
        let d = v.gt_depth.as_ref().unwrap();
        let depth = data_prep::depth::DepthImage::new(d.width, d.height, &d.data).unwrap();
        points.extend(data_prep::lift::lift_depth_map(&mpsim::prep::pinhole(&v.camera), &depth, 2).unwrap());
    }
    let ply = dir.path().join("art.ply");
    let cloud = data_prep::ply::PointCloud {
        points,
        colors: Vec::new(),
        normals: Vec::new(),
    };
    data_prep::ply::write_point_cloud(&ply, &cloud).unwrap();
    let art = common::shared_data().join("middlebury2005/Art");
    let path = dir.path().join("ply.toml");
    std::fs::write(
        &path,
        format!(
            "name = \"ply\"\n[data]\nscenes = [{{ path = {art:?}, scale = 0.25, references = [\"3\"], cloud = {ply:?} }}]\n\
             samples_per_reference = 100\n"
        ),
    )
    .unwrap();
    let config = TrainingConfig::load(&path).unwrap();
    let summary = prepare(&config, &path, &dir.path().join("out")).unwrap();
    let s = &summary.splits[0].scenes[0];
    assert!(s.cloud_source.starts_with("ply:") && s.cloud_points == cloud.points.len());
    assert_eq!(
        s.references[0].depth_rejected, 0,
        "view 3 has no GT map to check against"
    );
    let (_, samples) = read_all(&dir.path().join("out/train.idx"));
    assert_eq!(samples.len(), 200);
    let view3 = &scene.views[3];
    for pos in samples.iter().filter(|s| s.label == 1) {
        assert_eq!(pos.reference, 3);
        let p = view3.camera.unproject(pos.x as f64, pos.y as f64, pos.depth as f64);
        // The PLY stores f32 coordinates: positives are cloud points to float precision (mm).
        let nearest = cloud
            .points
            .iter()
            .map(|q| (q - p).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(nearest < 0.05, "positive {p} is {nearest} mm from the cloud");
    }
}
