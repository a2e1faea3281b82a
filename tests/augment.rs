//! Training augmentation (`[augment]`, `learned::augment`): off is bit-exact, each op does what
//! its key says, draws are a function of (seed, step, position) only, bad keys fail clearly,
//! and `--resume` stays exact with augmentation on.

mod common;

use data_prep::sample::{MAX_SOURCES, SampleSpec};
use mpsim::gray_image::GrayImage;
use mpsim::learned::augment::{Augmenter, ViewLevels, add_noise, apply_gamma, augment_patch, gaussian_blur};
use mpsim::learned::config::{AugmentSection, TrainingConfig};
use mpsim::learned::data::{NormalizedImage, PatchSource, cut_batch, cut_training_batch};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::sync::OnceLock;

const W: usize = 32;

/// Middlebury Art at quarter resolution, normalised once for all tests.
fn art() -> &'static PatchSource {
    static SOURCE: OnceLock<PatchSource> = OnceLock::new();
    SOURCE.get_or_init(|| {
        let scene = mpsim::readers::load_scene(&common::shared_data().join("middlebury2005/Art"), None)
            .unwrap()
            .scaled(0.25);
        PatchSource::new(scene)
    })
}

/// 16 tuples (reference view 1, sources 0, 2, 3, 4) spread over the image at mid-range depths.
fn specs() -> Vec<SampleSpec> {
    let source = art();
    let view = &source.scene.views[1];
    let range = source.scene.depth_range.unwrap();
    let mut sources = [0u16; MAX_SOURCES];
    sources[..4].copy_from_slice(&[0, 2, 3, 4]);
    (0..16)
        .map(|i| SampleSpec {
            scene: 0,
            reference: 1,
            source_count: 4,
            sources,
            x: (20 + (i % 4) * (view.image.width - 40) / 4) as f32,
            y: (20 + (i / 4) * (view.image.height - 40) / 4) as f32,
            depth: (range.min + (range.max - range.min) * (0.3 + 0.02 * i as f64)) as f32,
            label: (i % 2 == 0) as u8,
        })
        .collect()
}

fn everything_on() -> AugmentSection {
    AugmentSection {
        enabled: true,
        gain_probability: 0.5,
        offset_probability: 0.5,
        gamma_probability: 0.5,
        noise_probability: 0.5,
        blur_probability: 0.5,
        ..Default::default()
    }
}

/// Only the op whose probability is set, with the range fixed to one value.
fn only(edit: impl FnOnce(&mut AugmentSection)) -> AugmentSection {
    let mut a = AugmentSection {
        enabled: true,
        ..Default::default()
    };
    edit(&mut a);
    a
}

fn patch(seed: u64) -> Vec<f32> {
    // A smooth pattern plus texture, roughly normalised.
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..W * W)
        .map(|i| {
            let (x, y) = ((i % W) as f32, (i / W) as f32);
            (x * 0.3).sin() + (y * 0.2).cos() + rand::Rng::random::<f32>(&mut rng) - 0.5
        })
        .collect()
}

fn mean_std(v: &[f32]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n;
    (m, var.sqrt())
}

