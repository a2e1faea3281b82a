//! The warp's general (projective) path against a straightforward per-pixel reference on real
//! posed scenes, and the rectified fast path against the projective path on the same
//! homography: the fast paths change how a row is computed, never what it holds (≤ 1e-4 per
//! sample, the same invalid samples).
mod common;

use mpsim::depth_job::{DepthJobSpec, PreparedSweep, Similarity, prepare};
use mpsim::gray_image::GrayImage;
use mpsim::sweep::homography::{PlaneHomography, apply};
use mpsim::sweep::warp::{WarpPath, WarpedSource, warp_row, warp_row_projective};
use nalgebra::Matrix3;

const TOL: f32 = 1e-4;

fn scene(dir: &str, reference: &str, scale: f64) -> PreparedSweep {
    let spec = DepthJobSpec {
        scale,
        ..DepthJobSpec::new(common::shared_data().join(dir), reference, Similarity::Zncc)
    };
    prepare(&spec).unwrap()
}

/// The per-pixel definition: H·(x, y, 1), in front of the source (w > 0), divided out, then
/// `GrayImage::sample` (bilinear, None outside [0, W−1]×[0, H−1]).
fn reference_sample(src: &GrayImage, h: &Matrix3<f64>, x: usize, y: usize) -> Option<f32> {
    let p = h * nalgebra::Vector3::new(x as f64, y as f64, 1.0);
    if p.z.is_nan() || p.z <= 0.0 {
        return None;
    }
    src.sample(p.x / p.z, p.y / p.z)
}

#[derive(Default, Debug)]
struct Agreement {
    inside: usize,
    outside: usize,
    max_diff: f32,
}

/// Compares `row` (reference row y warped through h) with the per-pixel reference.
fn check_row(src: &GrayImage, h: &Matrix3<f64>, y: usize, row: &[f32], what: &str, a: &mut Agreement) {
    for (x, &got) in row.iter().enumerate() {
        match reference_sample(src, h, x, y) {
            Some(want) => {
                assert!(
                    !got.is_nan(),
                    "{what}: ({x},{y}) is inside the source (reference {want}) but came out NaN"
                );
                let d = (got - want).abs();
                assert!(d <= TOL, "{what}: ({x},{y}) {got} vs reference {want}");
                a.max_diff = a.max_diff.max(d);
                a.inside += 1;
            }
            None => {
                assert!(
                    got.is_nan(),
                    "{what}: ({x},{y}) is outside the source but came out {got}"
                );
                a.outside += 1;
            }
        }
    }
}

/// Every 8th plane of the sweep (near and far ends included) for every source.
fn plane_homographies(prep: &PreparedSweep) -> Vec<(usize, usize, Matrix3<f64>)> {
    let views = prep.views();
    let mut out = Vec::new();
    for (s, src) in views.sources.iter().enumerate() {
        let ph = PlaneHomography::new(&views.reference.camera, &src.camera);
        let n = prep.planes.len();
        for p in (0..n).step_by(8).chain([n - 1]) {
            out.push((s, p, ph.at_depth(prep.planes.depth(p))));
        }
    }
    out
}

/// Every plane of [`plane_homographies`] must take the projective path; each warped row must
/// match the per-pixel reference, and the explicit entry point `warp_row_projective` must give
/// the same bits.
fn check_projective_sweep(prep: &PreparedSweep) -> Agreement {
    let views = prep.views();
    let (w, h) = (views.reference.image.width, views.reference.image.height);
    let mut a = Agreement::default();
    let mut row = vec![0.0f32; w];
    for (s, p, hom) in plane_homographies(prep) {
        assert_eq!(WarpPath::of(&hom), WarpPath::Projective, "source {s} plane {p}");
        let img = &views.sources[s].image;
        let warped = WarpedSource::new(img, hom, w, h).warp_all();
        for y in 0..h {
            let warped_row = &warped[y * w..(y + 1) * w];
            check_row(img, &hom, y, warped_row, &format!("source {s} plane {p}"), &mut a);
            warp_row_projective(img, &hom, y, &mut row);
            assert!(
                row.iter()
                    .zip(warped_row)
                    .all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())),
                "source {s} plane {p} row {y}: warp_row_projective differs from the warped source"
            );
        }
    }
    a
}

