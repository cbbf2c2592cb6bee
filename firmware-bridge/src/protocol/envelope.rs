//! What every frame of the protocol shares: the raw CAN frame, the rolling counter, the
//! decode errors, and the protection bytes 6–7 (counter, version, CRC) that sealing writes
//! and opening checks.

use core::fmt;

use super::{FRAME_LEN, LIMIT_MAX_RAW, PROTOCOL_VERSION, frame_crc};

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
pub(super) fn open_frame(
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
pub(super) fn seal_frame(id: u16, mut d: [u8; FRAME_LEN], counter: Counter4) -> WireFrame {
    d[6] = (PROTOCOL_VERSION << 4) | counter.get();
    d[7] = frame_crc(id, &d);
    WireFrame {
        id,
        len: FRAME_LEN as u8,
        data: d,
    }
}

pub(super) fn check_reserved(
    d: &[u8; FRAME_LEN],
    byte: usize,
    allowed: u8,
) -> Result<(), DecodeError> {
    let bits = d[byte] & !allowed;
    if bits != 0 {
        return Err(DecodeError::ReservedBitsSet {
            byte: byte as u8,
            bits,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counter_wraps() {
        assert_eq!(Counter4::wrapping(15).next(), Counter4::ZERO);
        assert_eq!(Counter4::wrapping(14).delta_to(Counter4::wrapping(1)), 3);
        assert_eq!(Counter4::wrapping(3).delta_to(Counter4::wrapping(3)), 0);
        assert_eq!(Counter4::wrapping(3).delta_to(Counter4::wrapping(2)), 15);
    }
}
