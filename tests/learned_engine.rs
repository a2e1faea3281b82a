//! The host engine (per-depth-map setup, host GEMMs, balanced tiles) against burn's forward
//! (the implementation before it) on real tiles of the bundled Art sample: every score of every
//! pixel must agree to 1e-4, for the pooled and dense geometries, both fusions and the 2-view
//! mode. And the cascade (`--prune K`) scores exactly what the exact sweep scores on the planes
//! it keeps, keeps every pixel's K best ZNCC planes ±1 (over the box filter's spread), and costs
//! the rest +∞; `--view-groups G` combines the groups' plain costs.

use burn::prelude::*;
use mpsim::learned::inference::{Cascade, Engine, LearnedCost, LearnedCostOptions, ScoreCost};
use mpsim::learned::model::{BranchConfig, Fusion, MultiPatchNetConfig};
use mpsim::learned::stereo::LearnedStereo;
use mpsim::readers::load_scene;
use mpsim::scene::Scene;
use mpsim::sweep::consensus::{Consensus, PairwiseConsensus};
use mpsim::sweep::cost::{PlaneCost, SweepViews};
use mpsim::sweep::depth_planes::DepthPlanes;
use mpsim::sweep::prune::PlaneCandidates;
use mpsim::sweep::zncc::Zncc;
use std::path::PathBuf;

fn art() -> Scene {
    load_scene(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third"),
        None,
    )
    .unwrap()
}

fn views(scene: &Scene) -> SweepViews<'_> {
    let r = scene.view_index("1").unwrap();
    SweepViews {
        reference: &scene.views[r],
        sources: ["0", "2", "3", "4"]
            .iter()
            .map(|n| &scene.views[scene.view_index(n).unwrap()])
            .collect(),
    }
}

fn tiny() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("runs/tiny/model.bpk")
}

fn both(build: impl Fn(Engine) -> LearnedCost) -> (LearnedCost, LearnedCost) {
    let host = build(Engine::Host);
    let burn = build(Engine::Burn);
    assert!(host.host_engine() && !burn.host_engine());
    (host, burn)
}

/// Every value equal to 1e-4 (or both +∞).
fn assert_same(what: &str, a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len());
    let mut finite = 0;
    let mut worst = 0f32;
    for (i, (&x, &y)) in a.iter().zip(b).enumerate() {
        assert!(!x.is_nan() && !y.is_nan(), "{what}: NaN at {i}");
        if x.is_infinite() || y.is_infinite() {
            assert_eq!(x, y, "{what}: value {i}: {x} vs {y}");
            continue;
        }
        finite += 1;
        worst = worst.max((x - y).abs());
        assert!((x - y).abs() <= 1e-4, "{what}: value {i}: host {x} vs burn {y}");
    }
    assert!(
        finite > a.len() / 2,
        "{what}: only {finite} of {} values are scores",
        a.len()
    );
    eprintln!("{what}: {finite} scores, largest difference {worst:.2e}");
}

fn compare(what: &str, scene: &Scene, host: &dyn PlaneCost, burn: &dyn PlaneCost, planes: std::ops::Range<usize>) {
    let v = views(scene);
    let dp = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let (w, h) = (v.reference.image.width, v.reference.image.height);
    let mut a = vec![0f32; planes.len() * w * h];
    let mut b = vec![0f32; planes.len() * w * h];
    host.cost_planes(&v, &dp, planes.clone(), &mut a).unwrap();
    burn.cost_planes(&v, &dp, planes, &mut b).unwrap();
    assert_same(what, &a, &b);
}

