//! Training patches, cut by exactly the sweep's warp: every source pixel of a tuple is the
//! reference patch pixel mapped through [`PlaneHomography::at_depth`] at the sample's depth and
//! read with [`GrayImage::sample`] (bilinear, out-of-image = 0 after normalisation). The sweep's
//! tiles ([`crate::learned::inference`]) use the same [`NormalizedImage`] and the same pixel
//! convention, so the network sees the same function in training and at test time.
//!
//! Pixel convention: a W×W patch "at" (x, y) covers reference pixels x − W/2 + i, y − W/2 + j
//! (i, j = 0..W), i.e. (x, y) is the pixel right-below the patch centre. For integer (x, y) the
//! reference patch is read at pixel centres, exactly as an image tile is at test time.
//!
//! Training batches ([`cut_training_batch`]) then go through [`crate::learned::augment`] (off by
//! default); validation and inference see the patches exactly as cut.

use crate::camera::Camera;
use crate::gray_image::GrayImage;
use crate::learned::augment::{Augmenter, ViewLevels};
use crate::prep::SourceScale;
use crate::scene::{Scene, View};
use crate::sweep::homography::{PlaneHomography, apply};
use data_prep::sample::SampleSpec;
use rayon::prelude::*;
use std::collections::HashMap;

/// Default ε of [`NormalizedImage::local`], in grey levels (0–255): about the sensor noise of
/// the 8-bit images we hold, so texture below it is not blown up.
pub const LOCAL_NORM_EPSILON: f64 = 4.0;

/// How a network's input images are normalised (its config's `normalization_window` and
/// `normalization_epsilon`): window 0 is the global normalisation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputNorm {
    pub window: usize,
    /// ε of the local normalisation, grey levels.
    pub epsilon: f64,
}

impl InputNorm {
    /// Each image by its global mean and std (the paper's).
    pub const GLOBAL: InputNorm = InputNorm {
        window: 0,
        epsilon: LOCAL_NORM_EPSILON,
    };

    pub fn local(window: usize, epsilon: f64) -> Self {
        InputNorm { window, epsilon }
    }

    /// Checks the `normalization_window` / `normalization_epsilon` keys of a model config
    /// (the message names them).
    pub fn validate(&self) -> std::result::Result<(), String> {
        let eps = self.epsilon;
        if !(eps.is_finite() && eps > 0.0 && eps <= 255.0) {
            return Err(format!("normalization_epsilon = {eps} must be in (0, 255] grey levels"));
        }
        let nw = self.window;
        if nw != 0 && (nw.is_multiple_of(2) || nw > crate::limits::MAX_NORMALIZATION_WINDOW) {
            return Err(format!(
                "normalization_window = {nw} must be 0 (global) or odd and in 3..={}",
                crate::limits::MAX_NORMALIZATION_WINDOW
            ));
        }
        Ok(())
    }
}

/// A view's grey image shifted and scaled to zero mean and unit variance (globally, or per
/// neighbourhood with [`NormalizedImage::local`]). Per-image rather than per-patch statistics
/// keep the network fully convolutional at test time, while removing exposure and contrast
/// differences between datasets.
#[derive(Clone, Debug)]
pub struct NormalizedImage {
    pub image: GrayImage,
    /// The grey-level mean and divisor used: raw (0–255) = normalised · `std` + `mean`.
    pub mean: f64,
    pub std: f64,
}

impl NormalizedImage {
    pub fn new(gray: &GrayImage) -> Self {
        let n = gray.data.len().max(1) as f64;
        let mean = gray.data.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = gray.data.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        // A flat image keeps unit scale rather than blowing up noise.
        let inv = if var > 1e-6 { 1.0 / var.sqrt() } else { 1.0 };
        let data = gray.data.iter().map(|&v| ((v as f64 - mean) * inv) as f32).collect();
        NormalizedImage {
            image: GrayImage::from_vec(gray.width, gray.height, data),
            mean,
            std: 1.0 / inv,
        }
    }

    /// The input normalisation `norm` (a network config's): [`Self::new`] for window 0, else
    /// [`Self::local`]. Training and inference both come here.
    pub fn for_net(gray: &GrayImage, norm: InputNorm) -> Self {
        if norm.window == 0 {
            Self::new(gray)
        } else {
            Self::local(gray, norm.window, norm.epsilon)
        }
    }

