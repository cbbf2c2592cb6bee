//! The robot-computer side: every period, compute the speed limit from the newest map and
//! pose and send it, whether or not it changed; a watchdog commands the safe speed instead
//! when an input is missing or older than its timeout; bus errors are survived.
//!
//! Watchdog semantics: an input is fresh while `now − received ≤ timeout`. Each cycle checks
//! freshness before computing, so the first frame sent after an input goes stale carries the
//! safe speed: at most one period after the timeout expires.
//!
//! Bus errors: a full transmit queue (error-passive, nobody acknowledging) drops that
//! period's frame and goes on: the next period sends a fresh value, never a backlog. Bus-off,
//! a vanished or downed interface, or a kernel without CAN close the socket and reopen it with
//! exponential backoff (initial, doubling per failure, capped, reset by the first frame that
//! gets through); the command keeps being computed meanwhile,
//! so the first frame after recovery is current. The rolling counter advances only for frames
//! the kernel accepted, so the vehicle sees no gap for a frame that never reached the bus.

use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use log::{debug, error, info, warn};

use crate::clock::Clock;
use crate::input::{MapSource, PoseSource};
use crate::limit::{LimitConfig, LimitConfigError, speed_limit};
use crate::protocol::{
    Counter4, HEARTBEAT_ID, HeartbeatFrame, LimitReasons, LimitSource, SPEED_LIMIT_ID,
    SenderFaults, SenderState, SpeedLimit, SpeedLimitFrame, VEHICLE_STATUS_ID, VehicleStatusFrame,
    WireFrame,
};
use crate::rx::SequenceTracker;
use crate::transport::{BusEvent, CanTransport, TransportError};

/// Sender settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SenderConfig {
    /// Period of the speed-limit frame. Default 50 ms (20 Hz).
    pub period: Duration,
    /// Period of the heartbeat. Default 250 ms.
    pub heartbeat_period: Duration,
    /// A map older than this is stale. Default 500 ms.
    pub map_timeout: Duration,
    /// A pose older than this is stale. Default 200 ms.
    pub pose_timeout: Duration,
    /// Commanded while an input is missing, stale or unusable, m/s. Default 0 (stop).
    pub safe_speed_mps: f32,
    /// Vehicle geometry and dynamics.
    pub limit: LimitConfig,
    /// First reopen delay after a link failure. Default 100 ms.
    pub backoff_initial: Duration,
    /// Longest reopen delay. Default 5 s.
    pub backoff_max: Duration,
    /// At most this many received frames are handled per cycle. Default 64.
    pub max_rx_per_cycle: usize,
}

impl Default for SenderConfig {
    fn default() -> Self {
        Self {
            period: Duration::from_millis(50),
            heartbeat_period: Duration::from_millis(250),
            map_timeout: Duration::from_millis(500),
            pose_timeout: Duration::from_millis(200),
            safe_speed_mps: 0.0,
            limit: LimitConfig::default(),
            backoff_initial: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
            max_rx_per_cycle: 64,
        }
    }
}

/// Why a [`SenderConfig`] is unusable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SenderConfigError {
    /// A duration is zero, or the backoff cap is below its start.
    InvalidDuration {
        /// Field name.
        field: &'static str,
    },
    /// The safe speed is NaN, negative or above the vehicle maximum.
    InvalidSafeSpeed(f32),
    /// The limit settings.
    Limit(LimitConfigError),
}

