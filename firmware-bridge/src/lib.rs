//! The speed-limit protocol between FITAM and the vehicle: a no_std frame codec for the
//! firmware side and a SocketCAN sender with a watchdog for the robot computer.
//!
//! This crate is being built; see the project's issues for what lands next. The speed-limit
//! message itself is [`fitam_core::message::SpeedLimitCommand`].

#![no_std]

pub use fitam_core::message::{SpeedLimitCommand, SpeedLimitSource};