#[test]
fn off_is_bit_exact_and_on_changes_the_batch() {
    let scenes = std::slice::from_ref(art());
    let specs = specs();
    let plain = cut_batch(scenes, &specs, W);
    for config in [
        AugmentSection::default(),
        // Enabled but every probability 0: nothing can fire.
        AugmentSection {
            enabled: true,
            ..Default::default()
        },
        // Probabilities set but the master switch off.
        AugmentSection {
            enabled: false,
            ..everything_on()
        },
    ] {
        let aug = Augmenter::new(&config, 3).unwrap();
        assert!(!aug.is_active());
        let b = cut_training_batch(scenes, &specs, W, &aug, 7);
        assert!(
            b.patches
                .iter()
                .zip(&plain.patches)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
        assert_eq!(b.labels, plain.labels);
    }
    let config = everything_on();
    let on = cut_training_batch(scenes, &specs, W, &Augmenter::new(&config, 3).unwrap(), 7);
    assert_eq!(on.labels, plain.labels, "augmentation never touches labels");
    let changed = on
        .patches
        .chunks(W * W)
        .zip(plain.patches.chunks(W * W))
        .filter(|(a, b)| a != b)
        .count();
    // Each patch escapes all five ops with probability 1/32.
    assert!(changed > 60, "{changed} of 80 patches changed");
}

#[test]
fn draws_depend_only_on_seed_step_and_position() {
    let scenes = std::slice::from_ref(art());
    let specs = specs();
    let config = everything_on();
    let aug = Augmenter::new(&config, 3).unwrap();
    let a = cut_training_batch(scenes, &specs, W, &aug, 7);
    let again = cut_training_batch(scenes, &specs, W, &aug, 7);
    assert_eq!(a.patches, again.patches, "same seed and step");
    // Position i of a batch gets the same draws whatever follows it (and whatever thread cuts it).
    let head = cut_training_batch(scenes, &specs[..5], W, &aug, 7);
    assert_eq!(head.patches, a.patches[..head.patches.len()]);
    let other_step = cut_training_batch(scenes, &specs, W, &aug, 8);
    assert_ne!(other_step.patches, a.patches);
    let other_seed = cut_training_batch(scenes, &specs, W, &Augmenter::new(&config, 4).unwrap(), 7);
    assert_ne!(other_seed.patches, a.patches);
    // Views of one tuple draw independently: no two patches of a tuple get the same noise.
    let noise = only(|a| {
        a.noise_probability = 1.0;
        a.noise_sigma = [0.1, 0.1];
    });
    let n = cut_training_batch(scenes, &specs, W, &Augmenter::new(&noise, 3).unwrap(), 7);
    let plain = cut_batch(scenes, &specs, W);
    let diff: Vec<f32> = n.patches.iter().zip(&plain.patches).map(|(a, b)| a - b).collect();
    let views: Vec<&[f32]> = diff[..5 * W * W].chunks(W * W).collect();
    for i in 0..5 {
        for j in 0..i {
            assert_ne!(views[i], views[j], "patches {i} and {j} share their noise");
        }
    }
}

#[test]
fn gain_and_offset_scale_and_shift() {
    let levels = &art().levels[1];
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let p = patch(1);
    let mut g = p.clone();
    augment_patch(
        &only(|a| {
            a.gain_probability = 1.0;
            a.gain = [2.0, 2.0];
        }),
        &mut rng,
        &mut g,
        W,
        levels,
    );
    assert!(g.iter().zip(&p).all(|(a, b)| *a == 2.0 * b));
    let mut o = p.clone();
    augment_patch(
        &only(|a| {
            a.offset_probability = 1.0;
            a.offset = [0.25, 0.25];
        }),
        &mut rng,
        &mut o,
        W,
        levels,
    );
    assert!(o.iter().zip(&p).all(|(a, b)| *a == b + 0.25));
    // Drawn gains stay inside their range, log-uniformly (as many below 1 as above for [0.5, 2]).
    let wide = only(|a| {
        a.gain_probability = 1.0;
        a.gain = [0.5, 2.0];
    });
    let mut below = 0;
    for _ in 0..2000 {
        let mut one = vec![1.0f32];
        augment_patch(&wide, &mut rng, &mut one, 1, levels);
        assert!((0.5..=2.0).contains(&one[0]), "{}", one[0]);
        below += (one[0] < 1.0) as usize;
    }
    assert!((below as f64 / 2000.0 - 0.5).abs() < 0.05, "{below} of 2000 below 1");
}

#[test]
fn blur_keeps_the_mean_and_smooths() {
    for sigma in [0.5, 1.0, 3.0] {
        let p = patch(2);
        let mut b = p.clone();
        gaussian_blur(&mut b, W, sigma);
        let ((m0, s0), (m1, s1)) = (mean_std(&p), mean_std(&b));
        assert!((m0 - m1).abs() < 1e-5, "σ {sigma}: mean {m0} → {m1}");
        assert!(s1 < s0, "σ {sigma}: std {s0} → {s1}");
    }
    // A constant patch stays constant; σ = 0 is the identity; a small window works too.
    let mut flat = vec![0.7f32; W * W];
    gaussian_blur(&mut flat, W, 1.0);
    assert!(flat.iter().all(|v| (v - 0.7).abs() < 1e-6));
    let p = patch(3);
    let mut same = p.clone();
    gaussian_blur(&mut same, W, 0.0);
    assert_eq!(same, p);
    let mut small: Vec<f32> = (0..11 * 11).map(|i| (i % 7) as f32).collect();
    let m = mean_std(&small).0;
    gaussian_blur(&mut small, 11, 3.0);
    assert!((mean_std(&small).0 - m).abs() < 1e-5);
}

#[test]
fn noise_has_the_configured_sigma() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut z = vec![0f32; 64 * W * W];
    add_noise(&mut z, 0.1, &mut rng);
    let (m, s) = mean_std(&z);
    assert!(m.abs() < 0.002 && (s - 0.1).abs() < 0.002, "mean {m}, std {s}");
    // Through the config: the added noise of one patch has the drawn (here fixed) sigma.
    let cfg = only(|a| {
        a.noise_probability = 1.0;
        a.noise_sigma = [0.05, 0.05];
    });
    let p = patch(4);
    let mut n = p.clone();
    augment_patch(&cfg, &mut rng, &mut n, W, &art().levels[1]);
    let d: Vec<f32> = n.iter().zip(&p).map(|(a, b)| a - b).collect();
    let s = mean_std(&d).1;
    assert!((s - 0.05).abs() < 0.005, "std {s}");
}

