//! Ensemble training (paper §IV-C; reference §2.5).
//!
//! For every range bin k and member m a bootstrap subset of bin k's samples (a fraction
//! ρ_boot drawn without replacement, seed + m, as the reference's 80/20 split) trains head
//! (k, m); the rest is that member's validation set. Class weights γ = N / (G · n_c) come from
//! the member's own subset (a class it never sees gets γ = 0 instead of the reference's crash,
//! and is reported). The loss of a batch is Σ weight · γ · cross-entropy over every
//! (sample, member) pair in the members' subsets, divided by the number of such pairs — the
//! reference's per-member batch mean, pooled. The shared backbone learns from all members.
//! Early stopping: the pooled validation loss is checked after every epoch; training stops
//! after `patience` epochs without improvement and the best weights are restored.

use std::time::Instant;

use candle_core::{D, Device, Tensor, Var};
use candle_nn::Optimizer;
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

pub use fitam_runtime::card::{
    ClassWeighting, EpochStats, OptimizerConfig, TrainConfig, TrainReport, ValidationSplit,
};
use fitam_runtime::model::{
    BackboneKind, ConvLayer, ModelError, ModelSpec, Network, SpecError, append_slices,
};

use crate::dataset::{Dataset, Sample};
use crate::drivelog::DriveLog;

/// Why training failed ([`train`], [`train_frozen`], [`FrozenBackbone`]).
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A field of the training configuration is out of range.
    #[error(transparent)]
    Config(#[from] fitam_runtime::card::TrainConfigError),
    /// [`FrozenBackbone::from_model`] was given a model whose backbone is not patchify.
    #[error(
        "training configuration: from_model takes a patchify model; load a ResNet-18 with FrozenBackbone::resnet18"
    )]
    NotPatchify,
    /// A sample refers to a frame the drive log does not have.
    #[error("dataset: sample refers to frame {frame} but the drive log has {frames}")]
    MissingFrame {
        /// The sample's frame index.
        frame: u32,
        /// Frames in the log.
        frames: usize,
    },
    /// A sample's slice does not fit its frame (another height, or past the right edge).
    #[error(
        "dataset: sample at frame {frame} column {column} does not fit the {width} × {height} frame"
    )]
    SliceOutside {
        /// The sample's frame index.
        frame: u32,
        /// The slice's first column.
        column: u32,
        /// Frame columns.
        width: u32,
        /// Frame rows.
        height: u32,
    },
    /// A bin has fewer than 2 samples (one to train, one to validate).
    #[error(
        "dataset: bin {bin} has {samples} samples; each bin needs at least 2 (one to train, one to validate)"
    )]
    TooFewSamples {
        /// Range bin.
        bin: usize,
        /// Its samples.
        samples: usize,
    },
    /// A bin has no training or no validation samples once the held-out frames are set
    /// apart ([`fitam_runtime::ValidationSplit`]).
    #[error(
        "dataset: bin {bin} has {train} training and {validation} validation samples after holding out whole frames of {frames}; it needs both (a longer drive, or another validation split)"
    )]
    EmptySplit {
        /// Range bin.
        bin: usize,
        /// Its samples in training frames.
        train: usize,
        /// Its samples in held-out frames.
        validation: usize,
        /// Frames in the dataset.
        frames: usize,
    },
    /// The validation loss became NaN or infinite.
    #[error(
        "training diverged: validation loss became {loss} at epoch {epoch}; lower optimizer.lr"
    )]
    Diverged {
        /// The loss.
        loss: f64,
        /// The epoch.
        epoch: usize,
    },
    /// Model or candle error.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The frozen DINOv2 backbone could not be loaded.
    #[error(transparent)]
    Dinov2(Box<fitam_runtime::dinov2::Dinov2Error>),
}

impl From<fitam_runtime::dinov2::Dinov2Error> for TrainError {
    fn from(e: fitam_runtime::dinov2::Dinov2Error) -> Self {
        TrainError::Dinov2(Box::new(e))
    }
}

