//! Synthetic checks of the sweep's parts against brute force and known geometry.
mod common;
use mpsim::camera::Camera;
use mpsim::gray_image::GrayImage;
use mpsim::scene::{DepthRange, View};
use mpsim::sweep::consensus::{Consensus, PairwiseConsensus};
use mpsim::sweep::cost::SweepViews;
use mpsim::sweep::depth_planes::DepthPlanes;
use mpsim::sweep::homography::{PlaneHomography, apply};
use mpsim::sweep::pairwise::PairwiseCost;
use mpsim::sweep::plane_sweep::{PlaneSweep, SweepOptions};
use mpsim::sweep::sad::Sad;
use mpsim::sweep::warp::WarpedSource;
use mpsim::sweep::zncc::{MIN_VARIANCE, Zncc};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_image(rng: &mut ChaCha8Rng, w: usize, h: usize) -> GrayImage {
    GrayImage::from_vec(w, h, (0..w * h).map(|_| rng.random_range(0.0..255.0)).collect())
}

/// Brute-force window costs of `reference` against `source` warped by `h`, window S×S with the
/// pixel at offset S/2 (clipped to the reference); None = no score.
fn brute_force(reference: &GrayImage, source: &GrayImage, h: &Matrix3<f64>, s: usize, zncc: bool) -> Vec<Option<f64>> {
    let (w, ht) = (reference.width, reference.height);
    let (before, after) = (s / 2, s - 1 - s / 2);
    let mut out = Vec::new();
    for y in 0..ht {
        for x in 0..w {
            let mut pairs = Vec::new();
            let mut invalid = false;
            for yy in y.saturating_sub(before)..=(y + after).min(ht - 1) {
                for xx in x.saturating_sub(before)..=(x + after).min(w - 1) {
                    let (u, v) = apply(h, xx as f64, yy as f64);
                    match source.sample(u, v) {
                        Some(sv) => pairs.push((reference.get(xx, yy) as f64, sv as f64)),
                        None => invalid = true,
                    }
                }
            }
            if invalid {
                out.push(None);
                continue;
            }
            let n = pairs.len() as f64;
            if !zncc {
                out.push(Some(pairs.iter().map(|(r, s)| (r - s).abs()).sum::<f64>() / n));
                continue;
            }
            let mr = pairs.iter().map(|p| p.0).sum::<f64>() / n;
            let ms = pairs.iter().map(|p| p.1).sum::<f64>() / n;
            let vr = pairs.iter().map(|p| (p.0 - mr).powi(2)).sum::<f64>() / n;
            let vs = pairs.iter().map(|p| (p.1 - ms).powi(2)).sum::<f64>() / n;
            let cov = pairs.iter().map(|p| (p.0 - mr) * (p.1 - ms)).sum::<f64>() / n;
            out.push(if vr <= MIN_VARIANCE || vs <= MIN_VARIANCE {
                None
            } else {
                Some(1.0 - (cov / (vr * vs).sqrt()).clamp(-1.0, 1.0))
            });
        }
    }
    out
}

fn check_against_brute_force<C: PairwiseCost>(cost: &C, window: usize, zncc: bool) {
    let mut rng = ChaCha8Rng::seed_from_u64(window as u64 * 7 + zncc as u64);
    let reference = random_image(&mut rng, 23, 17);
    let source = random_image(&mut rng, 21, 19);
    // Shift, slight scale and a projective term: parts of the window fall outside the source.
    let h = Matrix3::new(1.02, 0.03, 2.7, -0.02, 0.98, -1.3, 0.0008, -0.0005, 1.0);
    let prepared = cost.prepare(&reference);
    let mut got = vec![0.0f32; 23 * 17];
    cost.pair_cost(&reference, &prepared, &WarpedSource::new(&source, h, 23, 17), &mut got);
    let want = brute_force(&reference, &source, &h, window, zncc);
    let (mut scored, mut unscored) = (0, 0);
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        match w {
            Some(w) => {
                scored += 1;
                assert!(
                    (*g as f64 - w).abs() < 2e-4 * (1.0 + w.abs()),
                    "{} pixel {i}: {g} vs {w}",
                    cost.name()
                );
            }
            None => {
                unscored += 1;
                assert_eq!(*g, f32::INFINITY, "{} pixel {i} must have no score", cost.name());
            }
        }
    }
    // (A 1×1 window is always flat for ZNCC: nothing is scored there.)
    let min_scored = if zncc && window == 1 { 0 } else { 100 };
    assert!(
        scored >= min_scored && unscored > 20,
        "{}: {scored} scored, {unscored} not",
        cost.name()
    );
}