#[test]
fn gamma_is_the_raw_curve_renormalised_like_the_view() {
    let source = art();
    let gray = &source.scene.views[1].image;
    let normalized = &source.normalized[1];
    let levels = &source.levels[1];
    // γ = 1 is the identity (up to rounding).
    let mut one = normalized.image.data.clone();
    apply_gamma(&mut one, levels, 1.0);
    let worst = one
        .iter()
        .zip(&normalized.image.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(worst < 1e-3, "γ = 1 moved a value by {worst}");
    // On the whole view, the gamma op equals normalising the gamma-corrected raw image: what the
    // network would see at test time from a camera with that response.
    for gamma in [0.5, 2.0] {
        let mut all = normalized.image.data.clone();
        apply_gamma(&mut all, levels, gamma);
        let raw: Vec<f32> = gray
            .data
            .iter()
            .map(|&v| (255.0 * (v as f64 / 255.0).powf(gamma)) as f32)
            .collect();
        let want = NormalizedImage::new(&GrayImage::from_vec(gray.width, gray.height, raw));
        let worst = all
            .iter()
            .zip(&want.image.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        eprintln!("γ {gamma}: worst difference {worst}");
        assert!(worst < 2e-3, "γ {gamma}: {worst} from the renormalised gamma image");
    }
    // The histogram's statistics of a flat view: no blow-up.
    let flat = GrayImage::from_vec(4, 4, vec![100.0; 16]);
    let n = NormalizedImage::new(&flat);
    let mut v = vec![0f32; 4];
    apply_gamma(&mut v, &ViewLevels::new(&flat, n.mean, n.std), 2.0);
    assert!(v.iter().all(|x| x.abs() < 1e-3), "{v:?}");
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_augment_keys_name_the_file_and_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let base = "name = \"x\"\n[data]\nscenes = [{ path = \"a\" }]\n[augment]\nenabled = true\n";
    common::assert_config_errors(
        dir.path(),
        base,
        &[
            ("p.toml", "gain_probability = 1.5\n", "gain_probability"),
            ("unknown.toml", "gian = [1.0, 2.0]\n", "gian"),
            ("order.toml", "gamma = [1.5, 0.8]\n", "gamma"),
            ("gamma.toml", "gamma = [0.1, 1.0]\n", "gamma"),
            ("blur.toml", "blur_sigma = [0.5, 4.0]\n", "blur_sigma"),
            ("noise.toml", "noise_sigma = [-0.1, 0.1]\n", "noise_sigma"),
            ("noisep.toml", "noise_probability = -0.5\n", "noise_probability"),
            ("gain.toml", "gain = [0.0, 1.0]\n", "gain"),
            ("mirror.toml", "mirror_probability = 2.0\n", "mirror_probability"),
            (
                "vmirror.toml",
                "vertical_mirror_probability = -1\n",
                "vertical_mirror_probability",
            ),
        ],
    );
    // Every key of the section parses; the default is off.
    let p = write(
        dir.path(),
        "ok.toml",
        &format!(
            "{base}gain_probability = 0.5\ngain = [0.7, 1.4]\noffset_probability = 0.5\noffset = [-0.3, 0.3]\n\
             gamma_probability = 0.5\ngamma = [0.6, 1.6]\nnoise_probability = 0.5\nnoise_sigma = [0.0, 0.1]\n\
             blur_probability = 0.5\nblur_sigma = [0.2, 1.5]\n"
        ),
    );
    let cfg = TrainingConfig::load(&p).unwrap();
    assert!(cfg.augment.is_active() && cfg.augment.gamma == [0.6, 1.6]);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for shipped in ["configs/dtu.toml", "configs/tiny.toml"] {
        let cfg = TrainingConfig::load(&root.join(shipped)).unwrap();
        assert!(!cfg.augment.is_active(), "{shipped} must train without augmentation");
    }
}

/// configs/tiny.toml on the shared data, with every augmentation op on and a tiny schedule.
fn augmented_tiny(index_dir: &Path) -> TrainingConfig {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut cfg = TrainingConfig::load(&root.join("configs/tiny.toml")).unwrap();
    let data = common::shared_data();
    for s in cfg.data.scenes.iter_mut().chain(cfg.data.validation.iter_mut()) {
        let name = s.path.file_name().unwrap().to_owned();
        s.path = data.join("middlebury2005").join(name);
    }
    cfg.data.samples_per_reference = 200;
    cfg.data.index_dir = Some(index_dir.to_path_buf());
    cfg.train.iterations = 6;
    cfg.train.batch_size = 16;
    cfg.train.checkpoint_every = 3;
    cfg.train.validate_every = 3;
    cfg.train.validation_samples = 64;
    cfg.augment = everything_on();
    cfg
}

fn options(dir: &Path, resume: bool, stop_after: Option<u64>) -> mpsim::learned::training::TrainOptions {
    mpsim::learned::training::TrainOptions {
        run_dir: dir.to_path_buf(),
        resume,
        progress: false,
        stop_after,
    }
}

fn outputs(model: &Path) -> Vec<f32> {
    let device = burn::tensor::Device::flex();
    let (m, _) = mpsim::learned::checkpoint::load_model(model, &device).unwrap();
    let x: Vec<f32> = (0..5 * 32 * 32)
        .map(|i| ((i * 7919) % 255) as f32 / 64.0 - 2.0)
        .collect();
    let input = burn::tensor::Tensor::<4>::from_data(burn::tensor::TensorData::new(x, [1, 5, 32, 32]), &device);
    mpsim::learned::backend::to_vec(m.forward(input)).unwrap()
}

#[test]
fn resume_stays_exact_with_augmentation_on() {
    use mpsim::learned::training::train;
    let index = tempfile::tempdir().unwrap();
    let cfg = augmented_tiny(index.path());
    let straight = tempfile::tempdir().unwrap();
    train(&cfg, &options(straight.path(), false, None)).unwrap();

    let killed = tempfile::tempdir().unwrap();
    train(&cfg, &options(killed.path(), false, Some(4))).unwrap();
    let cps = mpsim::learned::checkpoint::list_checkpoints(killed.path()).unwrap();
    assert_eq!(cps.iter().map(|c| c.0).collect::<Vec<_>>(), vec![3, 4]);
    std::fs::remove_dir_all(&cps[1].1).unwrap();
    train(&cfg, &options(killed.path(), true, None)).unwrap();
    let want = outputs(&straight.path().join("model.bpk"));
    assert_eq!(
        outputs(&killed.path().join("model.bpk")),
        want,
        "resumed weights differ"
    );

    // The trainer really augments: the same run without augmentation ends elsewhere.
    let mut plain_cfg = cfg.clone();
    plain_cfg.augment = AugmentSection::default();
    let plain = tempfile::tempdir().unwrap();
    train(&plain_cfg, &options(plain.path(), false, None)).unwrap();
    assert_ne!(outputs(&plain.path().join("model.bpk")), want);
}

#[test]
fn cross_epipolar_shift_moves_sources_across_the_line_only() {
    // Art is rectified: epipolar lines are image rows, so a move across them is vertical, and a
    // fronto-parallel plane maps a reference pixel (x, y) to (x + d, y). A source shifted by ±1 px
    // must therefore read exactly what the unshifted cut of the sample one row up or down reads,
    // while the reference patch and the photometric draws stay as they were.
    let scenes = std::slice::from_ref(art());
    let specs = specs();
    let config = only(|a| {
        a.cross_epipolar_shift_probability = 1.0;
        a.cross_epipolar_shift = [1.0, 1.0];
    });
    let aug = Augmenter::new(&config, 3).unwrap();
    assert!(aug.is_active() && aug.shifts_sources());
    let shifted = cut_training_batch(scenes, &specs, W, &aug, 7);
    let plain = cut_batch(scenes, &specs, W);
    let moved = |dy: f32| {
        let s: Vec<SampleSpec> = specs.iter().map(|s| SampleSpec { y: s.y + dy, ..*s }).collect();
        cut_batch(scenes, &s, W)
    };
    let (up, down) = (moved(-1.0), moved(1.0));
    let ww = W * W;
    let (mut ups, mut downs) = (0, 0);
    for t in 0..specs.len() {
        let tuple = |b: &mpsim::learned::data::PatchBatch| b.patches[t * 5 * ww..(t + 1) * 5 * ww].to_vec();
        let (s, p, u, d) = (tuple(&shifted), tuple(&plain), tuple(&up), tuple(&down));
        assert_eq!(s[..ww], p[..ww], "tuple {t}: the reference patch never moves");
        for k in 1..5 {
            let patch = &s[k * ww..(k + 1) * ww];
            let close = |other: &[f32]| patch.iter().zip(other).all(|(a, b)| (a - b).abs() < 1e-4);
            assert!(!close(&p[k * ww..(k + 1) * ww]), "tuple {t} source {k} did not move");
            if close(&u[k * ww..(k + 1) * ww]) {
                ups += 1;
            } else if close(&d[k * ww..(k + 1) * ww]) {
                downs += 1;
            } else {
                panic!("tuple {t} source {k} moved other than one row across the epipolar line");
            }
        }
    }
    assert!(
        ups > 10 && downs > 10,
        "signs are drawn at random: {ups} up, {downs} down"
    );
    // Its draws have their own stream: adding it to the photometric ops changes no photometric draw.
    let noise = only(|a| {
        a.noise_probability = 1.0;
        a.noise_sigma = [0.1, 0.1];
    });
    let both = AugmentSection {
        cross_epipolar_shift_probability: 1.0,
        cross_epipolar_shift: [1.0, 1.0],
        ..noise.clone()
    };
    let n = cut_training_batch(scenes, &specs, W, &Augmenter::new(&noise, 3).unwrap(), 7);
    let nb = cut_training_batch(scenes, &specs, W, &Augmenter::new(&both, 3).unwrap(), 7);
    for t in 0..specs.len() {
        let r = t * 5 * ww..t * 5 * ww + ww;
        assert_eq!(n.patches[r.clone()], nb.patches[r], "tuple {t}: same reference noise");
    }
    // A shift longer than the validated 8 px is refused, naming the key.
    let bad = only(|a| {
        a.cross_epipolar_shift_probability = 0.5;
        a.cross_epipolar_shift = [0.0, 9.0];
    });
    let err = Augmenter::new(&bad, 3).unwrap_err();
    assert!(err.contains("cross_epipolar_shift"), "{err}");
}

/// `mirror_probability` / `vertical_mirror_probability` at 1 mirror every patch of every tuple
/// the same way (the cut batch, columns or rows reversed, labels kept); at 0.5 some tuples are
/// mirrored and some not, each tuple all or nothing.
#[test]
fn mirror_flips_whole_tuples() {
    use mpsim::learned::augment::mirror_patch;
    let scenes = std::slice::from_ref(art());
    let specs = specs();
    let plain = cut_batch(scenes, &specs, W);
    for (h, v) in [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
        let config = only(|a| {
            a.mirror_probability = h;
            a.vertical_mirror_probability = v;
        });
        let aug = Augmenter::new(&config, 5).unwrap();
        assert!(aug.is_active());
        let b = cut_training_batch(scenes, &specs, W, &aug, 3);
        assert_eq!(b.labels, plain.labels);
        let mut expected = plain.patches.clone();
        for p in expected.chunks_exact_mut(W * W) {
            mirror_patch(p, W, h > 0.0, v > 0.0);
        }
        assert_eq!(b.patches, expected, "mirror ({h}, {v})");
    }
    // Twice the same mirror is the identity; a vertical mirror reverses the rows.
    let p = patch(1);
    let mut q = p.clone();
    mirror_patch(&mut q, W, true, true);
    assert_eq!(q[0], p[W * W - 1]);
    mirror_patch(&mut q, W, true, true);
    assert_eq!(q, p);
    let mut r = p.clone();
    mirror_patch(&mut r, W, false, true);
    assert_eq!(&r[..W], &p[(W - 1) * W..]);

    let config = only(|a| a.mirror_probability = 0.5);
    let b = cut_training_batch(scenes, &specs, W, &Augmenter::new(&config, 5).unwrap(), 3);
    let per = 5 * W * W;
    let mut mirrored = 0;
    for (got, cut) in b.patches.chunks_exact(per).zip(plain.patches.chunks_exact(per)) {
        let mut flipped = cut.to_vec();
        for p in flipped.chunks_exact_mut(W * W) {
            mirror_patch(p, W, true, false);
        }
        assert!(
            got == cut || got == flipped.as_slice(),
            "a tuple is mirrored whole or not at all"
        );
        mirrored += usize::from(got != cut);
    }
    assert!((1..16).contains(&mirrored), "{mirrored} of 16 tuples mirrored");
}
