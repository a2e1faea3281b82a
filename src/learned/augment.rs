//! Augmentation of training patches (the `[augment]` section, [`AugmentSection`]): blur, gamma,
//! gain, offset and noise, drawn independently for every patch (view) of every tuple, and one
//! geometric op, a source patch cut slightly off its epipolar line
//! ([`Augmenter::cross_epipolar_shift`], applied by the cutter since it changes where pixels
//! are read), and one more on whole tuples, a mirror ([`Augmenter::mirror_tuple`]). Only the
//! trainer's batches go through it ([`crate::learned::data::cut_training_batch`]); validation
//! and inference never do.
//!
//! Where each op acts. Patches are cut from views normalised to zero mean and unit variance
//! ([`crate::learned::data::NormalizedImage`]). A gain or offset of a *whole* view is undone
//! exactly by that normalisation, in training and at test time alike, so it would teach the
//! network nothing; what the normalisation leaves are *local* differences between the views of
//! a tuple (vignetting, shading of non-Lambertian surfaces, uneven light, different response
//! curves). The ops therefore act on each cut patch, in this order:
//! - **blur** (optics): separable Gaussian of sigma σ_b over the W×W patch, kernel radius
//!   ⌈3σ_b⌉, half-sample symmetric borders (… x₁ x₀ | x₀ x₁ …). That border keeps the patch
//!   mean exactly; the outermost ~σ_b pixels see mirrored rather than true neighbours, which
//!   matters little for σ_b ≤ 3 (the validated limit). Linear, so raw or normalised is the same.
//! - **gamma** (camera response), the physical one, on the raw intensity: a patch value v goes
//!   back to the view's grey level r = v·σ + μ (0–255, the view's own normalisation), through
//!   the curve (r/255)^γ, and is normalised again with the mean and standard deviation the
//!   *whole view* would have after the same curve — what the network would see at test time
//!   from a camera with that response. Those statistics come from a histogram of the view
//!   ([`ViewLevels`], 256 grey levels, linear binning so the mean is exact): 256 powers per
//!   patch instead of a pass over the image, and γ = 1 is the identity up to rounding.
//! - **gain** g and **offset** o: v·g + o in normalised units (o in view standard deviations):
//!   local contrast and brightness changes.
//! - **noise** (sensor): v + s·N(0, 1), last, so the added noise has exactly the drawn sigma s.
//!
//! Gain and gamma are drawn log-uniformly in their ranges (so [0.8, 1.25] is symmetric about
//! 1), the other parameters uniformly.
//!
//! Determinism: the draws of the tuple at position i of the iteration-k batch come from a
//! ChaCha8 RNG seeded by (train seed, k, i) only ([`tuple_seed`]), so a batch's augmentation
//! does not depend on the thread count, and `--resume` replays it exactly. The geometric draws
//! have their own stream ([`Augmenter::shift_rng`]), so turning the shift on leaves every
//! photometric draw as it was.

use crate::gray_image::GrayImage;
use crate::learned::config::AugmentSection;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Grey levels of one view, as the gamma op needs them.
#[derive(Clone, Debug)]
pub struct ViewLevels {
    /// The view's normalisation: raw grey (0–255) = normalised · `std` + `mean`.
    pub mean: f64,
    pub std: f64,
    /// Share of the view's pixels at grey 0..=255, linearly binned (a pixel at 7.3 adds 0.7
    /// to bin 7 and 0.3 to bin 8), so Σ share·grey is the exact mean.
    histogram: Vec<f64>,
}

impl ViewLevels {
    /// The levels of `gray`, normalised with `mean` and `std` (`NormalizedImage`'s).
    pub fn new(gray: &GrayImage, mean: f64, std: f64) -> Self {
        let mut histogram = vec![0.0f64; 256];
        for &v in &gray.data {
            let g = (v as f64).clamp(0.0, 255.0);
            let f = (g.floor() as usize).min(254);
            let t = g - f as f64;
            histogram[f] += 1.0 - t;
            histogram[f + 1] += t;
        }
        let n = gray.data.len().max(1) as f64;
        histogram.iter_mut().for_each(|h| *h /= n);
        ViewLevels { mean, std, histogram }
    }

