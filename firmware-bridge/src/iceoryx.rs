//! Map and pose sources over fitam's iceoryx2 services (feature `iceoryx2`): the sender reads
//! the perception node's fused map where it lies in shared memory, without copying it.
//!
//! Each source keeps the newest sample it has received (older ones go back to the publisher)
//! with its arrival time on the sender's clock, which is what the watchdog ages.

use std::time::Duration;

use fitam_core::Pose;
use fitam_core::message::FusedMap;
use fitam_ipc::iceoryx2::node::Node;
use fitam_ipc::iceoryx2::port::subscriber::Subscriber;
use fitam_ipc::iceoryx2::prelude::ipc;
use fitam_ipc::iceoryx2::sample::Sample;
use fitam_ipc::{FusedMapMsg, IpcError, MAP_WINDOW, PoseMsg, Topic};

use crate::clock::Clock;
use crate::input::{MapSource, PoseSource};

/// The fused map of `<prefix>/fused_map`.
pub struct IceoryxMapSource<C: Clock> {
    _node: Node<ipc::Service>,
    maps: Subscriber<ipc::Service, FusedMapMsg, ()>,
    latest: Option<(Sample<ipc::Service, FusedMapMsg, ()>, Duration)>,
    clock: C,
    receive_errors: u64,
}

impl<C: Clock> IceoryxMapSource<C> {
    /// Subscribes to the fused map under `prefix`; arrival times come from `clock`.
    pub fn connect(prefix: &str, clock: C) -> Result<Self, IpcError> {
        fitam_ipc::quiet_logging();
        let (node, _) = fitam_ipc::create_node("fitam_bridge_maps")?;
        Ok(Self {
            maps: fitam_ipc::subscriber(&node, prefix, Topic::FusedMap)?,
            _node: node,
            latest: None,
            clock,
            receive_errors: 0,
        })
    }

    /// Receive calls that failed (the sender then keeps the previous map, which ages).
    pub fn receive_errors(&self) -> u64 {
        self.receive_errors
    }
}

impl<C: Clock> MapSource for IceoryxMapSource<C> {
    type Map = FusedMap<MAP_WINDOW, MAP_WINDOW>;

    fn with_latest<R>(&mut self, f: impl FnOnce(&Self::Map, Duration) -> R) -> Option<R> {
        loop {
            match self.maps.receive() {
                Ok(Some(s)) => self.latest = Some((s, self.clock.now())),
                Ok(None) => break,
                Err(_) => {
                    self.receive_errors += 1;
                    break;
                }
            }
        }
        self.latest.as_ref().map(|(s, t)| f(&s.payload().0, *t))
    }
}

/// The robot pose of `<prefix>/pose`; poses that are not finite are skipped (counted).
pub struct IceoryxPoseSource<C: Clock> {
    _node: Node<ipc::Service>,
    poses: Subscriber<ipc::Service, PoseMsg, ()>,
    latest: Option<(Pose, Duration)>,
    clock: C,
    rejected: u64,
}

impl<C: Clock> IceoryxPoseSource<C> {
    /// Subscribes to poses under `prefix`; arrival times come from `clock`.
    pub fn connect(prefix: &str, clock: C) -> Result<Self, IpcError> {
        fitam_ipc::quiet_logging();
        let (node, _) = fitam_ipc::create_node("fitam_bridge_poses")?;
        Ok(Self {
            poses: fitam_ipc::subscriber(&node, prefix, Topic::Pose)?,
            _node: node,
            latest: None,
            clock,
            rejected: 0,
        })
    }

    /// Poses skipped because a coordinate or the heading was not finite.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

impl<C: Clock> PoseSource for IceoryxPoseSource<C> {
    fn latest_pose(&mut self) -> Option<(Pose, Duration)> {
        while let Ok(Some(s)) = self.poses.receive() {
            let p = s.payload();
            let pose = Pose::new(p.x_m as f32, p.y_m as f32, p.yaw_rad);
            if pose.x.is_finite() && pose.y.is_finite() && pose.yaw.is_finite() {
                self.latest = Some((pose, self.clock.now()));
            } else {
                self.rejected += 1;
            }
        }
        self.latest
    }
}
