#![doc = include_str!("../README.md")]
#![deny(missing_docs)]

pub mod card;
pub mod dinov2;
pub mod ensemble;
pub mod image;
pub mod model;
pub mod node;
pub mod perception;
pub mod resnet;
pub mod slices;

pub use card::{
    CameraMismatch, CardMismatch, ClassWeighting, EpochStats, ModelCard, ModelMetrics,
    OptimizerConfig, TrainConfig, TrainConfigError, TrainReport, ValidationSplit,
};
pub use ensemble::{FarFieldModel, ModelDirError};
pub use image::{ImageError, RgbImage, RgbView};
pub use model::{BackboneKind, ConvLayer, ModelError, ModelSpec, Network};
