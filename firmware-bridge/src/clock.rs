//! Time for the sender, as a trait so the watchdog is tested deterministically.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A monotonic clock.
pub trait Clock {
    /// Time since an arbitrary, fixed origin.
    fn now(&self) -> Duration;
    /// Blocks until [`now`](Self::now) ≥ `t` (returns at once if it already is).
    fn sleep_until(&self, t: Duration);
}

/// The operating system's monotonic clock.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    origin: Instant,
}

impl MonotonicClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> Duration {
        self.origin.elapsed()
    }

    fn sleep_until(&self, t: Duration) {
        let now = self.now();
        if t > now {
            std::thread::sleep(t - now);
        }
    }
}

/// A clock that moves only when told to (tests, replays). Clones share the time;
/// `sleep_until` jumps forward instead of waiting.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    nanos: Arc<AtomicU64>,
}

impl ManualClock {
    /// A clock at `t`.
    pub fn at(t: Duration) -> Self {
        let c = Self::default();
        c.set(t);
        c
    }

    /// Sets the time (it may go backwards: a test of a misbehaving clock may want that).
    pub fn set(&self, t: Duration) {
        self.nanos
            .store(t.as_nanos().min(u64::MAX as u128) as u64, Ordering::SeqCst);
    }

    /// Moves the time forward by `d`.
    pub fn advance(&self, d: Duration) {
        self.set(self.now() + d);
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.nanos.load(Ordering::SeqCst))
    }

    fn sleep_until(&self, t: Duration) {
        if t > self.now() {
            self.set(t);
        }
    }
}
