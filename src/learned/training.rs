//! The trainer: a custom loop (burn's `Learner` needs the `train` feature, which does not build
//! here) over the sample index. Softmax cross-entropy on (dissimilar, similar) logits, SGD with
//! momentum and a step learning-rate schedule, validation on held-out scenes, atomic
//! checkpoints, exact `--resume`, a CSV log and a curve image in the run folder.
//!
//! Data order: epoch e visits the training index in a permutation seeded by (seed, e); the
//! iteration-k batch is records k·B .. (k+1)·B of that endless stream. The checkpoint's step
//! therefore fixes the data position exactly, and a resumed run sees the same batches the
//! uninterrupted run would have.

use crate::error::{Error, Result};
use crate::learned::augment::Augmenter;
use crate::learned::backend::to_vec;
use crate::learned::checkpoint::{self, LogRow, TrainState};
use crate::learned::config::{Optimizer, RankingSection, TrainSection, TrainingConfig};
use crate::learned::curves::{CurveLabels, write_curves_labelled, write_log_csv};
use crate::learned::data::{
    InputNorm, PatchBatch, PatchSource, check_sample, cut_batch, cut_training_groups, ranking_group,
};
use crate::learned::model::{MultiPatchNet, MultiPatchNetConfig, TrainBackward};
use crate::prep::{IndexMetadata, TRAIN_INDEX, VAL_INDEX, ensure_index};
use burn::module::Module;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::momentum::MomentumConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, SgdConfig};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use data_prep::index::IndexReader;
use data_prep::sample::SampleSpec;
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How `train` runs (the config says what is trained).
#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub run_dir: PathBuf,
    /// Continue from the newest checkpoint in `run_dir` (fresh start if there is none).
    pub resume: bool,
    /// Show the progress bar (it also hides itself when stderr is not a terminal).
    pub progress: bool,
    /// Stop after this many iterations of this invocation (tests; a "killed" run).
    pub stop_after: Option<u64>,
}

/// What a finished (or stopped) run reports.
#[derive(Clone, Debug)]
pub struct TrainReport {
    pub steps: u64,
    pub model_path: PathBuf,
    pub log: Vec<LogRow>,
}

impl TrainReport {
    /// The validation rows (step, loss, accuracy).
    pub fn validations(&self) -> Vec<(u64, f64, f64)> {
        self.log
            .iter()
            .filter(|r| r.val_loss.is_finite())
            .map(|r| (r.step, r.val_loss, r.val_accuracy))
            .collect()
    }
}

/// A sample index opened with the scenes its records refer to.
pub struct SampleSet {
    pub reader: IndexReader,
    pub scenes: Vec<PatchSource>,
    pub path: PathBuf,
}

