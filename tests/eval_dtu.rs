//! The DTU point-cloud protocol on written fixtures (the DTU ground truth is not in shared/):
//! planar clouds with known offsets, a tiny MATLAB v5 writer for ObsMask / Plane files
//! (compressed and not), and the failure messages of bad input.

mod common;

use data_prep::ply::{PointCloud, write_point_cloud};
use mpsim::eval::cloud_metrics::{CloudEvalOptions, NamedCloud, Outliers, evaluate_cloud};
use mpsim::eval::density::reduce_density;
use mpsim::eval::ground_plane::GroundPlane;
use mpsim::eval::obs_mask::ObsMask;
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

// ---------- a tiny MATLAB Level 5 writer (little-endian), independent of the reader ----------

enum MatValues<'a> {
    Double(&'a [f64]),
    Logical(&'a [bool]),
}

fn pad8(v: &mut Vec<u8>) {
    while !v.len().is_multiple_of(8) {
        v.push(0);
    }
}

fn tag(v: &mut Vec<u8>, kind: u32, n: usize) {
    v.extend_from_slice(&kind.to_le_bytes());
    v.extend_from_slice(&(n as u32).to_le_bytes());
}

fn matrix_element(name: &str, dims: &[usize], values: &MatValues) -> Vec<u8> {
    let mut body = Vec::new();
    let (class, flags) = match values {
        MatValues::Double(_) => (6u32, 0u32),  // mxDOUBLE_CLASS
        MatValues::Logical(_) => (9u32, 0x02), // mxUINT8_CLASS + logical flag
    };
    tag(&mut body, 6, 8); // miUINT32 array flags
    body.extend_from_slice(&(class | (flags << 8)).to_le_bytes());
    body.extend_from_slice(&0u32.to_le_bytes());
    tag(&mut body, 5, 4 * dims.len()); // miINT32 dimensions
    for d in dims {
        body.extend_from_slice(&(*d as i32).to_le_bytes());
    }
    pad8(&mut body);
    tag(&mut body, 1, name.len()); // miINT8 name
    body.extend_from_slice(name.as_bytes());
    pad8(&mut body);
    match values {
        MatValues::Double(v) => {
            tag(&mut body, 9, 8 * v.len()); // miDOUBLE
            for x in *v {
                body.extend_from_slice(&x.to_le_bytes());
            }
        }
        MatValues::Logical(v) => {
            tag(&mut body, 2, v.len()); // miUINT8
            body.extend(v.iter().map(|&b| b as u8));
        }
    }
    pad8(&mut body);
    let mut el = Vec::new();
    tag(&mut el, 14, body.len()); // miMATRIX
    el.extend(body);
    el
}

fn write_mat(path: &Path, vars: &[(&str, Vec<usize>, MatValues)], compressed: bool) {
    let mut out = b"MATLAB 5.0 MAT-file, Platform: test, written by tests/eval_dtu.rs".to_vec();
    out.resize(116, b' ');
    out.extend_from_slice(&[0; 8]);
    out.extend_from_slice(&0x0100u16.to_le_bytes());
    out.extend_from_slice(b"IM");
    for (name, dims, values) in vars {
        let el = matrix_element(name, dims, values);
        if compressed {
            let mut enc = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
            enc.write_all(&el).unwrap();
            let z = enc.finish().unwrap();
            tag(&mut out, 15, z.len()); // miCOMPRESSED, not padded
            out.extend(z);
        } else {
            out.extend(el);
        }
    }
    std::fs::write(path, out).unwrap();
}

// ---------- fixtures ----------

/// Grid on the plane z = `z`, x in [0, x_max], y in [0, 100], spacing 0.5 mm.
fn plane_grid(x_max: f64, z: f64) -> Vec<Point3<f64>> {
    let mut pts = Vec::new();
    for i in 0..=(x_max / 0.5).round() as usize {
        for j in 0..=200 {
            pts.push(Point3::new(i as f64 * 0.5, j as f64 * 0.5, z));
        }
    }
    pts
}

fn named<'a>(path: &'a str, points: &'a [Point3<f64>]) -> NamedCloud<'a> {
    NamedCloud {
        path: Path::new(path),
        points,
    }
}

/// A voxel mask over BB [0,0,-5]..[100,100,5] at 1 mm with voxels observed only for x ≤ 50.
fn half_mask_file(dir: &Path, compressed: bool) -> PathBuf {
    let dims = [101usize, 101, 11];
    let mut voxels = vec![false; dims.iter().product()];
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..=50 {
                voxels[i + dims[0] * (j + dims[1] * k)] = true;
            }
        }
    }
    let path = dir.join(if compressed {
        "ObsMask1_10.mat"
    } else {
        "ObsMask1_10_plain.mat"
    });
    let bb = [0.0, 100.0, 0.0, 100.0, -5.0, 5.0]; // column-major 2×3
    write_mat(
        &path,
        &[
            ("ObsMask", dims.to_vec(), MatValues::Logical(&voxels)),
            ("BB", vec![2, 3], MatValues::Double(&bb)),
            ("Res", vec![1, 1], MatValues::Double(&[1.0])),
        ],
        compressed,
    );
    path
}

