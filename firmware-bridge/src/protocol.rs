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

use core::fmt;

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

// ---------------------------------------------------------------------------------------------
// CRC-8/SAE-J1850

const CRC8_POLY: u8 = 0x1D;
const CRC8_TABLE: [u8; 256] = crc8_table();

const fn crc8_table() -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ CRC8_POLY
            } else {
                c << 1
            };
            bit += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

/// CRC-8/SAE-J1850 of `bytes` (check value of `b"123456789"`: 0x4B).
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    crc8_update(0xFF, bytes) ^ 0xFF
}

fn crc8_update(mut crc: u8, bytes: &[u8]) -> u8 {
    for &b in bytes {
        crc = CRC8_TABLE[(crc ^ b) as usize];
    }
    crc
}

/// The CRC a frame with identifier `id` carries in byte 7: over the id (little-endian) and
/// data bytes 0–6.
pub fn frame_crc(id: u16, data: &[u8; FRAME_LEN]) -> u8 {
    let crc = crc8_update(0xFF, &id.to_le_bytes());
    crc8_update(crc, &data[..FRAME_LEN - 1]) ^ 0xFF
}

// ---------------------------------------------------------------------------------------------
// Raw frames, counters, speed values

/// A classic CAN data frame as the protocol sees it: an 11-bit id and up to 8 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct WireFrame {
    /// Standard (11-bit) identifier.
    pub id: u16,
    /// Data length code, 0…8.
    pub len: u8,
    /// Data; bytes past `len` are zero.
    pub data: [u8; FRAME_LEN],
}

impl WireFrame {
    /// A frame from an id and up to 8 bytes; None if the id is not 11-bit or `data` is longer
    /// than 8 bytes.
    pub fn new(id: u16, data: &[u8]) -> Option<Self> {
        if id > 0x7FF || data.len() > FRAME_LEN {
            return None;
        }
        let mut d = [0u8; FRAME_LEN];
        d[..data.len()].copy_from_slice(data);
        Some(Self {
            id,
            len: data.len() as u8,
            data: d,
        })
    }

    /// The data bytes, `len` of them.
    pub fn payload(&self) -> &[u8] {
        &self.data[..(self.len as usize).min(FRAME_LEN)]
    }
}

/// A 4-bit rolling counter value, 0…15.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub struct Counter4(u8);

impl Counter4 {
    /// Zero.
    pub const ZERO: Self = Self(0);

    /// The low four bits of `v`.
    pub const fn wrapping(v: u8) -> Self {
        Self(v & 0x0F)
    }

    /// The value, 0…15.
    pub const fn get(self) -> u8 {
        self.0
    }

    /// The next value (15 → 0).
    pub const fn next(self) -> Self {
        Self((self.0 + 1) & 0x0F)
    }

    /// How far `later` is ahead of `self`, 0…15 (mod 16).
    pub const fn delta_to(self, later: Self) -> u8 {
        later.0.wrapping_sub(self.0) & 0x0F
    }
}

/// A speed limit in units of [`LIMIT_SCALE_MPS`] (0.01 m/s), 0…[`LIMIT_MAX_RAW`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub struct SpeedLimit(u16);

/// Why a speed could not become a [`SpeedLimit`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpeedLimitError {
    /// NaN or negative.
    Invalid(f32),
    /// Above 60.00 m/s (the wire's range), or a raw value above [`LIMIT_MAX_RAW`].
    OutOfRange(f32),
}

impl fmt::Display for SpeedLimitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SpeedLimitError::Invalid(v) => write!(f, "speed limit {v} m/s is NaN or negative"),
            SpeedLimitError::OutOfRange(v) => {
                write!(f, "speed limit {v} m/s is above the protocol's 60.00 m/s")
            }
        }
    }
}

impl core::error::Error for SpeedLimitError {}

impl SpeedLimit {
    /// Standstill.
    pub const ZERO: Self = Self(0);
    /// The largest value the wire carries.
    pub const MAX: Self = Self(LIMIT_MAX_RAW);

    /// From raw wire units, None above [`LIMIT_MAX_RAW`].
    pub const fn from_raw(raw: u16) -> Option<Self> {
        if raw <= LIMIT_MAX_RAW {
            Some(Self(raw))
        } else {
            None
        }
    }