impl SampleSet {
    /// Opens `path` and loads the scenes of `entries`, checking that the index was made for them;
    /// their images are normalised as a network with input normalisation `norm` reads them.
    pub fn open(path: &Path, entries: &[crate::learned::config::SceneEntry], norm: InputNorm) -> Result<SampleSet> {
        let reader = IndexReader::open(path).map_err(|e| Error::invalid(path, e.to_string()))?;
        if reader.is_empty() {
            return Err(Error::invalid(path, "sample index is empty"));
        }
        // The index names its scenes in record order; they must be the config's, since the
        // records index them by position.
        let meta = IndexMetadata::from_index(path, &reader)?;
        if meta.scenes.len() != entries.len()
            || meta
                .scenes
                .iter()
                .zip(entries)
                .any(|(a, b)| a.path != b.path || a.scale != b.scale)
        {
            return Err(Error::invalid(
                path,
                "index was sampled for other scenes than the config names; delete it to resample",
            ));
        }
        let scenes = meta
            .scenes
            .iter()
            .map(|s| {
                crate::readers::load_scene(&s.path, Some(&s.format)).map(|sc| {
                    PatchSource::with_normalization(sc.scaled(s.scale), norm).with_source_scales(&s.source_scales)
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(SampleSet {
            reader,
            scenes,
            path: path.to_path_buf(),
        })
    }

    pub fn len(&self) -> u64 {
        self.reader.len()
    }

    pub fn is_empty(&self) -> bool {
        self.reader.is_empty()
    }

    /// Reads and checks the records `indices`.
    pub fn specs(&self, indices: &[u64]) -> Result<Vec<SampleSpec>> {
        indices
            .iter()
            .map(|&i| {
                let s = self
                    .reader
                    .get(i)
                    .map_err(|e| Error::invalid(&self.path, e.to_string()))?;
                check_sample(&self.scenes, &s).map_err(|m| Error::invalid(&self.path, format!("record {i}: {m}")))?;
                Ok(s)
            })
            .collect()
    }
}

/// The endless shuffled stream of training record indices.
struct SampleOrder {
    len: u64,
    seed: u64,
    epoch: u64,
    perm: Vec<u64>,
}

impl SampleOrder {
    fn new(len: u64, seed: u64) -> Self {
        SampleOrder {
            len,
            seed,
            epoch: u64::MAX,
            perm: Vec::new(),
        }
    }

    fn at(&mut self, cursor: u64) -> u64 {
        let epoch = cursor / self.len;
        if epoch != self.epoch {
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ epoch.wrapping_mul(0x9e37_79b9_7f4a_7c15));
            self.perm = (0..self.len).collect();
            self.perm.shuffle(&mut rng);
            self.epoch = epoch;
        }
        self.perm[(cursor % self.len) as usize]
    }

    fn batch(&mut self, step: u64, size: usize) -> Vec<u64> {
        let start = step * size as u64;
        (0..size as u64).map(|i| self.at(start + i)).collect()
    }
}

/// Patches [B, n, W, W] and one-hot targets [B, 2] on `device`.
pub fn batch_tensors(batch: &PatchBatch, device: &Device) -> (Tensor<4>, Tensor<2>) {
    let (b, n, w) = (batch.batch, batch.views, batch.window);
    let x = Tensor::from_data(TensorData::new(batch.patches.clone(), [b, n, w, w]), device);
    let onehot: Vec<f32> = batch
        .labels
        .iter()
        .flat_map(|&l| if l == 1 { [0.0, 1.0] } else { [1.0, 0.0] })
        .collect();
    (x, Tensor::from_data(TensorData::new(onehot, [b, 2]), device))
}

/// Mean softmax cross-entropy (shape `[1]`) and the logits (`[B, 2]`) of a batch.
pub fn loss_and_logits(model: &MultiPatchNet, x: Tensor<4>, target: Tensor<2>) -> (Tensor<1>, Tensor<2>) {
    let (loss, logits, _) = train_loss(model, x, target);
    (loss, logits)
}

/// [`loss_and_logits`] and the backward that turns the loss into parameter gradients
/// ([`TrainBackward::gradients`]).
pub fn train_loss(model: &MultiPatchNet, x: Tensor<4>, target: Tensor<2>) -> (Tensor<1>, Tensor<2>, TrainBackward) {
    let (logits, backward) = model.forward_train(x); // [B, 2]
    let loss = (log_softmax(logits.clone(), 1) * target).sum_dim(1).mean().neg(); // [1]
    (loss, logits, backward)
}

/// `[train.ranking]`'s loss of a batch of groups of `group` tuples (positive first; logits
/// `[G·P, 2]`, one-hot targets `[G·P, 2]`): the softmax cross-entropy over each group's
/// similarity margins z₁ − z₀ with the positive as the target, plus `binary_weight` × the
/// per-tuple cross-entropy with positives and negatives weighted to balance. Shape `[1]`.
pub fn ranking_loss(logits: Tensor<2>, target: Tensor<2>, group: usize, binary_weight: f64) -> Tensor<1> {
    let [b, _] = logits.dims();
    let g = b / group;
    let margin = (logits.clone().narrow(1, 1, 1) - logits.clone().narrow(1, 0, 1)).reshape([g, group]); // [G, P]
    let rank = log_softmax(margin, 1).narrow(1, 0, 1).mean().neg(); // [1]
    let per_tuple = (log_softmax(logits, 1) * target).sum_dim(1).reshape([g, group]); // [G, P] log-likelihoods
    let positives = per_tuple.clone().narrow(1, 0, 1).mean(); // [1]
    let negatives = per_tuple.narrow(1, 1, group - 1).mean(); // [1]
    rank - (positives + negatives) * (0.5 * binary_weight)
}

/// Mean of the positives' and the negatives' accuracy (the batch is not balanced).
pub fn balanced_accuracy(logits: &[f32], labels: &[u8]) -> f64 {
    let mut hits = [0usize; 2];
    let mut counts = [0usize; 2];
    for (i, &l) in labels.iter().enumerate() {
        let c = (l == 1) as usize;
        counts[c] += 1;
        hits[c] += ((logits[2 * i + 1] > logits[2 * i]) == (l == 1)) as usize;
    }
    let rate = |c: usize| hits[c] as f64 / counts[c].max(1) as f64;
    0.5 * (rate(0) + rate(1))
}

/// The tuples of one iteration from its records `ids` of the shuffled stream: the records
/// themselves or, with `[train.ranking]`, one group per positive among them (as many as fit
/// in the batch).
fn batch_specs(set: &SampleSet, ids: &[u64], t: &TrainSection) -> Result<Vec<SampleSpec>> {
    let specs = set.specs(ids)?;
    let Some(r) = &t.ranking else {
        return Ok(specs);
    };
    let groups = t.batch_size / r.group();
    let mut out = Vec::with_capacity(groups * r.group());
    for spec in specs.iter().filter(|s| s.label == 1).take(groups) {
        ranking_group(&set.scenes[spec.scene as usize], spec, &r.offsets, &mut out);
    }
    Ok(out)
}

/// One training batch through a model: its mean loss, its accuracy and, when the loss is
/// finite, the loss's gradients with respect to the parameters (a diverged step is not taken).
pub struct BatchStep {
    pub loss: f64,
    pub accuracy: f64,
    pub grads: Option<GradientsParams>,
}

impl BatchStep {
    /// From a loss on the autodiff graph, its accuracy and how to take its gradients.
    pub fn new(loss: Tensor<1>, accuracy: f64, gradients: impl FnOnce(Tensor<1>) -> GradientsParams) -> Result<Self> {
        let value = to_vec(loss.clone())?[0] as f64;
        Ok(BatchStep {
            loss: value,
            accuracy,
            grads: value.is_finite().then(|| gradients(loss)),
        })
    }
}

/// Fraction of samples whose larger logit is the label.
pub fn accuracy(logits: &[f32], labels: &[u8]) -> f64 {
    let hits = labels
        .iter()
        .enumerate()
        .filter(|&(i, &l)| (logits[2 * i + 1] > logits[2 * i]) == (l == 1))
        .count();
    hits as f64 / labels.len().max(1) as f64
}

/// Mean loss and accuracy of `model` over a fixed, evenly spread subset of `set`.
pub fn evaluate(
    model: &MultiPatchNet,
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
        let (x, t) = batch_tensors(&b, &device);
        let (loss, logits) = loss_and_logits(model, x, t);
        loss_sum += to_vec(loss)?[0] as f64 * chunk.len() as f64;
        hits += accuracy(&to_vec(logits)?, &b.labels) * chunk.len() as f64;
    }
    Ok((loss_sum / n as f64, hits / n as f64))
}

/// The device a model's parameters live on (Flex when it has none).
pub(crate) fn model_device<M: Module>(model: &M) -> Device {
    model.devices().into_iter().next().unwrap_or_else(Device::flex)
}

fn optimizer(cfg: &TrainingConfig) -> ModuleOptimizer {
    let t = &cfg.train;
    let decay = (t.weight_decay > 0.0).then_some(WeightDecayConfig {
        penalty: t.weight_decay as f32,
    });
    if t.optimizer == Optimizer::Adam {
        return AdamConfig::new().with_weight_decay(decay).init();
    }
    let mut sgd = SgdConfig::new();
    if t.momentum > 0.0 {
        sgd = sgd.with_momentum(Some(MomentumConfig {
            momentum: t.momentum,
            dampening: 0.0,
            nesterov: false,
        }));
    }
    sgd.with_weight_decay(decay).init()
}

/// The run folder's copy of the config; a resumed run must agree on data and model.
/// `log.csv` and `curves.png` of the run so far (rewritten whole: both are small).
fn write_run_logs(run_dir: &Path, log: &[LogRow], batch_size: usize, name: &str, labels: CurveLabels) -> Result<()> {
    write_log_csv(&run_dir.join("log.csv"), log)?;
    write_curves_labelled(&run_dir.join("curves.png"), log, batch_size, name, labels)
}

fn check_or_write_run_config(cfg: &TrainingConfig, run_dir: &Path, resume: bool) -> Result<()> {
    let path = run_dir.join("config.json");
    let now = serde_json::to_value(cfg).map_err(|e| Error::config(e.to_string()))?;
    if resume && path.is_file() {
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let old: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| Error::parse(&path, e.line(), e.to_string()))?;
        for section in ["data", "model", "descriptor"] {
            if old.get(section) != now.get(section) {
                return Err(Error::invalid(
                    &path,
                    format!(
                        "the config's [{section}] section changed since this run started; --resume needs the same data and model"
                    ),
                ));
            }
        }
    }
    let text = serde_json::to_string_pretty(&now).map_err(|e| Error::config(e.to_string()))?;
    crate::io::atomic::write_bytes_atomic(&path, text.as_bytes())
}

/// What [`train`]'s loop trains: the multi-patch network ([`MultiPatchTrainee`]) or the
/// learned descriptor ([`crate::learned::descriptor_training::DescriptorTrainee`]). Everything
/// else — prep, the data order and prefetch, augmentation, the optimiser and its schedule,
/// validation, `log.csv`/`curves.png`, checkpoints and exact `--resume` — is shared.
pub trait Trainee {
    type Model: Module;
    /// The untrained model on `device`, or `[train] init_from`'s weights (architecture checked).
    fn initial(&self, cfg: &TrainingConfig, device: &Device) -> Result<Self::Model>;
    /// A fresh model to load a checkpoint into.
    fn fresh(&self, device: &Device) -> Self::Model;
    /// The input normalisation of the model's patches.
    fn input_norm(&self) -> InputNorm;
    /// One batch's loss, accuracy and gradients.
    fn batch_step(&self, model: &Self::Model, batch: &PatchBatch, device: &Device) -> Result<BatchStep>;
    /// Mean loss and accuracy over `samples` evenly spread records of `set`.
    fn evaluate(
        &self,
        model: &Self::Model,
        set: &SampleSet,
        samples: usize,
        batch: usize,
        window: usize,
    ) -> Result<(f64, f64)>;
    /// Writes `path` (weights) and `model.json` beside it.
    fn save_model(&self, path: &Path, model: &Self::Model) -> Result<()>;
    /// What the curves' y axes measure.
    fn curve_labels(&self) -> CurveLabels {
        CurveLabels::CROSS_ENTROPY
    }
    /// A closing line about the trained model on the validation set, printed after training
    /// (None: nothing beyond the log).
    fn report(&self, _model: &Self::Model, _val: &SampleSet, _cfg: &TrainingConfig) -> Result<Option<String>> {
        Ok(None)
    }
}

/// The multi-patch similarity network of `[model]`: softmax cross-entropy on its two logits.
pub struct MultiPatchTrainee {
    pub net: MultiPatchNetConfig,
    /// `[train.ranking]` (None: the paper's per-tuple loss).
    pub ranking: Option<RankingSection>,
}

impl Trainee for MultiPatchTrainee {
    type Model = MultiPatchNet;

