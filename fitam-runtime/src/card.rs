//! The model card (`model.json`): what a trained far-field model predicts (range edges, slice
//! width, cost classes), what it reads (slice size, normalisation, panorama width), its
//! backbone, and how it was trained and scored. The card's training record is part of its
//! schema, so its types live here, beside the card, and the learning crate fills them in.

use fitam_core::camera::CameraIntrinsics;
use fitam_core::config::{CameraModel, FitamConfig};
use serde::{Deserialize, Serialize};

use crate::model::{BackboneKind, ConvLayer, IMAGENET_MEAN, IMAGENET_STD, ModelSpec};

/// Format tag of a model card.
pub const CARD_FORMAT: &str = "fitam-model-1";
/// Weights file name in a model directory.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// Model card file name in a model directory.
pub const CARD_FILE: &str = "model.json";

/// Scores on held-out data.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelMetrics {
    /// Class-weighted one-vs-rest ROC AUC per range bin (None where a bin's held-out labels
    /// have a single class).
    pub auc_per_bin: Vec<Option<f64>>,
    /// Held-out samples per bin.
    pub samples_per_bin: Vec<usize>,
    /// Confusion counts per bin, `[bin][true class][predicted class]` (prediction = argmax p̄).
    pub confusion_per_bin: Vec<Vec<Vec<usize>>>,
    /// Mean ensemble confidence (max p̄) on imagery like the training worlds, all members.
    pub confidence_in_distribution: Option<f64>,
    /// Mean confidence on out-of-distribution imagery, all M members.
    pub confidence_ood_all_members: Option<f64>,
    /// Mean confidence on out-of-distribution imagery, one member.
    pub confidence_ood_one_member: Option<f64>,
}

/// The model card.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCard {
    /// [`CARD_FORMAT`].
    pub format: String,
    /// Network shape.
    pub spec: ModelSpec,
    /// Backbone description.
    pub backbone: String,
    /// Range-bin edges, metres.
    pub range_edges: Vec<f32>,
    /// Slice width Δθ, radians.
    pub slice_width: f32,
    /// Cost-class speed edges, m/s.
    pub speed_edges: Vec<f32>,
    /// Representative class speeds, m/s.
    pub class_speeds: Vec<f32>,
    /// Width of the frames the slices are cut from, pixels (a panorama's or a forward
    /// camera's).
    pub panorama_width: u32,
    /// The camera the frames come from (cards written before cameras were recorded read as a
    /// panorama): a forward camera's slices are crops ([`crate::slices`]).
    #[serde(default = "panorama")]
    pub camera: CameraModel,
    /// The camera's full intrinsics, when the training drive log recorded them: frames of
    /// another camera are refused ([`ModelCard::check_camera`]).
    #[serde(default)]
    pub intrinsics: Option<CameraIntrinsics>,
    /// Input normalisation: channel means and stds of RGB in \[0, 1\].
    pub normalization: [[f32; 3]; 2],
    /// Training record.
    pub training: Option<TrainReport>,
    /// Held-out scores.
    pub metrics: ModelMetrics,
    /// The frozen DINOv2 backbone's weights file, hash and configuration (DINOv2 models only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dinov2: Option<crate::dinov2::Dinov2Backbone>,
}

fn panorama() -> CameraModel {
    CameraModel::Panorama
}