    /// Rounds **down** to the next 0.01 m/s, so the wire never allows more than was computed.
    /// `+inf` and values above 60 m/s are out of range; clamp before if that is meant.
    pub fn from_mps(mps: f32) -> Result<Self, SpeedLimitError> {
        if mps.is_nan() || mps < 0.0 {
            return Err(SpeedLimitError::Invalid(mps));
        }
        // Exact at the top of the range: 60.0 / 0.01 in f32 is 6000.0001.
        let raw = libm::floorf(mps * 100.0 + 1e-3);
        if raw > LIMIT_MAX_RAW as f32 {
            return Err(SpeedLimitError::OutOfRange(mps));
        }
        // Never above the request, even where the 1e-3 nudge crossed an integer.
        let raw = if raw * LIMIT_SCALE_MPS > mps && raw > 0.0 {
            raw - 1.0
        } else {
            raw
        };
        Ok(Self(raw as u16))
    }

    /// Clamps `mps` into the wire's range first (NaN → zero, fail-safe), then rounds down.
    pub fn saturating_from_mps(mps: f32) -> Self {
        if mps.is_nan() || mps <= 0.0 {
            return Self::ZERO;
        }
        Self::from_mps(mps.min(LIMIT_MAX_RAW as f32 * LIMIT_SCALE_MPS)).unwrap_or(Self::MAX)
    }

    /// Raw wire units.
    pub const fn raw(self) -> u16 {
        self.0
    }

    /// Metres per second.
    pub fn mps(self) -> f32 {
        self.0 as f32 * LIMIT_SCALE_MPS
    }
}

// ---------------------------------------------------------------------------------------------
// Errors

/// Why a received frame was rejected by a decoder. Codes ([`code`](Self::code)) are shared
/// with the C header and the vehicle status frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeError {
    /// The frame's id is not the one this decoder reads.
    UnexpectedId {
        /// Expected id.
        expected: u16,
        /// Received id.
        found: u16,
    },
    /// The data length is not 8.
    WrongLength {
        /// Received DLC.
        len: u8,
    },
    /// Byte 7 does not match the CRC of the id and bytes 0–6: corruption, or a frame sent
    /// under another id.
    BadCrc {
        /// CRC computed over the received bytes.
        computed: u8,
        /// CRC the frame carried.
        received: u8,
    },
    /// The version nibble is not [`PROTOCOL_VERSION`].
    UnsupportedVersion {
        /// The received version.
        version: u8,
    },
    /// The speed field is above [`LIMIT_MAX_RAW`].
    LimitOutOfRange {
        /// The raw value.
        raw: u16,
    },
    /// An enumerated field holds a value the protocol does not define.
    UnknownEnumValue {
        /// Which field (byte index).
        byte: u8,
        /// The value.
        value: u8,
    },
    /// Bits reserved as zero are set.
    ReservedBitsSet {
        /// Byte index.
        byte: u8,
        /// The offending bits.
        bits: u8,
    },
}

impl DecodeError {
    /// Stable numeric code (1…7), as in `fitam_bridge.h` (negated there).
    pub const fn code(&self) -> u8 {
        match self {
            DecodeError::UnexpectedId { .. } => 1,
            DecodeError::WrongLength { .. } => 2,
            DecodeError::BadCrc { .. } => 3,
            DecodeError::UnsupportedVersion { .. } => 4,
            DecodeError::LimitOutOfRange { .. } => 5,
            DecodeError::UnknownEnumValue { .. } => 6,
            DecodeError::ReservedBitsSet { .. } => 7,
        }
    }
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DecodeError::UnexpectedId { expected, found } => {
                write!(
                    f,
                    "frame id {found:#05x} is not the expected {expected:#05x}"
                )
            }
            DecodeError::WrongLength { len } => write!(f, "data length {len}, expected 8"),
            DecodeError::BadCrc { computed, received } => write!(
                f,
                "CRC mismatch: frame carries {received:#04x}, bytes give {computed:#04x}"
            ),
            DecodeError::UnsupportedVersion { version } => write!(
                f,
                "protocol version {version}, this decoder speaks {PROTOCOL_VERSION}"
            ),
            DecodeError::LimitOutOfRange { raw } => write!(
                f,
                "speed limit raw {raw} is above {LIMIT_MAX_RAW} (60.00 m/s)"
            ),
            DecodeError::UnknownEnumValue { byte, value } => {
                write!(f, "byte {byte} holds undefined value {value}")
            }
            DecodeError::ReservedBitsSet { byte, bits } => {
                write!(f, "reserved bits {bits:#04x} set in byte {byte}")
            }
        }
    }
}

