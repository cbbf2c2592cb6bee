//! The speed-limit command, id 0x2A0 (robot → vehicle).

use super::envelope::{check_reserved, open_frame, seal_frame};
use super::speed::raw_limit;
use super::{Counter4, DecodeError, FRAME_LEN, SPEED_LIMIT_ID, SpeedLimit, WireFrame};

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

bitflags::bitflags! {
    /// What bound a map-derived speed limit (bit flags of byte 3).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct LimitReasons: u8 {
        /// The vehicle maximum was the binding limit.
        const VEHICLE_MAX = 1 << 0;
        /// The slowest cell under the footprint was the binding limit.
        const FOOTPRINT = 1 << 1;
        /// A cell in the lookahead (with braking distance) was the binding limit.
        const LOOKAHEAD = 1 << 2;
        /// A cell without a confident estimate lies under the footprint or lookahead.
        const UNKNOWN_TERRAIN = 1 << 3;
        /// An impassable (or invalid-cost) cell lies under the footprint or lookahead.
        const IMPASSABLE = 1 << 4;
        /// Part of the footprint or lookahead lies outside the map.
        const OUTSIDE_MAP = 1 << 5;
    }
}

impl LimitReasons {
    /// All defined bits; bits 6–7 are reserved (zero).
    pub const ALL: Self = Self::all();
    /// No flags.
    pub const NONE: Self = Self::empty();
}

impl Default for LimitReasons {
    /// No flags.
    fn default() -> Self {
        Self::NONE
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
            reasons: LimitReasons::from_bits_retain(d[3]),
            input_age_ms: u16::from_le_bytes([d[4], d[5]]),
            counter,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{HEARTBEAT_ID, HeartbeatFrame, frame_crc};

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
    fn reason_bits_are_the_wire_ones() {
        // The values of byte 3, as in `fitam_bridge.h` and the DBC.
        let bits = [
            LimitReasons::VEHICLE_MAX,
            LimitReasons::FOOTPRINT,
            LimitReasons::LOOKAHEAD,
            LimitReasons::UNKNOWN_TERRAIN,
            LimitReasons::IMPASSABLE,
            LimitReasons::OUTSIDE_MAP,
        ]
        .map(|r| r.bits());
        assert_eq!(bits, [0x01, 0x02, 0x04, 0x08, 0x10, 0x20]);
        assert_eq!(LimitReasons::ALL.bits(), 0x3F);
        assert_eq!(LimitReasons::NONE.bits(), 0);
        assert_eq!(LimitReasons::default(), LimitReasons::NONE);
        assert_eq!(LimitReasons::from_bits(0x3F), Some(LimitReasons::ALL));
        assert_eq!(LimitReasons::from_bits(0x40), None);
        assert_eq!(LimitReasons::from_bits(0x80), None);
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
}
