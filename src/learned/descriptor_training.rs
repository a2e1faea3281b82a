//! Training the learned descriptor ([`crate::learned::descriptor`]) with `mpsim train` on a
//! config with a `[descriptor]` section: the same prep tuples, data order, augmentation,
//! optimiser, validation, checkpoints and curves as the multi-patch network (the loop is
//! [`crate::learned::training::run_training`]); only the loss differs.
//!
//! A tuple (reference patch + n − 1 source patches cut at one depth, [`crate::learned::data::cut_tuple`])
//! gives n − 1 pairs (reference, source), all with the tuple's label: matching at the GT depth,
//! non-matching at a negative depth. Each patch's descriptor is computed once (the reference's
//! serves all its pairs), and the contrastive margin loss (Hadsell et al. 2006) of the pairs'
//! distances d is averaged: d² for a matching pair, max(0, m − d)² for a non-matching one.
//! The logged accuracy is that of the threshold m/2. After training, [`Trainee::report`]
//! prints the share of validation (positive, negative) pairs — same reference pixel, same
//! source, GT depth against a wrong one — whose true depth is the nearer: what the sweep's
//! winner-take-all needs.

use crate::error::{Error, Result};
use crate::learned::backend::to_vec;
use crate::learned::config::{DescriptorSection, TrainingConfig};
use crate::learned::curves::CurveLabels;
use crate::learned::data::{InputNorm, PatchBatch, cut_batch};
use crate::learned::descriptor::{DescriptorNet, DescriptorNetConfig, load_descriptor, save_descriptor};
use crate::learned::training::{BatchStep, SampleSet, Trainee, model_device};
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::activation::relu;
use std::path::Path;

/// Added to d² under the square root of a non-matching pair's distance (finite gradient at 0).
const DISTANCE_EPSILON: f64 = 1e-8;

/// The descriptor of `[descriptor]` and its margin.
pub struct DescriptorTrainee {
    pub net: DescriptorNetConfig,
    pub margin: f64,
}

impl DescriptorTrainee {
    pub fn new(section: &DescriptorSection, window: usize) -> Result<Self> {
        Ok(DescriptorTrainee {
            net: section.net_config(window).map_err(Error::config)?,
            margin: section.margin,
        })
    }
}

/// Squared distances [B, n − 1] between each tuple's reference descriptor and its sources'.
pub fn pair_squared_distances(model: &DescriptorNet, batch: &PatchBatch, device: &Device) -> Tensor<2> {
    let (b, n, w) = (batch.batch, batch.views, batch.window);
    let x = Tensor::<4>::from_data(TensorData::new(batch.patches.clone(), [b * n, 1, w, w]), device); // [B·n, 1, W, W]
    let d = model.forward(x); // [B·n, D]
    let dim = d.dims()[1];
    let d = d.reshape([b, n, dim]); // [B, n, D]
    let reference = d.clone().narrow(1, 0, 1); // [B, 1, D]
    let sources = d.narrow(1, 1, n - 1); // [B, n−1, D]
    (sources - reference).powi_scalar(2).sum_dim(2).reshape([b, n - 1]) // [B, n−1]
}

/// Mean contrastive loss (shape [1]) of squared distances [B, m] whose rows carry `labels`.
pub fn contrastive_loss(squared: Tensor<2>, labels: &[u8], margin: f64, device: &Device) -> Tensor<1> {
    let b = labels.len();
    let y: Vec<f32> = labels.iter().map(|&l| l as f32).collect();
    let y = Tensor::<2>::from_data(TensorData::new(y, [b, 1]), device); // [B, 1]
    let d = squared.clone().add_scalar(DISTANCE_EPSILON).sqrt(); // [B, m]
    let pull = squared * y.clone(); // [B, m]: matching pairs, d²
    let push = relu(d.neg().add_scalar(margin)).powi_scalar(2) * y.neg().add_scalar(1.0); // [B, m]: max(0, m − d)²
    (pull + push).mean() // [1]
}

/// Share of pairs classified right by the threshold `margin`/2 on the distance.
pub fn threshold_accuracy(squared: &[f32], labels: &[u8], margin: f64) -> f64 {
    let per = squared.len() / labels.len().max(1);
    let t = (margin / 2.0).powi(2) as f32;
    let hits = squared
        .chunks(per.max(1))
        .zip(labels)
        .map(|(row, &l)| row.iter().filter(|&&d2| (d2 < t) == (l == 1)).count())
        .sum::<usize>();
    hits as f64 / squared.len().max(1) as f64
}

impl Trainee for DescriptorTrainee {
    type Model = DescriptorNet;

    fn initial(&self, cfg: &TrainingConfig, device: &Device) -> Result<DescriptorNet> {
        let Some(from) = &cfg.train.init_from else {
            return Ok(self.net.init(device));
        };
        let (model, from_cfg) = load_descriptor(from, device)?;
        if from_cfg != self.net {
            return Err(Error::invalid(
                from,
                format!(
                    "[train] init_from: this descriptor's architecture ({from_cfg:?}) differs from the config's [descriptor] ({:?})",
                    self.net
                ),
            ));
        }
        eprintln!("weights initialised from {}", from.display());
        Ok(model)
    }

