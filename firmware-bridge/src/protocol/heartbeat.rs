//! The sender's heartbeat, id 0x2A1 (robot → vehicle).

use super::envelope::{check_reserved, open_frame, seal_frame};
use super::{Counter4, DecodeError, FRAME_LEN, HEARTBEAT_ID, WireFrame};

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

bitflags::bitflags! {
    /// Sender faults since the previous heartbeat (bit flags of byte 1).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct SenderFaults: u8 {
        /// The map is stale.
        const MAP_STALE = 1 << 0;
        /// The pose is stale.
        const POSE_STALE = 1 << 1;
        /// No map received yet.
        const NO_MAP = 1 << 2;
        /// No pose received yet.
        const NO_POSE = 1 << 3;
        /// Error frames were received since the previous heartbeat.
        const BUS_ERRORS = 1 << 4;
        /// Frames were dropped (no buffer space) since the previous heartbeat.
        const TX_DROPPED = 1 << 5;
    }
}

impl SenderFaults {
    /// All defined bits; 6–7 reserved.
    pub const ALL: Self = Self::all();
    /// No faults.
    pub const NONE: Self = Self::empty();
}

impl Default for SenderFaults {
    /// No flags.
    fn default() -> Self {
        Self::NONE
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
            faults: SenderFaults::from_bits_retain(d[1]),
            uptime_s: u16::from_le_bytes([d[2], d[3]]),
            bus_problems: u16::from_le_bytes([d[4], d[5]]),
            counter,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_bits_are_the_wire_ones() {
        // The values of byte 1, as in the DBC.
        let bits = [
            SenderFaults::MAP_STALE,
            SenderFaults::POSE_STALE,
            SenderFaults::NO_MAP,
            SenderFaults::NO_POSE,
            SenderFaults::BUS_ERRORS,
            SenderFaults::TX_DROPPED,
        ]
        .map(|f| f.bits());
        assert_eq!(bits, [0x01, 0x02, 0x04, 0x08, 0x10, 0x20]);
        assert_eq!(SenderFaults::ALL.bits(), 0x3F);
        assert_eq!(SenderFaults::default(), SenderFaults::NONE);
        assert_eq!(SenderFaults::from_bits(0x40), None);
    }

    #[test]
    fn heartbeat_round_trips() {
        let hb = HeartbeatFrame {
            state: SenderState::SafeStop,
            faults: SenderFaults::MAP_STALE | SenderFaults::BUS_ERRORS,
            uptime_s: 65535,
            bus_problems: 3,
            counter: Counter4::wrapping(15),
        };
        assert_eq!(HeartbeatFrame::decode(&hb.encode()), Ok(hb));
    }
}
