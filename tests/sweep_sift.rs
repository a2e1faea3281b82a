//! `--similarity sift` (src/sweep/sift.rs) on real data, Middlebury 2005 Art at quarter size:
//! the dense descriptors against a direct per-patch implementation written here from the
//! definition (Lowe 2004 without orientation and scale), Lowe's normalisation, the pair cost,
//! and a whole depth map beside SAD and ZNCC.
mod common;

use mpsim::eval::gt_check::gt_summary;
use mpsim::readers::load_scene;
use mpsim::scene::Scene;
use mpsim::sweep::consensus::{Consensus, PairwiseConsensus};
use mpsim::sweep::cost::PlaneCost;
use mpsim::sweep::depth_planes::DepthPlanes;
use mpsim::sweep::homography::PlaneHomography;
use mpsim::sweep::pairwise::PairwiseCost;
use mpsim::sweep::plane_sweep::{PlaneSweep, SweepOptions};
use mpsim::sweep::sad::Sad;
use mpsim::sweep::sift::{CLIP, DESCRIPTOR_LEN, MIN_NORM, Sift, Stage, dense_descriptors};
use mpsim::sweep::warp::WarpedSource;
use mpsim::sweep::zncc::Zncc;
use std::f64::consts::TAU;

fn art_quarter() -> Scene {
    load_scene(&common::shared_data().join("middlebury2005/Art"), None)
        .unwrap()
        .scaled(0.25)
}

/// View 3 warped onto view 1 through the plane at index `plane` of 256: NaN where it leaves
/// view 3 (a band along the left or right edge, depending on the plane).
fn warped_source(scene: &Scene, plane: usize) -> Vec<f32> {
    let (r, s) = (
        &scene.views[scene.view_index("1").unwrap()],
        &scene.views[scene.view_index("3").unwrap()],
    );
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let h = PlaneHomography::new(&r.camera, &s.camera).at_depth(planes.depth(plane));
    WarpedSource::new(&s.image, h, r.image.width, r.image.height).warp_all()
}

/// The raw descriptor of pixel (x, y), straight from the definition, one patch sample at a
/// time in f64: None if a sample's gradient stencil holds an invalid (NaN) value.
fn direct_raw(img: &[f32], w: usize, h: usize, p: usize, x: usize, y: usize) -> Option<[f64; DESCRIPTOR_LEN]> {
    let at = |xx: usize, yy: usize| img[yy * w + xx] as f64;
    let (cell, sigma) = (p as f64 / 4.0, p as f64 / 2.0);
    // Patch x − P/2 ..= x − P/2 + P − 1, centre x − P/2 + (P − 1)/2.
    let (cx, cy) = (
        x as f64 - (p / 2) as f64 + (p as f64 - 1.0) / 2.0,
        y as f64 - (p / 2) as f64 + (p as f64 - 1.0) / 2.0,
    );
    let mut d = [0.0f64; DESCRIPTOR_LEN];
    for yy in (y as i64 - (p / 2) as i64)..(y as i64 - (p / 2) as i64 + p as i64) {
        for xx in (x as i64 - (p / 2) as i64)..(x as i64 - (p / 2) as i64 + p as i64) {
            if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                continue; // clipped to the image
            }
            let (xx, yy) = (xx as usize, yy as usize);
            let (l, r) = (xx.saturating_sub(1), (xx + 1).min(w - 1));
            let (u, dn) = (yy.saturating_sub(1), (yy + 1).min(h - 1));
            let vals = [at(xx, yy), at(l, yy), at(r, yy), at(xx, u), at(xx, dn)];
            if vals.iter().any(|v| v.is_nan()) {
                return None;
            }
            let (gx, gy) = ((vals[2] - vals[1]) / 2.0, (vals[4] - vals[3]) / 2.0);
            let m = gx.hypot(gy);
            let (dx, dy) = (xx as f64 - cx, yy as f64 - cy);
            let weight = m * (-(dx * dx + dy * dy) / (2.0 * sigma * sigma)).exp();
            // Trilinear: continuous cell coordinates (cell i centred at i) and orientation bin.
            let (rx, ry) = (dx / cell + 1.5, dy / cell + 1.5);
            let mut ro = gy.atan2(gx) / TAU * 8.0;
            if ro < 0.0 {
                ro += 8.0;
            }
            for j in 0..4 {
                let wy = 1.0 - (ry - j as f64).abs();
                if wy <= 0.0 {
                    continue;
                }
                for i in 0..4 {
                    let wx = 1.0 - (rx - i as f64).abs();
                    if wx <= 0.0 {
                        continue;
                    }
                    let b0 = ro.floor();
                    let f = ro - b0;
                    let b0 = b0 as usize % 8;
                    d[(j * 4 + i) * 8 + b0] += weight * wy * wx * (1.0 - f);
                    d[(j * 4 + i) * 8 + (b0 + 1) % 8] += weight * wy * wx * f;
                }
            }
        }
    }
    Some(d)
}

