//! A trained far-field model on disk and in use: `model.safetensors` (the weights, PyTorch
//! layout, see [`crate::model`]) beside `model.json`, its model card — what it predicts
//! (range edges, slice width, cost classes), what it reads (slice size, normalisation,
//! panorama width), its backbone, and how it was trained and scored.
//!
//! Inference is one batched forward per frame for all K slices, B bins and M members.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use fitam_core::config::FitamConfig;
use serde::{Deserialize, Serialize};

use crate::drivelog::RgbImage;
use crate::model::{
    BackboneKind, IMAGENET_MEAN, IMAGENET_STD, ModelError, ModelSpec, Network, RESNET18_PREFIX,
    slices_tensor,
};
use crate::train::TrainReport;

/// Format tag of a model card.
pub const CARD_FORMAT: &str = "fitam-model-1";
/// Weights file name in a model directory.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// Model card file name in a model directory.
pub const CARD_FILE: &str = "model.json";

/// Scores on held-out data.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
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
    /// Width of the panoramas the slices are cut from, pixels.
    pub panorama_width: u32,
    /// Input normalisation: channel means and stds of RGB in \[0, 1\].
    pub normalization: [[f32; 3]; 2],
    /// Training record.
    pub training: Option<TrainReport>,
    /// Held-out scores.
    pub metrics: ModelMetrics,
}

impl ModelCard {
    /// A card for a model trained under `fitam`.
    pub fn new(spec: ModelSpec, fitam: &FitamConfig, panorama_width: u32) -> Self {
        Self {
            format: CARD_FORMAT.into(),
            backbone: if spec.backbone == BackboneKind::ResNet18 {
                "frozen torchvision ResNet-18 without fc (512 features)".into()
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
            normalization: [IMAGENET_MEAN, IMAGENET_STD],
            training: None,
            metrics: ModelMetrics::default(),
        }
    }

    /// Checks that this model predicts what `fitam` configures.
    pub fn check_against(&self, fitam: &FitamConfig) -> Result<(), String> {
        let close = |a: &[f32], b: &[f32]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-4)
        };
        if !close(&self.range_edges, &fitam.polar.range_edges) {
            return Err(format!(
                "model predicts range bins {:?} but polar.range_edges is {:?}",
                self.range_edges,
                fitam.polar.range_edges.as_slice()
            ));
        }
        if (self.slice_width - fitam.polar.slice_width).abs() > 1e-5 {
            return Err(format!(
                "model slices are {} rad wide but polar.slice_width is {}",
                self.slice_width, fitam.polar.slice_width
            ));
        }
        if !close(&self.speed_edges, &fitam.classes.speed_edges)
            || !close(&self.class_speeds, &fitam.classes.speeds)
        {
            return Err(format!(
                "model classes (edges {:?}, speeds {:?}) differ from classes ({:?}, {:?})",
                self.speed_edges,
                self.class_speeds,
                fitam.classes.speed_edges.as_slice(),
                fitam.classes.speeds.as_slice()
            ));
        }
        Ok(())
    }
}

/// A loaded model, ready for inference (plain tensors: no autograd graph is recorded).
pub struct FarFieldModel {
    card: ModelCard,
    tensors: Vec<Tensor>,
    /// A frozen ResNet-18 backbone and its named tensors (None for the patchify backbone).
    resnet: Option<(crate::resnet::ResNet18, Vec<(String, Tensor)>)>,
    device: Device,
}