    fn initial(&self, cfg: &TrainingConfig, device: &Device) -> Result<MultiPatchNet> {
        let Some(from) = &cfg.train.init_from else {
            return Ok(self.net.init(device));
        };
        let (init, from_cfg) = checkpoint::load_model(from, device)?;
        let same = |c: &MultiPatchNetConfig| serde_json::to_value(c).ok();
        if same(&from_cfg) == same(&self.net) {
            eprintln!("weights initialised from {}", from.display());
            return Ok(init);
        }
        if from_cfg.branch.kernel < self.net.branch.kernel {
            // A larger branch kernel with everything else equal: grow the trained one (same
            // scores on the central window; see MultiPatchNet::grown_to_kernel, which checks
            // that nothing else differs).
            let grown = init.grown_to_kernel(&from_cfg, &self.net, device).map_err(|why| {
                Error::invalid(
                    from,
                    format!(
                        "[train] init_from: cannot grow its kernel {} to the config's {}: {why}",
                        from_cfg.branch.kernel, self.net.branch.kernel
                    ),
                )
            })?;
            eprintln!(
                "weights initialised from {} with its branch kernels grown {} → {} (zero-padded)",
                from.display(),
                from_cfg.branch.kernel,
                self.net.branch.kernel
            );
            return Ok(grown);
        }
        Err(Error::invalid(
            from,
            format!(
                "[train] init_from: this model's architecture differs from the config's [model] ({} vs {} parameters; model.json beside it says which)",
                from_cfg.parameter_count(),
                self.net.parameter_count()
            ),
        ))
    }

