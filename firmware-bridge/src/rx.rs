//! The vehicle side: sequence checking of received commands and the limit to apply, with a
//! timeout to the safe speed. no_std, no alloc, fixed size (a C controller keeps one in a
//! static through `fitam_bridge.h`).
//!
//! Counter rule (per frame id): the first frame, and the first after a timeout, sets the
//! reference. Then with `delta = (received − last) mod 16`:
//! - `delta == 0` → [`SequenceError::Repeated`] (a replay or a stuck sender); the reference
//!   stays;
//! - `1 ≤ delta ≤ max_counter_delta` → accepted; `delta − 1` frames were lost;
//! - `max_counter_delta < delta < 8` → [`SequenceError::Skipped`] (too many lost): rejected,
//!   and the reference moves to the received counter, so a sender that really continued from
//!   there is accepted from its next frame on;
//! - `delta ≥ 8` → [`SequenceError::Skipped`] too, but the frame is taken as older than the
//!   reference (out of order, or replayed) and the reference stays.
//!
//! Timeout rule: the commanded limit applies for `timeout_ms` after the last **accepted**
//! frame; afterwards, or before any frame, the safe speed applies. Rejected frames never
//! refresh it. Times are a wrapping `u32` millisecond tick, as firmware timers are.
//!
//! Limits of a 4-bit counter without a key: a frame replayed 16 frames later, or the first
//! frame after a timeout, cannot be told from a fresh one. The protection is against faults
//! (repetition, loss, reordering, corruption, a stuck or restarted sender), not an attacker.

use core::fmt;

use crate::protocol::{
    Counter4, DecodeError, SpeedLimit, SpeedLimitFrame, VehicleRxState, VehicleStatusFrame,
    WireFrame,
};

/// Why a frame was rejected for its counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SequenceError {
    /// The counter did not advance: the same frame again, or a replay.
    Repeated {
        /// The repeated value.
        counter: u8,
    },
    /// The counter jumped by more than allowed, or went backwards (out of order).
    Skipped {
        /// The counter that would have been accepted next.
        expected: u8,
        /// The counter received.
        received: u8,
    },
}

impl fmt::Display for SequenceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SequenceError::Repeated { counter } => {
                write!(f, "counter {counter} repeated (replayed or stuck frame)")
            }
            SequenceError::Skipped { expected, received } => write!(
                f,
                "counter {received} where {expected} was expected (frames lost or out of order)"
            ),
        }
    }
}

impl core::error::Error for SequenceError {}

/// Tracks one id's rolling counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SequenceTracker {
    last: Option<Counter4>,
    max_delta: u8,
}

impl SequenceTracker {
    /// A tracker that accepts jumps of up to `max_delta` (1 = no frame may be lost; clamped to
    /// 1…7 so that a reorder is always caught).
    pub const fn new(max_delta: u8) -> Self {
        let max_delta = if max_delta < 1 {
            1
        } else if max_delta > 7 {
            7
        } else {
            max_delta
        };
        Self {
            last: None,
            max_delta,
        }
    }

    /// Checks `counter`; on success returns how many frames were lost before it.
    pub fn check(&mut self, counter: Counter4) -> Result<u8, SequenceError> {
        let Some(last) = self.last else {
            self.last = Some(counter);
            return Ok(0);
        };
        let delta = last.delta_to(counter);
        if delta == 0 {
            return Err(SequenceError::Repeated {
                counter: counter.get(),
            });
        }
        if delta > self.max_delta {
            if delta < 8 {
                self.last = Some(counter);
            }
            return Err(SequenceError::Skipped {
                expected: last.next().get(),
                received: counter.get(),
            });
        }
        self.last = Some(counter);
        Ok(delta - 1)
    }

    /// Forgets the reference (the next frame is accepted whatever its counter).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

/// Why the receiver rejected a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RxError {
    /// The frame itself is invalid.
    Decode(DecodeError),
    /// The frame is valid but out of sequence.
    Sequence(SequenceError),
}

impl RxError {
    /// Code for the vehicle status frame and the C API: 1–7 decode errors, 8 repeated, 9
    /// skipped.
    pub const fn code(&self) -> u8 {
        match self {
            RxError::Decode(e) => e.code(),
            RxError::Sequence(SequenceError::Repeated { .. }) => 8,
            RxError::Sequence(SequenceError::Skipped { .. }) => 9,
        }
    }
}

impl fmt::Display for RxError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RxError::Decode(e) => write!(f, "rejected frame: {e}"),
            RxError::Sequence(e) => write!(f, "rejected frame: {e}"),
        }
    }
}