impl From<SpecError> for TrainError {
    fn from(e: SpecError) -> Self {
        TrainError::Model(e.into())
    }
}

impl From<candle_core::Error> for TrainError {
    fn from(e: candle_core::Error) -> Self {
        TrainError::Model(ModelError::Candle(e))
    }
}

/// Labelled samples as the epoch loop sees them: a sample trains one bin's heads with one
/// class label and a loss weight (`frame` and `column` only matter to `logits_of`).
pub(crate) struct Labelled<'a> {
    /// The samples.
    pub samples: &'a [Sample],
    /// Range bins B.
    pub bins: usize,
    /// Classes G.
    pub classes: usize,
}

impl<'a> From<&'a Dataset> for Labelled<'a> {
    fn from(ds: &'a Dataset) -> Self {
        Self {
            samples: &ds.samples,
            bins: ds.bins,
            classes: ds.classes,
        }
    }
}

/// Per-sample membership and loss factors.
pub(crate) struct Plan {
    /// `inbag[s · M + m]`: sample s trains member m.
    pub inbag: Vec<bool>,
    /// `validation[s]`: sample s is of a held-out frame and validates every member (and
    /// trains none).
    pub validation: Vec<bool>,
    /// γ\[bin\]\[member\]\[class\].
    gamma: Vec<Vec<Vec<f32>>>,
}

/// Trains an ensemble on `ds` (whose frames come from `log`); returns its spec, its weights
/// (the best epoch's) and a report. `progress` shows progress bars.
pub fn train(
    ds: &Dataset,
    log: &DriveLog,
    cfg: &TrainConfig,
    progress: bool,
) -> Result<(ModelSpec, Vec<Tensor>, TrainReport), TrainError> {
    let started = Instant::now();
    let samples_per_bin = check_inputs(ds, log, cfg)?;
    let spec = spec_of(ds, cfg, cfg.layers.clone(), BackboneKind::Patchify)?;
    let plan = make_plan(&ds.into(), cfg)?;

    let device = Device::Cpu;
    let vars: Vec<Var> = spec
        .init(cfg.seed, &device)?
        .into_iter()
        .map(|(_, t)| Var::from_tensor(&t))
        .collect::<Result<_, _>>()?;
    let logits_of = |tensors: &[Tensor], chunk: &[usize]| -> Result<Tensor, TrainError> {
        let net = Network::new(&spec, tensors)?;
        let samples: Vec<Sample> = chunk.iter().map(|&s| ds.samples[s]).collect();
        let x = batch_input(ds, log, &samples, &device)?;
        Ok(net.head_logits(&net.features(&x)?)?)
    };
    let fitted = fit(&ds.into(), cfg, &plan, vars, &logits_of, progress)?;
    let (weights, report) = fitted.into_report(cfg, samples_per_bin, plan, started);
    Ok((spec, weights, report))
}

/// Checks the configuration and the dataset, and derives the model's shape.
fn check_inputs(ds: &Dataset, log: &DriveLog, cfg: &TrainConfig) -> Result<Vec<usize>, TrainError> {
    cfg.validate()?;
    for s in &ds.samples {
        let f = log
            .frames
            .get(s.frame as usize)
            .ok_or(TrainError::MissingFrame {
                frame: s.frame,
                frames: log.frames.len(),
            })?;
        if f.image.height != ds.image_height || s.column + ds.slice_px > f.image.width {
            return Err(TrainError::SliceOutside {
                frame: s.frame,
                column: s.column,
                width: f.image.width,
                height: f.image.height,
            });
        }
    }
    let samples_per_bin: Vec<usize> = (0..ds.bins).map(|k| ds.bin_samples(k).count()).collect();
    if let Some(k) = samples_per_bin.iter().position(|&n| n < 2) {
        return Err(TrainError::TooFewSamples {
            bin: k,
            samples: samples_per_bin[k],
        });
    }
    Ok(samples_per_bin)
}