impl core::error::Error for DecodeError {}

/// Checks id, length, CRC and version; returns the data and the counter.
fn open_frame(
    expected: u16,
    frame: &WireFrame,
) -> Result<(&[u8; FRAME_LEN], Counter4), DecodeError> {
    if frame.id != expected {
        return Err(DecodeError::UnexpectedId {
            expected,
            found: frame.id,
        });
    }
    if frame.len as usize != FRAME_LEN {
        return Err(DecodeError::WrongLength { len: frame.len });
    }
    let d = &frame.data;
    let computed = frame_crc(expected, d);
    if computed != d[7] {
        return Err(DecodeError::BadCrc {
            computed,
            received: d[7],
        });
    }
    let version = d[6] >> 4;
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::UnsupportedVersion { version });
    }
    Ok((d, Counter4::wrapping(d[6])))
}

/// Writes counter, version and CRC into bytes 6–7.
fn seal_frame(id: u16, mut d: [u8; FRAME_LEN], counter: Counter4) -> WireFrame {
    d[6] = (PROTOCOL_VERSION << 4) | counter.get();
    d[7] = frame_crc(id, &d);
    WireFrame {
        id,
        len: FRAME_LEN as u8,
        data: d,
    }
}

fn raw_limit(d: &[u8; FRAME_LEN], at: usize) -> Result<SpeedLimit, DecodeError> {
    let raw = u16::from_le_bytes([d[at], d[at + 1]]);
    SpeedLimit::from_raw(raw).ok_or(DecodeError::LimitOutOfRange { raw })
}

fn check_reserved(d: &[u8; FRAME_LEN], byte: usize, allowed: u8) -> Result<(), DecodeError> {
    let bits = d[byte] & !allowed;
    if bits != 0 {
        return Err(DecodeError::ReservedBitsSet {
            byte: byte as u8,
            bits,
        });
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Speed-limit command, 0x2A0

/// Why a speed limit was commanded: the sender's state when it computed it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum LimitSource {
    /// From a fresh map and pose.
    Map = 0,
    /// The map is older than the sender's timeout: safe speed.
    StaleMap = 1,
    /// The pose is older than the sender's timeout: safe speed.
    StalePose = 2,
    /// No map or no pose received yet: safe speed.
    Startup = 3,
    /// The inputs were unusable (non-finite pose, bad configuration): safe speed.
    InputFault = 4,
}

impl LimitSource {
    /// From its wire value.
    pub const fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => Self::Map,
            1 => Self::StaleMap,
            2 => Self::StalePose,
            3 => Self::Startup,
            4 => Self::InputFault,
            _ => return None,
        })
    }

    /// Whether this is a watchdog / fault state that commands the safe speed.
    pub const fn is_safe_stop(self) -> bool {
        !matches!(self, Self::Map)
    }
}

/// What bound a map-derived speed limit (bit flags of byte 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct LimitReasons(u8);

impl LimitReasons {
    /// The vehicle maximum was the binding limit.
    pub const VEHICLE_MAX: Self = Self(1 << 0);
    /// The slowest cell under the footprint was the binding limit.
    pub const FOOTPRINT: Self = Self(1 << 1);
    /// A cell in the lookahead (with braking distance) was the binding limit.
    pub const LOOKAHEAD: Self = Self(1 << 2);
    /// A cell without a confident estimate lies under the footprint or lookahead.
    pub const UNKNOWN_TERRAIN: Self = Self(1 << 3);
    /// An impassable (or invalid-cost) cell lies under the footprint or lookahead.
    pub const IMPASSABLE: Self = Self(1 << 4);
    /// Part of the footprint or lookahead lies outside the map.
    pub const OUTSIDE_MAP: Self = Self(1 << 5);
    /// All defined bits; bits 6–7 are reserved (zero).
    pub const ALL: Self = Self(0x3F);
    /// No flags.
    pub const NONE: Self = Self(0);