#[test]
fn box_sum_sad_and_zncc_equal_brute_force_windows() {
    for window in [1, 3, 4, 7, 8] {
        check_against_brute_force(&Sad::new(window).unwrap(), window, false);
        check_against_brute_force(&Zncc::new(window).unwrap(), window, true);
    }
}

#[test]
fn flat_windows_have_no_zncc_score_and_never_nan() {
    let reference = GrayImage::from_vec(12, 12, vec![90.0; 144]);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let source = random_image(&mut rng, 12, 12);
    let zncc = Zncc::new(5).unwrap();
    let mut out = vec![0.0f32; 144];
    let prep = zncc.prepare(&reference);
    zncc.pair_cost(
        &reference,
        &prep,
        &WarpedSource::new(&source, Matrix3::identity(), 12, 12),
        &mut out,
    );
    assert!(out.iter().all(|v| *v == f32::INFINITY), "{out:?}");
    // And the other way round: textured reference, flat source.
    let prep = zncc.prepare(&source);
    zncc.pair_cost(
        &source,
        &prep,
        &WarpedSource::new(&reference, Matrix3::identity(), 12, 12),
        &mut out,
    );
    assert!(out.iter().all(|v| *v == f32::INFINITY), "{out:?}");
}

#[test]
fn samples_outside_the_source_are_invalid_not_wrapped() {
    // Shifting by +5 px: windows of the last columns read past the right edge. A wrapped or
    // clamped implementation would score them; ours must not.
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let img = random_image(&mut rng, 20, 10);
    let h = Matrix3::new(1.0, 0.0, 5.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    let sad = Sad::new(3).unwrap();
    let mut out = vec![0.0f32; 200];
    sad.pair_cost(&img, &(), &WarpedSource::new(&img, h, 20, 10), &mut out);
    for y in 0..10 {
        for x in 0..20 {
            // window columns x−1..x+1 sample x+4..x+6, all inside iff x + 6 ≤ 19
            let inside = x + 1 + 5 <= 19;
            assert_eq!(out[y * 20 + x].is_finite(), inside, "({x},{y}) = {}", out[y * 20 + x]);
        }
    }
}

/// A textured fronto-parallel plane at depth `depth` (reference frame), seen by `camera`.
fn render_plane(camera: &Camera, reference: &Camera, depth: f64) -> GrayImage {
    let texture = |u: f64, v: f64| {
        // Smooth, aperiodic texture in reference-pixel units.
        128.0
            + 40.0 * (0.37 * u + 0.11 * v).sin()
            + 30.0 * (0.23 * v - 0.05 * u + 1.0).sin()
            + 25.0 * (0.71 * u * 0.6 + 0.53 * v * 0.4 + 2.0).sin() * (0.13 * v).cos()
    };
    let k_inv = camera.k.try_inverse().unwrap();
    let c = camera.center();
    let mut img = GrayImage::new(camera.width, camera.height);
    for y in 0..camera.height {
        for x in 0..camera.width {
            // Ray in world (= reference camera) coordinates: X = C + λ·Rᵀ K⁻¹ (x, y, 1).
            let dir = camera.r.transpose() * (k_inv * Vector3::new(x as f64, y as f64, 1.0));
            let lambda = (depth - c.z) / dir.z;
            let p = c + dir * lambda;
            let (uv, _) = reference.project(&p);
            img.data[y * camera.width + x] = texture(uv.x, uv.y) as f32;
        }
    }
    img
}

fn view(name: &str, camera: Camera, image: GrayImage) -> View {
    let rgb = image::RgbImage::new(image.width as u32, image.height as u32);
    View {
        name: name.into(),
        path: name.into(),
        image,
        rgb,
        camera,
        gt_depth: None,
        depth_range: None,
    }
}

#[test]
fn textured_plane_is_recovered_to_sub_plane_accuracy() {
    let (w, h) = (96, 72);
    let k = Matrix3::new(120.0, 0.0, 47.5, 0.0, 120.0, 35.5, 0.0, 0.0, 1.0);
    let reference = Camera::new(k, Matrix3::identity(), Vector3::zeros(), w, h);
    let planes = DepthPlanes::new(DepthRange::new(2.0, 8.0).unwrap(), 48).unwrap();
    let true_index = 21.37;
    let depth = planes.depth_at(true_index);
    // Sources around the reference, slightly rotated towards the plane's centre.
    let poses = [
        (0.4, 0.0, 0.05),
        (-0.4, 0.1, -0.04),
        (0.1, -0.35, 0.03),
        (-0.2, 0.3, 0.0),
    ];
    let mut views = vec![view(
        "ref",
        reference.clone(),
        render_plane(&reference, &reference, depth),
    )];
    for (i, &(cx, cy, yaw)) in poses.iter().enumerate() {
        let r = Rotation3::from_euler_angles(0.02 * i as f64, yaw, 0.01).into_inner();
        let centre = Vector3::new(cx, cy, 0.0);
        let cam = Camera::new(k, r, -(r * centre), w, h);
        let img = render_plane(&cam, &reference, depth);
        views.push(view(&format!("s{i}"), cam, img));
    }
    let sweep_views = SweepViews {
        reference: &views[0],
        sources: views[1..].iter().collect(),
    };
    for consensus in [Consensus::Mean, Consensus::BestK(2)] {
        let cost = PairwiseConsensus::new(Zncc::new(7).unwrap(), consensus);
        let result = PlaneSweep::new(SweepOptions::default())
            .run(&sweep_views, &planes, &cost)
            .unwrap();
        let mut errors: Vec<f64> = result
            .plane
            .iter()
            .filter(|p| p.is_finite())
            .map(|&p| (p as f64 - true_index).abs())
            .collect();
        assert!(
            errors.len() > w * h * 8 / 10,
            "{} of {} pixels scored",
            errors.len(),
            w * h
        );
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        let p90 = errors[errors.len() * 9 / 10];
        assert!(
            median < 0.15 && p90 < 0.4,
            "{consensus}: median {median:.3}, p90 {p90:.3} planes"
        );
        // Without the parabola the error is the distance to the nearest plane, 0.37.
        let depth_err = result
            .depth
            .data
            .iter()
            .filter(|d| **d > 0.0)
            .map(|&d| (d as f64 - depth).abs() / depth)
            .fold(0.0f64, |a, e| a + e)
            / errors.len() as f64;
        assert!(depth_err < 0.01, "mean relative depth error {depth_err}");
    }
    // The box filter keeps the plane (it averages equal-depth costs).
    let cost = PairwiseConsensus::new(Sad::new(5).unwrap(), Consensus::Mean);
    let result = PlaneSweep::new(SweepOptions {
        box_filter: 5,
        subpixel: false,
        ..Default::default()
    })
    .run(&sweep_views, &planes, &cost)
    .unwrap();
    let good = result.plane.iter().filter(|p| p.is_finite() && **p == 21.0).count();
    assert!(good > w * h * 8 / 10, "{good} of {} pixels at the nearest plane", w * h);
}

/// The bundled Art sample (Middlebury 2005 Art, third size) and its 5-view sweep of view 1.
fn art_sample() -> mpsim::scene::Scene {
    mpsim::readers::load_scene(
        &std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third"),
        None,
    )
    .unwrap()
}

fn art_views(scene: &mpsim::scene::Scene) -> SweepViews<'_> {
    let at = |n: &str| &scene.views[scene.view_index(n).unwrap()];
    SweepViews {
        reference: at("1"),
        sources: vec![at("0"), at("2"), at("3"), at("4")],
    }
}