fn missing_classes(plan: &Plan) -> Vec<(usize, usize, usize)> {
    let mut missing = Vec::new();
    for (k, per_member) in plan.gamma.iter().enumerate() {
        for (m, g) in per_member.iter().enumerate() {
            for (c, &w) in g.iter().enumerate() {
                if w == 0.0 {
                    missing.push((k, m, c));
                }
            }
        }
    }
    missing
}

/// Batch logits \[n, B, M, G\] from the current tensors and the batch's sample indices.
pub(crate) type LogitsOf<'a> = dyn Fn(&[Tensor], &[usize]) -> Result<Tensor, TrainError> + 'a;

pub(crate) struct Fitted {
    pub weights: Vec<Tensor>,
    pub history: Vec<EpochStats>,
    pub best_epoch: usize,
    pub best_val_loss: f64,
}

impl Fitted {
    /// The best weights and the training record.
    pub(crate) fn into_report(
        self,
        cfg: &TrainConfig,
        samples_per_bin: Vec<usize>,
        plan: Plan,
        started: Instant,
    ) -> (Vec<Tensor>, TrainReport) {
        let report = TrainReport {
            config: cfg.clone(),
            samples_per_bin,
            history: self.history,
            best_epoch: self.best_epoch,
            best_val_loss: self.best_val_loss,
            missing_classes: missing_classes(&plan),
            class_weights: plan.gamma,
            seconds: started.elapsed().as_secs_f64(),
        };
        (self.weights, report)
    }
}

/// The epoch loop shared by joint and frozen-backbone training: `logits_of(current
/// tensors, sample indices)` gives the batch's logits \[n, B, M, G\].
pub(crate) fn fit(
    ds: &Labelled<'_>,
    cfg: &TrainConfig,
    plan: &Plan,
    vars: Vec<Var>,
    logits_of: &LogitsOf<'_>,
    progress: bool,
) -> Result<Fitted, TrainError> {
    let device = Device::Cpu;
    let mut opt = Opt::new(&cfg.optimizer, vars.clone())?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5eed);
    let mut order: Vec<usize> = (0..ds.samples.len()).collect();
    let mut history = Vec::new();
    let mut best: Option<(f64, usize, Vec<Tensor>)> = None;
    let mut since_best = 0;
    let batches = ds.samples.len().div_ceil(cfg.batch_size);
    let bar = if progress {
        let b = ProgressBar::new((batches * cfg.max_epochs) as u64);
        b.set_style(
            ProgressStyle::with_template(
                "training {bar:30} {pos}/{len} batches  {msg}  [{elapsed_precise} < {eta}]",
            )
            .expect("valid template"),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    for epoch in 1..=cfg.max_epochs {
        let t0 = Instant::now();
        order.shuffle(&mut rng);
        let mut train_sum = 0.0;
        let mut train_n = 0usize;
        for chunk in order.chunks(cfg.batch_size) {
            let tensors: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
            let logits = logits_of(&tensors, chunk)?;
            let (sum, count) = weighted_nll_sum(&logits, ds, plan, chunk, true, &device)?;
            bar.inc(1);
            if count == 0 {
                continue;
            }
            let loss = (sum / count as f64)?;
            opt.backward_step(&loss)?;
            train_sum += loss.to_scalar::<f32>()? as f64;
            train_n += 1;
        }
        let tensors: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().detach()).collect();
        let (mut sum, mut count) = (0.0f64, 0usize);
        let all: Vec<usize> = (0..ds.samples.len()).collect();
        for chunk in all.chunks(cfg.batch_size) {
            let logits = logits_of(&tensors, chunk)?;
            let (s, c) = weighted_nll_sum(&logits, ds, plan, chunk, false, &device)?;
            sum += s.to_scalar::<f32>()? as f64;
            count += c;
        }
        let val = sum / count.max(1) as f64;
        let stats = EpochStats {
            epoch,
            train_loss: train_sum / train_n.max(1) as f64,
            val_loss: val,
            seconds: t0.elapsed().as_secs_f64(),
        };
        bar.set_message(format!(
            "epoch {epoch}: train {:.4} val {:.4}",
            stats.train_loss, stats.val_loss
        ));
        history.push(stats);
        if !val.is_finite() {
            return Err(TrainError::Diverged { loss: val, epoch });
        }
        if best.as_ref().is_none_or(|(b, _, _)| val < *b) {
            let snapshot = tensors
                .iter()
                .map(|t| t.copy())
                .collect::<Result<Vec<_>, _>>()?;
            best = Some((val, epoch, snapshot));
            since_best = 0;
        } else {
            since_best += 1;
            if since_best >= cfg.patience {
                break;
            }
        }
    }
    bar.finish_and_clear();
    let (best_val_loss, best_epoch, weights) = best.expect("at least one epoch ran");
    Ok(Fitted {
        weights,
        history,
        best_epoch,
        best_val_loss,
    })
}