    fn fresh(&self, device: &Device) -> MultiPatchNet {
        self.net.init(device)
    }

    fn input_norm(&self) -> InputNorm {
        self.net.input_norm()
    }

    fn batch_step(&self, model: &MultiPatchNet, batch: &PatchBatch, device: &Device) -> Result<BatchStep> {
        let (x, target) = batch_tensors(batch, device);
        let Some(r) = &self.ranking else {
            let (loss, logits, backward) = train_loss(model, x, target);
            let acc = accuracy(&to_vec(logits)?, &batch.labels);
            return BatchStep::new(loss, acc, |loss| backward.gradients(loss, model));
        };
        let (logits, backward) = model.forward_train(x); // [G·P, 2]
        let loss = ranking_loss(logits.clone(), target, r.group(), r.binary_weight); // [1]
        let acc = balanced_accuracy(&to_vec(logits)?, &batch.labels);
        BatchStep::new(loss, acc, |loss| backward.gradients(loss, model))
    }

    fn evaluate(
        &self,
        model: &MultiPatchNet,
        set: &SampleSet,
        samples: usize,
        batch: usize,
        window: usize,
    ) -> Result<(f64, f64)> {
        evaluate(model, set, samples, batch, window)
    }

    fn save_model(&self, path: &Path, model: &MultiPatchNet) -> Result<()> {
        checkpoint::save_model(path, model, &self.net)
    }