impl fmt::Display for SenderConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SenderConfigError::InvalidDuration { field } => {
                write!(
                    f,
                    "sender setting {field} must be positive (and backoff_max ≥ backoff_initial)"
                )
            }
            SenderConfigError::InvalidSafeSpeed(v) => {
                write!(f, "safe speed {v} m/s must be in [0, vehicle_max_mps]")
            }
            SenderConfigError::Limit(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for SenderConfigError {}

impl SenderConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), SenderConfigError> {
        for (field, d) in [
            ("period", self.period),
            ("heartbeat_period", self.heartbeat_period),
            ("map_timeout", self.map_timeout),
            ("pose_timeout", self.pose_timeout),
            ("backoff_initial", self.backoff_initial),
        ] {
            if d.is_zero() {
                return Err(SenderConfigError::InvalidDuration { field });
            }
        }
        if self.backoff_max < self.backoff_initial {
            return Err(SenderConfigError::InvalidDuration {
                field: "backoff_max",
            });
        }
        self.limit.validate().map_err(SenderConfigError::Limit)?;
        let s = self.safe_speed_mps;
        if !(s >= 0.0 && s <= self.limit.vehicle_max_mps) {
            return Err(SenderConfigError::InvalidSafeSpeed(s));
        }
        Ok(())
    }
}

/// Counters since start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SenderStats {
    /// Cycles run.
    pub cycles: u64,
    /// Speed-limit frames the kernel accepted.
    pub limits_sent: u64,
    /// Heartbeats the kernel accepted.
    pub heartbeats_sent: u64,
    /// Cycles whose command was the safe speed because of the watchdog or an input fault.
    pub safe_stop_cycles: u64,
    /// Frames dropped for lack of buffer space.
    pub tx_dropped: u64,
    /// Error frames received.
    pub error_frames: u64,
    /// Bus-off events.
    pub bus_off: u64,
    /// Times the link went down (bus-off, interface gone or down, other I/O errors).
    pub link_failures: u64,
    /// Failed open attempts.
    pub open_failures: u64,
    /// Successful opens (the first one included).
    pub opens: u64,
    /// Vehicle status frames accepted.
    pub vehicle_status_rx: u64,
    /// Vehicle status frames rejected (decode or sequence).
    pub vehicle_status_rejected: u64,
}

/// What one cycle did.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleReport {
    /// Clock time of the cycle.
    pub at: Duration,
    /// The command of this cycle (its counter is the one it was, or would have been, sent
    /// with).
    pub command: SpeedLimitFrame,
    /// Whether the kernel accepted it.
    pub sent: bool,
    /// Whether a heartbeat went out too.
    pub heartbeat_sent: bool,
    /// Whether the link is up after the cycle.
    pub link_up: bool,
    /// The transport error of this cycle, if any.
    pub error: Option<TransportError>,
}

#[derive(Debug, Clone)]
enum Link {
    Up,
    Down {
        retry_at: Duration,
        attempts: u32,
        last_error: Option<TransportError>,
    },
}

/// The cyclic speed-limit sender.
pub struct SpeedLimitSender<T, M, P, C> {
    cfg: SenderConfig,
    safe_limit: SpeedLimit,
    transport: T,
    maps: M,
    poses: P,
    clock: C,
    link: Link,
    /// Delay before the next reopen attempt; doubles per failure (a failed open, or a link
    /// that fails again before any frame got through), back to the initial value once a frame
    /// is sent, so an interface that opens but cannot send is not hammered.
    backoff: Duration,
    limit_counter: Counter4,
    heartbeat_counter: Counter4,
    next_heartbeat: Duration,
    started: Duration,
    pending_faults: SenderFaults,
    drop_streak: u64,
    stats: SenderStats,
    vehicle: Option<(VehicleStatusFrame, Duration)>,
    vehicle_sequence: SequenceTracker,
}