#[test]
fn host_engine_equals_burn_forward_pooled_model() {
    let scene = art();
    let (host, burn) = both(|engine| {
        LearnedCost::load(
            &tiny(),
            LearnedCostOptions {
                engine,
                ..Default::default()
            },
        )
        .unwrap()
    });
    compare("tiny pooled, mean", &scene, &host, &burn, 120..123);
    // `--learned-cost margin` (z₀ − z₁) on both engines, and its relation to −ln p:
    // −ln p = softplus(z₀ − z₁) on the anchors (every 4th pixel of this pooled net; between
    // them both are interpolated, which the softplus does not commute with).
    let (host_margin, burn_margin) = both(|engine| {
        LearnedCost::load(
            &tiny(),
            LearnedCostOptions {
                engine,
                cost: ScoreCost::Margin,
                ..Default::default()
            },
        )
        .unwrap()
    });
    compare("tiny pooled, margin", &scene, &host_margin, &burn_margin, 120..121);
    let v = views(&scene);
    let dp = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let w = v.reference.image.width;
    let n = w * v.reference.image.height;
    let (mut margin, mut neg_log) = (vec![0f32; n], vec![0f32; n]);
    host_margin.cost_planes(&v, &dp, 120..121, &mut margin).unwrap();
    host.cost_planes(&v, &dp, 120..121, &mut neg_log).unwrap();
    let softplus = |d: f32| d.max(0.0) + (-d.abs()).exp().ln_1p();
    let anchors = (0..n).filter(|i| (i % w).is_multiple_of(4) && (i / w).is_multiple_of(4));
    for (m, l) in anchors.map(|i| (margin[i], neg_log[i])) {
        assert_eq!(m.is_infinite(), l.is_infinite(), "{m} vs {l}");
        assert!(m.is_infinite() || (softplus(m) - l).abs() < 1e-4, "{m} vs {l}");
    }
    // The 2-view mode: pairs share the reference features, best-2 consensus per pixel.
    let host = LearnedStereo::new(host, Consensus::BestK(2)).unwrap();
    let burn = LearnedStereo::new(burn, Consensus::BestK(2)).unwrap();
    compare("tiny pooled, stereo bestk:2", &scene, &host, &burn, 140..141);
}

#[test]
fn host_engine_equals_burn_forward_dense_models() {
    let scene = art();
    let device = Device::flex();
    device.seed(17);
    // The shipped dense geometry (11×11 window), and dense_mv5's 7×7 kernels (15×15 window);
    // narrower than shipped to keep burn's side fast.
    for (fusion, kernel) in [(Fusion::Mean, 5), (Fusion::Concat, 5), (Fusion::MeanVar, 7)] {
        let cfg = MultiPatchNetConfig::new()
            .with_branch(
                BranchConfig::new()
                    .with_channels1(8)
                    .with_channels2(16)
                    .with_kernel(kernel)
                    .with_pool(false),
            )
            .with_head_channels(32)
            .with_head_kernel(3)
            .with_fusion(fusion);
        let model = cfg.init(&device);
        let (host, burn) = both(|engine| {
            let opts = LearnedCostOptions {
                engine,
                ..Default::default()
            };
            LearnedCost::new(model.clone(), cfg.clone(), opts, device.clone()).unwrap()
        });
        compare(
            &format!("dense {fusion}, kernel {kernel}"),
            &scene,
            &host,
            &burn,
            200..201,
        );
    }
}