impl core::error::Error for RxError {}

impl From<DecodeError> for RxError {
    fn from(e: DecodeError) -> Self {
        RxError::Decode(e)
    }
}

impl From<SequenceError> for RxError {
    fn from(e: SequenceError) -> Self {
        RxError::Sequence(e)
    }
}

/// Receiver settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RxConfig {
    /// How long an accepted command stays valid, ms. Default 200 (four periods of the default
    /// 50 ms sender).
    pub timeout_ms: u32,
    /// Applied before the first command and after a timeout. Default 0 (stop).
    pub safe_limit: SpeedLimit,
    /// Largest accepted counter jump (see the module docs). Default 2: one lost frame is
    /// tolerated.
    pub max_counter_delta: u8,
}

impl Default for RxConfig {
    fn default() -> Self {
        Self {
            timeout_ms: 200,
            safe_limit: SpeedLimit::ZERO,
            max_counter_delta: 2,
        }
    }
}

/// The limit to apply now, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AppliedLimit {
    /// The limit.
    pub limit: SpeedLimit,
    /// Why.
    pub state: VehicleRxState,
}

/// A command accepted by [`SpeedLimitReceiver::on_frame`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Accepted {
    /// The decoded command.
    pub command: SpeedLimitFrame,
    /// Frames lost just before it.
    pub lost: u8,
}

/// The vehicle's speed-limit receiver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpeedLimitReceiver {
    config: RxConfig,
    sequence: SequenceTracker,
    /// Last accepted limit and when.
    last: Option<(SpeedLimit, u32)>,
    timed_out: bool,
    rejected: u32,
    last_rejection: Option<RxError>,
    status_counter: Counter4,
}

impl SpeedLimitReceiver {
    /// A receiver that applies the safe speed until the first valid command.
    pub const fn new(config: RxConfig) -> Self {
        Self {
            config,
            sequence: SequenceTracker::new(config.max_counter_delta),
            last: None,
            timed_out: false,
            rejected: 0,
            last_rejection: None,
            status_counter: Counter4::ZERO,
        }
    }

    /// The settings.
    pub fn config(&self) -> &RxConfig {
        &self.config
    }

    /// Feeds one received frame (call it only for [`SPEED_LIMIT_ID`](crate::protocol::SPEED_LIMIT_ID),
    /// or let it reject other ids).
    pub fn on_frame(&mut self, frame: &WireFrame, now_ms: u32) -> Result<Accepted, RxError> {
        // Let a timeout that expired since the last call reset the sequence first.
        self.limit(now_ms);
        let result = self.check(frame);
        match result {
            Ok(a) => {
                self.last = Some((a.command.limit, now_ms));
                self.timed_out = false;
            }
            Err(e) => {
                self.rejected = self.rejected.saturating_add(1);
                self.last_rejection = Some(e);
            }
        }
        result
    }

    fn check(&mut self, frame: &WireFrame) -> Result<Accepted, RxError> {
        let command = SpeedLimitFrame::decode(frame)?;
        let lost = self.sequence.check(command.counter)?;
        Ok(Accepted { command, lost })
    }

    /// The limit to apply at `now_ms`.
    pub fn limit(&mut self, now_ms: u32) -> AppliedLimit {
        let safe = self.config.safe_limit;
        match self.last {
            None => AppliedLimit {
                limit: safe,
                state: VehicleRxState::NoCommand,
            },
            Some((limit, at))
                if !self.timed_out && now_ms.wrapping_sub(at) <= self.config.timeout_ms =>
            {
                // A safe limit above the commanded one never raises it.
                AppliedLimit {
                    limit,
                    state: VehicleRxState::Tracking,
                }
            }
            Some(_) => {
                // Latched, so that the tick wrapping after 49 days cannot revive an old command.
                // A restarted or recovered sender is accepted at once, whatever its counter.
                if !self.timed_out {
                    self.sequence.reset();
                }
                self.timed_out = true;
                AppliedLimit {
                    limit: safe,
                    state: VehicleRxState::TimedOut,
                }
            }
        }
    }

    /// Frames rejected since start.
    pub fn rejected(&self) -> u32 {
        self.rejected
    }

    /// The most recent rejection.
    pub fn last_rejection(&self) -> Option<RxError> {
        self.last_rejection
    }

