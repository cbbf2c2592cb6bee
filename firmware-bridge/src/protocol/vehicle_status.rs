//! The vehicle's status report, id 0x2A2 (vehicle → robot).

use super::envelope::{check_reserved, open_frame, seal_frame};
use super::speed::raw_limit;
use super::{Counter4, DecodeError, FRAME_LEN, SpeedLimit, VEHICLE_STATUS_ID, WireFrame};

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
    use crate::protocol::frame_crc;

    #[test]
    fn status_round_trips_and_rejects_unknown_codes() {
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