/// `--textured-box`: every pixel's cost curve gets one box, so on the real Art sample each pixel
/// of the adaptive sweep has the depth of the large-box sweep where the reference is weakly
/// textured and of the small-box sweep where it is textured, bit for bit; thresholds 0 and ∞
/// are the two plain sweeps. Sizes it cannot run are refused.
#[test]
fn textured_box_takes_each_pixels_box_from_the_texture_mask() {
    use mpsim::sweep::cost_filter::{TexturedBox, texture_mask};
    let scene = art_sample();
    let views = art_views(&scene);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 48).unwrap();
    let cost = PairwiseConsensus::new(Zncc::new(5).unwrap(), Consensus::Mean);
    let sweep = |box_filter: usize, textured_box: Option<TexturedBox>| {
        PlaneSweep::new(SweepOptions {
            box_filter,
            subpixel: true,
            textured_box,
            guided_eps: None,
            textured_scene: None,
            extra_filters: Vec::new(),
            sgm: None,
        })
        .quiet()
        .run(&views, &planes, &cost)
        .unwrap()
        .depth
        .data
    };
    let (large, small) = (sweep(9, None), sweep(5, None));
    let textured = |min_std: f32| Some(TexturedBox { size: 5, min_std });
    assert_eq!(sweep(9, textured(0.0)), small, "every pixel is textured at threshold 0");
    assert_eq!(sweep(9, textured(1e9)), large, "no pixel is textured at threshold 10⁹");
    let mask = texture_mask(&views.reference.image, 9, 12.0);
    let share = mask.iter().filter(|&&t| t).count() as f64 / mask.len() as f64;
    assert!((0.1..0.9).contains(&share), "the threshold splits the sample: {share}");
    let adaptive = sweep(9, textured(12.0));
    let mut differ = 0;
    for (i, &d) in adaptive.iter().enumerate() {
        let expected = if mask[i] { small[i] } else { large[i] };
        assert_eq!(d.to_bits(), expected.to_bits(), "pixel {i} (textured: {})", mask[i]);
        differ += usize::from(small[i] != large[i]);
    }
    assert!(differ > 1000, "the two boxes disagree somewhere: {differ}");
    for bad in [
        TexturedBox { size: 9, min_std: 8.0 },
        TexturedBox { size: 0, min_std: 8.0 },
        TexturedBox {
            size: 5,
            min_std: f32::NAN,
        },
    ] {
        let options = SweepOptions {
            box_filter: 9,
            subpixel: true,
            textured_box: Some(bad),
            guided_eps: None,
            textured_scene: None,
            extra_filters: Vec::new(),
            sgm: None,
        };
        let err = options.validate_for(100, 100).expect_err("refused");
        assert!(err.to_string().contains("--textured-box"), "{err}");
    }
}

