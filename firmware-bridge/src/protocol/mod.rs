//! The speed-limit CAN protocol, shared with the vehicle firmware (no_std, no alloc, no panics
//! on input).
//!
//! Three classic CAN frames, 11-bit identifiers, 8 data bytes each, multi-byte fields
//! little-endian (DBC `@1+`). `firmware-bridge/dbc/fitam_bridge.dbc` describes the same layout.
//!
//! | id | frame | direction |
//! |---|---|---|
//! | `0x2A0` | [`SpeedLimitFrame`] | robot → vehicle, every sender period |
//! | `0x2A1` | [`HeartbeatFrame`] | robot → vehicle, every heartbeat period |
//! | `0x2A2` | [`VehicleStatusFrame`] | vehicle → robot |
//!
//! Every frame ends in the same two protection bytes (AUTOSAR E2E profile 1 style):
//! - byte 6: bits 0–3 a rolling counter (0…15, +1 per frame of that id), bits 4–7 the
//!   [`PROTOCOL_VERSION`];
//! - byte 7: CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF, not reflected) over the
//!   CAN id as two little-endian bytes, then bytes 0–6. Mixing in the id rejects a frame that
//!   arrives under the wrong identifier.
//!
//! The protection is against bus and software faults (corruption, repetition, loss,
//! reordering, a stuck sender), not against an attacker: there is no key.
//!
//! Code: `crc` (the checksum), `envelope` (the raw frame, the counter, the decode errors and
//! bytes 6–7 that every frame shares), `speed` (the 0.01 m/s value), then one file per frame
//! (`speed_limit`, `heartbeat`, `vehicle_status`); everything public is re-exported here.

/// Identifier of [`SpeedLimitFrame`].
pub const SPEED_LIMIT_ID: u16 = 0x2A0;
/// Identifier of [`HeartbeatFrame`].
pub const HEARTBEAT_ID: u16 = 0x2A1;
/// Identifier of [`VehicleStatusFrame`].
pub const VEHICLE_STATUS_ID: u16 = 0x2A2;
/// Data length of every frame of the protocol.
pub const FRAME_LEN: usize = 8;
/// Carried in the high nibble of byte 6; a decoder rejects any other value.
pub const PROTOCOL_VERSION: u8 = 1;

/// Metres per second per bit of a [`SpeedLimit`].
pub const LIMIT_SCALE_MPS: f32 = 0.01;
/// Largest raw speed limit on the wire (60.00 m/s); larger values are out of range.
pub const LIMIT_MAX_RAW: u16 = 6000;

mod crc;
mod envelope;
mod heartbeat;
mod speed;
mod speed_limit;
mod vehicle_status;

pub use crc::{crc8_sae_j1850, frame_crc};
pub use envelope::{Counter4, DecodeError, WireFrame};
pub use heartbeat::{HeartbeatFrame, SenderFaults, SenderState};
pub use speed::{SpeedLimit, SpeedLimitError};
pub use speed_limit::{LimitReasons, LimitSource, SpeedLimitFrame};
pub use vehicle_status::{MAX_REJECTION_CODE, VehicleRxState, VehicleStatusFrame};