    /// Mean and normalisation divisor (0–1 units) of the view after the curve (r/255)^γ, by
    /// `NormalizedImage`'s rule (a flat view keeps the divisor 1 grey level).
    pub fn after_gamma(&self, gamma: f64) -> (f64, f64) {
        let (mut m1, mut m2) = (0.0f64, 0.0f64);
        for (i, h) in self.histogram.iter().enumerate() {
            if *h > 0.0 {
                let y = (i as f64 / 255.0).powf(gamma);
                m1 += h * y;
                m2 += h * y * y;
            }
        }
        let var = (m2 - m1 * m1).max(0.0);
        let div = if var * 255.0 * 255.0 > 1e-6 {
            var.sqrt()
        } else {
            1.0 / 255.0
        };
        (m1, div)
    }
}

/// The trainer's augmentation: the `[augment]` section and the run's seed.
#[derive(Clone, Copy, Debug)]
pub struct Augmenter<'a> {
    config: &'a AugmentSection,
    seed: u64,
}

impl<'a> Augmenter<'a> {
    /// Validates `config`; `seed` is the training seed.
    pub fn new(config: &'a AugmentSection, seed: u64) -> Result<Self, String> {
        config.validate()?;
        Ok(Augmenter { config, seed })
    }

    /// Whether any patch can change; when not, batches are cut without touching the RNG.
    pub fn is_active(&self) -> bool {
        self.config.is_active()
    }

    /// The RNG of the tuple at `position` in the batch of iteration `step`.
    pub fn tuple_rng(&self, step: u64, position: usize) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(tuple_seed(self.seed, step, position as u64))
    }

    /// The RNG of the geometric draws of the tuple at `position` in the batch of `step`.
    pub fn shift_rng(&self, step: u64, position: usize) -> ChaCha8Rng {
        const SHIFT_SALT: u64 = 0x5EED_C0DE_E91F_0017;
        ChaCha8Rng::seed_from_u64(tuple_seed(self.seed ^ SHIFT_SALT, step, position as u64))
    }

    /// Mirrors the whole tuple at `position` of `step`'s batch in place, left-right and/or
    /// up-down as its draws say (`patches`: [n, W, W] row-major, every patch the same way).
    /// Its own RNG stream, so adding the keys at probability 0 changes no other draw.
    pub fn mirror_tuple(&self, step: u64, position: usize, patches: &mut [f32], window: usize) {
        if !self.config.mirrors_tuples() {
            return;
        }
        const MIRROR_SALT: u64 = 0x0F11_9ED0_7A9B_E5A1;
        let mut rng = ChaCha8Rng::seed_from_u64(tuple_seed(self.seed ^ MIRROR_SALT, step, position as u64));
        let horizontal = fires(&mut rng, self.config.mirror_probability);
        let vertical = fires(&mut rng, self.config.vertical_mirror_probability);
        for patch in patches.chunks_exact_mut(window * window) {
            mirror_patch(patch, window, horizontal, vertical);
        }
    }

    /// Whether source patches can be cut off their epipolar line.
    pub fn shifts_sources(&self) -> bool {
        self.config.shifts_sources()
    }

    /// One source patch's move across its epipolar line, in source pixels and signed; 0 when
    /// the op does not fire for it.
    pub fn cross_epipolar_shift(&self, rng: &mut impl Rng) -> f64 {
        if !self.shifts_sources() || !fires(rng, self.config.cross_epipolar_shift_probability) {
            return 0.0;
        }
        let length = uniform(rng, self.config.cross_epipolar_shift);
        if rng.random::<bool>() { length } else { -length }
    }

    /// Augments one tuple in place: `patches` is [n, W, W] row-major (n = `levels.len()`),
    /// `levels[k]` belongs to the view of patch k.
    pub fn augment_tuple(
        &self,
        step: u64,
        position: usize,
        patches: &mut [f32],
        window: usize,
        levels: &[&ViewLevels],
    ) {
        if !self.is_active() {
            return;
        }
        let mut rng = self.tuple_rng(step, position);
        let ww = window * window;
        for (patch, view) in patches.chunks_exact_mut(ww).zip(levels) {
            augment_patch(self.config, &mut rng, patch, window, view);
        }
    }
}