    /// Local contrast normalisation: each pixel becomes (I − μ)/√(σ² + ε²) with μ, σ² over the
    /// `window`×`window` neighbourhood clipped to the image and ε = `epsilon` grey levels
    /// (default [`LOCAL_NORM_EPSILON`]), so a flat, noisy region reads ≈ 0 instead of amplified
    /// noise. `mean` and `std` keep the global statistics (the augmentation's levels refer to them).
    pub fn local(gray: &GrayImage, window: usize, epsilon: f64) -> Self {
        let global = Self::new(gray);
        let (w, h) = (gray.width, gray.height);
        let r = window / 2;
        // Integral images of I and I² (f64: 255² · 10⁶ pixels stays exact enough).
        let stride = w + 1;
        let mut s1 = vec![0f64; stride * (h + 1)];
        let mut s2 = vec![0f64; stride * (h + 1)];
        for y in 0..h {
            let (mut row1, mut row2) = (0f64, 0f64);
            for x in 0..w {
                let v = gray.data[y * w + x] as f64;
                row1 += v;
                row2 += v * v;
                s1[(y + 1) * stride + x + 1] = s1[y * stride + x + 1] + row1;
                s2[(y + 1) * stride + x + 1] = s2[y * stride + x + 1] + row2;
            }
        }
        let eps2 = epsilon * epsilon;
        let mut data = vec![0f32; w * h];
        data.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            for (x, out) in row.iter_mut().enumerate() {
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
                let n = ((y1 - y0) * (x1 - x0)) as f64;
                let rect =
                    |s: &[f64]| s[y1 * stride + x1] - s[y0 * stride + x1] - s[y1 * stride + x0] + s[y0 * stride + x0];
                let mean = rect(&s1) / n;
                let var = (rect(&s2) / n - mean * mean).max(0.0);
                *out = ((gray.data[y * w + x] as f64 - mean) / (var + eps2).sqrt()) as f32;
            }
        });
        NormalizedImage {
            image: GrayImage::from_vec(w, h, data),
            ..global
        }
    }

    /// Bilinear sample; 0 (the mean) outside the image, in training and inference alike.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> f32 {
        self.image.sample(x, y).unwrap_or(0.0)
    }
}

/// A scene with every view normalised once, ready to cut patches from.
pub struct PatchSource {
    pub scene: Scene,
    pub normalized: Vec<NormalizedImage>,
    /// Each view's grey levels, for the training augmentation's gamma.
    pub levels: Vec<ViewLevels>,
    /// Cameras that stand in for a source's when a sample of one reference cuts it, by
    /// (reference, source): the index's `fit_source_scales` factors ([`Self::with_source_scales`]).
    pub source_cameras: HashMap<(u16, u16), Camera>,
}

impl PatchSource {
    pub fn new(scene: Scene) -> Self {
        Self::with_normalization(scene, InputNorm::GLOBAL)
    }

    /// The scene normalised as a network with input normalisation `norm` reads it.
    pub fn with_normalization(scene: Scene, norm: InputNorm) -> Self {
        let normalized: Vec<NormalizedImage> = scene
            .views
            .par_iter()
            .map(|v| NormalizedImage::for_net(&v.image, norm))
            .collect();
        let levels = scene
            .views
            .par_iter()
            .zip(&normalized)
            .map(|(v, n)| ViewLevels::new(&v.image, n.mean, n.std))
            .collect();
        PatchSource {
            scene,
            normalized,
            levels,
            source_cameras: HashMap::new(),
        }
    }

    /// The scene with the index's fitted source baselines: a sample of `reference` then cuts
    /// `source` through [`SourceScale::camera`], as prep sampled it.
    pub fn with_source_scales(mut self, scales: &[SourceScale]) -> Self {
        self.source_cameras = scales
            .iter()
            .map(|s| ((s.reference, s.source), s.camera(&self.scene)))
            .collect();
        self
    }

    /// The camera source view `source` is cut through for a sample of `reference`.
    pub fn source_camera(&self, reference: u16, source: u16) -> &Camera {
        self.source_cameras
            .get(&(reference, source))
            .unwrap_or(&self.scene.views[source as usize].camera)
    }
}

/// Writes the `window`² reference-pixel grid starting at (x0, y0), warped by `h` (None =
/// identity, the reference itself), into `out` (row-major).
pub fn warp_window(
    image: &NormalizedImage,
    h: Option<&nalgebra::Matrix3<f64>>,
    x0: f64,
    y0: f64,
    width: usize,
    height: usize,
    out: &mut [f32],
) {
    for j in 0..height {
        for i in 0..width {
            let (x, y) = (x0 + i as f64, y0 + j as f64);
            let (u, v) = match h {
                Some(h) => apply(h, x, y),
                None => (x, y),
            };
            out[j * width + i] = image.sample(u, v);
        }
    }
}