impl<T: CanTransport, M: MapSource, P: PoseSource, C: Clock> SpeedLimitSender<T, M, P, C> {
    /// A sender; no I/O happens until the first [`cycle`](Self::cycle), which opens the
    /// transport.
    pub fn new(
        cfg: SenderConfig,
        transport: T,
        maps: M,
        poses: P,
        clock: C,
    ) -> Result<Self, SenderConfigError> {
        cfg.validate()?;
        let safe_limit = SpeedLimit::from_mps(cfg.safe_speed_mps)
            .map_err(|_| SenderConfigError::InvalidSafeSpeed(cfg.safe_speed_mps))?;
        let now = clock.now();
        Ok(Self {
            cfg,
            safe_limit,
            transport,
            maps,
            poses,
            clock,
            link: Link::Down {
                retry_at: now,
                attempts: 0,
                last_error: None,
            },
            backoff: cfg.backoff_initial,
            limit_counter: Counter4::ZERO,
            heartbeat_counter: Counter4::ZERO,
            next_heartbeat: now,
            started: now,
            pending_faults: SenderFaults::NONE,
            drop_streak: 0,
            stats: SenderStats::default(),
            vehicle: None,
            vehicle_sequence: SequenceTracker::new(2),
        })
    }

    /// Counters since start.
    pub fn stats(&self) -> &SenderStats {
        &self.stats
    }

    /// Whether the link is up.
    pub fn link_up(&self) -> bool {
        matches!(self.link, Link::Up)
    }

    /// Why the link is down, if it is and an attempt failed.
    pub fn link_error(&self) -> Option<&TransportError> {
        match &self.link {
            Link::Up => None,
            Link::Down { last_error, .. } => last_error.as_ref(),
        }
    }

    /// The newest accepted vehicle status and when it arrived.
    pub fn vehicle_status(&self) -> Option<(VehicleStatusFrame, Duration)> {
        self.vehicle
    }

    /// The transport.
    pub fn transport(&self) -> &T {
        &self.transport
    }

    /// Cycles every period until `stop` is set. A late cycle does not cause a burst: the
    /// schedule restarts from now.
    pub fn run_until(&mut self, stop: &AtomicBool) {
        let mut next = self.clock.now();
        while !stop.load(Ordering::Relaxed) {
            self.cycle();
            next += self.cfg.period;
            let now = self.clock.now();
            if next < now {
                next = now;
            }
            self.clock.sleep_until(next);
        }
    }

    /// One period: maintain the link, read the bus, decide, send.
    pub fn cycle(&mut self) -> CycleReport {
        let now = self.clock.now();
        self.stats.cycles += 1;
        let mut error = None;
        if let Link::Down { retry_at, .. } = self.link
            && now >= retry_at
        {
            self.try_open(now);
        }
        if self.link_up() {
            self.drain_rx(now, &mut error);
        }
        let (mut command, state, faults) = self.decide(now);
        if command.source.is_safe_stop() {
            self.stats.safe_stop_cycles += 1;
        }
        command.counter = self.limit_counter;
        let mut sent = false;
        if self.link_up() {
            match self.transmit(now, &command.encode()) {
                Ok(()) => {
                    sent = true;
                    self.stats.limits_sent += 1;
                    self.limit_counter = self.limit_counter.next();
                }
                Err(e) => error = Some(e),
            }
        }
        let mut heartbeat_sent = false;
        if self.link_up() && now >= self.next_heartbeat {
            let hb = HeartbeatFrame {
                state,
                faults: faults | self.pending_faults,
                uptime_s: now
                    .saturating_sub(self.started)
                    .as_secs()
                    .min(u16::MAX as u64) as u16,
                bus_problems: (self.stats.error_frames
                    + self.stats.tx_dropped
                    + self.stats.open_failures
                    + self.stats.link_failures)
                    .min(u16::MAX as u64) as u16,
                counter: self.heartbeat_counter,
            };
            match self.transmit(now, &hb.encode()) {
                Ok(()) => {
                    heartbeat_sent = true;
                    self.stats.heartbeats_sent += 1;
                    self.heartbeat_counter = self.heartbeat_counter.next();
                    self.pending_faults = SenderFaults::NONE;
                }
                Err(e) => error = error.or(Some(e)),
            }
            self.next_heartbeat = (self.next_heartbeat + self.cfg.heartbeat_period).max(now);
        }
        CycleReport {
            at: now,
            command,
            sent,
            heartbeat_sent,
            link_up: self.link_up(),
            error,
        }
    }