/// SplitMix64 chain of (seed, step, position), salted apart from the sample order's seeds.
pub fn tuple_seed(seed: u64, step: u64, position: u64) -> u64 {
    fn mix(z: u64) -> u64 {
        let mut z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    mix(mix(mix(seed ^ 0xA5A5_0F0F_A061_2017) ^ step) ^ position)
}

/// Applies the enabled ops of `config` to one W×W patch (row-major) of the view `levels`, in
/// the module's order, drawing from `rng`. Does nothing when `config.enabled` is false.
pub fn augment_patch(
    config: &AugmentSection,
    rng: &mut impl Rng,
    patch: &mut [f32],
    window: usize,
    levels: &ViewLevels,
) {
    if !config.enabled {
        return;
    }
    if fires(rng, config.blur_probability) {
        let sigma = uniform(rng, config.blur_sigma);
        gaussian_blur(patch, window, sigma);
    }
    if fires(rng, config.gamma_probability) {
        let gamma = log_uniform(rng, config.gamma);
        apply_gamma(patch, levels, gamma);
    }
    if fires(rng, config.gain_probability) {
        let g = log_uniform(rng, config.gain) as f32;
        patch.iter_mut().for_each(|v| *v *= g);
    }
    if fires(rng, config.offset_probability) {
        let o = uniform(rng, config.offset) as f32;
        patch.iter_mut().for_each(|v| *v += o);
    }
    if fires(rng, config.noise_probability) {
        let sigma = uniform(rng, config.noise_sigma);
        add_noise(patch, sigma, rng);
    }
}

/// A W×W row-major patch mirrored in place: its columns reversed (`horizontal`), its rows
/// (`vertical`).
pub fn mirror_patch(patch: &mut [f32], window: usize, horizontal: bool, vertical: bool) {
    if horizontal {
        for row in patch.chunks_exact_mut(window) {
            row.reverse();
        }
    }
    if vertical {
        for y in 0..window / 2 {
            let (top, bottom) = patch.split_at_mut((window - 1 - y) * window);
            top[y * window..(y + 1) * window].swap_with_slice(&mut bottom[..window]);
        }
    }
}

fn fires(rng: &mut impl Rng, probability: f64) -> bool {
    probability > 0.0 && rng.random::<f64>() < probability
}

fn uniform(rng: &mut impl Rng, [lo, hi]: [f64; 2]) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

fn log_uniform(rng: &mut impl Rng, [lo, hi]: [f64; 2]) -> f64 {
    uniform(rng, [lo.ln(), hi.ln()]).exp()
}

/// The gamma curve on the raw intensity, renormalised with the view's statistics under the
/// same curve (see the module docs): v → ((r/255)^γ − μ_γ) / σ_γ with r = v·σ + μ.
pub fn apply_gamma(patch: &mut [f32], levels: &ViewLevels, gamma: f64) {
    let (mean, div) = levels.after_gamma(gamma);
    for v in patch.iter_mut() {
        let r = (*v as f64 * levels.std + levels.mean).clamp(0.0, 255.0);
        *v = (((r / 255.0).powf(gamma) - mean) / div) as f32;
    }
}

/// Adds N(0, sigma²) noise to every value (Box–Muller, both normals of each pair used).
pub fn add_noise(patch: &mut [f32], sigma: f64, rng: &mut impl Rng) {
    for pair in patch.chunks_mut(2) {
        let u1 = 1.0 - rng.random::<f64>(); // (0, 1]: ln stays finite
        let u2 = rng.random::<f64>();
        let r = sigma * (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        pair[0] += (r * c) as f32;
        if let Some(v) = pair.get_mut(1) {
            *v += (r * s) as f32;
        }
    }
}

/// Separable Gaussian blur of a W×W patch (row-major) with half-sample symmetric borders,
/// which keep the patch mean exactly (up to rounding). sigma ≤ 0 leaves the patch unchanged.
pub fn gaussian_blur(patch: &mut [f32], window: usize, sigma: f64) {
    if sigma <= 0.0 || window == 0 {
        return;
    }
    let radius = (3.0 * sigma).ceil() as isize;
    let mut kernel: Vec<f64> = (-radius..=radius)
        .map(|k| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    kernel.iter_mut().for_each(|w| *w /= total);
    // Half-sample symmetric reflection, for any radius: the signal repeats with period 2W.
    let n = window as isize;
    let reflect = |i: isize| {
        let m = i.rem_euclid(2 * n);
        (if m >= n { 2 * n - 1 - m } else { m }) as usize
    };
    let mut tmp = vec![0f32; patch.len()];
    // Rows: patch → tmp.
    for y in 0..window {
        let row = &patch[y * window..(y + 1) * window];
        for x in 0..window {
            let s: f64 = kernel
                .iter()
                .enumerate()
                .map(|(k, w)| w * row[reflect(x as isize + k as isize - radius)] as f64)
                .sum();
            tmp[y * window + x] = s as f32;
        }
    }
    // Columns: tmp → patch.
    for y in 0..window {
        for x in 0..window {
            let s: f64 = kernel
                .iter()
                .enumerate()
                .map(|(k, w)| w * tmp[reflect(y as isize + k as isize - radius) * window + x] as f64)
                .sum();
            patch[y * window + x] = s as f32;
        }
    }
}