    /// The next status frame to send back, with its own rolling counter.
    pub fn status_frame(&mut self, now_ms: u32) -> VehicleStatusFrame {
        let applied = self.limit(now_ms);
        let counter = self.status_counter;
        self.status_counter = counter.next();
        VehicleStatusFrame {
            applied: applied.limit,
            state: applied.state,
            rejected: self.rejected.min(255) as u8,
            last_rejection: self.last_rejection.map_or(0, |e| e.code()),
            counter,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{LimitReasons, LimitSource};

    fn cmd(raw: u16, counter: u8) -> WireFrame {
        SpeedLimitFrame {
            limit: SpeedLimit::from_raw(raw).unwrap(),
            source: LimitSource::Map,
            reasons: LimitReasons::FOOTPRINT,
            input_age_ms: 10,
            counter: Counter4::wrapping(counter),
        }
        .encode()
    }

    #[test]
    fn sequence_rules() {
        let mut s = SequenceTracker::new(2);
        assert_eq!(s.check(Counter4::wrapping(14)), Ok(0));
        assert_eq!(s.check(Counter4::wrapping(15)), Ok(0));
        assert_eq!(s.check(Counter4::wrapping(1)), Ok(1)); // wraps, one lost
        assert_eq!(
            s.check(Counter4::wrapping(1)),
            Err(SequenceError::Repeated { counter: 1 })
        );
        // 0 is behind 1 (out of order): rejected, the reference stays at 1.
        assert_eq!(
            s.check(Counter4::wrapping(0)),
            Err(SequenceError::Skipped {
                expected: 2,
                received: 0
            })
        );
        assert_eq!(s.check(Counter4::wrapping(2)), Ok(0));
        // A forward jump of 4: rejected, resynchronised on 6, so 7 is accepted.
        assert_eq!(
            s.check(Counter4::wrapping(6)),
            Err(SequenceError::Skipped {
                expected: 3,
                received: 6
            })
        );
        assert_eq!(s.check(Counter4::wrapping(7)), Ok(0));
        let mut strict = SequenceTracker::new(1);
        strict.check(Counter4::ZERO).unwrap();
        assert!(strict.check(Counter4::wrapping(2)).is_err());
    }

    #[test]
    fn safe_speed_before_first_command_and_after_timeout() {
        let mut rx = SpeedLimitReceiver::new(RxConfig {
            safe_limit: SpeedLimit::from_raw(50).unwrap(),
            ..RxConfig::default()
        });
        assert_eq!(
            rx.limit(0),
            AppliedLimit {
                limit: SpeedLimit::from_raw(50).unwrap(),
                state: VehicleRxState::NoCommand
            }
        );
        rx.on_frame(&cmd(300, 0), 1000).unwrap();
        assert_eq!(rx.limit(1200).limit.raw(), 300);
        assert_eq!(
            rx.limit(1201),
            AppliedLimit {
                limit: SpeedLimit::from_raw(50).unwrap(),
                state: VehicleRxState::TimedOut
            }
        );
        // Latched even if the tick were to come back.
        assert_eq!(rx.limit(1100).state, VehicleRxState::TimedOut);
        rx.on_frame(&cmd(250, 1), 1300).unwrap();
        assert_eq!(rx.limit(1300).limit.raw(), 250);
    }

    #[test]
    fn rejected_frames_do_not_refresh_the_command() {
        let mut rx = SpeedLimitReceiver::new(RxConfig::default());
        rx.on_frame(&cmd(300, 3), 0).unwrap();
        // A replay of the same frame keeps being rejected; the timeout still runs from t = 0.
        for t in [50, 100, 150, 200] {
            assert_eq!(
                rx.on_frame(&cmd(300, 3), t),
                Err(RxError::Sequence(SequenceError::Repeated { counter: 3 }))
            );
        }
        let mut corrupt = cmd(300, 4);
        corrupt.data[0] ^= 0x10;
        assert!(matches!(
            rx.on_frame(&corrupt, 210),
            Err(RxError::Decode(DecodeError::BadCrc { .. }))
        ));
        assert_eq!(rx.limit(201).state, VehicleRxState::TimedOut);
        assert_eq!(rx.rejected(), 5);
        let status = rx.status_frame(201);
        assert_eq!((status.rejected, status.last_rejection), (5, 3));
        assert_eq!(status.applied, SpeedLimit::ZERO);
    }

    #[test]
    fn timeout_across_tick_wrap() {
        let mut rx = SpeedLimitReceiver::new(RxConfig::default());
        rx.on_frame(&cmd(100, 0), u32::MAX - 10).unwrap();
        assert_eq!(rx.limit(100).state, VehicleRxState::Tracking);
        assert_eq!(rx.limit(190).state, VehicleRxState::TimedOut);
    }
}