    /// From raw bits, None if reserved bits are set.
    pub const fn from_bits(bits: u8) -> Option<Self> {
        if bits & !Self::ALL.0 == 0 {
            Some(Self(bits))
        } else {
            None
        }
    }

    /// Raw bits.
    pub const fn bits(self) -> u8 {
        self.0
    }

    /// Whether all of `other`'s flags are set.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// Sets `other`'s flags.
    pub fn insert(&mut self, other: Self) {
        self.0 |= other.0;
    }
}

impl core::ops::BitOr for LimitReasons {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        Self(self.0 | rhs.0)
    }
}

/// The speed-limit command (id 0x2A0).
///
/// | byte | field |
/// |---|---|
/// | 0–1 | limit, u16 LE, 0.01 m/s per bit, 0…6000 (0…60.00 m/s) |
/// | 2 | [`LimitSource`] |
/// | 3 | [`LimitReasons`] bits, 6–7 reserved |
/// | 4–5 | input age, u16 LE, ms (age of the older of map and pose; 65535 = ≥ 65.5 s or none) |
/// | 6 | counter (bits 0–3), version (bits 4–7) |
/// | 7 | CRC-8/SAE-J1850 |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SpeedLimitFrame {
    /// The allowed speed.
    pub limit: SpeedLimit,
    /// Why.
    pub source: LimitSource,
    /// What bound it.
    pub reasons: LimitReasons,
    /// Age of the inputs when it was computed, ms, saturating.
    pub input_age_ms: u16,
    /// Rolling counter.
    pub counter: Counter4,
}

impl SpeedLimitFrame {
    /// The CAN frame.
    pub fn encode(&self) -> WireFrame {
        let mut d = [0u8; FRAME_LEN];
        d[0..2].copy_from_slice(&self.limit.raw().to_le_bytes());
        d[2] = self.source as u8;
        d[3] = self.reasons.bits();
        d[4..6].copy_from_slice(&self.input_age_ms.to_le_bytes());
        seal_frame(SPEED_LIMIT_ID, d, self.counter)
    }

    /// Checks and decodes one frame (no sequence check: see [`crate::rx`]).
    pub fn decode(frame: &WireFrame) -> Result<Self, DecodeError> {
        let (d, counter) = open_frame(SPEED_LIMIT_ID, frame)?;
        let limit = raw_limit(d, 0)?;
        let source = LimitSource::from_u8(d[2]).ok_or(DecodeError::UnknownEnumValue {
            byte: 2,
            value: d[2],
        })?;
        check_reserved(d, 3, LimitReasons::ALL.bits())?;
        Ok(Self {
            limit,
            source,
            reasons: LimitReasons(d[3]),
            input_age_ms: u16::from_le_bytes([d[4], d[5]]),
            counter,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Heartbeat, 0x2A1

/// The sender's state, as told by its heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum SenderState {
    /// No map or pose received yet.
    Starting = 0,
    /// Inputs fresh, limits come from the map.
    Running = 1,
    /// The watchdog commands the safe speed (stale or faulty input).
    SafeStop = 2,
}

impl SenderState {
    /// From its wire value.
    pub const fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => Self::Starting,
            1 => Self::Running,
            2 => Self::SafeStop,
            _ => return None,
        })
    }
}

/// Sender faults since the previous heartbeat (bit flags of byte 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct SenderFaults(u8);

impl SenderFaults {
    /// The map is stale.
    pub const MAP_STALE: Self = Self(1 << 0);
    /// The pose is stale.
    pub const POSE_STALE: Self = Self(1 << 1);
    /// No map received yet.
    pub const NO_MAP: Self = Self(1 << 2);
    /// No pose received yet.
    pub const NO_POSE: Self = Self(1 << 3);
    /// Error frames were received since the previous heartbeat.
    pub const BUS_ERRORS: Self = Self(1 << 4);
    /// Frames were dropped (no buffer space) since the previous heartbeat.
    pub const TX_DROPPED: Self = Self(1 << 5);
    /// All defined bits; 6–7 reserved.
    pub const ALL: Self = Self(0x3F);
    /// No faults.
    pub const NONE: Self = Self(0);

