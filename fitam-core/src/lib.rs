#![no_std]
#![doc = include_str!("../README.md")]
#![deny(missing_docs)]
#![forbid(unsafe_op_in_unsafe_fn)]
// Tests tweak one field of a default config at a time; that reads best as an assignment.
#![cfg_attr(test, allow(clippy::field_reassign_with_default))]

// Tests build on std, so they cover the `alloc` items whatever the features.
#[cfg(any(test, feature = "alloc"))]
extern crate alloc;

pub mod config;
pub mod cost;
pub mod geometry;
pub mod kalman;
pub mod label;
pub mod message;
pub mod polar;

pub use config::{ConfigError, FitamConfig};
pub use cost::{DecodeError, Measurement, VarianceModel};
pub use geometry::{CellIndex, Pose, PoseError};
pub use kalman::{CellEstimate, FarFieldError, FarFieldUpdate, KalmanGrid};
pub use label::{
    BinLabel, CellObservation, FrameBin, FrameLabelError, LabelError, LocalCostmap, label_bin,
    label_frame,
};
pub use message::{FusedMap, MapHeader};
pub use polar::{FrameRow, FrameRows, FrameRun, PolarGeometry, SliceLayout, Swath, SwathError};