/// The texture mask: a flat image has none, a checkerboard is textured everywhere.
#[test]
fn texture_mask_marks_the_grey_level_spread() {
    use mpsim::sweep::cost_filter::texture_mask;
    let mut flat = GrayImage::new(20, 10);
    flat.data.fill(100.0);
    assert!(texture_mask(&flat, 5, 1.0).iter().all(|&t| !t));
    let mut checker = GrayImage::new(20, 10);
    for (i, v) in checker.data.iter_mut().enumerate() {
        *v = if (i % 20 + i / 20) % 2 == 0 { 0.0 } else { 50.0 };
    }
    assert!(texture_mask(&checker, 5, 20.0).iter().all(|&t| t));
}

/// `--blend-box M` (`BlendedCost::with_filters`): each term is box-filtered on its own before
/// the weighted sum, bit for bit `box_N(primary) + W · box_M(secondary)` per plane on the real
/// Art sample; with M = N it is the sweep-filtered blend up to rounding (box filters are
/// linear), and a different M moves winners. `mpsim infer` refuses it without a blend and
/// beside `--textured-box`.
#[test]
fn blend_box_filters_each_term_on_its_own() {
    use mpsim::sweep::blend::BlendedCost;
    use mpsim::sweep::cost::PlaneCost;
    use mpsim::sweep::cost_filter::box_filter_plane;
    let scene = art_sample();
    let views = art_views(&scene);
    let (w, h) = (views.reference.image.width, views.reference.image.height);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 32).unwrap();
    let primary = || Box::new(PairwiseConsensus::new(Zncc::new(9).unwrap(), Consensus::Mean));
    let secondary = || Box::new(PairwiseConsensus::new(Sad::new(5).unwrap(), Consensus::Mean));
    let weight = 0.01;
    let blend = |filters: Option<(usize, usize)>| {
        let b = BlendedCost::new(primary(), secondary(), weight).unwrap();
        match filters {
            Some((n, m)) => b.with_filters(n, m),
            None => b,
        }
    };

    // One plane, by hand.
    let split = blend(Some((9, 5)));
    assert!(
        split.name().contains("box9(") && split.name().contains("box5("),
        "{}",
        split.name()
    );
    let prepared = split.prepare(&views, &planes).unwrap();
    let (p1, p2) = (primary(), secondary());
    let (q1, q2) = (
        p1.prepare(&views, &planes).unwrap(),
        p2.prepare(&views, &planes).unwrap(),
    );
    let mut got = vec![0f32; w * h];
    let (mut a, mut b) = (vec![0f32; w * h], vec![0f32; w * h]);
    prepared.cost_planes(12..13, &mut got).unwrap();
    q1.cost_planes(12..13, &mut a).unwrap();
    q2.cost_planes(12..13, &mut b).unwrap();
    box_filter_plane(&mut a, w, h, 9);
    box_filter_plane(&mut b, w, h, 5);
    for (i, (&g, (&x, &y))) in got.iter().zip(a.iter().zip(&b)).enumerate() {
        let want = x + weight * y;
        assert!(g.to_bits() == want.to_bits(), "pixel {i}: {g} vs {want}");
    }

    // Whole sweeps: M = N against the sweep's own filter of the sum, then M = 5.
    let run = |cost: &BlendedCost, box_filter: usize| {
        PlaneSweep::new(SweepOptions {
            box_filter,
            subpixel: true,
            textured_box: None,
            guided_eps: None,
            textured_scene: None,
            extra_filters: Vec::new(),
            sgm: None,
        })
        .quiet()
        .run(&views, &planes, cost)
        .unwrap()
    };
    // Only where every source sees the whole window can the two agree: elsewhere each term
    // averages its own scored pixels (a box mean skips +∞), the sum only those both scored.
    let summed = run(&blend(None), 9);
    let same = run(&blend(Some((9, 9))), 0);
    let seen_by_all = |i: usize| {
        let (x, y) = ((i % w) as f64, (i / w) as f64);
        let depths = [planes.depth(0), planes.depth(planes.len() - 1)];
        views.sources.iter().all(|s| {
            let homs = PlaneHomography::new(&views.reference.camera, &s.camera);
            depths.iter().all(|&d| {
                let hom = homs.at_depth(d);
                let ok = |dx: f64, dy: f64| {
                    let (u, v) = apply(&hom, x + dx, y + dy);
                    u >= 6.0 && v >= 6.0 && u <= (w - 7) as f64 && v <= (h - 7) as f64
                };
                ok(-5.0, -5.0) && ok(5.0, 5.0) && ok(-5.0, 5.0) && ok(5.0, -5.0)
            })
        })
    };
    let (mut inside, mut agree) = (0, 0);
    for (i, (a, b)) in summed.plane.iter().zip(&same.plane).enumerate() {
        if seen_by_all(i) {
            inside += 1;
            agree += usize::from((a - b).abs() < 1e-3);
        }
    }
    assert!(inside as f64 > 0.5 * (w * h) as f64, "{inside} pixels seen by all");
    assert!(
        agree as f64 >= 0.999 * inside as f64,
        "{agree} of {inside} pixels agree"
    );
    let five = run(&blend(Some((9, 5))), 0);
    let moved = summed
        .plane
        .iter()
        .zip(&five.plane)
        .filter(|(a, b)| (*a - *b).abs() >= 0.5)
        .count();
    assert!(moved > 100, "a 5×5 box for the secondary moves winners: {moved}");

    // The job refuses what makes no sense.
    let sample = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third");
    let mut spec = mpsim::depth_job::DepthJobSpec::new(&sample, "1", mpsim::depth_job::Similarity::Learned);
    spec.planes = 8;
    spec.box_filter = 9;
    assert_eq!(
        spec.sweep_options().box_filter,
        9,
        "without --blend-box the sweep filters the sum"
    );
    spec.blend_box = Some(5);
    // infer and reconstruct both take the sweep's options from here: the blend filters its terms.
    assert_eq!(
        spec.sweep_options().box_filter,
        0,
        "with --blend-box the sweep filters nothing"
    );
    let err = mpsim::depth_job::sweep(&spec).err().expect("no blend").to_string();
    assert!(err.contains("--blend-box") && err.contains("--blend-zncc"), "{err}");
    spec.blend_zncc = Some(2.0);
    spec.textured_box = Some(mpsim::sweep::cost_filter::TexturedBox { size: 5, min_std: 8.0 });
    spec.box_filter = 9;
    let err = mpsim::depth_job::sweep(&spec)
        .err()
        .expect("two box choices")
        .to_string();
    assert!(err.contains("--blend-box") && err.contains("--textured-box"), "{err}");
}