pub(crate) fn make_plan(ds: &Labelled<'_>, cfg: &TrainConfig) -> Result<Plan, TrainError> {
    let m_count = cfg.members;
    let frames = ds
        .samples
        .iter()
        .map(|s| s.frame as usize + 1)
        .max()
        .unwrap_or(0);
    let held_out = cfg.validation.held_out(frames);
    let validation: Vec<bool> = ds
        .samples
        .iter()
        .map(|s| held_out[s.frame as usize])
        .collect();
    let mut inbag = vec![false; ds.samples.len() * m_count];
    let mut gamma = vec![vec![vec![0.0f32; ds.classes]; m_count]; ds.bins];
    for (k, gamma_k) in gamma.iter_mut().enumerate() {
        let in_bin = |s: &usize| ds.samples[*s].bin as usize == k;
        let idx: Vec<usize> = (0..ds.samples.len())
            .filter(|s| in_bin(s) && !validation[*s])
            .collect();
        let held = (0..ds.samples.len())
            .filter(|s| in_bin(s) && validation[*s])
            .count();
        if idx.is_empty() || held == 0 {
            return Err(TrainError::EmptySplit {
                bin: k,
                train: idx.len(),
                validation: held,
                frames,
            });
        }
        let n_train =
            ((idx.len() as f32 * cfg.bootstrap_fraction).round() as usize).clamp(1, idx.len());
        for m in 0..m_count {
            // The reference seeds each member's split with 42 + m.
            let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed + m as u64 + 1000 * k as u64);
            let mut shuffled = idx.clone();
            shuffled.shuffle(&mut rng);
            let mut counts = vec![0usize; ds.classes];
            for &s in &shuffled[..n_train] {
                inbag[s * m_count + m] = true;
                counts[ds.samples[s].label as usize] += 1;
            }
            for c in 0..ds.classes {
                if counts[c] > 0 {
                    gamma_k[m][c] = match cfg.class_weighting {
                        ClassWeighting::Balanced => {
                            n_train as f32 / (ds.classes as f32 * counts[c] as f32)
                        }
                        ClassWeighting::None => 1.0,
                    };
                }
            }
        }
    }
    Ok(Plan {
        inbag,
        validation,
        gamma,
    })
}

/// Input tensor of a batch of samples.
fn batch_input(
    ds: &Dataset,
    log: &DriveLog,
    samples: &[Sample],
    device: &Device,
) -> Result<Tensor, ModelError> {
    let mut data =
        Vec::with_capacity(samples.len() * 3 * ds.image_height as usize * ds.slice_px as usize);
    for s in samples {
        append_slices(
            &log.frames[s.frame as usize].image,
            &[s.column],
            ds.slice_px,
            &mut data,
        )?;
    }
    Ok(Tensor::from_vec(
        data,
        (
            samples.len(),
            ds.image_height as usize,
            ds.slice_px as usize,
            3,
        ),
        device,
    )?)
}