    fn fresh(&self, device: &Device) -> DescriptorNet {
        self.net.init(device)
    }

    fn input_norm(&self) -> InputNorm {
        self.net.input_norm()
    }

    fn batch_step(&self, model: &DescriptorNet, batch: &PatchBatch, device: &Device) -> Result<BatchStep> {
        let squared = pair_squared_distances(model, batch, device);
        let acc = threshold_accuracy(&to_vec(squared.clone())?, &batch.labels, self.margin);
        let loss = contrastive_loss(squared, &batch.labels, self.margin, device);
        BatchStep::new(loss, acc, |loss| GradientsParams::from_grads(loss.backward(), model))
    }

    fn evaluate(
        &self,
        model: &DescriptorNet,
        set: &SampleSet,
        samples: usize,
        batch: usize,
        window: usize,
    ) -> Result<(f64, f64)> {
        let n = (samples as u64).min(set.len()).max(1);
        let indices: Vec<u64> = (0..n).map(|i| i * set.len() / n).collect();
        let device = model_device(model);
        let (mut loss_sum, mut hits) = (0.0f64, 0.0f64);
        for chunk in indices.chunks(batch.max(1)) {
            let b = cut_batch(&set.scenes, &set.specs(chunk)?, window);
            let squared = pair_squared_distances(model, &b, &device);
            hits += threshold_accuracy(&to_vec(squared.clone())?, &b.labels, self.margin) * chunk.len() as f64;
            let loss = contrastive_loss(squared, &b.labels, self.margin, &device);
            loss_sum += to_vec(loss)?[0] as f64 * chunk.len() as f64;
        }
        Ok((loss_sum / n as f64, hits / n as f64))
    }

    fn save_model(&self, path: &Path, model: &DescriptorNet) -> Result<()> {
        save_descriptor(path, model, &self.net)
    }

    fn curve_labels(&self) -> CurveLabels {
        CurveLabels::CONTRASTIVE
    }

    fn report(&self, model: &DescriptorNet, val: &SampleSet, cfg: &TrainingConfig) -> Result<Option<String>> {
        let (right, total) = pair_ranking(model, val, cfg.train.validation_samples / 2, cfg.data.window)?;
        Ok(Some(format!(
            "validation ranking: the GT depth is the nearer in {:.1} % of {total} (positive, negative) source pairs",
            100.0 * right as f64 / total.max(1) as f64
        )))
    }
}

/// Over up to `pairs` evenly spread (positive, negative) record pairs of `set` (records 2k and
/// 2k + 1: same reference pixel and sources, GT depth and a negative depth), how many
/// (reference, source) comparisons put the positive nearer, and how many were made.
pub fn pair_ranking(model: &DescriptorNet, set: &SampleSet, pairs: usize, window: usize) -> Result<(usize, usize)> {
    let available = set.len() / 2;
    let n = (pairs as u64).min(available).max(1);
    let device = model_device(model);
    let (mut right, mut total) = (0usize, 0usize);
    let ks: Vec<u64> = (0..n).map(|i| i * available / n).collect();
    for chunk in ks.chunks(256) {
        let indices: Vec<u64> = chunk.iter().flat_map(|&k| [2 * k, 2 * k + 1]).collect();
        let specs = set.specs(&indices)?;
        let b = cut_batch(&set.scenes, &specs, window);
        let squared = to_vec(pair_squared_distances(model, &b, &device))?;
        let per = b.views - 1;
        for (i, pair) in specs.chunks_exact(2).enumerate() {
            let (p, q) = (&pair[0], &pair[1]);
            if !(p.label == 1 && q.label == 0 && p.x == q.x && p.y == q.y && p.reference == q.reference) {
                continue; // not a prep pair (an index written otherwise)
            }
            for s in 0..per {
                right += (squared[2 * i * per + s] < squared[(2 * i + 1) * per + s]) as usize;
                total += 1;
            }
        }
    }
    Ok((right, total))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contrastive_loss_and_threshold_accuracy() {
        let device = Device::flex();
        // Two tuples of two pairs: a positive at distances 0.1, 0.3 and a negative at 0.2, 1.5.
        let squared = Tensor::<2>::from_data(TensorData::new(vec![0.01f32, 0.09, 0.04, 2.25], [2, 2]), &device);
        let loss = to_vec(contrastive_loss(squared, &[1, 0], 1.0, &device)).unwrap()[0];
        let want = (0.01 + 0.09 + 0.8f32 * 0.8 + 0.0) / 4.0;
        assert!((loss - want).abs() < 1e-5, "{loss} vs {want}");
        // Threshold 0.5: positives at 0.1, 0.3 right, negative at 0.2 wrong, at 1.5 right.
        assert_eq!(threshold_accuracy(&[0.01, 0.09, 0.04, 2.25], &[1, 0], 1.0), 0.75);
    }
}