/// bad-2 of Middlebury 2006 Lampshade2 view 1 (ThirdSize, sources 0, 2, 3, 4, 256 planes,
/// ZNCC 5×5 best-2) swept with `options`: the real scene the filter tests measure on.
fn lampshade2_bad2(options: SweepOptions) -> f64 {
    use mpsim::eval::gt_check::gt_summary;
    let scene = mpsim::readers::load_scene(
        &common::shared_data().join("middlebury2006/Lampshade2"),
        Some("middlebury2006"),
    )
    .unwrap();
    let r = scene.view_index("1").unwrap();
    let views = common::rig_views(&scene, "1", &["0", "2", "3", "4"]);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let cost = PairwiseConsensus::new(Zncc::new(5).unwrap(), Consensus::BestK(2));
    let res = PlaneSweep::new(options).quiet().run(&views, &planes, &cost).unwrap();
    gt_summary(&res.depth, scene.views[r].gt_depth.as_ref().unwrap(), &planes).bad2
}

/// `--guided-eps`: the guided filter over the box's window aggregates without carrying costs
/// across grey-level edges. On a real Middlebury 2006 scene (Lampshade2 view 1, ThirdSize, 4
/// sources, 256 planes, ZNCC 5×5 best-2) it beats the box of the same size by more than a point
/// of bad-2 (measured: 19.29 → 17.11 %), and options it cannot run are refused.
#[test]
fn guided_filter_beats_the_box_on_a_real_scene() {
    let bad2 = |guided_eps: Option<f32>| {
        lampshade2_bad2(SweepOptions {
            box_filter: 9,
            subpixel: true,
            textured_box: None,
            guided_eps,
            textured_scene: None,
            extra_filters: Vec::new(),
            sgm: None,
        })
    };
    let (boxed, guided) = (bad2(None), bad2(Some(64.0)));
    eprintln!(
        "Lampshade2 v1, ZNCC 5×5 best-2, 9×9: box {:.2} %, guided {:.2} %",
        100.0 * boxed,
        100.0 * guided
    );
    assert!(guided < boxed - 0.01, "guided {guided} vs box {boxed}");
    for (box_filter, eps, textured_box) in [
        (9, 0.0, None),
        (9, f32::NAN, None),
        (1, 64.0, None),
        (
            9,
            64.0,
            Some(mpsim::sweep::cost_filter::TexturedBox { size: 5, min_std: 8.0 }),
        ),
    ] {
        let options = SweepOptions {
            box_filter,
            subpixel: true,
            textured_box,
            guided_eps: Some(eps),
            textured_scene: None,
            extra_filters: Vec::new(),
            sgm: None,
        };
        let err = options.validate_for(100, 100).expect_err("refused");
        assert!(err.to_string().contains("--guided-eps"), "{err}");
    }
}