fn write_ply(path: &Path, points: &[Point3<f64>]) {
    write_point_cloud(
        path,
        &PointCloud {
            points: points.to_vec(),
            colors: Vec::new(),
            normals: Vec::new(),
        },
    )
    .unwrap();
}

// ---------- the protocol ----------

#[test]
fn plane_shifted_by_one_mm_scores_one_mm_both_ways() {
    let gt = plane_grid(100.0, 0.0);
    let data = plane_grid(100.0, 1.0);
    let m = evaluate_cloud(
        named("d.ply", &data),
        named("gt.ply", &gt),
        None,
        None,
        &CloudEvalOptions::default(),
    )
    .unwrap();
    // A 0.5 mm grid survives 0.2 mm reduction untouched.
    assert_eq!((m.data_points, m.reduced_points), (data.len(), data.len()));
    for s in [&m.accuracy, &m.completeness] {
        assert!((s.mean - 1.0).abs() < 1e-9 && (s.median - 1.0).abs() < 1e-9, "{s:?}");
        assert_eq!(s.inlier_share, 1.0);
    }
    assert!((m.overall - 1.0).abs() < 1e-9);
}

#[test]
fn missing_half_shows_in_completeness_under_both_outlier_rules() {
    let gt = plane_grid(100.0, 0.0);
    let data = plane_grid(50.0, 1.0);
    // Closed form: GT point (x, y, 0) is sqrt((x − 50)₊² + 1) from the nearest data point.
    let d: Vec<f64> = gt
        .iter()
        .map(|p| ((p.x - 50.0).max(0.0).powi(2) + 1.0).sqrt())
        .collect();
    let inl: Vec<f64> = d.iter().copied().filter(|&v| v < 20.0).collect();
    let want_discard = inl.iter().sum::<f64>() / inl.len() as f64;
    let want_clamp = d.iter().map(|v| v.min(20.0)).sum::<f64>() / d.len() as f64;
    let want_share = inl.len() as f64 / d.len() as f64;

    let mut opts = CloudEvalOptions::default();
    let m = evaluate_cloud(named("d.ply", &data), named("gt.ply", &gt), None, None, &opts).unwrap();
    assert!((m.accuracy.mean - 1.0).abs() < 1e-9, "{:?}", m.accuracy);
    assert!(
        (m.completeness.mean - want_discard).abs() < 1e-9,
        "{:?}",
        m.completeness
    );
    assert_eq!(m.completeness.inlier_share, want_share);
    assert!(
        want_share < 0.75,
        "the fixture must lose GT points beyond the 20 mm cut"
    );

    opts.outliers = Outliers::Clamp;
    let c = evaluate_cloud(named("d.ply", &data), named("gt.ply", &gt), None, None, &opts).unwrap();
    assert!((c.completeness.mean - want_clamp).abs() < 1e-9, "{:?}", c.completeness);
    assert!(c.completeness.mean > m.completeness.mean + 2.0);
    // Truncation: no distance counts more than max_dist.
    assert!(c.completeness.mean <= 20.0 && c.completeness.median <= 20.0);
}

