#![doc = include_str!("../README.md")]
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod limit;
pub mod protocol;
pub mod rx;

#[cfg(feature = "std")]
pub mod clock;
#[cfg(feature = "iceoryx2")]
pub mod iceoryx;
#[cfg(feature = "std")]
pub mod input;
#[cfg(feature = "std")]
pub mod sender;
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub mod socketcan_bus;
#[cfg(feature = "std")]
pub mod transport;

pub use limit::{CostView, LimitConfig, LimitDecision, speed_limit};
pub use protocol::{
    DecodeError, HeartbeatFrame, LimitReasons, LimitSource, SpeedLimit, SpeedLimitFrame,
    VehicleStatusFrame, WireFrame,
};
pub use rx::{RxConfig, RxError, SpeedLimitReceiver};
