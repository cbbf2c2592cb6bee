//! Where the sender gets its map and pose: traits, so that the iceoryx2 map subscriber (and
//! tests) plug in, plus [`Latest`], a shared latest-value slot for in-process producers.
//!
//! Ages are measured on the sender's own clock, from when an input was **received**, not from
//! the stamp inside it: the robot's processes need not share a clock for the watchdog to work.

use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use fitam_core::Pose;

use crate::limit::CostView;

/// A source of fused maps.
pub trait MapSource {
    /// The map type (e.g. `FusedMap<W, H>` or an iceoryx2 sample of one).
    type Map: CostView;
    /// Runs `f` on the newest map and the time it was received; None if no map yet.
    fn with_latest<R>(&mut self, f: impl FnOnce(&Self::Map, Duration) -> R) -> Option<R>;
}

/// A source of robot poses.
pub trait PoseSource {
    /// The newest pose and the time it was received; None if none yet.
    fn latest_pose(&mut self) -> Option<(Pose, Duration)>;
}

/// The newest value of something, shared between a producer and the sender. Clones share the
/// slot.
#[derive(Debug)]
pub struct Latest<T> {
    slot: Arc<Mutex<Option<(T, Duration)>>>,
}

impl<T> Clone for Latest<T> {
    fn clone(&self) -> Self {
        Self {
            slot: Arc::clone(&self.slot),
        }
    }
}

impl<T> Default for Latest<T> {
    fn default() -> Self {
        Self {
            slot: Arc::new(Mutex::new(None)),
        }
    }
}

impl<T> Latest<T> {
    /// An empty slot.
    pub fn new() -> Self {
        Self::default()
    }

    /// Replaces the value, received at `t` (on the sender's clock).
    pub fn publish(&self, value: T, t: Duration) {
        *self.slot.lock().unwrap_or_else(PoisonError::into_inner) = Some((value, t));
    }

    /// Updates the value in place (a large map is not moved), received at `t`. `init` makes
    /// the first value.
    pub fn update(&self, t: Duration, init: impl FnOnce() -> T, f: impl FnOnce(&mut T)) {
        let mut g = self.slot.lock().unwrap_or_else(PoisonError::into_inner);
        let (v, stamp) = g.get_or_insert_with(|| (init(), t));
        f(v);
        *stamp = t;
    }

    fn with<R>(&self, f: impl FnOnce(&T, Duration) -> R) -> Option<R> {
        let g = self.slot.lock().unwrap_or_else(PoisonError::into_inner);
        g.as_ref().map(|(v, t)| f(v, *t))
    }
}

impl<M: CostView> MapSource for Latest<M> {
    type Map = M;
    fn with_latest<R>(&mut self, f: impl FnOnce(&M, Duration) -> R) -> Option<R> {
        self.with(f)
    }
}

impl PoseSource for Latest<Pose> {
    fn latest_pose(&mut self) -> Option<(Pose, Duration)> {
        self.with(|p, t| (*p, t))
    }
}