/// The cascade on real Art tiles: every score it computes is the exact sweep's, bit for bit;
/// every plane a pixel nominated (±1) is scored at that pixel and, with a spread r (the box
/// filter's radius), at every pixel within r of it; and some scores are skipped.
#[test]
fn cascade_scores_the_kept_planes_exactly_and_the_rest_never() {
    let scene = art();
    let v = views(&scene);
    let n = 48;
    let dp = DepthPlanes::new(scene.depth_range.unwrap(), n).unwrap();
    let (w, h) = (v.reference.image.width, v.reference.image.height);
    let keep = 2;
    let build = |cascade| {
        LearnedCost::load(
            &tiny(),
            LearnedCostOptions {
                cascade,
                ..Default::default()
            },
        )
        .unwrap()
    };
    let exact = build(None);
    let mut a = vec![0f32; n * w * h];
    exact.cost_planes(&v, &dp, 0..n, &mut a).unwrap();
    let zncc = PairwiseConsensus::new(Zncc::new(Cascade::DEFAULT_WINDOW).unwrap(), Consensus::Mean);
    let candidates = PlaneCandidates::from_cost(&zncc, &v, &dp, keep).unwrap();
    let mut skipped_by_spread = Vec::new();
    for (box_filter, name) in [(0, "learned-mean-prune2"), (7, "learned-mean-prune2-spread3")] {
        let cascade = Cascade::new(keep).for_box_filter(box_filter);
        let pruned = build(Some(cascade));
        assert_eq!(pruned.name(), name);
        let mut b = vec![0f32; n * w * h];
        pruned.cost_planes(&v, &dp, 0..n, &mut b).unwrap();
        let mut skipped = 0;
        for (i, (&x, &y)) in a.iter().zip(&b).enumerate() {
            if y.is_infinite() && x.is_finite() {
                skipped += 1;
            } else {
                assert_eq!(x.to_bits(), y.to_bits(), "a kept plane's score changed at {i}");
            }
        }
        let r = cascade.spread;
        // Spot-check every 7th pixel's nominations over its whole spread square.
        for py in (0..h).step_by(7) {
            for px in (0..w).step_by(7) {
                for c in candidates.of_pixel(px, py) {
                    for p in c.saturating_sub(1)..=(c + 1).min(n - 1) {
                        for qy in py.saturating_sub(r)..=(py + r).min(h - 1) {
                            for qx in px.saturating_sub(r)..=(px + r).min(w - 1) {
                                let i = p * w * h + qy * w + qx;
                                assert!(
                                    b[i].is_finite() || a[i].is_infinite(),
                                    "({px},{py}) nominated plane {p}, not scored at ({qx},{qy}) (spread {r})"
                                );
                            }
                        }
                    }
                }
            }
        }
        let scores = a.iter().filter(|c| c.is_finite()).count();
        eprintln!(
            "cascade K={keep}, spread {r}: {:.1} % of the scores skipped",
            100.0 * skipped as f64 / scores as f64
        );
        assert!(skipped > 0, "the cascade scored every plane");
        skipped_by_spread.push(skipped);
    }
    assert!(
        skipped_by_spread[1] < skipped_by_spread[0],
        "a spread scores more: {skipped_by_spread:?}"
    );
}

/// `--blend-zncc W`: on real Art tiles the blended cost is the learned cost plus W × ZNCC 5×5
/// (mean consensus), plane by plane, through the cascade; and the option is refused for a
/// classic similarity, by name.
#[test]
fn blend_adds_weighted_zncc_to_the_learned_cost() {
    use mpsim::depth_job::{DepthJobSpec, Similarity, build_cost};
    use mpsim::sweep::blend::BlendedCost;
    let scene = art();
    let v = views(&scene);
    let n = 24;
    let dp = DepthPlanes::new(scene.depth_range.unwrap(), n).unwrap();
    let (w, h) = (v.reference.image.width, v.reference.image.height);
    let learned = || {
        LearnedCost::load(
            &tiny(),
            LearnedCostOptions {
                cascade: Some(Cascade::new(4)),
                ..Default::default()
            },
        )
        .unwrap()
    };
    let zncc = || PairwiseConsensus::new(Zncc::new(5).unwrap(), Consensus::Mean);
    let blend = BlendedCost::new(Box::new(learned()), Box::new(zncc()), 0.75).unwrap();
    let (mut l, mut z, mut b) = (vec![0f32; n * w * h], vec![0f32; n * w * h], vec![0f32; n * w * h]);
    learned().cost_planes(&v, &dp, 0..n, &mut l).unwrap();
    zncc().cost_planes(&v, &dp, 0..n, &mut z).unwrap();
    blend.cost_planes(&v, &dp, 0..n, &mut b).unwrap();
    let expected: Vec<f32> = l.iter().zip(&z).map(|(&l, &z)| l + 0.75 * z).collect();
    for (i, (x, y)) in b.iter().zip(&expected).enumerate() {
        assert_eq!(x.to_bits(), y.to_bits(), "value {i}: {x} vs {y}");
    }
    assert!(b.iter().any(|c| c.is_infinite()) && b.iter().any(|c| c.is_finite()));

    let mut spec = DepthJobSpec::new("unused", "1", Similarity::Zncc);
    spec.blend_zncc = Some(1.0);
    let err = build_cost(&spec, 4).err().expect("a blend on zncc is refused");
    assert!(err.to_string().contains("--blend-zncc"), "{err}");
    spec.similarity = Similarity::Learned;
    spec.model = Some(tiny());
    spec.blend_zncc = Some(-1.0);
    let err = build_cost(&spec, 4).err().expect("a negative weight is refused");
    assert!(err.to_string().contains("blend weight"), "{err}");
}