impl ModelCard {
    /// A card for a model trained under `fitam` (its camera: `fitam.polar.camera`; the
    /// intrinsics are for the caller to record from the drive log).
    pub fn new(spec: ModelSpec, fitam: &FitamConfig, panorama_width: u32) -> Self {
        Self {
            format: CARD_FORMAT.into(),
            backbone: if spec.backbone == BackboneKind::ResNet18 {
                "frozen torchvision ResNet-18 without fc (512 features)".into()
            } else if let BackboneKind::Dinov2 { features } = spec.backbone {
                format!("frozen DINOv2 ViT (Hugging Face Dinov2Model layout, {features} features)")
            } else {
                format!(
                    "patchify cnn: {}, ReLU after each; mean over columns",
                    spec.layers
                        .iter()
                        .map(|l| format!("conv {0}×{0}/{0} → {1}", l.kernel, l.channels))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            },
            spec,
            range_edges: fitam.polar.range_edges.to_vec(),
            slice_width: fitam.polar.slice_width,
            speed_edges: fitam.classes.speed_edges.to_vec(),
            class_speeds: fitam.classes.speeds.to_vec(),
            panorama_width,
            camera: fitam.polar.camera,
            intrinsics: None,
            normalization: [IMAGENET_MEAN, IMAGENET_STD],
            training: None,
            metrics: ModelMetrics::default(),
            dinov2: None,
        }
    }

    /// Checks that this model predicts what `fitam` configures.
    pub fn check_against(&self, fitam: &FitamConfig) -> Result<(), CardMismatch> {
        let close = |a: &[f32], b: &[f32]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-4)
        };
        if !close(&self.range_edges, &fitam.polar.range_edges) {
            return Err(CardMismatch::RangeEdges {
                model: self.range_edges.clone(),
                config: fitam.polar.range_edges.to_vec(),
            });
        }
        if (self.slice_width - fitam.polar.slice_width).abs() > 1e-5 {
            return Err(CardMismatch::SliceWidth {
                model: self.slice_width,
                config: fitam.polar.slice_width,
            });
        }
        if !same_model(self.camera, fitam.polar.camera) {
            return Err(CardMismatch::Camera {
                model: self.camera,
                config: fitam.polar.camera,
            });
        }
        if !close(&self.speed_edges, &fitam.classes.speed_edges)
            || !close(&self.class_speeds, &fitam.classes.speeds)
        {
            return Err(CardMismatch::Classes {
                model_edges: self.speed_edges.clone(),
                model_speeds: self.class_speeds.clone(),
                config_edges: fitam.classes.speed_edges.to_vec(),
                config_speeds: fitam.classes.speeds.to_vec(),
            });
        }
        Ok(())
    }

    /// Checks that frames of `camera` are what this model reads: the camera model (and a
    /// forward camera's FOV), the size, and, where the card recorded them, every intrinsic.
    pub fn check_camera(&self, camera: &CameraIntrinsics) -> Result<(), CameraMismatch> {
        let mismatch = |field: &'static str| CameraMismatch {
            field,
            model: self.intrinsics.unwrap_or(CameraIntrinsics {
                model: self.camera,
                width: self.panorama_width,
                height: self.spec.input_height as u32,
                ..*camera
            }),
            frame: *camera,
        };
        if !same_model(self.camera, camera.model) {
            return Err(mismatch("model"));
        }
        if camera.width != self.panorama_width {
            return Err(mismatch("width"));
        }
        if camera.height as usize != self.spec.input_height {
            return Err(mismatch("height"));
        }
        if let Some(m) = &self.intrinsics {
            let near = |a: f32, b: f32| (a - b).abs() <= 1e-5;
            if !near(m.vertical_fov, camera.vertical_fov) {
                return Err(mismatch("vertical_fov"));
            }
            if !near(m.pitch, camera.pitch) {
                return Err(mismatch("pitch"));
            }
            if !near(m.camera_height, camera.camera_height) {
                return Err(mismatch("camera_height"));
            }
        }
        Ok(())
    }
}

/// Same camera model, forward FOVs within 1e-5 rad.
fn same_model(a: CameraModel, b: CameraModel) -> bool {
    match (a, b) {
        (CameraModel::Panorama, CameraModel::Panorama) => true,
        (CameraModel::Forward { fov: x }, CameraModel::Forward { fov: y }) => (x - y).abs() <= 1e-5,
        _ => false,
    }
}

/// Frames of another camera than the model's ([`ModelCard::check_camera`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("camera {field} differs: the model reads {model:?}, the frame is {frame:?}")]
pub struct CameraMismatch {
    /// The first field that differs: `model`, `width`, `height`, `vertical_fov`, `pitch` or
    /// `camera_height`.
    pub field: &'static str,
    /// The model's camera (the card's intrinsics; without them, its model and size with the
    /// frame's other fields).
    pub model: CameraIntrinsics,
    /// The frame's camera.
    pub frame: CameraIntrinsics,
}