fn norm(d: &[f64]) -> f64 {
    d.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Lowe: normalise, clip at 0.2, renormalise (None for a flat patch).
fn lowe(raw: &[f64; DESCRIPTOR_LEN]) -> Option<[f64; DESCRIPTOR_LEN]> {
    let n = norm(raw);
    if n < MIN_NORM as f64 {
        return None;
    }
    let clipped = raw.map(|v| (v / n).min(CLIP as f64));
    let n2 = norm(&clipped);
    Some(clipped.map(|v| v / n2))
}

/// Pixels to check: all four borders, both sides of the invalid band, and a scatter inside.
fn probe_pixels(w: usize, h: usize) -> Vec<(usize, usize)> {
    let mut px = Vec::new();
    for &y in &[0, 1, 2, h / 2, h - 2, h - 1] {
        for x in (0..w).step_by(7).chain([w - 1]) {
            px.push((x, y));
        }
    }
    for y in (0..h).step_by(11) {
        for &x in &[0, 1, 31, 32, 33, w / 2, w - 33, w - 32, w - 2, w - 1] {
            px.push((x, y));
        }
    }
    px
}

#[test]
fn dense_descriptors_equal_the_direct_per_patch_definition() {
    let scene = art_quarter();
    let r = &scene.views[scene.view_index("1").unwrap()].image;
    let (w, h) = (r.width, r.height);
    // The reference, and view 3 warped by a far plane (a wide invalid band on one side).
    let images = [
        ("reference", r.data.clone()),
        ("warped view 3, plane 200", warped_source(&scene, 200)),
    ];
    for (name, img) in &images {
        for &p in &[64usize, 21] {
            let raw = dense_descriptors(img, w, h, p, Stage::Raw).unwrap();
            let fin = dense_descriptors(img, w, h, p, Stage::Final).unwrap();
            let (mut checked, mut invalid, mut worst_raw, mut worst) = (0, 0, 0.0f64, 0.0f64);
            for (x, y) in probe_pixels(w, h) {
                let want = direct_raw(img, w, h, p, x, y);
                match (&want, raw.get(x, y)) {
                    (None, None) => {
                        invalid += 1;
                        assert!(fin.get(x, y).is_none());
                        continue;
                    }
                    (Some(want), Some(got)) => {
                        let scale = want.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                        for (a, b) in got.iter().zip(want) {
                            worst_raw = worst_raw.max((*a as f64 - b).abs() / scale);
                        }
                        let want_final = lowe(want).expect("real patches are not flat");
                        let got_final = fin.get(x, y).expect("valid raw ⇒ descriptor");
                        for (a, b) in got_final.iter().zip(&want_final) {
                            worst = worst.max((*a as f64 - b).abs());
                        }
                        checked += 1;
                    }
                    (want, got) => panic!(
                        "{name}, P={p}, ({x},{y}): direct valid {} vs dense valid {}",
                        want.is_some(),
                        got.is_some()
                    ),
                }
            }
            eprintln!(
                "{name}, P={p}: {checked} pixels agree (raw rel. {worst_raw:.2e}, final {worst:.2e}), {invalid} invalid on both"
            );
            assert!(worst_raw < 1e-4 && worst < 1e-4, "{name}, P={p}: {worst_raw} / {worst}");
            assert!(checked > 300, "{name}, P={p}: only {checked} pixels checked");
            if name.starts_with("warped") {
                assert!(
                    invalid > 50,
                    "{name}, P={p}: the invalid band was not probed ({invalid})"
                );
            }
        }
    }
}

#[test]
fn descriptors_follow_lowes_normalisation() {
    let scene = art_quarter();
    let r = &scene.views[scene.view_index("1").unwrap()].image;
    let (w, h) = (r.width, r.height);
    let raw = dense_descriptors(&r.data, w, h, 64, Stage::Raw).unwrap();
    let clipped = dense_descriptors(&r.data, w, h, 64, Stage::Clipped).unwrap();
    let fin = dense_descriptors(&r.data, w, h, 64, Stage::Final).unwrap();
    let (mut n, mut clip_active) = (0usize, 0usize);
    for y in (0..h).step_by(3) {
        for x in (0..w).step_by(3) {
            let Some(f) = fin.get(x, y) else {
                assert!(clipped.get(x, y).is_none());
                continue;
            };
            let c = clipped.get(x, y).unwrap();
            let rw = raw.get(x, y).unwrap();
            let f64s = |d: [f32; DESCRIPTOR_LEN]| d.map(|v| v as f64);
            let (f, c, rw) = (f64s(f), f64s(c), f64s(rw));
            assert!((norm(&f) - 1.0).abs() < 1e-5, "({x},{y}) |d| = {}", norm(&f));
            assert!(
                f.iter().chain(&c).chain(&rw).all(|&v| v >= 0.0),
                "({x},{y}) negative entry"
            );
            assert!(
                c.iter().all(|&v| v <= CLIP as f64 + 1e-6),
                "({x},{y}) entry above 0.2 before renormalising"
            );
            assert!(norm(&c) <= 1.0 + 1e-5);
            let nc = norm(&c);
            for (a, b) in f.iter().zip(&c) {
                assert!((a - b / nc).abs() < 1e-5, "({x},{y}) final ≠ clipped / |clipped|");
            }
            let nr = norm(&rw);
            clip_active += rw.iter().any(|&v| v / nr > CLIP as f64) as usize;
            n += 1;
        }
    }
    eprintln!("{n} descriptors, clipping active in {clip_active}");
    assert!(n > 8000, "{n}");
    assert!(clip_active > n / 100, "clipping never mattered ({clip_active} of {n})");
}

#[test]
fn pair_cost_is_the_descriptor_distance() {
    let scene = art_quarter();
    let (rv, sv) = (
        &scene.views[scene.view_index("1").unwrap()],
        &scene.views[scene.view_index("3").unwrap()],
    );
    let (w, h) = (rv.image.width, rv.image.height);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let sift = Sift::new(64).unwrap();
    let prepared = sift.prepare(&rv.image);
    let reference = dense_descriptors(&rv.image.data, w, h, 64, Stage::Final).unwrap();
    for plane in [30, 200] {
        let hom = PlaneHomography::new(&rv.camera, &sv.camera).at_depth(planes.depth(plane));
        let warped = WarpedSource::new(&sv.image, hom, w, h);
        let mut cost = vec![0.0f32; w * h];
        sift.pair_cost(&rv.image, &prepared, &warped, &mut cost);
        let source = dense_descriptors(&warped.warp_all(), w, h, 64, Stage::Final).unwrap();
        let (mut scored, mut unscored) = (0, 0);
        for y in (0..h).step_by(5) {
            for x in (0..w).step_by(5) {
                let got = cost[y * w + x];
                match (reference.get(x, y), source.get(x, y)) {
                    (Some(a), Some(b)) => {
                        let want = a.iter().zip(&b).map(|(a, b)| (a - b) * (a - b)).sum::<f32>().sqrt();
                        assert!((got - want).abs() < 1e-5, "plane {plane} ({x},{y}): {got} vs {want}");
                        assert!((0.0..=2f32.sqrt() + 1e-5).contains(&got));
                        scored += 1;
                    }
                    _ => {
                        assert_eq!(got, f32::INFINITY, "plane {plane} ({x},{y})");
                        unscored += 1;
                    }
                }
            }
        }
        assert!(
            scored > 500 && unscored > 100,
            "plane {plane}: {scored} scored, {unscored} not"
        );
    }
}

/// One depth map of Art (view 1; sources 0, 2, 3, 4; 256 planes over the full-size disparity
/// range, so 1 plane = 1/4 px here): share of GT pixels within 2 planes, bad-2 and seconds.
fn sweep(scene: &Scene, cost: &dyn PlaneCost) -> (f64, f64, f64) {
    let r = scene.view_index("1").unwrap();
    let views = common::rig_views(scene, "1", &["0", "2", "3", "4"]);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let t = std::time::Instant::now();
    let res = PlaneSweep::new(SweepOptions::default())
        .quiet()
        .run(&views, &planes, cost)
        .unwrap();
    let secs = t.elapsed().as_secs_f64();
    let s = gt_summary(&res.depth, scene.views[r].gt_depth.as_ref().unwrap(), &planes);
    eprintln!(
        "{:>16}: within 2 planes {:5.1} %, bad-2 {:5.1} %, bad-4 {:5.1} %, no depth {:4.1} %, {secs:6.2} s ({} GT pixels)",
        cost.name(),
        100.0 * (1.0 - s.bad2),
        100.0 * s.bad2,
        100.0 * s.bad4,
        100.0 * s.missing,
        s.pixels
    );
    (1.0 - s.bad2, s.bad2, secs)
}

#[test]
fn sift_depth_map_of_art_is_sensible() {
    let scene = art_quarter();
    let sift = |p| PairwiseConsensus::new(Sift::new(p).unwrap(), Consensus::Mean);
    // The paper's 64×64 patch spans a fifth of this 348×278 image (its fronto-parallel
    // assumption breaks on the slanted parts), so 16×16 is timed and checked beside it.
    let (sift64, _, sift_secs) = sweep(&scene, &sift(64));
    let (sift16, _, _) = sweep(&scene, &sift(16));
    let (zncc, _, zncc_secs) = sweep(&scene, &PairwiseConsensus::new(Zncc::new(9).unwrap(), Consensus::Mean));
    let (zncc64, _, _) = sweep(&scene, &PairwiseConsensus::new(Zncc::new(64).unwrap(), Consensus::Mean));
    sweep(&scene, &PairwiseConsensus::new(Sad::new(9).unwrap(), Consensus::Mean));
    eprintln!("sift-64 / zncc-9 time: {:.1}×", sift_secs / zncc_secs);
    // Chance is 5 of 256 planes (2 %). Measured (2 cores shared with other work): sift-64
    // 12.2 %, zncc-64 15.2 %, sift-16 47.9 %, zncc-9 63.0 %.
    let ctx = format!(
        "within 2 planes: sift-64 {:.1} %, sift-16 {:.1} %, zncc-64 {:.1} %, zncc-9 {:.1} %",
        100.0 * sift64,
        100.0 * sift16,
        100.0 * zncc64,
        100.0 * zncc
    );
    assert!(sift64 > 0.08, "{ctx}");
    assert!(sift16 > 0.35, "{ctx}");
}