/// `--view-groups G` on real Art tiles: G = 1 is the plain learned cost bit for bit; G = 2 is,
/// per pixel, the consensus of the plain cost on each group's views (blocks of the ranking:
/// sources 0, 2 and 3, 4 of the ranked 0, 2, 3, 4), for the tiny pooled mean-fusion model and
/// the shipped dense mean/variance one. More sources than the model's trained 4 get blocks of 4
/// without `--view-groups`.
#[test]
fn view_groups_combine_the_groups_plain_costs() {
    use mpsim::depth_job::{DepthJobSpec, Similarity, build_cost};
    use mpsim::learned::inference::rank_blocks;
    use mpsim::learned::view_groups::LearnedGroups;
    let scene = art();
    let v = views(&scene);
    let n = 4;
    let dp = DepthPlanes::new(scene.depth_range.unwrap(), n).unwrap();
    let (w, h) = (v.reference.image.width, v.reference.image.height);
    let len = n * w * h;
    type Build = fn() -> LearnedCost;
    let models: [(&str, Build); 2] = [
        ("tiny", || {
            LearnedCost::load(&tiny(), LearnedCostOptions::default()).unwrap()
        }),
        ("shipped", || {
            LearnedCost::load_shipped(LearnedCostOptions {
                cost: ScoreCost::Margin,
                ..Default::default()
            })
            .unwrap()
        }),
    ];
    for (name, build) in models {
        let run = |cost: &dyn PlaneCost, views: &SweepViews| {
            let mut out = vec![0f32; len];
            cost.cost_planes(views, &dp, 0..n, &mut out).unwrap();
            out
        };
        let plain = run(&build(), &v);
        let one = LearnedGroups::new(build(), 1, Consensus::Mean).unwrap();
        let grouped1 = run(&one, &v);
        for (i, (a, b)) in plain.iter().zip(&grouped1).enumerate() {
            assert_eq!(a.to_bits(), b.to_bits(), "{name}: G = 1 changed value {i}");
        }
        for consensus in [Consensus::Mean, Consensus::BestK(1)] {
            let two = LearnedGroups::new(build(), 2, consensus).unwrap();
            assert!(two.name().ends_with(&format!("-groups2-{consensus}")), "{}", two.name());
            let grouped = run(&two, &v);
            let group = |ks: [usize; 2]| SweepViews {
                reference: v.reference,
                sources: ks.iter().map(|&k| v.sources[k]).collect(),
            };
            let (g0, g1) = (run(&build(), &group([0, 1])), run(&build(), &group([2, 3])));
            let mut finite = 0;
            for i in 0..len {
                let expected = consensus.combine(&[g0[i], g1[i]]);
                let got = grouped[i];
                if expected.is_infinite() || got.is_infinite() {
                    assert_eq!(expected, got, "{name} {consensus}: value {i}");
                    continue;
                }
                finite += 1;
                assert!(
                    (expected - got).abs() <= 1e-5 * (1.0 + expected.abs()),
                    "{name} {consensus}: value {i}: {got} vs {expected}"
                );
            }
            assert!(finite > len / 2, "{name}: most scores are finite");
        }
        // --group-decay: group g weighs D^g in the mean over the groups that see the pixel.
        let weighted = LearnedGroups::weighted(build(), 2, Consensus::Mean, 0.25).unwrap();
        assert!(
            weighted.name().ends_with("-groups2-mean-decay0.25"),
            "{}",
            weighted.name()
        );
        let got = run(&weighted, &v);
        let group = |ks: [usize; 2]| SweepViews {
            reference: v.reference,
            sources: ks.iter().map(|&k| v.sources[k]).collect(),
        };
        let (g0, g1) = (run(&build(), &group([0, 1])), run(&build(), &group([2, 3])));
        for i in 0..len {
            let expected = match (g0[i].is_finite(), g1[i].is_finite()) {
                (true, true) => (g0[i] + 0.25 * g1[i]) / 1.25,
                (true, false) => g0[i],
                (false, true) => g1[i],
                (false, false) => f32::INFINITY,
            };
            if expected.is_infinite() {
                assert_eq!(expected, got[i], "{name} decay: value {i}");
            } else {
                assert!(
                    (expected - got[i]).abs() <= 1e-5 * (1.0 + expected.abs()),
                    "{name} decay: value {i}: {} vs {expected}",
                    got[i]
                );
            }
        }
    }
    for (decay, consensus, want) in [
        (0.0, Consensus::Mean, "must be in (0, 1]"),
        (1.5, Consensus::Mean, "must be in (0, 1]"),
        (f32::NAN, Consensus::Mean, "must be in (0, 1]"),
        (0.5, Consensus::BestK(1), "weighs the mean of the groups"),
    ] {
        let tiny_cost = LearnedCost::load(&tiny(), LearnedCostOptions::default()).unwrap();
        let err = LearnedGroups::weighted(tiny_cost, 2, consensus, decay)
            .err()
            .expect("refused");
        assert!(err.to_string().contains(want), "{decay} {consensus}: {err}");
    }
    let err = LearnedGroups::new(
        LearnedCost::load(&tiny(), LearnedCostOptions::default()).unwrap(),
        0,
        Consensus::Mean,
    )
    .err()
    .expect("G = 0 is refused");
    assert!(err.to_string().contains("--view-groups"), "{err}");
    // The engine's strided groups (g, g + G, …) hold these ranks: blocks.
    assert_eq!(rank_blocks(8, 2), [0, 4, 1, 5, 2, 6, 3, 7]);
    assert_eq!(rank_blocks(5, 2), [0, 3, 1, 4, 2]);
    assert_eq!(rank_blocks(4, 1), [0, 1, 2, 3]);
    assert_eq!(rank_blocks(3, 3), [0, 1, 2]);
    // Their weights in ranking order (--group-decay), which a --blend-zncc term's pairs follow.
    use mpsim::learned::inference::rank_group_weights;
    assert_eq!(
        rank_group_weights(8, 2, 0.25),
        [1.0, 1.0, 1.0, 1.0, 0.25, 0.25, 0.25, 0.25]
    );
    assert_eq!(rank_group_weights(5, 2, 0.5), [1.0, 1.0, 1.0, 0.5, 0.5]);
    assert_eq!(rank_group_weights(3, 3, 0.5), [1.0, 0.5, 0.25]);
    let learned = DepthJobSpec::new("unused", "1", Similarity::Learned);
    let name = |spec: &DepthJobSpec, sources: usize| build_cost(spec, sources).unwrap().name();
    assert!(!name(&learned, 4).contains("groups"), "{}", name(&learned, 4));
    assert!(
        name(&learned, 8).contains("-groups2-mean-decay0.25"),
        "{}",
        name(&learned, 8)
    );
    assert!(name(&learned, 9).contains("-groups3-mean"), "{}", name(&learned, 9));
    let all_fused = DepthJobSpec {
        view_groups: Some(1),
        ..learned.clone()
    };
    assert!(name(&all_fused, 8).contains("-groups1-"), "{}", name(&all_fused, 8));
    // --group-consensus: the groups combine by it, a --blend-zncc term's pairs by --consensus.
    let by_best_group = DepthJobSpec {
        group_consensus: Some(Consensus::BestK(1)),
        blend_zncc: Some(8.0),
        ..learned.clone()
    };
    let n = name(&by_best_group, 8);
    assert!(n.contains("-groups2-bestk:1+") && n.ends_with("zncc-5-mean"), "{n}");
    // With the default decay the blend's pairs weigh as their sources' groups do.
    let blended = DepthJobSpec {
        blend_zncc: Some(8.0),
        ..learned.clone()
    };
    let n = name(&blended, 8);
    assert!(
        n.contains("-decay0.25+") && n.ends_with("zncc-5-mean-rank-weighted"),
        "{n}"
    );
    assert!(name(&blended, 4).ends_with("zncc-5-mean"), "{}", name(&blended, 4));
    let plain_mean = DepthJobSpec {
        group_decay: Some(1.0),
        ..learned.clone()
    };
    assert!(
        name(&plain_mean, 8).ends_with("-groups2-mean"),
        "{}",
        name(&plain_mean, 8)
    );
    assert!(
        !name(&by_best_group, 4).contains("groups"),
        "no groups, nothing to combine"
    );
    let too_many = DepthJobSpec {
        group_consensus: Some(Consensus::BestK(3)),
        ..learned.clone()
    };
    let err = build_cost(&too_many, 8).err().expect("bestk:3 of 2 groups is refused");
    assert!(
        err.to_string().contains("bestk:3 needs at least 3 view groups"),
        "{err}"
    );
    let mut spec = DepthJobSpec::new("unused", "1", Similarity::Zncc);
    spec.view_groups = Some(2);
    let err = build_cost(&spec, 4).err().expect("--view-groups on zncc is refused");
    assert!(err.to_string().contains("--view-groups"), "{err}");
}

