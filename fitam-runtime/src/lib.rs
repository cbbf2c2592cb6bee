//! FITAM's std runtime on the robot: the drive-log format, self-supervised datasets, the candle
//! ensemble (training and inference), the perception node, and the iceoryx2 services that share
//! its maps zero-copy.
//!
//! It re-exports the core so that every process links one definition of the message types.

pub mod dataset;
pub mod drivelog;
pub mod ensemble;
pub mod hadsell;
pub mod model;
pub mod node;
pub mod perception;
pub mod resnet;
pub mod train;

pub use fitam_core as core;
/// The iceoryx2 services and payloads (the `fitam-ipc` crate).
pub use fitam_ipc as ipc;
/// The iceoryx2 this crate was built with, for clients of its services.
pub use iceoryx2;

pub use dataset::{Balancing, Dataset, DatasetConfig, DatasetError, Sample};
pub use drivelog::{DriveLog, DriveLogError, LoggedFrame, ObservedMap, RgbImage};
pub use ensemble::{FarFieldModel, ModelCard, ModelDirError, ModelMetrics, weighted_auc};
pub use hadsell::{
    HadsellConfig, HadsellError, PanoramaCamera, PatchDataset, PatchLayout, SpatialLabelBaseline,
    SpatialLabelNet, SpatialLabelReport, SpatialLabelUpdate,
};
pub use model::{BackboneKind, ConvLayer, ModelError, ModelSpec, Network};
pub use train::{
    ClassWeighting, FrozenBackbone, OptimizerConfig, TrainConfig, TrainError, TrainReport, train,
    train_frozen,
};