/// Why a model card does not fit a far-field configuration ([`ModelCard::check_against`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CardMismatch {
    /// The model's range bins are not `polar.range_edges`.
    #[error("model predicts range bins {model:?} but polar.range_edges is {config:?}")]
    RangeEdges {
        /// The card's edges, metres.
        model: Vec<f32>,
        /// The configuration's edges, metres.
        config: Vec<f32>,
    },
    /// The model's slices are not `polar.slice_width` wide.
    #[error("model slices are {model} rad wide but polar.slice_width is {config}")]
    SliceWidth {
        /// The card's Δθ, radians.
        model: f32,
        /// The configuration's Δθ, radians.
        config: f32,
    },
    /// The model reads another camera than `polar.camera`.
    #[error("model reads a {model:?} camera but polar.camera is {config:?}")]
    Camera {
        /// The card's camera.
        model: CameraModel,
        /// The configuration's camera.
        config: CameraModel,
    },
    /// The model's cost classes are not the configuration's.
    #[error(
        "model classes (edges {model_edges:?}, speeds {model_speeds:?}) differ from classes \
         ({config_edges:?}, {config_speeds:?})"
    )]
    Classes {
        /// The card's speed edges, m/s.
        model_edges: Vec<f32>,
        /// The card's class speeds, m/s.
        model_speeds: Vec<f32>,
        /// The configuration's speed edges, m/s.
        config_edges: Vec<f32>,
        /// The configuration's class speeds, m/s.
        config_speeds: Vec<f32>,
    },
}

/// Optimiser and step size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum OptimizerConfig {
    /// Plain SGD (the reference: lr 1e-3, no momentum).
    Sgd {
        /// Learning rate.
        lr: f64,
    },
    /// AdamW.
    AdamW {
        /// Learning rate.
        lr: f64,
        /// Decoupled weight decay.
        weight_decay: f64,
    },
}

/// How the ensemble is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Members M per bin.
    pub members: usize,
    /// Backbone convolutions.
    pub layers: Vec<ConvLayer>,
    /// Fraction ρ_boot of a bin's samples in each member's subset.
    pub bootstrap_fraction: f32,
    /// Samples per batch.
    pub batch_size: usize,
    /// Optimiser.
    pub optimizer: OptimizerConfig,
    /// Epoch limit.
    pub max_epochs: usize,
    /// Epochs without validation improvement before stopping.
    pub patience: usize,
    /// Seed of the initial weights, subsets and batch order.
    pub seed: u64,
    /// Per-class loss weights γ.
    pub class_weighting: ClassWeighting,
    /// The frames held out for early stopping.
    pub validation: ValidationSplit,
}

/// Which frames validate (early stopping, the reported validation loss): whole frames, in
/// blocks of consecutive frames spread evenly over the drive, the same for every member. The
/// members share one backbone, so a per-member split (the reference's, whose members are
/// separate networks) would let the backbone train on every member's validation samples; and
/// a sample-level split would validate on slices of frames trained on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValidationSplit {
    /// Share of the frames held out, in (0, 1).
    pub fraction: f32,
    /// Consecutive frames per block (25 frames of a 2 m spacing are 50 m of drive); a short
    /// log uses smaller blocks.
    pub block_frames: usize,
}

impl Default for ValidationSplit {
    fn default() -> Self {
        Self {
            fraction: 0.2,
            block_frames: 25,
        }
    }
}

impl ValidationSplit {
    /// Whether each of `frames` frames is held out. The frames form n blocks of
    /// `min(block_frames, ⌊frames / 25⌋)` frames (at least 1, so that a short drive still
    /// has 25 blocks to spread over); v = round(n · fraction) of them (at least 1, at most
    /// n − 1) are held out, block round((j + ½)·n/v − ½) for j < v: evenly spread over the
    /// drive.
    pub fn held_out(&self, frames: usize) -> Vec<bool> {
        let block = self.block_frames.min(frames / 25).max(1);
        let n = frames.div_ceil(block);
        if n < 2 {
            return vec![false; frames];
        }
        let v = ((n as f32 * self.fraction).round() as usize).clamp(1, n - 1);
        let mut held = vec![false; n];
        for j in 0..v {
            let b = ((j as f64 + 0.5) * n as f64 / v as f64 - 0.5).round() as usize;
            held[b.min(n - 1)] = true;
        }
        (0..frames).map(|f| held[f / block]).collect()
    }
}

/// How the loss weights classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClassWeighting {
    /// γ_c = N / (G · n_c) from the member's subset (the reference, scikit-learn's
    /// "balanced").
    Balanced,
    /// γ = 1: the dataset's class frequencies are the model's prior.
    None,
}