/// Why a model directory could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelDirError {
    /// File system.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Cause (in the message, not a chained source, so it prints once).
        error: std::io::Error,
    },
    /// The card is not valid.
    #[error("{path}: {reason}")]
    Card {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Weights or inference.
    #[error(transparent)]
    Model(#[from] ModelError),
}

impl FarFieldModel {
    /// Wraps trained weights.
    pub fn new(card: ModelCard, tensors: Vec<Tensor>) -> Result<Self, ModelError> {
        Network::new(&card.spec, &tensors)?;
        Ok(Self {
            card,
            tensors,
            resnet: None,
            device: Device::Cpu,
        })
    }

    /// Wraps trained heads on a frozen ResNet-18 backbone.
    pub fn with_resnet(
        card: ModelCard,
        heads: Vec<Tensor>,
        resnet: crate::resnet::ResNet18,
        resnet_tensors: Vec<(String, Tensor)>,
    ) -> Result<Self, ModelError> {
        Network::with_resnet(&card.spec, &heads, &resnet)?;
        Ok(Self {
            card,
            tensors: heads,
            resnet: Some((resnet, resnet_tensors)),
            device: Device::Cpu,
        })
    }

    fn network(&self) -> Result<Network<'_>, ModelError> {
        match &self.resnet {
            Some((net, _)) => Network::with_resnet(&self.card.spec, &self.tensors, net),
            None => Network::new(&self.card.spec, &self.tensors),
        }
    }

    /// The card.
    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    /// Mutable card (to record metrics before saving).
    pub fn card_mut(&mut self) -> &mut ModelCard {
        &mut self.card
    }

    /// The weights.
    pub fn tensors(&self) -> &[Tensor] {
        &self.tensors
    }

    /// Writes `model.safetensors` and `model.json` into `dir`.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<(), ModelDirError> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| ModelDirError::Io {
            path: dir.into(),
            error: source,
        })?;
        let extra = self.resnet.as_ref().map_or(&[][..], |(_, t)| t.as_slice());
        crate::model::save_weights(
            &self.card.spec,
            &self.tensors,
            extra,
            &dir.join(WEIGHTS_FILE),
        )?;
        let path = dir.join(CARD_FILE);
        let json = serde_json::to_vec_pretty(&self.card).expect("card serialises");
        std::fs::write(&path, json).map_err(|source| ModelDirError::Io {
            path,
            error: source,
        })
    }

    /// Loads a model directory, checking the card and the weights against each other.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, ModelDirError> {
        let dir = dir.as_ref();
        let path = dir.join(CARD_FILE);
        let bytes = std::fs::read(&path).map_err(|source| ModelDirError::Io {
            path: path.clone(),
            error: source,
        })?;
        let card: ModelCard = serde_json::from_slice(&bytes).map_err(|e| ModelDirError::Card {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        if card.format != CARD_FORMAT {
            return Err(ModelDirError::Card {
                path,
                reason: format!("format is `{}`, expected `{CARD_FORMAT}`", card.format),
            });
        }
        card.spec.validate().map_err(|e| ModelDirError::Card {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        if card.range_edges.len() != card.spec.bins + 1
            || card.class_speeds.len() != card.spec.classes
        {
            return Err(ModelDirError::Card {
                path,
                reason: format!(
                    "{} range edges and {} class speeds do not fit {} bins and {} classes",
                    card.range_edges.len(),
                    card.class_speeds.len(),
                    card.spec.bins,
                    card.spec.classes
                ),
            });
        }
        let device = Device::Cpu;
        let weights = dir.join(WEIGHTS_FILE);
        let tensors = crate::model::load_weights(&card.spec, &weights, &device)?;
        let resnet = match card.spec.backbone {
            BackboneKind::Patchify => None,
            BackboneKind::ResNet18 => Some(crate::model::load_resnet18(
                &weights,
                RESNET18_PREFIX,
                &device,
            )?),
        };
        Ok(Self {
            card,
            tensors,
            resnet,
            device,
        })
    }

    /// Ensemble distributions `P[N][B][G]` (flattened) for the slices of `image` starting at
    /// `columns`, from the first `members` members (all when None).
    pub fn predict(
        &self,
        image: &RgbImage,
        columns: &[u32],
        members: Option<usize>,
    ) -> Result<Vec<f32>, ModelError> {
        let spec = &self.card.spec;
        if image.height as usize != spec.input_height {
            return Err(ModelError::Input(format!(
                "frame is {} px high, the model reads {} px",
                image.height, spec.input_height
            )));
        }
        if image.width != self.card.panorama_width {
            return Err(ModelError::Input(format!(
                "frame is {} px wide, the model was trained on {}-px panoramas",
                image.width, self.card.panorama_width
            )));
        }
        let x = slices_tensor(image, columns, spec.input_width as u32, &self.device)?;
        let net = self.network()?;
        let p = match members {
            None => net.probabilities(&x)?,
            Some(m) => net.probabilities_of_members(&x, m)?,
        };
        Ok(p.flatten_all()?.to_vec1::<f32>()?)
    }

    /// First columns of the K slices of a frame (slice i spans columns `i · w .. (i + 1) · w`).
    pub fn frame_columns(&self) -> Vec<u32> {
        let w = self.card.spec.input_width as u32;
        let k = (self.card.panorama_width / w).max(1);
        (0..k).map(|i| i * w).collect()
    }
}

/// Class-weighted one-vs-rest ROC AUC (scikit-learn's `average="weighted"`): the AUC of each
/// class present with both positives and negatives, weighted by its support. `probs` holds
/// `labels.len() · classes` values. None when fewer than two classes occur.
pub fn weighted_auc(probs: &[f32], labels: &[u8], classes: usize) -> Option<f64> {
    let n = labels.len();
    let mut total = 0.0;
    let mut weight = 0usize;
    for c in 0..classes {
        let pos = labels.iter().filter(|&&l| l as usize == c).count();
        if pos == 0 || pos == n {
            continue;
        }
        let scores: Vec<(f32, bool)> = (0..n)
            .map(|i| (probs[i * classes + c], labels[i] as usize == c))
            .collect();
        total += auc(scores) * pos as f64;
        weight += pos;
    }
    (weight > 0 && labels.iter().any(|&l| labels[0] != l)).then(|| total / weight as f64)
}

/// Mann–Whitney AUC with ties counted as one half.
fn auc(mut scores: Vec<(f32, bool)>) -> f64 {
    scores.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut rank_sum, mut pos, mut i) = (0.0f64, 0usize, 0usize);
    while i < scores.len() {
        let mut j = i;
        while j < scores.len() && scores[j].0 == scores[i].0 {
            j += 1;
        }
        let mid_rank = (i + j + 1) as f64 / 2.0; // ranks i+1 ..= j
        for s in &scores[i..j] {
            if s.1 {
                rank_sum += mid_rank;
                pos += 1;
            }
        }
        i = j;
    }
    let neg = scores.len() - pos;
    (rank_sum - (pos * (pos + 1)) as f64 / 2.0) / (pos as f64 * neg as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auc_matches_hand_computed_values() {
        // Perfect separation, perfect inversion, and a tie.
        assert_eq!(auc(vec![(0.1, false), (0.9, true)]), 1.0);
        assert_eq!(auc(vec![(0.9, false), (0.1, true)]), 0.0);
        assert_eq!(auc(vec![(0.5, false), (0.5, true)]), 0.5);
        // 2 positives, 2 negatives, one misordered pair of four: 0.75.
        let s = vec![(0.1, false), (0.4, true), (0.5, false), (0.8, true)];
        assert!((auc(s) - 0.75).abs() < 1e-12);
    }

    #[test]
    fn weighted_auc_weights_by_support() {
        // Class 0 perfectly ranked; class 1 inverted; two classes, supports 3 and 1.
        let labels = [0u8, 0, 0, 1];
        let probs = [0.9, 0.1, 0.8, 0.2, 0.7, 0.3, 0.95, 0.05];
        // Class 0: positives 0.9, 0.8, 0.7 vs negative 0.95 → AUC 0; class 1: positive 0.05
        // vs 0.1, 0.2, 0.3 → 0. Weighted 0.
        assert_eq!(weighted_auc(&probs, &labels, 2), Some(0.0));
        let probs = [0.9, 0.1, 0.8, 0.2, 0.7, 0.3, 0.1, 0.9];
        assert_eq!(weighted_auc(&probs, &labels, 2), Some(1.0));
        assert_eq!(weighted_auc(&[0.5, 0.5], &[1], 2), None);
    }
}