/// `--feature-warp S` where it must equal the exact sweep: sources whose warp is a translation
/// by a multiple of 1/S pixel at every plane (each the Art sample's image of a real source, its
/// camera the reference's with the principal point moved; same centre, so the plane homography
/// is that translation). The branch of the translated image is then the translated branch,
/// windows past the border included (both read 0 there). The cascade on top scores exactly
/// the feature-warped sweep where it scores.
#[test]
fn feature_warp_equals_the_exact_sweep_on_translations_of_its_grid() {
    let scene = art();
    let v = views(&scene);
    let dp = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let (w, h) = (v.reference.image.width, v.reference.image.height);
    let planes = 100..102;
    let len = planes.len() * w * h;
    let run = |opts: LearnedCostOptions, views: &SweepViews| {
        let cost = LearnedCost::load_shipped(LearnedCostOptions {
            cost: ScoreCost::Margin,
            ..opts
        })
        .unwrap();
        let mut out = vec![0f32; len];
        cost.cost_planes(views, &dp, planes.clone(), &mut out).unwrap();
        out
    };
    for (sub, shifts) in [(1, [-3.0, 2.0, 5.0, 7.0]), (2, [-1.5, 0.5, 4.0, 6.5])] {
        let moved: Vec<mpsim::scene::View> = v
            .sources
            .iter()
            .zip(shifts)
            .map(|(s, d)| {
                let mut s = (*s).clone();
                s.camera = v.reference.camera.clone();
                s.camera.k[(0, 2)] += d; // source pixel u' = u + d at every depth
                s
            })
            .collect();
        let translated = SweepViews {
            reference: v.reference,
            sources: moved.iter().collect(),
        };
        let exact = run(LearnedCostOptions::default(), &translated);
        let warped = run(
            LearnedCostOptions {
                feature_warp: Some(sub),
                ..Default::default()
            },
            &translated,
        );
        // Where every source sees a score's whole 11×11 window with a pixel to spare: at the
        // border the exact warp reads a sample the homography's rounding puts 1e-12 px outside
        // the image as 0, where the feature map holds the pixel.
        let inside = |i: usize| {
            let (x, y) = ((i % w) as f64, ((i / w) % h) as f64);
            let r = 6.0;
            (r..=(h - 1) as f64 - r).contains(&y)
                && shifts.iter().all(|d| x + d - r >= 0.0 && x + d + r <= (w - 1) as f64)
        };
        let keep = |v: &[f32]| -> Vec<f32> { (0..len).filter(|&i| inside(i)).map(|i| v[i]).collect() };
        assert_same(
            &format!("feature warp {sub} on shifts {shifts:?}"),
            &keep(&warped),
            &keep(&exact),
        );
    }
    // The cascade on the real sources scores exactly the feature-warped sweep where it scores.
    let warped = |cascade| LearnedCostOptions {
        feature_warp: Some(2),
        cascade,
        ..Default::default()
    };
    let (all, pruned) = (run(warped(None), &v), run(warped(Some(Cascade::new(8))), &v));
    let scored = pruned.iter().filter(|c| c.is_finite()).count();
    assert!(
        scored > 0 && scored < len,
        "the cascade scores some values: {scored} of {len}"
    );
    for (i, (&c, &e)) in pruned.iter().zip(&all).enumerate() {
        assert!(
            c.is_infinite() || (c - e).abs() <= 1e-4,
            "cascade value {i}: {c} vs {e}"
        );
    }
    // Refused where it cannot run: a classic similarity, a pooled net, S outside 1–4.
    let sample = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/sample/Art-third");
    let mut spec = mpsim::depth_job::DepthJobSpec::new(&sample, "1", mpsim::depth_job::Similarity::Zncc);
    spec.planes = 8;
    spec.feature_warp = Some(1);
    let err = mpsim::depth_job::sweep(&spec)
        .err()
        .expect("zncc has no features")
        .to_string();
    assert!(err.contains("--feature-warp"), "{err}");
    let pooled = LearnedCost::load(
        &tiny(),
        LearnedCostOptions {
            feature_warp: Some(1),
            ..Default::default()
        },
    );
    let err = pooled.err().expect("a pooled net is refused");
    assert!(err.to_string().contains("--feature-warp"), "{err}");
    let err = LearnedCost::load_shipped(LearnedCostOptions {
        feature_warp: Some(5),
        ..Default::default()
    })
    .err()
    .expect("S = 5 is refused");
    assert!(err.to_string().contains("--feature-warp"), "{err}");
}