    /// From raw bits, None if reserved bits are set.
    pub const fn from_bits(bits: u8) -> Option<Self> {
        if bits & !Self::ALL.0 == 0 {
            Some(Self(bits))
        } else {
            None
        }
    }

    /// Raw bits.
    pub const fn bits(self) -> u8 {
        self.0
    }

    /// Whether all of `other`'s flags are set.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// Sets `other`'s flags.
    pub fn insert(&mut self, other: Self) {
        self.0 |= other.0;
    }
}

impl core::ops::BitOr for SenderFaults {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        Self(self.0 | rhs.0)
    }
}

/// The sender's heartbeat (id 0x2A1): lets the vehicle tell a silent sender from a quiet
/// bus, and shows why it commands the safe speed.
///
/// | byte | field |
/// |---|---|
/// | 0 | [`SenderState`] |
/// | 1 | [`SenderFaults`] bits, 6–7 reserved |
/// | 2–3 | uptime, u16 LE, seconds, saturating |
/// | 4–5 | bus problems (error frames + dropped frames + reopen attempts), u16 LE, saturating |
/// | 6 | counter (bits 0–3), version (bits 4–7) |
/// | 7 | CRC-8/SAE-J1850 |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct HeartbeatFrame {
    /// State.
    pub state: SenderState,
    /// Faults.
    pub faults: SenderFaults,
    /// Seconds since the sender started.
    pub uptime_s: u16,
    /// Bus problems since the sender started.
    pub bus_problems: u16,
    /// Rolling counter.
    pub counter: Counter4,
}

impl HeartbeatFrame {
    /// The CAN frame.
    pub fn encode(&self) -> WireFrame {
        let mut d = [0u8; FRAME_LEN];
        d[0] = self.state as u8;
        d[1] = self.faults.bits();
        d[2..4].copy_from_slice(&self.uptime_s.to_le_bytes());
        d[4..6].copy_from_slice(&self.bus_problems.to_le_bytes());
        seal_frame(HEARTBEAT_ID, d, self.counter)
    }

    /// Checks and decodes one frame.
    pub fn decode(frame: &WireFrame) -> Result<Self, DecodeError> {
        let (d, counter) = open_frame(HEARTBEAT_ID, frame)?;
        let state = SenderState::from_u8(d[0]).ok_or(DecodeError::UnknownEnumValue {
            byte: 0,
            value: d[0],
        })?;
        check_reserved(d, 1, SenderFaults::ALL.bits())?;
        Ok(Self {
            state,
            faults: SenderFaults(d[1]),
            uptime_s: u16::from_le_bytes([d[2], d[3]]),
            bus_problems: u16::from_le_bytes([d[4], d[5]]),
            counter,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Vehicle status, 0x2A2

/// What the vehicle's receiver currently applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum VehicleRxState {
    /// No valid command received yet: safe speed.
    NoCommand = 0,
    /// A fresh command is applied.
    Tracking = 1,
    /// Commands stopped arriving (or were all rejected) for longer than the timeout: safe
    /// speed.
    TimedOut = 2,
}

impl VehicleRxState {
    /// From its wire value.
    pub const fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => Self::NoCommand,
            1 => Self::Tracking,
            2 => Self::TimedOut,
            _ => return None,
        })
    }
}

/// The vehicle's report (id 0x2A2).
///
/// | byte | field |
/// |---|---|
/// | 0–1 | applied limit, u16 LE, 0.01 m/s, 0…6000 |
/// | 2 | [`VehicleRxState`] |
/// | 3 | rejected frames since start, saturating |
/// | 4 | code of the last rejection (0 none; 1–7 [`DecodeError::code`], 8 repeated counter, 9 skipped counter) |
/// | 5 | reserved, 0 |
/// | 6 | counter (bits 0–3), version (bits 4–7) |
/// | 7 | CRC-8/SAE-J1850 |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct VehicleStatusFrame {
    /// The limit the vehicle applies now.
    pub applied: SpeedLimit,
    /// Receiver state.
    pub state: VehicleRxState,
    /// Frames rejected since start, saturating at 255.
    pub rejected: u8,
    /// Code of the most recent rejection, 0 if none.
    pub last_rejection: u8,
    /// Rolling counter.
    pub counter: Counter4,
}