#[test]
fn projective_warp_matches_the_per_pixel_reference_on_posed_video() {
    // HoloLens frame 00120 (the projective row of scripts/bench_warp_paths.sh), full size.
    let a = check_projective_sweep(&scene("hololens/000", "00120", 1.0));
    // Both kinds of sample occur in quantity (a real sweep has large parts outside the sources).
    assert!(a.inside > 1_000_000 && a.outside > 100_000, "{a:?}");
    eprintln!("hololens: {a:?}");
}

#[test]
fn projective_warp_matches_the_per_pixel_reference_on_dtu() {
    // DTU scan 24 at quarter size: wider baselines and rotations than the video.
    let a = check_projective_sweep(&scene("dtu", "12", 0.25));
    assert!(a.inside > 100_000 && a.outside > 10_000, "{a:?}");
    eprintln!("dtu: {a:?}");
}

#[test]
fn rectified_homographies_give_the_same_rows_on_every_path() {
    // Middlebury Art (rectified: every plane a pure translation), the rectified row of
    // scripts/bench_warp_paths.sh.
    let prep = scene("middlebury2005/Art", "1", 0.39);
    let views = prep.views();
    let (w, h) = (views.reference.image.width, views.reference.image.height);
    let (mut fast, mut general) = (vec![0.0f32; w], vec![0.0f32; w]);
    let (mut compared, mut nan, mut snapped, mut max_diff) = (0usize, 0usize, 0usize, 0.0f32);
    for (s, p, hom) in plane_homographies(&prep) {
        assert_eq!(WarpPath::of(&hom), WarpPath::Translation, "source {s} plane {p}");
        let img = &views.sources[s].image;
        for y in 0..h {
            warp_row(img, &hom, y, &mut fast);
            warp_row_projective(img, &hom, y, &mut general);
            for (x, (&a, &b)) in fast.iter().zip(&general).enumerate() {
                if a.is_nan() != b.is_nan() {
                    // The translation path snaps a column fraction within 1e-9 of an integer
                    // (warp.rs, translate_row), so a position a rounding error outside the
                    // image edge can count as on it there; nowhere else may they differ.
                    let (u, v) = apply(&hom, x as f64, y as f64);
                    let max_u = img.width as f64 - 1.0;
                    assert!(
                        u.abs() < 1e-9 || (u - max_u).abs() < 1e-9,
                        "source {s} plane {p} ({x},{y}): translation {a}, projective {b}, at ({u}, {v})"
                    );
                    snapped += 1;
                    continue;
                }
                if a.is_nan() {
                    nan += 1;
                } else {
                    assert!((a - b).abs() <= TOL, "source {s} plane {p} ({x},{y}): {a} vs {b}");
                    max_diff = max_diff.max((a - b).abs());
                    compared += 1;
                }
            }
            // And both agree with the per-pixel reference.
            let mut agreement = Agreement::default();
            check_row(img, &hom, y, &general, "projective path", &mut agreement);
        }
    }
    assert!(compared > 1_000_000 && nan > 10_000, "{compared} {nan}");
    // The snapped edge columns are a rounding-error case, not a pattern.
    assert!(snapped * 10_000 < compared, "{snapped} snapped of {compared}");
    eprintln!(
        "art: {compared} samples compared (max diff {max_diff}), {nan} invalid on both paths, {snapped} edge columns the translation path snaps inside"
    );
}

#[test]
fn affine_rows_match_the_per_pixel_reference() {
    // A rectified pair with a zoom between the views (no perspective term): the affine path.
    let prep = scene("middlebury2005/Art", "1", 0.39);
    let views = prep.views();
    let (w, h) = (views.reference.image.width, views.reference.image.height);
    let img = &views.sources[0].image;
    let zoom = Matrix3::new(1.07, 0.0, -9.5, 0.03, 0.96, 4.25, 0.0, 0.0, 1.0);
    let mut a = Agreement::default();
    let mut row = vec![0.0f32; w];
    for (_, _, hom) in plane_homographies(&prep).into_iter().take(8) {
        let hom = zoom * hom;
        assert_eq!(WarpPath::of(&hom), WarpPath::Affine);
        for y in 0..h {
            warp_row(img, &hom, y, &mut row);
            check_row(img, &hom, y, &row, "affine path", &mut a);
        }
    }
    assert!(a.inside > 100_000 && a.outside > 10_000, "{a:?}");
}