    /// The command of this cycle (counter not yet set), the heartbeat state and the faults.
    fn decide(&mut self, now: Duration) -> (SpeedLimitFrame, SenderState, SenderFaults) {
        let cfg = self.cfg;
        let pose = self.poses.latest_pose();
        let pose_age = pose.map(|(_, t)| now.saturating_sub(t));
        let outcome = self.maps.with_latest(|map, received| {
            let map_age = now.saturating_sub(received);
            let limit = match pose {
                Some((p, _))
                    if map_age <= cfg.map_timeout
                        && pose_age.is_some_and(|a| a <= cfg.pose_timeout) =>
                {
                    Some(speed_limit(map, &p, &cfg.limit))
                }
                _ => None,
            };
            (map_age, limit)
        });
        let safe_limit = self.safe_limit;
        let age_ms = |d: Option<Duration>| {
            d.map_or(u16::MAX, |d| d.as_millis().min(u16::MAX as u128) as u16)
        };
        let safe = |source, faults, age| {
            let state = if source == LimitSource::Startup {
                SenderState::Starting
            } else {
                SenderState::SafeStop
            };
            let frame = SpeedLimitFrame {
                limit: safe_limit,
                source,
                reasons: LimitReasons::NONE,
                input_age_ms: age,
                counter: Counter4::ZERO,
            };
            (frame, state, faults)
        };
        let Some((map_age, limit)) = outcome else {
            let mut f = SenderFaults::NO_MAP;
            if pose.is_none() {
                f.insert(SenderFaults::NO_POSE);
            }
            return safe(LimitSource::Startup, f, u16::MAX);
        };
        let Some(pose_age) = pose_age else {
            return safe(LimitSource::Startup, SenderFaults::NO_POSE, u16::MAX);
        };
        let oldest = age_ms(Some(map_age.max(pose_age)));
        let mut stale = SenderFaults::NONE;
        if map_age > cfg.map_timeout {
            stale.insert(SenderFaults::MAP_STALE);
        }
        if pose_age > cfg.pose_timeout {
            stale.insert(SenderFaults::POSE_STALE);
        }
        if stale.contains(SenderFaults::MAP_STALE) {
            return safe(LimitSource::StaleMap, stale, oldest);
        }
        if stale.contains(SenderFaults::POSE_STALE) {
            return safe(LimitSource::StalePose, stale, oldest);
        }
        match limit {
            Some(Ok(d)) => {
                let frame = SpeedLimitFrame {
                    limit: SpeedLimit::saturating_from_mps(d.limit_mps),
                    source: LimitSource::Map,
                    reasons: d.reasons,
                    input_age_ms: oldest,
                    counter: Counter4::ZERO,
                };
                (frame, SenderState::Running, SenderFaults::NONE)
            }
            Some(Err(e)) => {
                warn!("speed limit not computable, commanding the safe speed: {e}");
                safe(LimitSource::InputFault, SenderFaults::NONE, oldest)
            }
            None => safe(LimitSource::InputFault, SenderFaults::NONE, oldest),
        }
    }

    fn try_open(&mut self, now: Duration) {
        let Link::Down {
            attempts,
            last_error,
            ..
        } = self.link.clone()
        else {
            return;
        };
        let backoff = self.backoff;
        match self.transport.open() {
            Ok(()) => {
                self.stats.opens += 1;
                if attempts > 0 {
                    info!("CAN link up after {} failed attempt(s)", attempts);
                } else {
                    debug!("CAN link up");
                }
                self.link = Link::Up;
            }
            Err(e) => {
                self.stats.open_failures += 1;
                let attempts = attempts + 1;
                if last_error.as_ref() != Some(&e) {
                    error!(
                        "{e}; retrying in {backoff:?} (backoff up to {:?})",
                        self.cfg.backoff_max
                    );
                } else if attempts.is_power_of_two() {
                    warn!(
                        "CAN link still down after {attempts} attempts: {e}; next retry in {backoff:?}"
                    );
                }
                self.link = Link::Down {
                    retry_at: now + backoff,
                    attempts,
                    last_error: Some(e),
                };
                self.backoff = (backoff * 2).min(self.cfg.backoff_max);
            }
        }
    }