/// The n = 1 + sources patches of one sample, [n, W, W] row-major, reference first.
pub fn cut_tuple(source: &PatchSource, spec: &SampleSpec, window: usize, out: &mut [f32]) {
    cut_tuple_shifted(source, spec, window, &mut || 0.0, out)
}

/// [`cut_tuple`] with source k's sampling grid moved by `shift()` source pixels (drawn once
/// per source, in order) across its epipolar line at the patch centre.
fn cut_tuple_shifted(
    source: &PatchSource,
    spec: &SampleSpec,
    window: usize,
    shift: &mut dyn FnMut() -> f64,
    out: &mut [f32],
) {
    let views = &source.scene.views;
    let r = spec.reference as usize;
    let half = (window / 2) as f64;
    let (x0, y0) = (spec.x as f64 - half, spec.y as f64 - half);
    let ww = window * window;
    warp_window(&source.normalized[r], None, x0, y0, window, window, &mut out[..ww]);
    for (k, &s) in spec.sources().iter().enumerate() {
        let plane = PlaneHomography::new(&views[r].camera, source.source_camera(spec.reference, s));
        let mut h = plane.at_depth(spec.depth as f64);
        let length = shift();
        if length != 0.0 {
            h = across_epipolar_line(&plane, &h, spec, length) * h;
        }
        let o = (k + 1) * ww;
        warp_window(
            &source.normalized[s as usize],
            Some(&h),
            x0,
            y0,
            window,
            window,
            &mut out[o..o + ww],
        );
    }
}

/// The source-image translation by `length` pixels across the epipolar line through the
/// sample's centre (the line its centre moves along as the depth changes), as a matrix to
/// pre-multiply the plane homography `at_depth` (`plane` at the sample's depth) with. Identity
/// where the line is degenerate (a source that does not move with depth).
fn across_epipolar_line(
    plane: &PlaneHomography,
    at_depth: &nalgebra::Matrix3<f64>,
    spec: &SampleSpec,
    length: f64,
) -> nalgebra::Matrix3<f64> {
    let (cx, cy) = (spec.x as f64, spec.y as f64);
    let (u0, v0) = apply(at_depth, cx, cy);
    let (u1, v1) = apply(&plane.at_depth(spec.depth as f64 * 0.99), cx, cy);
    let (dx, dy) = (u1 - u0, v1 - v0);
    let norm = dx.hypot(dy);
    if norm.is_nan() || norm <= 1e-9 {
        return nalgebra::Matrix3::identity();
    }
    // The line's normal, (−dy, dx)/|d|.
    let (tx, ty) = (-dy / norm * length, dx / norm * length);
    nalgebra::Matrix3::new(1.0, 0.0, tx, 0.0, 1.0, ty, 0.0, 0.0, 1.0)
}

/// A batch of tuples as one flat buffer [B, n, W, W] plus labels; all samples must have the
/// same number of views.
pub struct PatchBatch {
    pub patches: Vec<f32>,
    pub labels: Vec<u8>,
    pub batch: usize,
    pub views: usize,
    pub window: usize,
}

/// Cuts a batch in parallel. `scenes[spec.scene]` holds the images each sample refers to.
pub fn cut_batch(scenes: &[PatchSource], specs: &[SampleSpec], window: usize) -> PatchBatch {
    cut(scenes, specs, window, None)
}

/// [`cut_batch`] for the training batch of iteration `step`: every tuple then goes through
/// the `[augment]` ops, seeded by (train seed, `step`, position in the batch). With
/// augmentation off the batch is bit-identical to [`cut_batch`]'s.
pub fn cut_training_batch(
    scenes: &[PatchSource],
    specs: &[SampleSpec],
    window: usize,
    augmenter: &Augmenter,
    step: u64,
) -> PatchBatch {
    cut_training_groups(scenes, specs, window, augmenter, step, 1)
}

/// [`cut_training_batch`] for a batch of groups of `group` consecutive tuples
/// ([`ranking_group`]): every tuple of a group gets the same augmentation draws (the draws of
/// the group's position), so a group shows one set of images at several depths, as the sweep
/// does. `group` = 1 is [`cut_training_batch`].
pub fn cut_training_groups(
    scenes: &[PatchSource],
    specs: &[SampleSpec],
    window: usize,
    augmenter: &Augmenter,
    step: u64,
    group: usize,
) -> PatchBatch {
    cut(
        scenes,
        specs,
        window,
        augmenter.is_active().then_some((augmenter, step, group.max(1))),
    )
}