/// Σ weight · γ · cross-entropy over the batch's (sample, member) pairs in the members'
/// training subsets (`train`) or validation sets, and the number of such pairs.
fn weighted_nll_sum(
    logits: &Tensor,
    ds: &Labelled<'_>,
    plan: &Plan,
    chunk: &[usize],
    train: bool,
    device: &Device,
) -> Result<(Tensor, usize), TrainError> {
    let (n, b, m, g) = logits.dims4()?;
    let mut mask = vec![0f32; n * b * m];
    let mut onehot = vec![0f32; n * g];
    let mut count = 0;
    for (i, &si) in chunk.iter().enumerate() {
        let s = ds.samples[si];
        let k = s.bin as usize;
        onehot[i * g + s.label as usize] = 1.0;
        for mm in 0..m {
            let used = if train {
                plan.inbag[si * m + mm]
            } else {
                plan.validation[si]
            };
            if used {
                mask[(i * b + k) * m + mm] = s.weight * plan.gamma[k][mm][s.label as usize];
                count += 1;
            }
        }
    }
    let logp = candle_nn::ops::log_softmax(logits, D::Minus1)?;
    let onehot = Tensor::from_vec(onehot, (n, 1, 1, g), device)?;
    let nll = logp.broadcast_mul(&onehot)?.sum(D::Minus1)?.neg()?;
    let mask = Tensor::from_vec(mask, (n, b, m), device)?;
    Ok(((nll * mask)?.sum_all()?, count))
}

enum Opt {
    Sgd(candle_nn::SGD),
    AdamW(candle_nn::AdamW),
}

impl Opt {
    fn new(cfg: &OptimizerConfig, vars: Vec<Var>) -> Result<Self, candle_core::Error> {
        Ok(match *cfg {
            OptimizerConfig::Sgd { lr } => Opt::Sgd(candle_nn::SGD::new(vars, lr)?),
            OptimizerConfig::AdamW { lr, weight_decay } => Opt::AdamW(candle_nn::AdamW::new(
                vars,
                candle_nn::ParamsAdamW {
                    lr,
                    weight_decay,
                    ..Default::default()
                },
            )?),
        })
    }

    fn backward_step(&mut self, loss: &Tensor) -> Result<(), candle_core::Error> {
        match self {
            Opt::Sgd(o) => o.backward_step(loss),
            Opt::AdamW(o) => o.backward_step(loss),
        }
    }
}

/// A frozen feature extractor: the paper's real-robot path (DINOv2 features, cached), here a
/// torchvision ResNet-18, a DINOv2 ViT or the patchify backbone of a model trained before.
pub enum FrozenBackbone {
    /// The convolutions of a patchify model.
    Patchify {
        /// Its layers.
        layers: Vec<ConvLayer>,
        /// Its convolution tensors, in [`ModelSpec::tensor_shapes`] order.
        tensors: Vec<Tensor>,
    },
    /// A ResNet-18 (see [`fitam_runtime::model::load_resnet18`]).
    ResNet18 {
        /// The network.
        net: fitam_runtime::resnet::ResNet18,
        /// Its tensors, named for saving.
        tensors: Vec<(String, Tensor)>,
    },
    /// A DINOv2 ViT (see [`fitam_runtime::dinov2`]); its weights stay in their file.
    Dinov2 {
        /// The network.
        net: fitam_runtime::dinov2::Dinov2,
        /// The weights file and its hash, for the model card.
        record: fitam_runtime::dinov2::Dinov2Backbone,
    },
}

impl FrozenBackbone {
    /// The backbone of a trained patchify model.
    pub fn from_model(model: &fitam_runtime::FarFieldModel) -> Result<Self, TrainError> {
        let spec = &model.card().spec;
        if spec.backbone != BackboneKind::Patchify {
            return Err(TrainError::NotPatchify);
        }
        let n = model.tensors().len() - 2;
        Ok(FrozenBackbone::Patchify {
            layers: spec.layers.clone(),
            tensors: model.tensors()[..n].to_vec(),
        })
    }

    /// A torchvision ResNet-18 state dict in a safetensors file (tensor names under `prefix`).
    pub fn resnet18(path: &std::path::Path, prefix: &str) -> Result<Self, TrainError> {
        let (net, tensors) = fitam_runtime::model::load_resnet18(path, prefix, &Device::Cpu)?;
        Ok(FrozenBackbone::ResNet18 { net, tensors })
    }