#[test]
fn density_reduction_leaves_spacing_above_dst_and_covers_the_input() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let pts: Vec<Point3<f64>> = (0..20_000)
        .map(|_| {
            Point3::new(
                rng.random::<f64>() * 4.0,
                rng.random::<f64>() * 4.0,
                rng.random::<f64>() * 0.5,
            )
        })
        .collect();
    let kept = reduce_density(&pts, 0.2, 1);
    assert!(kept.len() > 500 && kept.len() < 10_000, "{}", kept.len());
    let kp: Vec<Point3<f64>> = kept.iter().map(|&i| pts[i]).collect();
    let mut min_sq = f64::INFINITY;
    for a in 0..kp.len() {
        for b in a + 1..kp.len() {
            min_sq = min_sq.min((kp[a] - kp[b]).norm_squared());
        }
    }
    assert!(min_sq.sqrt() > 0.2, "two kept points {} apart", min_sq.sqrt());
    // Every removed point was removed by a kept neighbour within dst.
    for p in &pts {
        assert!(kp.iter().any(|q| (p - q).norm() <= 0.2 + 1e-12));
    }
    // Seeded: the same seed gives the same subset, another seed (almost surely) a different one.
    assert_eq!(reduce_density(&pts, 0.2, 1), kept);
    assert_ne!(reduce_density(&pts, 0.2, 2), kept);
}

#[test]
fn obs_mask_excludes_points_and_plane_excludes_the_table() {
    let dir = tempfile::tempdir().unwrap();
    // GT: the object plane plus a "table" 3 mm below it that the method never reconstructs.
    let mut gt = plane_grid(100.0, 0.0);
    let table = plane_grid(100.0, -3.0);
    gt.extend(&table);
    // Reconstruction: the object 1 mm off, and junk 4 mm off where the mask is unobserved.
    let mut data = plane_grid(100.0, 1.0);
    data.extend(plane_grid(100.0, 4.0).into_iter().filter(|p| p.x > 60.0));

    for compressed in [true, false] {
        let mask = ObsMask::load(&half_mask_file(dir.path(), compressed)).unwrap();
        assert_eq!(mask.dims, [101, 101, 11]);
        assert_eq!(
            (mask.bb_min, mask.bb_max, mask.res),
            ([0.0, 0.0, -5.0], [100.0, 100.0, 5.0], 1.0)
        );
        assert!(mask.contains(&Point3::new(50.4, 3.0, 0.0)) && !mask.contains(&Point3::new(50.6, 3.0, 0.0)));
        assert!(!mask.contains(&Point3::new(-0.6, 3.0, 0.0)) && !mask.contains(&Point3::new(10.0, 3.0, 5.6)));
    }
    let mask = ObsMask::load(&half_mask_file(dir.path(), true)).unwrap();
    let plane_path = dir.path().join("Plane1.mat");
    write_mat(
        &plane_path,
        &[("P", vec![4, 1], MatValues::Double(&[0.0, 0.0, 1.0, 1.0]))],
        false,
    );
    let plane = GroundPlane::load(&plane_path).unwrap();
    assert!(plane.above(&Point3::new(0.0, 0.0, 0.0)) && !plane.above(&Point3::new(0.0, 0.0, -3.0)));

    let opts = CloudEvalOptions::default();
    let (d, g) = (named("d.ply", &data), named("gt.ply", &gt));
    let plain = evaluate_cloud(d, g, None, None, &opts).unwrap();
    let masked = evaluate_cloud(d, g, Some(&mask), Some(&plane), &opts).unwrap();
    // Without the mask the junk 4 mm off raises accuracy; with it only x ≤ 50.5 counts.
    assert!(plain.accuracy.mean > 1.5, "{:?}", plain.accuracy);
    assert!((masked.accuracy.mean - 1.0).abs() < 1e-9, "{:?}", masked.accuracy);
    assert_eq!(masked.data_in_mask, 101 * 201);
    // Without the plane the unreconstructed table costs ~3 mm per table point.
    assert!(plain.completeness.mean > 1.5, "{:?}", plain.completeness);
    assert!(
        (masked.completeness.mean - 1.0).abs() < 1e-9,
        "{:?}",
        masked.completeness
    );
    assert_eq!(masked.gt_evaluated, gt.len() - table.len());
}

// ---------- the command line ----------