/// `--sgm`: semi-global matching over the filtered volume carries evidence along whole
/// scanlines. On Lampshade2 view 1 (ThirdSize, 4 sources, 256 planes, ZNCC 5×5 best-2, 5×5
/// box), it lowers bad-2 by more than a point; a volume too large for memory is refused by name.
#[test]
fn sgm_beats_the_plain_winner_on_a_real_scene() {
    use mpsim::sweep::sgm::Sgm;
    let bad2 = |sgm: Option<Sgm>| {
        lampshade2_bad2(SweepOptions {
            box_filter: 5,
            sgm,
            ..SweepOptions::default()
        })
    };
    let (plain, sgm) = (bad2(None), bad2(Some("0.3,3".parse().unwrap())));
    eprintln!(
        "Lampshade2 v1, ZNCC 5×5 best-2, 5×5 box: plain {:.2} %, SGM 0.3,3 {:.2} %",
        100.0 * plain,
        100.0 * sgm
    );
    assert!(sgm < plain - 0.01, "SGM {sgm} vs plain {plain}");
    let err = mpsim::sweep::plane_sweep::check_sgm_memory(1 << 30, 8192, 17)
        .unwrap_err()
        .to_string();
    assert!(err.contains("--sgm") && err.contains("GiB"), "{err}");
}

/// A Middlebury 2006 scene at half its ThirdSize, with 128 planes over its depth range.
fn middlebury2006_half_size(name: &str) -> (mpsim::scene::Scene, DepthPlanes) {
    let scene = mpsim::readers::load_scene(
        &common::shared_data().join("middlebury2006").join(name),
        Some("middlebury2006"),
    )
    .unwrap()
    .scaled(0.5);
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), 128).unwrap();
    (scene, planes)
}