/// Largest code in byte 4 of [`VehicleStatusFrame`].
pub const MAX_REJECTION_CODE: u8 = 9;

impl VehicleStatusFrame {
    /// The CAN frame.
    pub fn encode(&self) -> WireFrame {
        let mut d = [0u8; FRAME_LEN];
        d[0..2].copy_from_slice(&self.applied.raw().to_le_bytes());
        d[2] = self.state as u8;
        d[3] = self.rejected;
        d[4] = self.last_rejection;
        seal_frame(VEHICLE_STATUS_ID, d, self.counter)
    }

    /// Checks and decodes one frame.
    pub fn decode(frame: &WireFrame) -> Result<Self, DecodeError> {
        let (d, counter) = open_frame(VEHICLE_STATUS_ID, frame)?;
        let applied = raw_limit(d, 0)?;
        let state = VehicleRxState::from_u8(d[2]).ok_or(DecodeError::UnknownEnumValue {
            byte: 2,
            value: d[2],
        })?;
        if d[4] > MAX_REJECTION_CODE {
            return Err(DecodeError::UnknownEnumValue {
                byte: 4,
                value: d[4],
            });
        }
        check_reserved(d, 5, 0)?;
        Ok(Self {
            applied,
            state,
            rejected: d[3],
            last_rejection: d[4],
            counter,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_sae_j1850_check_value() {
        // The catalogue's check value for CRC-8/SAE-J1850.
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
        assert_eq!(crc8_sae_j1850(b""), 0x00);
    }

    #[test]
    fn speed_limit_rounds_down_and_checks_range() {
        assert_eq!(SpeedLimit::from_mps(0.0), Ok(SpeedLimit::ZERO));
        assert_eq!(SpeedLimit::from_mps(1.239).unwrap().raw(), 123);
        assert_eq!(SpeedLimit::from_mps(2.25).unwrap().raw(), 225);
        assert_eq!(SpeedLimit::from_mps(60.0), Ok(SpeedLimit::MAX));
        assert!(matches!(
            SpeedLimit::from_mps(60.02),
            Err(SpeedLimitError::OutOfRange(_))
        ));
        assert!(matches!(
            SpeedLimit::from_mps(f32::INFINITY),
            Err(SpeedLimitError::OutOfRange(_))
        ));
        assert!(matches!(
            SpeedLimit::from_mps(-0.1),
            Err(SpeedLimitError::Invalid(_))
        ));
        assert!(matches!(
            SpeedLimit::from_mps(f32::NAN),
            Err(SpeedLimitError::Invalid(_))
        ));
        assert_eq!(
            SpeedLimit::saturating_from_mps(f32::INFINITY),
            SpeedLimit::MAX
        );
        assert_eq!(SpeedLimit::saturating_from_mps(f32::NAN), SpeedLimit::ZERO);
        assert_eq!(SpeedLimit::from_raw(6001), None);
        for raw in 0..=LIMIT_MAX_RAW {
            let v = SpeedLimit(raw).mps();
            let back = SpeedLimit::from_mps(v).unwrap();
            assert!(back.mps() <= v, "raw {raw}: {} > {v}", back.mps());
            assert_eq!(back.raw(), raw, "raw {raw} does not round-trip through m/s");
        }
    }

    #[test]
    fn counter_wraps() {
        assert_eq!(Counter4::wrapping(15).next(), Counter4::ZERO);
        assert_eq!(Counter4::wrapping(14).delta_to(Counter4::wrapping(1)), 3);
        assert_eq!(Counter4::wrapping(3).delta_to(Counter4::wrapping(3)), 0);
        assert_eq!(Counter4::wrapping(3).delta_to(Counter4::wrapping(2)), 15);
    }

    fn sample() -> SpeedLimitFrame {
        SpeedLimitFrame {
            limit: SpeedLimit::from_raw(425).unwrap(),
            source: LimitSource::Map,
            reasons: LimitReasons::LOOKAHEAD | LimitReasons::UNKNOWN_TERRAIN,
            input_age_ms: 37,
            counter: Counter4::wrapping(9),
        }
    }

    #[test]
    fn speed_limit_layout_is_the_documented_one() {
        let f = sample().encode();
        assert_eq!(f.id, 0x2A0);
        assert_eq!(f.len, 8);
        assert_eq!(&f.data[..7], &[0xA9, 0x01, 0, 0x0C, 37, 0, 0x19]);
        assert_eq!(f.data[7], frame_crc(0x2A0, &f.data));
        assert_eq!(SpeedLimitFrame::decode(&f), Ok(sample()));
    }

    #[test]
    fn every_single_bit_flip_is_rejected() {
        let f = sample().encode();
        for byte in 0..8 {
            for bit in 0..8 {
                let mut g = f;
                g.data[byte] ^= 1 << bit;
                assert!(
                    matches!(SpeedLimitFrame::decode(&g), Err(DecodeError::BadCrc { .. })),
                    "flip of byte {byte} bit {bit} accepted"
                );
            }
        }
    }

    #[test]
    fn typed_rejections() {
        let f = sample().encode();
        let mut other_id = f;
        other_id.id = HEARTBEAT_ID;
        assert_eq!(
            SpeedLimitFrame::decode(&other_id),
            Err(DecodeError::UnexpectedId {
                expected: 0x2A0,
                found: 0x2A1
            })
        );
        // The same bytes decoded as if sent under the heartbeat id fail the CRC.
        assert!(matches!(
            HeartbeatFrame::decode(&other_id),
            Err(DecodeError::BadCrc { .. })
        ));
        let mut short = f;
        short.len = 7;
        assert_eq!(
            SpeedLimitFrame::decode(&short),
            Err(DecodeError::WrongLength { len: 7 })
        );

        let reseal = |mut d: [u8; 8]| {
            d[7] = frame_crc(SPEED_LIMIT_ID, &d);
            WireFrame {
                id: SPEED_LIMIT_ID,
                len: 8,
                data: d,
            }
        };
        let mut d = f.data;
        d[0..2].copy_from_slice(&6001u16.to_le_bytes());
        assert_eq!(
            SpeedLimitFrame::decode(&reseal(d)),
            Err(DecodeError::LimitOutOfRange { raw: 6001 })
        );
        let mut d = f.data;
        d[2] = 5;
        assert_eq!(
            SpeedLimitFrame::decode(&reseal(d)),
            Err(DecodeError::UnknownEnumValue { byte: 2, value: 5 })
        );
        let mut d = f.data;
        d[3] |= 0x80;
        assert_eq!(
            SpeedLimitFrame::decode(&reseal(d)),
            Err(DecodeError::ReservedBitsSet {
                byte: 3,
                bits: 0x80
            })
        );
        let mut d = f.data;
        d[6] = 0x29;
        assert_eq!(
            SpeedLimitFrame::decode(&reseal(d)),
            Err(DecodeError::UnsupportedVersion { version: 2 })
        );
    }

    #[test]
    fn heartbeat_and_status_round_trip() {
        let hb = HeartbeatFrame {
            state: SenderState::SafeStop,
            faults: SenderFaults::MAP_STALE | SenderFaults::BUS_ERRORS,
            uptime_s: 65535,
            bus_problems: 3,
            counter: Counter4::wrapping(15),
        };
        assert_eq!(HeartbeatFrame::decode(&hb.encode()), Ok(hb));
        let st = VehicleStatusFrame {
            applied: SpeedLimit::from_raw(6000).unwrap(),
            state: VehicleRxState::TimedOut,
            rejected: 255,
            last_rejection: 9,
            counter: Counter4::ZERO,
        };
        assert_eq!(VehicleStatusFrame::decode(&st.encode()), Ok(st));
        let mut bad = st.encode();
        bad.data[4] = 10;
        bad.data[7] = frame_crc(VEHICLE_STATUS_ID, &bad.data);
        assert_eq!(
            VehicleStatusFrame::decode(&bad),
            Err(DecodeError::UnknownEnumValue { byte: 4, value: 10 })
        );
    }
}