fn mpsim(args: &[&str]) -> std::process::Output {
    Command::new(common::mpsim_bin())
        .arg("eval")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn cli_reports_dtu_table_and_writes_csv() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    write_ply(Path::new(&p("gt.ply")), &plane_grid(100.0, 0.0));
    write_ply(Path::new(&p("data.ply")), &plane_grid(100.0, 1.0));
    let mask = half_mask_file(dir.path(), true);
    let out = mpsim(&[
        "--cloud",
        &p("data.ply"),
        "--gt-cloud",
        &p("gt.ply"),
        "--obs-mask",
        mask.to_str().unwrap(),
        "--label",
        "shifted",
        "--csv",
        &p("dtu.csv"),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}{stdout}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("| label") && stdout.contains("accuracy mean") && stdout.contains("shifted"));
    assert!(stdout.contains("DTU protocol"), "{stdout}");
    let csv = std::fs::read_to_string(p("dtu.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    let col = |name: &str| rows[0].iter().position(|h| *h == name).unwrap();
    assert_eq!(rows[1][col("label")], "shifted");
    assert_eq!(rows[1][col("accuracy mean")], "1.0000");
    assert_eq!(rows[1][col("in mask")], (101 * 201).to_string());
    // Completeness: masked BB keeps all GT points; all of them are 1 mm from the data.
    assert_eq!(rows[1][col("completeness median")], "1.0000");
}

#[test]
fn cli_names_bad_clouds_and_mat_files() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    write_ply(Path::new(&p("gt.ply")), &plane_grid(10.0, 0.0));
    write_ply(Path::new(&p("empty.ply")), &[]);
    write_ply(Path::new(&p("far.ply")), &plane_grid(10.0, 1000.0));
    let err = |args: &[&str]| {
        let out = mpsim(args);
        assert!(!out.status.success(), "{args:?} should fail");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };

    let e = err(&["--cloud", &p("empty.ply"), "--gt-cloud", &p("gt.ply")]);
    assert!(e.contains("empty.ply") && e.contains("point cloud is empty"), "{e}");
    let e = err(&["--cloud", &p("missing.ply"), "--gt-cloud", &p("gt.ply")]);
    assert!(e.contains("missing.ply"), "{e}");
    let e = err(&["--cloud", &p("gt.ply")]);
    assert!(e.contains("--gt-cloud"), "{e}");

    // A mask file without BB, a v7.3 file, a truncated file.
    write_mat(
        Path::new(&p("nobb.mat")),
        &[("ObsMask", vec![2, 2, 2], MatValues::Logical(&[true; 8]))],
        true,
    );
    let e = err(&[
        "--cloud",
        &p("gt.ply"),
        "--gt-cloud",
        &p("gt.ply"),
        "--obs-mask",
        &p("nobb.mat"),
    ]);
    assert!(
        e.contains("nobb.mat") && e.contains("no variable 'BB'") && e.contains("ObsMask"),
        "{e}"
    );
    let mut v73 = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon".to_vec();
    v73.resize(512, b' ');
    v73.extend_from_slice(b"\x89HDF\r\n\x1a\n");
    std::fs::write(p("v73.mat"), v73).unwrap();
    let e = err(&[
        "--cloud",
        &p("gt.ply"),
        "--gt-cloud",
        &p("gt.ply"),
        "--plane",
        &p("v73.mat"),
    ]);
    assert!(e.contains("v73.mat") && e.contains("v7.3") && e.contains("-v7"), "{e}");
    let mask = half_mask_file(dir.path(), false);
    let bytes = std::fs::read(&mask).unwrap();
    std::fs::write(p("cut.mat"), &bytes[..bytes.len() / 2]).unwrap();
    let e = err(&[
        "--cloud",
        &p("gt.ply"),
        "--gt-cloud",
        &p("gt.ply"),
        "--obs-mask",
        &p("cut.mat"),
    ]);
    assert!(e.contains("cut.mat") && e.contains("truncated"), "{e}");

    // A reconstruction in another frame lies outside the mask entirely.
    let e = err(&[
        "--cloud",
        &p("far.ply"),
        "--gt-cloud",
        &p("gt.ply"),
        "--obs-mask",
        mask.to_str().unwrap(),
    ]);
    assert!(e.contains("far.ply") && e.contains("observed voxel"), "{e}");
    let e = err(&["--cloud", &p("gt.ply"), "--gt-cloud", &p("gt.ply"), "--max-dist", "0"]);
    assert!(e.contains("--max-dist"), "{e}");
}