    fn go_down(&mut self, now: Duration, e: TransportError) {
        self.transport.close();
        self.stats.link_failures += 1;
        if e == TransportError::BusOff {
            self.stats.bus_off += 1;
        }
        error!(
            "{e}; closing the CAN socket, reopening in {:?}",
            self.backoff
        );
        self.link = Link::Down {
            retry_at: now + self.backoff,
            attempts: 0,
            last_error: Some(e),
        };
        self.backoff = (self.backoff * 2).min(self.cfg.backoff_max);
    }

    fn transmit(&mut self, now: Duration, frame: &WireFrame) -> Result<(), TransportError> {
        match self.transport.send(frame) {
            Ok(()) => {
                self.backoff = self.cfg.backoff_initial;
                if self.drop_streak > 0 {
                    info!(
                        "CAN transmit recovered after {} dropped frame(s)",
                        self.drop_streak
                    );
                    self.drop_streak = 0;
                }
                Ok(())
            }
            Err(TransportError::NoBufferSpace) => {
                self.stats.tx_dropped += 1;
                self.drop_streak += 1;
                self.pending_faults.insert(SenderFaults::TX_DROPPED);
                if self.drop_streak == 1 || self.drop_streak.is_multiple_of(100) {
                    warn!(
                        "{}; dropped frame {:#05x} ({} in a row)",
                        TransportError::NoBufferSpace,
                        frame.id,
                        self.drop_streak
                    );
                }
                Err(TransportError::NoBufferSpace)
            }
            Err(e) => {
                self.go_down(now, e.clone());
                Err(e)
            }
        }
    }

    fn drain_rx(&mut self, now: Duration, error: &mut Option<TransportError>) {
        for _ in 0..self.cfg.max_rx_per_cycle {
            match self.transport.recv(Duration::ZERO) {
                Ok(None) => return,
                Ok(Some(BusEvent::Frame(f))) => self.on_frame(now, &f),
                Ok(Some(BusEvent::Error(info))) => {
                    self.stats.error_frames += 1;
                    self.pending_faults.insert(SenderFaults::BUS_ERRORS);
                    if self.stats.error_frames <= 10 || self.stats.error_frames.is_multiple_of(100)
                    {
                        warn!("{info} (error frame #{})", self.stats.error_frames);
                    }
                    if info.is_bus_off() {
                        self.go_down(now, TransportError::BusOff);
                        *error = Some(TransportError::BusOff);
                        return;
                    }
                }
                Err(TransportError::NoBufferSpace) => return,
                Err(e) => {
                    self.go_down(now, e.clone());
                    *error = Some(e);
                    return;
                }
            }
        }
    }

    fn on_frame(&mut self, now: Duration, f: &WireFrame) {
        match f.id {
            VEHICLE_STATUS_ID => {
                let r = VehicleStatusFrame::decode(f)
                    .map_err(crate::rx::RxError::from)
                    .and_then(|s| {
                        self.vehicle_sequence
                            .check(s.counter)
                            .map(|_| s)
                            .map_err(Into::into)
                    });
                match r {
                    Ok(s) => {
                        self.stats.vehicle_status_rx += 1;
                        self.vehicle = Some((s, now));
                    }
                    Err(e) => {
                        self.stats.vehicle_status_rejected += 1;
                        debug!("vehicle status {e}");
                    }
                }
            }
            // Our own frames looped back by another socket, or unrelated traffic.
            SPEED_LIMIT_ID | HEARTBEAT_ID => {}
            _ => {}
        }
    }
}
