//! FITAM's std runtime on the robot: candle ensemble inference and training, datasets built
//! from drive logs, the perception node, and iceoryx2 services that share maps zero-copy.
//!
//! This crate is being built; see the project's issues for what lands next. It re-exports the
//! core so that every process links one definition of the message types.

pub use fitam_core as core;