/// `--sgm …,refine:R`: on a textured scene (Cloth1 view 1, half ThirdSize, 4 sources, ZNCC 5×5
/// best-2, 5×5 box) the unaggregated winners are distinctive on most pixels, so each pixel's
/// depth moves to the unaggregated costs' best within R planes of SGM's and bad-2 does not get
/// worse; on a weakly textured one (Plastic view 1) they are not, and the map is SGM's bit for
/// bit.
#[test]
fn sgm_refine_moves_depths_on_textured_scenes_only() {
    use mpsim::eval::gt_check::gt_summary;
    let options = |sgm: &str| SweepOptions {
        box_filter: 5,
        sgm: Some(sgm.parse().unwrap()),
        ..SweepOptions::default()
    };
    let cost = PairwiseConsensus::new(Zncc::new(5).unwrap(), Consensus::BestK(2));
    for (name, textured) in [("Cloth1", true), ("Plastic", false)] {
        let (scene, planes) = middlebury2006_half_size(name);
        let views = common::rig_views(&scene, "1", &["0", "2", "3", "4"]);
        let run = |o: SweepOptions| PlaneSweep::new(o).quiet().run(&views, &planes, &cost).unwrap();
        let (sgm, refined) = (run(options("0.3,3,16")), run(options("0.3,3,16,refine:1")));
        assert!(sgm.sgm_refine.is_none());
        let choice = refined.sgm_refine.expect("refine reports its choice");
        assert_eq!(choice.textured, textured, "{name}: {:.1} % distinctive", choice.share);
        let gt = scene.views[scene.view_index("1").unwrap()].gt_depth.as_ref().unwrap();
        let (a, b) = (
            gt_summary(&sgm.depth, gt, &planes).bad2,
            gt_summary(&refined.depth, gt, &planes).bad2,
        );
        eprintln!(
            "{name}: {:.1} % distinctive; bad-2 SGM {:.2} %, refine:1 {:.2} %",
            choice.share,
            100.0 * a,
            100.0 * b
        );
        if textured {
            // Within one plane of SGM's winner, plus the parabola's half plane on either side.
            for (r, s) in refined.plane.iter().zip(&sgm.plane) {
                assert_eq!(r.is_finite(), s.is_finite());
                if r.is_finite() {
                    assert!((r - s).abs() <= 2.0 + 1e-4, "{r} vs {s}");
                }
            }
            assert!(b <= a + 1e-9, "refine {b} vs SGM {a}");
        } else {
            assert_eq!(refined.depth.data, sgm.depth.data);
        }
    }
}

/// `--textured-scene-filter`: the scene picks its cost filter from its own cost curves. On a
/// very textured Middlebury 2006 scene (Cloth1 view 1) most ZNCC 5×5 winners under a 5×5 box
/// are distinctive and the depth map is the box's; on a weakly textured one (Plastic view 1)
/// few are and it is the guided filter's. Either way the map is exactly one filter's sweep
/// (outside the border band the small filter leaves unscored).
#[test]
fn textured_scene_switch_picks_the_small_filter_on_texture_only() {
    use mpsim::sweep::cost_filter::CostFilter;
    use mpsim::sweep::texture_switch::TexturedScene;
    let guided = SweepOptions {
        box_filter: 15,
        guided_eps: Some(16.0),
        ..Default::default()
    };
    let small = SweepOptions {
        box_filter: 5,
        ..Default::default()
    };
    let switch = SweepOptions {
        textured_scene: Some(TexturedScene {
            filter: "5".parse::<CostFilter>().unwrap(),
            min_share: 79.0,
            skip_clipped: false,
        }),
        ..guided.clone()
    };
    let cost = PairwiseConsensus::new(Zncc::new(5).unwrap(), Consensus::BestK(2));
    let mut shares = Vec::new();
    for (name, textured) in [("Cloth1", true), ("Plastic", false)] {
        let (scene, planes) = middlebury2006_half_size(name);
        let views = common::rig_views(&scene, "1", &["0", "2", "3", "4"]);
        let run = |o: &SweepOptions| PlaneSweep::new(o.clone()).quiet().run(&views, &planes, &cost).unwrap();
        let chosen = run(&switch);
        let choice = chosen.scene_choice.expect("the switch reports its choice");
        shares.push((name, choice.share));
        assert_eq!(choice.textured, textured, "{name}: {:.1} % distinctive", choice.share);
        let expected = run(if textured { &small } else { &guided });
        let fallback = run(&guided);
        for i in 0..chosen.plane.len() {
            let e = if expected.plane[i].is_finite() {
                expected.plane[i]
            } else {
                fallback.plane[i]
            };
            assert!(
                chosen.plane[i] == e || (chosen.plane[i].is_nan() && e.is_nan()),
                "{name} pixel {i}"
            );
        }
    }
    eprintln!("distinctive shares (ZNCC 5×5 best-2, box 5): {shares:?}");
    let refused = SweepOptions {
        textured_scene: Some(TexturedScene {
            filter: CostFilter {
                size: 15,
                guided_eps: Some(16.0),
            },
            min_share: 79.0,
            skip_clipped: false,
        }),
        ..guided
    };
    let err = refused.validate_for(100, 100).expect_err("the same filter twice");
    assert!(err.to_string().contains("--textured-scene-filter"), "{err}");
}