    /// A DINOv2 ViT from a safetensors file in the Hugging Face `Dinov2Model` layout (`heads`:
    /// see [`fitam_runtime::dinov2::Dinov2Config::infer`]).
    pub fn dinov2(
        path: &std::path::Path,
        heads: Option<usize>,
        feature: fitam_runtime::dinov2::Dinov2Feature,
    ) -> Result<Self, TrainError> {
        let (record, net) = fitam_runtime::dinov2::Dinov2Backbone::load(path, heads, feature)?;
        Ok(FrozenBackbone::Dinov2 { net, record })
    }

    fn kind(&self) -> BackboneKind {
        match self {
            FrozenBackbone::Patchify { .. } => BackboneKind::Patchify,
            FrozenBackbone::ResNet18 { .. } => BackboneKind::ResNet18,
            FrozenBackbone::Dinov2 { net, .. } => BackboneKind::Dinov2 {
                features: net.feature_dim(),
            },
        }
    }
}

/// Trains the heads of an ensemble on a frozen backbone whose features of every sample are
/// computed once and cached (the paper's DINOv2 path; reference `extract_features_from_dataset`
/// and `LinearModel`). Subsets, class weights, loss and early stopping are as in [`train`];
/// `cfg.layers` is ignored. Returns the model (backbone and trained heads) and the report.
pub fn train_frozen(
    ds: &Dataset,
    log: &DriveLog,
    cfg: &TrainConfig,
    backbone: FrozenBackbone,
    card: impl FnOnce(ModelSpec) -> fitam_runtime::ModelCard,
    progress: bool,
) -> Result<(fitam_runtime::FarFieldModel, TrainReport), TrainError> {
    let started = Instant::now();
    let samples_per_bin = check_inputs(ds, log, cfg)?;
    let layers = match &backbone {
        FrozenBackbone::Patchify { layers, .. } => layers.clone(),
        FrozenBackbone::ResNet18 { .. } | FrozenBackbone::Dinov2 { .. } => Vec::new(),
    };
    let spec = spec_of(ds, cfg, layers, backbone.kind())?;
    let device = Device::Cpu;
    // Cache the features of every sample.
    let all: Vec<usize> = (0..ds.samples.len()).collect();
    let mut chunks = Vec::new();
    for chunk in all.chunks(cfg.batch_size) {
        let samples: Vec<Sample> = chunk.iter().map(|&s| ds.samples[s]).collect();
        let x = batch_input(ds, log, &samples, &device)?;
        let f = match &backbone {
            FrozenBackbone::Patchify { tensors, .. } => {
                let mut t = tensors.clone();
                t.extend(head_init(&spec, 0, &device)?);
                Network::new(&spec, &t)?.features(&x)?
            }
            FrozenBackbone::ResNet18 { net, .. } => {
                Network::with_resnet(&spec, &head_init(&spec, 0, &device)?, net)?.features(&x)?
            }
            FrozenBackbone::Dinov2 { net, .. } => {
                Network::with_dinov2(&spec, &head_init(&spec, 0, &device)?, net)?.features(&x)?
            }
        };
        chunks.push(f.detach());
    }
    let features = Tensor::cat(&chunks, 0)?;
    drop(chunks);

    let plan = make_plan(&ds.into(), cfg)?;
    let vars: Vec<Var> = head_init(&spec, cfg.seed, &device)?
        .iter()
        .map(Var::from_tensor)
        .collect::<Result<_, _>>()?;
    let logits_of = |tensors: &[Tensor], chunk: &[usize]| -> Result<Tensor, TrainError> {
        let f = select_rows(&features, chunk)?;
        Ok(fitam_runtime::model::head_logits(
            &spec,
            &tensors[0],
            &tensors[1],
            &f,
        )?)
    };
    let fitted = fit(&ds.into(), cfg, &plan, vars, &logits_of, progress)?;
    let (weights, report) = fitted.into_report(cfg, samples_per_bin, plan, started);
    let mut card = card(spec);
    card.training = Some(report.clone());
    let model = match backbone {
        FrozenBackbone::Patchify { mut tensors, .. } => {
            tensors.extend(weights);
            fitam_runtime::FarFieldModel::new(card, tensors)?
        }
        FrozenBackbone::ResNet18 { net, tensors } => {
            fitam_runtime::FarFieldModel::with_resnet(card, weights, net, tensors)?
        }
        FrozenBackbone::Dinov2 { net, record } => {
            fitam_runtime::FarFieldModel::with_dinov2(card, weights, net, record)?
        }
    };
    Ok((model, report))
}

