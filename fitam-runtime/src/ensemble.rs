//! A trained far-field model on disk and in use: `model.safetensors` (the weights, PyTorch
//! layout, see [`crate::model`]) beside `model.json`, its model card ([`crate::card`]).
//!
//! Inference is one batched forward per frame for all K slices, B bins and M members.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use fitam_core::SliceLayout;
use fitam_core::camera::CameraIntrinsics;
use fitam_core::config::CameraModel;

use crate::card::{CARD_FILE, CARD_FORMAT, CameraMismatch, ModelCard, WEIGHTS_FILE};
use crate::image::RgbView;
use crate::model::{
    BackboneKind, IMAGENET_MEAN, IMAGENET_STD, ModelError, ModelInputError, Network,
    RESNET18_PREFIX, SpecError, slices_tensor,
};

/// A loaded model, ready for inference (plain tensors: no autograd graph is recorded).
pub struct FarFieldModel {
    card: ModelCard,
    tensors: Vec<Tensor>,
    /// A frozen ResNet-18 backbone and its named tensors (None for the patchify backbone).
    resnet: Option<(crate::resnet::ResNet18, Vec<(String, Tensor)>)>,
    /// A frozen DINOv2 backbone (its weights stay in the file the card names).
    dinov2: Option<crate::dinov2::Dinov2>,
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
    /// `model.json` is not JSON of a model card's shape.
    #[error("{path}: not a model card")]
    CardJson {
        /// The file.
        path: PathBuf,
        /// Cause.
        #[source]
        source: serde_json::Error,
    },
    /// The card's format tag is not [`CARD_FORMAT`].
    #[error("{path}: format is `{found}`, expected `{CARD_FORMAT}`")]
    CardFormat {
        /// The file.
        path: PathBuf,
        /// The card's tag.
        found: String,
    },
    /// The card's model spec is unusable.
    #[error("{path}: invalid model spec")]
    CardSpec {
        /// The file.
        path: PathBuf,
        /// What is wrong with the spec.
        #[source]
        source: SpecError,
    },
    /// The card's range edges or class speeds do not fit its spec's bins and classes.
    #[error(
        "{path}: {range_edges} range edges and {class_speeds} class speeds do not fit {bins} bins and {classes} classes"
    )]
    CardShape {
        /// The file.
        path: PathBuf,
        /// Range edges in the card (B + 1 needed).
        range_edges: usize,
        /// Class speeds in the card (G needed).
        class_speeds: usize,
        /// The spec's bins B.
        bins: usize,
        /// The spec's classes G.
        classes: usize,
    },
    /// The card's input normalisation is not the one inference applies (ImageNet's mean and
    /// std): a model trained on other inputs would predict silently wrong.
    #[error(
        "{path}: normalization is {found:?}, but inference normalises with ImageNet's [{IMAGENET_MEAN:?}, {IMAGENET_STD:?}]"
    )]
    CardNormalization {
        /// The file.
        path: PathBuf,
        /// The card's `[mean, std]`.
        found: [[f32; 3]; 2],
    },
    /// Weights or inference.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A DINOv2 model's card does not name its backbone's weights.
    #[error("{path}: a DINOv2 model's card needs its `dinov2` record (weights file, SHA-256)")]
    Dinov2Record {
        /// The card.
        path: PathBuf,
    },
    /// The DINOv2 backbone the card names cannot be rebuilt (missing file, other hash).
    #[error("{path}: cannot rebuild the DINOv2 backbone")]
    Dinov2 {
        /// The card.
        path: PathBuf,
        /// Cause.
        #[source]
        source: Box<crate::dinov2::Dinov2Error>,
    },
}

impl FarFieldModel {
    /// Wraps trained weights.
    pub fn new(card: ModelCard, tensors: Vec<Tensor>) -> Result<Self, ModelError> {
        Network::new(&card.spec, &tensors)?;
        Ok(Self {
            card,
            tensors,
            resnet: None,
            dinov2: None,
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
            dinov2: None,
            device: Device::Cpu,
        })
    }

    /// Wraps trained heads on a frozen DINOv2 backbone; `record` (weights file, hash) goes into
    /// the card, so that [`FarFieldModel::load`] can rebuild the backbone.
    pub fn with_dinov2(
        mut card: ModelCard,
        heads: Vec<Tensor>,
        dinov2: crate::dinov2::Dinov2,
        record: crate::dinov2::Dinov2Backbone,
    ) -> Result<Self, ModelError> {
        Network::with_dinov2(&card.spec, &heads, &dinov2)?;
        card.dinov2 = Some(record);
        Ok(Self {
            card,
            tensors: heads,
            resnet: None,
            dinov2: Some(dinov2),
            device: Device::Cpu,
        })
    }

