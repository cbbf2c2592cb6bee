//! Speed values on the wire: 0.01 m/s per bit, rounded down.

use core::fmt;

use super::{DecodeError, FRAME_LEN, LIMIT_MAX_RAW, LIMIT_SCALE_MPS};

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

pub(super) fn raw_limit(d: &[u8; FRAME_LEN], at: usize) -> Result<SpeedLimit, DecodeError> {
    let raw = u16::from_le_bytes([d[at], d[at + 1]]);
    SpeedLimit::from_raw(raw).ok_or(DecodeError::LimitOutOfRange { raw })
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