/// The network `ds` and `cfg` describe, validated.
fn spec_of(
    ds: &Dataset,
    cfg: &TrainConfig,
    layers: Vec<ConvLayer>,
    backbone: BackboneKind,
) -> Result<ModelSpec, TrainError> {
    let spec = ModelSpec {
        bins: ds.bins,
        classes: ds.classes,
        members: cfg.members,
        input_height: ds.image_height as usize,
        input_width: ds.slice_px as usize,
        layers,
        backbone,
    };
    spec.validate()?;
    Ok(spec)
}

/// Seeded initial head tensors (weight, bias) of `spec`.
/// The rows `rows` of `t` (dim 0), in that order: a batch of cached inputs or features.
pub(crate) fn select_rows(t: &Tensor, rows: &[usize]) -> candle_core::Result<Tensor> {
    let idx = Tensor::from_vec(
        rows.iter().map(|&i| i as u32).collect::<Vec<_>>(),
        rows.len(),
        t.device(),
    )?;
    t.index_select(&idx, 0)
}

fn head_init(spec: &ModelSpec, seed: u64, device: &Device) -> Result<Vec<Tensor>, ModelError> {
    let all = spec.init(seed, device)?;
    let n = all.len();
    Ok(all.into_iter().skip(n - 2).map(|(_, t)| t).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 2 bins: bin 0 has 40 samples (class 2 only once), bin 1 has 30.
    fn samples() -> Vec<Sample> {
        let mut v = Vec::new();
        for i in 0..40u32 {
            let label = if i == 7 { 2 } else { (i % 2) as u8 };
            v.push(Sample {
                frame: i,
                column: 0,
                bin: 0,
                label,
                weight: 1.0,
            });
        }
        // Bin 1's samples spread over the same 40 frames, as a drive's bins do.
        for i in 0..30u32 {
            v.push(Sample {
                frame: i * 4 / 3,
                column: 0,
                bin: 1,
                label: (i % 3) as u8,
                weight: 1.0,
            });
        }
        v
    }

    /// The reference's per-member bootstrap subsets and class weights (paper §IV-C): each
    /// member trains on round(ρ · n) of its bin's n samples in training frames, seeded per
    /// member; γ_c = N / (G · n_c) from the member's own subset, and γ = 0 for a class the
    /// subset lacks.
    #[test]
    fn bootstrap_subsets_and_class_weights_follow_the_rule() {
        let s = samples();
        let cfg = TrainConfig {
            members: 5,
            ..TrainConfig::default()
        };
        let ds = Labelled {
            samples: &s,
            bins: 2,
            classes: 3,
        };
        let plan = make_plan(&ds, &cfg).unwrap();
        let m = cfg.members;
        let mut missing = 0;
        // 40 frames: frames 2, 7, …, 37 held out (8 of bin 0's, 6 of bin 1's).
        for (bin, n) in [(0usize, 32usize), (1, 24)] {
            let n_train = (n as f32 * cfg.bootstrap_fraction).round() as usize;
            let mut subsets = Vec::new();
            for member in 0..m {
                let inbag: Vec<usize> = (0..s.len())
                    .filter(|&i| s[i].bin as usize == bin && plan.inbag[i * m + member])
                    .collect();
                assert_eq!(inbag.len(), n_train, "bin {bin} member {member}");
                // Only the bin's own samples are in its members' subsets.
                assert!(
                    (0..s.len())
                        .filter(|&i| plan.inbag[i * m + member])
                        .all(|i| s[i].bin as usize != bin || inbag.contains(&i))
                );
                let mut counts = [0usize; 3];
                for &i in &inbag {
                    counts[s[i].label as usize] += 1;
                }
                for (c, &count) in counts.iter().enumerate() {
                    let want = if count == 0 {
                        missing += 1;
                        0.0
                    } else {
                        n_train as f32 / (3.0 * count as f32)
                    };
                    assert_eq!(
                        plan.gamma[bin][member][c], want,
                        "bin {bin} member {member} class {c}"
                    );
                }
                subsets.push(inbag);
            }
            // Seeded per member: the subsets differ.
            assert!(subsets.windows(2).any(|w| w[0] != w[1]), "bin {bin}");
        }
        // Class 2 of bin 0 is a single sample: out of some 80 % subsets, so γ = 0 there.
        assert!(missing > 0);
        assert_eq!(
            make_plan(&ds, &cfg).unwrap().inbag,
            plan.inbag,
            "the plan repeats"
        );

        // Without class weighting every present class weighs 1.
        let flat = make_plan(
            &ds,
            &TrainConfig {
                class_weighting: ClassWeighting::None,
                ..cfg.clone()
            },
        )
        .unwrap();
        for row in flat.gamma.iter().flatten() {
            assert!(row.iter().all(|&g| g == 0.0 || g == 1.0), "{row:?}");
        }
    }

    /// Validation is whole frames, the same for every member, in evenly spread blocks: no
    /// member (so not the shared backbone) trains on a held-out frame's slices, and every
    /// held-out sample validates.
    #[test]
    fn validation_holds_out_whole_frames_shared_by_every_member() {
        let split = ValidationSplit::default();
        // 3000 frames: 120 blocks of 25, every fifth held out from the third (24 blocks, 600
        // frames).
        let held = split.held_out(3000);
        assert_eq!(held.iter().filter(|&&h| h).count(), 600);
        assert!(held[50..75].iter().all(|&h| h) && held[..50].iter().all(|&h| !h));
        assert!(held[175..200].iter().all(|&h| h) && held[75..175].iter().all(|&h| !h));
        // Short logs shrink the blocks; one frame cannot be split.
        assert_eq!(split.held_out(8).iter().filter(|&&h| h).count(), 2);
        assert_eq!(split.held_out(3), vec![false, true, false]);
        assert!(split.held_out(1).iter().all(|&h| !h));

        let s = samples();
        let cfg = TrainConfig {
            members: 4,
            ..TrainConfig::default()
        };
        let ds = Labelled {
            samples: &s,
            bins: 2,
            classes: 3,
        };
        let plan = make_plan(&ds, &cfg).unwrap();
        let held_frames: std::collections::BTreeSet<u32> = (0..s.len())
            .filter(|&i| plan.validation[i])
            .map(|i| s[i].frame)
            .collect();
        // 40 frames: blocks of one frame, every fifth from the third held out.
        assert_eq!(held_frames, (0..8).map(|j| 5 * j + 2).collect());
        for (i, x) in s.iter().enumerate() {
            // A sample validates exactly when its frame is held out, and then trains nobody.
            assert_eq!(plan.validation[i], held_frames.contains(&x.frame));
            if plan.validation[i] {
                assert!((0..4).all(|m| !plan.inbag[i * 4 + m]), "sample {i}");
            }
        }
        // A bin without samples in the held-out frames is an error, not a silent no-op.
        let early: Vec<Sample> = s
            .iter()
            .copied()
            .filter(|x| x.bin == 0 || x.frame % 5 != 2)
            .collect();
        let err = make_plan(
            &Labelled {
                samples: &early,
                bins: 2,
                classes: 3,
            },
            &cfg,
        )
        .err()
        .expect("bin 1 has no held-out samples");
        assert!(
            matches!(
                err,
                TrainError::EmptySplit {
                    bin: 1,
                    validation: 0,
                    ..
                }
            ),
            "{err}"
        );
    }
}