    fn network(&self) -> Result<Network<'_>, ModelError> {
        match (&self.resnet, &self.dinov2) {
            (Some((net, _)), _) => Network::with_resnet(&self.card.spec, &self.tensors, net),
            (None, Some(net)) => Network::with_dinov2(&self.card.spec, &self.tensors, net),
            (None, None) => Network::new(&self.card.spec, &self.tensors),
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
        let card: ModelCard =
            serde_json::from_slice(&bytes).map_err(|source| ModelDirError::CardJson {
                path: path.clone(),
                source,
            })?;
        if card.format != CARD_FORMAT {
            return Err(ModelDirError::CardFormat {
                path,
                found: card.format,
            });
        }
        card.spec
            .validate()
            .map_err(|source| ModelDirError::CardSpec {
                path: path.clone(),
                source,
            })?;
        if card.range_edges.len() != card.spec.bins + 1
            || card.class_speeds.len() != card.spec.classes
        {
            return Err(ModelDirError::CardShape {
                path,
                range_edges: card.range_edges.len(),
                class_speeds: card.class_speeds.len(),
                bins: card.spec.bins,
                classes: card.spec.classes,
            });
        }
        if card.normalization != [IMAGENET_MEAN, IMAGENET_STD] {
            return Err(ModelDirError::CardNormalization {
                path,
                found: card.normalization,
            });
        }
        let device = Device::Cpu;
        let weights = dir.join(WEIGHTS_FILE);
        let tensors = crate::model::load_weights(&card.spec, &weights, &device)?;
        let dinov2 = match card.spec.backbone {
            BackboneKind::Dinov2 { .. } => {
                let record = card
                    .dinov2
                    .as_ref()
                    .ok_or_else(|| ModelDirError::Dinov2Record { path: path.clone() })?;
                let net = record
                    .rebuild(dir)
                    .map_err(|source| ModelDirError::Dinov2 {
                        path: path.clone(),
                        source: Box::new(source),
                    })?;
                Some(net)
            }
            _ => None,
        };
        let resnet = match card.spec.backbone {
            BackboneKind::Patchify | BackboneKind::Dinov2 { .. } => None,
            BackboneKind::ResNet18 => Some(crate::model::load_resnet18(
                &weights,
                RESNET18_PREFIX,
                &device,
            )?),
        };
        if let Some(net) = &dinov2 {
            // The card's feature length must be the rebuilt backbone's.
            Network::with_dinov2(&card.spec, &tensors, net)?;
        }
        Ok(Self {
            card,
            tensors,
            resnet,
            dinov2,
            device,
        })
    }

    /// Ensemble distributions `P[N][B][G]` (flattened) for the slices of `image` starting at
    /// `columns`, from the first `members` members (all when None).
    pub fn predict<'a>(
        &self,
        image: impl Into<RgbView<'a>>,
        columns: &[u32],
        members: Option<usize>,
    ) -> Result<Vec<f32>, ModelError> {
        let image = image.into();
        let spec = &self.card.spec;
        if image.height as usize != spec.input_height {
            return Err(ModelInputError::FrameHeight {
                height: image.height,
                expected: spec.input_height,
            }
            .into());
        }
        if image.width != self.card.panorama_width {
            return Err(ModelInputError::FrameWidth {
                width: image.width,
                expected: self.card.panorama_width,
            }
            .into());
        }
        let x = slices_tensor(image, columns, spec.input_width as u32, &self.device)?;
        let net = self.network()?;
        let p = match members {
            None => net.probabilities(&x)?,
            Some(m) => net.probabilities_of_members(&x, m)?,
        };
        let p = p.flatten_all()?.to_vec1::<f32>()?;
        if let Some(index) = p.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::NonFiniteOutput {
                index,
                value: p[index],
            });
        }
        Ok(p)
    }

    /// First columns of the slices of a frame: a panorama cut into whole slices of the
    /// model's input width `w` (slice i spans columns `i · w .. (i + 1) · w`,
    /// [`SliceLayout::whole_slice_starts`]), the slices the dataset cut for training; for a
    /// forward camera the crops of `w` columns centred on its K slices
    /// ([`crate::slices::forward_frame_columns`]).
    pub fn frame_columns(&self) -> Vec<u32> {
        let w = self.card.spec.input_width as u32;
        match self.card.camera {
            CameraModel::Panorama => {
                SliceLayout::whole_slice_starts(self.card.panorama_width, w).collect()
            }
            CameraModel::Forward { fov } => crate::slices::forward_frame_columns(
                fov,
                self.card.slice_width,
                self.card.panorama_width,
                w,
            ),
        }
    }

    /// Checks that frames of `camera` are what the model reads ([`ModelCard::check_camera`]).
    pub fn check_camera(&self, camera: &CameraIntrinsics) -> Result<(), CameraMismatch> {
        self.card.check_camera(camera)
    }
}