    fn curve_labels(&self) -> CurveLabels {
        match self.ranking {
            Some(_) => CurveLabels::RANKING,
            None => CurveLabels::CROSS_ENTROPY,
        }
    }
}

/// Trains the model of `cfg` (`[descriptor]` when present, else the multi-patch network of
/// `[model]`) in `opts.run_dir`; writes `model.bpk` + `model.json` there.
pub fn train(cfg: &TrainingConfig, opts: &TrainOptions) -> Result<TrainReport> {
    match &cfg.descriptor {
        Some(section) => run_training(
            cfg,
            opts,
            &crate::learned::descriptor_training::DescriptorTrainee::new(section, cfg.data.window)?,
        ),
        None => {
            let net = cfg
                .model
                .net_config(cfg.data.views, cfg.data.window)
                .map_err(Error::config)?;
            run_training(
                cfg,
                opts,
                &MultiPatchTrainee {
                    net,
                    ranking: cfg.train.ranking.clone(),
                },
            )
        }
    }
}

/// The training loop for any [`Trainee`].
pub fn run_training<T: Trainee>(cfg: &TrainingConfig, opts: &TrainOptions, trainee: &T) -> Result<TrainReport> {
    let run_dir = &opts.run_dir;
    std::fs::create_dir_all(run_dir).map_err(|e| Error::io(run_dir, e))?;
    let existing = checkpoint::list_checkpoints(run_dir)?;
    if !opts.resume && !existing.is_empty() {
        return Err(Error::invalid(
            run_dir,
            "run folder already holds checkpoints; pass --resume to continue it or choose another --run-dir",
        ));
    }
    check_or_write_run_config(cfg, run_dir, opts.resume)?;
    let t = &cfg.train;
    let window = cfg.data.window;

    // Samples come from `mpsim prep` (GT cloud, Katz visibility, balanced pairs); it runs here
    // when the indices are missing or were made from another [data] section.
    let index_dir = cfg.data.index_dir.clone().unwrap_or_else(|| run_dir.to_path_buf());
    if let crate::prep::IndexStatus::Prepared(summary) = ensure_index(cfg, &cfg.source, &index_dir)? {
        eprintln!("{}", summary.table().to_markdown());
    }
    let train_idx = index_dir.join(TRAIN_INDEX);
    let val_idx = (!cfg.data.validation.is_empty()).then(|| index_dir.join(VAL_INDEX));
    let train_set = SampleSet::open(&train_idx, &cfg.data.expanded_scenes()?, trainee.input_norm())?;
    let val_set = match &val_idx {
        Some(p) => Some(SampleSet::open(p, &cfg.data.validation, trainee.input_norm())?),
        None => None,
    };

    let device = t.backend.training_device()?;
    device.seed(t.seed);
    let mut model = trainee.initial(cfg, &device)?;
    let mut optim = optimizer(cfg);
    let mut state = TrainState {
        step: 0,
        order_seed: t.seed,
        batch_size: t.batch_size,
        log: Vec::new(),
    };
    // The newest checkpoint that loads and verifies; unusable newer ones (a truncated or
    // corrupt write) are named in a warning and skipped.
    if opts.resume
        && let Some(r) = checkpoint::load_newest_valid(&existing, || (trainee.fresh(&device), optimizer(cfg)))?
    {
        if r.state.batch_size != t.batch_size {
            return Err(Error::invalid(
                &r.dir,
                format!(
                    "checkpoint was trained with batch_size {}, config says {}",
                    r.state.batch_size, t.batch_size
                ),
            ));
        }
        (model, optim, state) = (r.model, r.optim, r.state);
        eprintln!(
            "resuming {} at iteration {} ({})",
            run_dir.display(),
            state.step,
            r.dir.display()
        );
    }

    eprintln!(
        "training '{}' on {}: {} training / {} validation tuples, {} parameters, {} iterations of {} → {}",
        cfg.name,
        t.backend,
        train_set.len(),
        val_set.as_ref().map_or(0, |v| v.len()),
        model.num_params(),
        t.iterations,
        t.batch_size,
        run_dir.display()
    );
    let mut order = SampleOrder::new(train_set.len(), state.order_seed);
    let end = match opts.stop_after {
        Some(n) => (state.step + n).min(t.iterations),
        None => t.iterations,
    };
    let bar = if opts.progress {
        ProgressBar::new(t.iterations)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(state.step);

    // The untrained network's validation anchors the curves at chance level.
    if state.step == 0
        && let Some(vs) = &val_set
    {
        let (loss, acc) = trainee.evaluate(&model.valid(), vs, t.validation_samples, t.batch_size, window)?;
        state.log.push(LogRow {
            step: 0,
            learning_rate: t.learning_rate,
            train_loss: f64::NAN,
            train_accuracy: f64::NAN,
            val_loss: loss,
            val_accuracy: acc,
            samples_per_second: f64::NAN,
        });
    }
    let (mut win_loss, mut win_acc, mut win_n) = (0.0f64, 0.0f64, 0u64);
    let mut win_start = Instant::now();
    let mut last_val = (f64::NAN, f64::NAN);
    // The next batch is cut on the rayon pool while the network trains on the current one,
    // augmented (when [augment] is on) as a function of (run seed, step, position) only.
    let augmenter = Augmenter::new(&cfg.augment, state.order_seed).map_err(Error::config)?;
    let group = t.ranking.as_ref().map_or(1, RankingSection::group);
    let mut next = (state.step < end)
        .then(|| {
            batch_specs(&train_set, &order.batch(state.step, t.batch_size), t)
                .map(|s| cut_training_groups(&train_set.scenes, &s, window, &augmenter, state.step, group))
        })
        .transpose()?;
    while state.step < end {
        let step = state.step;
        let lr = t.learning_rate_at(step);
        let batch = next.take().ok_or_else(|| Error::config("internal: no batch"))?;
        let next_ids = (step + 1 < end).then(|| order.batch(step + 1, t.batch_size));
        // The step runs on this thread while the next batch is cut on the pool beside it (not
        // rayon::join, which would move the step onto a pool worker): the step's large buffers
        // then come from this thread's malloc arena, which keeps them for the next step instead
        // of returning them to the system (see `MultiPatchNet::forward_train`).
        let mut train_step = || -> Result<(T::Model, f64, f64)> {
            let step = trainee.batch_step(&model, &batch, &device)?;
            match step.grads {
                Some(grads) => Ok((optim.step(lr, model.clone(), grads), step.loss, step.accuracy)),
                None => Ok((model.clone(), step.loss, step.accuracy)),
            }
        };
        let mut prefetched = None;
        let trained = rayon::in_place_scope(|scope| {
            scope.spawn(|_| {
                prefetched = Some(
                    next_ids
                        .map(|ids| {
                            let specs = batch_specs(&train_set, &ids, t)?;
                            Ok(cut_training_groups(
                                &train_set.scenes,
                                &specs,
                                window,
                                &augmenter,
                                step + 1,
                                group,
                            ))
                        })
                        .transpose(),
                );
            });
            train_step()
        });
        let prefetched = prefetched.ok_or_else(|| Error::config("internal: no prefetched batch"))?;
        let (m, loss_value, acc) = trained?;
        if !loss_value.is_finite() {
            bar.abandon();
            let last = checkpoint::list_checkpoints(run_dir)?.last().map(|c| c.0);
            return Err(Error::config(format!(
                "training diverged: the loss is {loss_value} at iteration {step} (learning rate {lr:e}); \
                 {} — lower [train] learning_rate and restart",
                match last {
                    Some(s) => format!("the last good checkpoint is iteration {s}"),
                    None => "no checkpoint was written yet".into(),
                }
            )));
        }
        model = m;
        next = prefetched?;
        state.step += 1;
        win_loss += loss_value;
        win_acc += acc;
        win_n += 1;
        bar.inc(1);

        let done = state.step == end;
        let validate = val_set.is_some() && (state.step.is_multiple_of(t.validate_every) || state.step == t.iterations);
        if validate && let Some(vs) = &val_set {
            let valid = model.valid();
            last_val = trainee.evaluate(&valid, vs, t.validation_samples, t.batch_size, window)?;
            bar.println(format!(
                "iteration {}: validation loss {:.4}, accuracy {:.1} %",
                state.step,
                last_val.0,
                100.0 * last_val.1
            ));
        }
        if state.step.is_multiple_of(t.log_every) || validate || done {
            let secs = win_start.elapsed().as_secs_f64().max(1e-9);
            let row = LogRow {
                step: state.step,
                learning_rate: lr,
                train_loss: win_loss / win_n as f64,
                train_accuracy: win_acc / win_n as f64,
                val_loss: if validate { last_val.0 } else { f64::NAN },
                val_accuracy: if validate { last_val.1 } else { f64::NAN },
                samples_per_second: (win_n as usize * t.batch_size) as f64 / secs,
            };
            bar.set_message(format!(
                "loss {:.4} acc {:.1}% lr {:.1e} {:.0} samples/s | val {:.4} {:.1}%",
                row.train_loss,
                100.0 * row.train_accuracy,
                lr,
                row.samples_per_second,
                last_val.0,
                100.0 * last_val.1
            ));
            state.log.push(row);
            write_run_logs(run_dir, &state.log, t.batch_size, &cfg.name, trainee.curve_labels())?;
            (win_loss, win_acc, win_n) = (0.0, 0.0, 0);
            win_start = Instant::now();
        }
        if state.step.is_multiple_of(t.checkpoint_every) || done {
            checkpoint::save_checkpoint(run_dir, &model, &optim, &state, t.keep_checkpoints)?;
            // The run folder always holds the newest weights as a usable model, so a long run
            // can be evaluated (`--model DIR/model.bpk`) while it trains.
            trainee.save_model(&run_dir.join("model.bpk"), &model.valid())?;
        }
    }
    bar.finish();
    let model_path = run_dir.join("model.bpk");
    trainee.save_model(&model_path, &model.valid())?;
    write_run_logs(run_dir, &state.log, t.batch_size, &cfg.name, trainee.curve_labels())?;
    if let Some(vs) = &val_set
        && let Some(line) = trainee.report(&model.valid(), vs, cfg)?
    {
        eprintln!("{line}");
    }
    Ok(TrainReport {
        steps: state.step,
        model_path,
        log: state.log,
    })
}