/// Source weights in the mean (how a `--blend-zncc` term follows `--group-decay`): on the real
/// Art sample the weighted ZNCC consensus is, per pixel and plane, Σ wₖ cₖ / Σ wₖ over the
/// sources that score it, each cₖ the one-source sweep's cost; best-K ignores the weights;
/// bad weights and a count that does not match the sweep's sources are refused.
#[test]
fn source_weights_weigh_each_pair_in_the_mean() {
    use mpsim::sweep::cost::PlaneCost;
    let scene = art_sample();
    let views = art_views(&scene);
    let (w, h) = (views.reference.image.width, views.reference.image.height);
    let n = 6;
    let planes = DepthPlanes::new(scene.depth_range.unwrap(), n).unwrap();
    let run = |cost: &dyn PlaneCost, views: &SweepViews| {
        let mut out = vec![0f32; n * w * h];
        cost.cost_planes(views, &planes, 0..n, &mut out).unwrap();
        out
    };
    let zncc = |consensus| PairwiseConsensus::new(Zncc::new(5).unwrap(), consensus);
    let weights = [1.0f32, 1.0, 0.25, 0.25];
    let weighted = zncc(Consensus::Mean).with_source_weights(weights.to_vec()).unwrap();
    assert!(weighted.name().ends_with("-mean-rank-weighted"), "{}", weighted.name());
    let got = run(&weighted, &views);
    let singles: Vec<Vec<f32>> = (0..4)
        .map(|k| {
            let one = SweepViews {
                reference: views.reference,
                sources: vec![views.sources[k]],
            };
            run(&zncc(Consensus::Mean), &one)
        })
        .collect();
    let mut finite = 0;
    for i in 0..got.len() {
        let (mut s, mut sw) = (0f32, 0f32);
        for (single, &wk) in singles.iter().zip(&weights) {
            if single[i].is_finite() {
                s += wk * single[i];
                sw += wk;
            }
        }
        if sw == 0.0 {
            assert_eq!(got[i], f32::INFINITY, "value {i}");
            continue;
        }
        finite += 1;
        let expected = s / sw;
        assert!((got[i] - expected).abs() <= 1e-5, "value {i}: {} vs {expected}", got[i]);
    }
    assert!(finite > got.len() / 2, "most costs are scored");
    let best2 = zncc(Consensus::BestK(2));
    let best2_weighted = zncc(Consensus::BestK(2)).with_source_weights(weights.to_vec()).unwrap();
    assert_eq!(
        run(&best2, &views),
        run(&best2_weighted, &views),
        "best-K ignores the weights"
    );
    for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        let err = zncc(Consensus::Mean)
            .with_source_weights(vec![1.0, bad])
            .err()
            .expect("refused");
        assert!(err.to_string().contains("finite and > 0"), "{bad}: {err}");
    }
    let three = zncc(Consensus::Mean).with_source_weights(vec![1.0; 3]).unwrap();
    let err = three.prepare(&views, &planes).err().expect("3 weights for 4 sources");
    assert!(
        err.to_string().contains("weights for 3 sources, the sweep has 4"),
        "{err}"
    );
}

/// `--coarse-weight`: the job scores the cost once more on the views at half size and adds it
/// (the record's cost names both terms); a coarse scale that is not coarser is refused before
/// any view is read.
#[test]
fn coarse_weight_adds_the_half_size_cost_and_refuses_bad_scales() {
    let sample = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third");
    let mut spec = mpsim::depth_job::DepthJobSpec::new(&sample, "1", mpsim::depth_job::Similarity::Zncc);
    spec.planes = 16;
    spec.window = Some(5);
    spec.coarse_weight = Some(1.0);
    let job = mpsim::depth_job::sweep(&spec).unwrap();
    let cost = job.record.cost.clone().unwrap_or_default();
    assert!(cost.contains("+1·0.5×("), "{cost}");
    let scored = job.result.depth.data.iter().filter(|d| **d > 0.0).count();
    assert!(
        scored * 10 > job.result.depth.data.len() * 9,
        "{scored} pixels with a depth"
    );
    for bad in [1.0, 0.0, 2.0] {
        spec.coarse_scale = bad;
        spec.scene = "/nonexistent/scene".into();
        let err = mpsim::depth_job::sweep(&spec).err().expect("refused").to_string();
        assert!(err.contains("--coarse-scale"), "{bad}: {err}");
    }
}