/// The group of the positive `spec` for `[train.ranking]`: `spec` itself, then one negative
/// per offset δ, at the depth where the source that moves most sees the reference pixel δ
/// pixels along its epipolar line from the ground truth (− nearer, + farther; to first order
/// the parallax is linear in inverse depth, which is what the sweep's planes are uniform in).
pub fn ranking_group(source: &PatchSource, spec: &SampleSpec, offsets: &[f64], out: &mut Vec<SampleSpec>) {
    let views = &source.scene.views;
    let r = spec.reference as usize;
    let (x, y, z) = (spec.x as f64, spec.y as f64, spec.depth as f64);
    let rho = 1.0 / z;
    let step = rho * 1e-3;
    // Source pixels per unit of inverse depth, in the source that moves most.
    let rate = spec
        .sources()
        .iter()
        .map(|&s| {
            let plane = PlaneHomography::new(&views[r].camera, source.source_camera(spec.reference, s));
            let (u0, v0) = apply(&plane.at_depth(z), x, y);
            let (u1, v1) = apply(&plane.at_depth(1.0 / (rho + step)), x, y);
            (u1 - u0).hypot(v1 - v0) / step
        })
        .filter(|r| r.is_finite())
        .fold(0.0, f64::max);
    out.push(*spec);
    for &d in offsets {
        // A source that does not move with depth: 1 % of inverse depth per "pixel".
        let rho_d = if rate > 0.0 {
            rho - d / rate
        } else {
            rho * (1.0 - 0.01 * d)
        };
        out.push(SampleSpec {
            label: 0,
            // A far offset past infinity becomes the plane 20× farther.
            depth: (1.0 / rho_d.max(rho * 0.05)) as f32,
            ..*spec
        });
    }
}

fn cut(
    scenes: &[PatchSource],
    specs: &[SampleSpec],
    window: usize,
    augment: Option<(&Augmenter, u64, usize)>,
) -> PatchBatch {
    let views = specs.first().map(|s| 1 + s.source_count as usize).unwrap_or(1);
    let per = views * window * window;
    let mut patches = vec![0f32; specs.len() * per];
    patches
        .par_chunks_mut(per)
        .zip(specs.par_iter())
        .enumerate()
        .for_each(|(position, (out, spec))| {
            let source = &scenes[spec.scene as usize];
            match augment {
                Some((augmenter, step, group)) if augmenter.shifts_sources() => {
                    let mut rng = augmenter.shift_rng(step, position / group);
                    cut_tuple_shifted(
                        source,
                        spec,
                        window,
                        &mut || augmenter.cross_epipolar_shift(&mut rng),
                        out,
                    )
                }
                _ => cut_tuple(source, spec, window, out),
            }
            if let Some((augmenter, step, group)) = augment {
                let levels: Vec<&ViewLevels> = std::iter::once(spec.reference)
                    .chain(spec.sources().iter().copied())
                    .map(|v| &source.levels[v as usize])
                    .collect();
                augmenter.augment_tuple(step, position / group, out, window, &levels);
                // A ranking group's tuples are one pixel at several depths: mirrored alike.
                augmenter.mirror_tuple(step, position / group, out, window);
            }
        });
    PatchBatch {
        patches,
        labels: specs.iter().map(|s| s.label).collect(),
        batch: specs.len(),
        views,
        window,
    }
}

/// Checks that a sample refers to existing scenes and views (a stale or foreign index gives a
/// clear message rather than an out-of-bounds panic).
pub fn check_sample(scenes: &[PatchSource], spec: &SampleSpec) -> Result<(), String> {
    let scene = scenes
        .get(spec.scene as usize)
        .ok_or_else(|| format!("sample names scene {} but {} are configured", spec.scene, scenes.len()))?;
    let n = scene.scene.views.len();
    let bad = |v: u16| v as usize >= n;
    if bad(spec.reference) || spec.sources().iter().any(|&s| bad(s)) || spec.source_count == 0 {
        return Err(format!(
            "sample names views {} / {:?} of scene '{}', which has {n}",
            spec.reference,
            spec.sources(),
            scene.scene.name
        ));
    }
    if !(spec.x.is_finite() && spec.y.is_finite() && spec.depth.is_finite() && spec.depth > 0.0) {
        return Err(format!("sample has a non-finite pixel or depth: {spec:?}"));
    }
    Ok(())
}

/// Convenience for tests and tools: the reference view of a sample.
pub fn reference_view<'a>(scenes: &'a [PatchSource], spec: &SampleSpec) -> &'a View {
    &scenes[spec.scene as usize].scene.views[spec.reference as usize]
}