/// The head's 3×3 convolution by Winograd's F(4×4, 3×3) against im2col, with the shipped
/// model on real Art tiles: every score agrees to 1e-4, every plane scored and through the
/// cascade, and the cascade's Winograd scores are the exact sweep's to 1e-5 (its blocks read
/// their whole input window, so a score does not depend on what the cascade's plan leaves out;
/// the GEMMs' shapes still differ).
#[test]
fn winograd_head_equals_im2col_on_real_tiles() {
    let scene = art();
    let v = views(&scene);
    let dp = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let (w, h) = (v.reference.image.width, v.reference.image.height);
    let planes = 60..63;
    let run = |winograd: bool, cascade: Option<Cascade>| {
        let cost = LearnedCost::load_shipped(LearnedCostOptions {
            cost: ScoreCost::Margin,
            feature_warp: Some(1),
            winograd,
            cascade,
            ..Default::default()
        })
        .unwrap();
        let mut out = vec![0f32; planes.len() * w * h];
        cost.cost_planes(&v, &dp, planes.clone(), &mut out).unwrap();
        out
    };
    let (fast, direct) = (run(true, None), run(false, None));
    assert_same("Winograd head, every plane", &fast, &direct);
    let cascade = Some(Cascade::new(8));
    let (fast_pruned, direct_pruned) = (run(true, cascade), run(false, cascade));
    let scored = fast_pruned.iter().filter(|c| c.is_finite()).count();
    assert!(
        scored > 0 && scored < fast.len(),
        "the cascade scores some values: {scored}"
    );
    let (mut worst_direct, mut worst_exact) = (0f32, 0f32);
    for (i, ((&c, &d), &e)) in fast_pruned.iter().zip(&direct_pruned).zip(&fast).enumerate() {
        assert_eq!(c.is_finite(), d.is_finite(), "cascade value {i}: {c} vs im2col's {d}");
        if c.is_finite() {
            assert!((c - d).abs() <= 1e-4, "cascade value {i}: {c} vs im2col's {d}");
            assert!((c - e).abs() <= 1e-5, "cascade value {i}: {c} vs the exact sweep's {e}");
            worst_direct = worst_direct.max((c - d).abs());
            worst_exact = worst_exact.max((c - e).abs());
        }
    }
    eprintln!(
        "cascade, {scored} scores: largest difference {worst_direct:.2e} to im2col, {worst_exact:.2e} to the exact sweep"
    );
}

