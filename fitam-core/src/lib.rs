#![no_std]
#![doc = include_str!("../README.md")]
#![deny(missing_docs)]
#![forbid(unsafe_op_in_unsafe_fn)]
// Tests tweak one field of a default config at a time; that reads best as an assignment.
#![cfg_attr(test, allow(clippy::field_reassign_with_default))]

// Tests build on std, so they cover the `alloc` items whatever the features.
#[cfg(any(test, feature = "alloc"))]
extern crate alloc;
// `camera::StdTrig`: the platform's `f32::tan`/`atan`, for callers whose outputs were made with
// them.
#[cfg(feature = "std")]
extern crate std;

/// Side, in cells, of the rolling far-field window: the map the robot's node fuses and
/// publishes (`fitam-ipc`'s fused-map service) and the simulator's beliefs keep. 512 cells at
/// 1 m: the 100 m far field fits, with room to drive before the window re-centres (when the
/// robot is more than a quarter of it from the centre). A design value of the map service's
/// contract, so it has this one home.
pub const MAP_WINDOW: usize = 512;

pub mod camera;
pub mod config;
pub mod cost;
pub mod error;
pub mod geometry;
pub mod kalman;
pub mod label;
pub mod message;
pub mod polar;

pub use camera::{CameraIntrinsics, CameraIntrinsicsError, CameraRows};
pub use config::{ConfigError, FitamConfig};
pub use cost::{DecodeError, Measurement, VarianceModel};
pub use error::ErrorChain;
pub use geometry::{CellIndex, Pose, PoseError};
pub use kalman::{CellEstimate, FarFieldError, FarFieldUpdate, KalmanGrid};
pub use label::{
    BinLabel, CellObservation, FrameBin, FrameLabelError, LabelError, LocalCostmap, label_bin,
    label_frame,
};
pub use message::{FusedMap, MapHeader};
pub use polar::{FrameRow, FrameRows, FrameRun, PolarGeometry, SliceLayout, Swath, SwathError};