impl Default for TrainConfig {
    /// M = 15 and the reference's batch 256, patience 10 and 80 % subsets; AdamW at 2e-3
    /// (plain SGD at 1e-3, the reference's, barely moves a from-scratch CNN in the epochs a
    /// CPU allows) and at most 20 epochs.
    fn default() -> Self {
        Self {
            members: 15,
            layers: vec![
                ConvLayer::new(4, 32),
                ConvLayer::new(2, 64),
                ConvLayer::new(1, 64),
            ],
            bootstrap_fraction: 0.8,
            batch_size: 256,
            optimizer: OptimizerConfig::AdamW {
                lr: 2e-3,
                weight_decay: 1e-4,
            },
            max_epochs: 20,
            patience: 10,
            seed: 42,
            class_weighting: ClassWeighting::Balanced,
            validation: ValidationSplit::default(),
        }
    }
}

/// A [`TrainConfig`] field out of its range: the field, its value and what it must be.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("training configuration: {field} is {value}, expected {expected}")]
pub struct TrainConfigError {
    /// The field, e.g. `optimizer.lr` or `layers[1].kernel`.
    pub field: String,
    /// Its value.
    pub value: String,
    /// What it must be.
    pub expected: &'static str,
}

impl TrainConfig {
    /// Checks every field before any data is read or any weight is drawn. An empty `layers`
    /// is allowed here (a frozen backbone has none); a patchify model checks it with its
    /// input size in [`ModelSpec::validate`].
    pub fn validate(&self) -> Result<(), TrainConfigError> {
        let bad = |field: &str, value: &dyn std::fmt::Display, expected| {
            Err(TrainConfigError {
                field: field.to_string(),
                value: value.to_string(),
                expected,
            })
        };
        if self.members == 0 {
            return bad("members", &self.members, "≥ 1");
        }
        for (i, l) in self.layers.iter().enumerate() {
            if l.kernel == 0 {
                return bad(&format!("layers[{i}].kernel"), &l.kernel, "≥ 1");
            }
            if l.channels == 0 {
                return bad(&format!("layers[{i}].channels"), &l.channels, "≥ 1");
            }
        }
        // NaN fails both comparisons.
        if !(self.bootstrap_fraction > 0.0 && self.bootstrap_fraction < 1.0) {
            return bad("bootstrap_fraction", &self.bootstrap_fraction, "in (0, 1)");
        }
        if self.batch_size == 0 {
            return bad("batch_size", &self.batch_size, "≥ 1");
        }
        if self.max_epochs == 0 {
            return bad("max_epochs", &self.max_epochs, "≥ 1");
        }
        let (lr, decay) = match self.optimizer {
            OptimizerConfig::Sgd { lr } => (lr, 0.0),
            OptimizerConfig::AdamW { lr, weight_decay } => (lr, weight_decay),
        };
        if !(lr.is_finite() && lr > 0.0) {
            return bad("optimizer.lr", &lr, "finite and > 0");
        }
        if !(decay.is_finite() && decay >= 0.0) {
            return bad("optimizer.weight_decay", &decay, "finite and ≥ 0");
        }
        let v = &self.validation;
        if !(v.fraction > 0.0 && v.fraction < 1.0) {
            return bad("validation.fraction", &v.fraction, "in (0, 1)");
        }
        if v.block_frames == 0 {
            return bad("validation.block_frames", &v.block_frames, "≥ 1");
        }
        Ok(())
    }
}

/// One epoch's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpochStats {
    /// Epoch, from 1.
    pub epoch: usize,
    /// Mean training loss over the epoch's batches.
    pub train_loss: f64,
    /// Pooled validation loss after the epoch.
    pub val_loss: f64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// What training did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainReport {
    /// The configuration.
    pub config: TrainConfig,
    /// Samples per bin.
    pub samples_per_bin: Vec<usize>,
    /// Per epoch.
    pub history: Vec<EpochStats>,
    /// Epoch whose weights were kept.
    pub best_epoch: usize,
    /// Its validation loss.
    pub best_val_loss: f64,
    /// Class weights γ\[bin\]\[member\]\[class\].
    pub class_weights: Vec<Vec<Vec<f32>>>,
    /// (bin, member, class) triples whose subset had no sample of the class.
    pub missing_classes: Vec<(usize, usize, usize)>,
    /// Wall time, seconds.
    pub seconds: f64,
}