/// `--ensemble-model` and `--mirror-average` through `build_cost` on real Art tiles: the mean of
/// a model with itself is that model's cost; the mean with the mirrored network is exactly the
/// mean of the two networks' costs (the mirrored one computed as the tiny model's mirror); a
/// classic similarity refuses both.
#[test]
fn ensembles_average_their_networks_costs() {
    use mpsim::depth_job::{DepthJobSpec, Similarity, build_cost};
    let scene = art();
    let v = views(&scene);
    let n = 8;
    let dp = DepthPlanes::new(scene.depth_range.unwrap(), 256).unwrap();
    let (w, h) = (v.reference.image.width, v.reference.image.height);
    let cost_of = |spec: &DepthJobSpec| {
        let mut out = vec![0f32; n * w * h];
        build_cost(spec, 4)
            .unwrap()
            .cost_planes(&v, &dp, 100..100 + n, &mut out)
            .unwrap();
        out
    };
    let mut spec = DepthJobSpec::new("unused", "1", Similarity::Learned);
    spec.model = Some(tiny());
    let plain = cost_of(&spec);
    spec.ensemble = vec![tiny()];
    let twice = cost_of(&spec);
    assert_same("tiny ensembled with itself", &plain, &twice);

    spec.ensemble.clear();
    spec.mirror_average = Some(mpsim::learned::inference::MirrorAverage::Lr);
    assert!(build_cost(&spec, 4).unwrap().name().starts_with("mean("));
    let averaged = cost_of(&spec);
    let mirror = LearnedCost::load(&tiny(), LearnedCostOptions::default())
        .unwrap()
        .mirrored(true, false)
        .unwrap();
    let mut m = vec![0f32; n * w * h];
    mirror.cost_planes(&v, &dp, 100..100 + n, &mut m).unwrap();
    let expected: Vec<f32> = plain.iter().zip(&m).map(|(a, b)| (a + b) * 0.5).collect();
    assert_same("mean of the network and its mirror", &averaged, &expected);
    assert!(
        averaged.iter().zip(&plain).any(|(a, b)| (a - b).abs() > 1e-3),
        "the mirror changed nothing"
    );

    spec.similarity = Similarity::Zncc;
    let err = build_cost(&spec, 4)
        .err()
        .expect("zncc has no network to mirror")
        .to_string();
    assert!(err.contains("--mirror-average"), "{err}");
}
