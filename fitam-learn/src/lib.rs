#![doc = include_str!("../README.md")]
#![deny(missing_docs)]

pub mod baselines;
pub mod dataset;
pub mod drivelog;
pub mod metrics;
pub mod train;

pub use dataset::{Balancing, Dataset, DatasetConfig, DatasetError, Sample};
pub use drivelog::{DriveLog, DriveLogError, LoggedFrame, ObservedMap};
pub use metrics::{bootstrap_auc_interval, confusion, weighted_auc};
pub use train::{FrozenBackbone, TrainError, train, train_frozen};
