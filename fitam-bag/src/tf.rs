//! Rigid transforms and a streaming transform tree: `/tf_static` edges, and stamped edges
//! (`/tf`, or the pose topic's) kept for a bounded window and interpolated at a stamp.

use std::collections::{HashMap, VecDeque};

use crate::msgs;

/// A rigid transform: a child frame's pose in its parent (rotation as a unit quaternion
/// `[x, y, z, w]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Translation, metres.
    pub t: [f64; 3],
    /// Rotation, unit quaternion `[x, y, z, w]`.
    pub q: [f64; 4],
}

impl Rigid {
    /// The identity.
    pub const IDENTITY: Rigid = Rigid {
        t: [0.0; 3],
        q: [0.0, 0.0, 0.0, 1.0],
    };

    /// From a ROS transform (the quaternion normalised).
    pub fn from_msg(t: &msgs::Transform) -> Self {
        Self::new(
            [t.translation.x, t.translation.y, t.translation.z],
            [t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w],
        )
    }

    /// From a ROS pose.
    pub fn from_pose(p: &msgs::Pose) -> Self {
        let o = &p.orientation;
        Self::new(
            [p.position.x, p.position.y, p.position.z],
            [o.x, o.y, o.z, o.w],
        )
    }

    /// A transform; the quaternion is normalised (a zero quaternion becomes the identity).
    pub fn new(t: [f64; 3], q: [f64; 4]) -> Self {
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let q = if n > 0.0 && n.is_finite() {
            if (n - 1.0).abs() < 1e-12 {
                q
            } else {
                q.map(|v| v / n)
            }
        } else {
            [0.0, 0.0, 0.0, 1.0]
        };
        Self { t, q }
    }

    /// A planar pose: position and yaw about z.
    pub fn planar(x: f64, y: f64, z: f64, yaw: f64) -> Self {
        let (s, c) = (yaw / 2.0).sin_cos();
        Self {
            t: [x, y, z],
            q: [0.0, 0.0, s, c],
        }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.t.iter().chain(&self.q).all(|v| v.is_finite())
    }

    /// `v` rotated by this transform's rotation.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let [x, y, z, w] = self.q;
        // v + 2w (q × v) + 2 q × (q × v)
        let c1 = [
            y * v[2] - z * v[1],
            z * v[0] - x * v[2],
            x * v[1] - y * v[0],
        ];
        let c2 = [
            y * c1[2] - z * c1[1],
            z * c1[0] - x * c1[2],
            x * c1[1] - y * c1[0],
        ];
        [
            v[0] + 2.0 * (w * c1[0] + c2[0]),
            v[1] + 2.0 * (w * c1[1] + c2[1]),
            v[2] + 2.0 * (w * c1[2] + c2[2]),
        ]
    }

    /// `self ∘ other`: `other`'s child expressed in `self`'s parent.
    pub fn then(&self, other: &Rigid) -> Rigid {
        let r = self.rotate(other.t);
        let [ax, ay, az, aw] = self.q;
        let [bx, by, bz, bw] = other.q;
        Rigid {
            t: [self.t[0] + r[0], self.t[1] + r[1], self.t[2] + r[2]],
            q: [
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
                aw * bw - ax * bx - ay * by - az * bz,
            ],
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Rigid {
        let [x, y, z, w] = self.q;
        let inv = Rigid {
            t: [0.0; 3],
            q: [-x, -y, -z, w],
        };
        let t = inv.rotate(self.t);
        Rigid {
            t: [-t[0], -t[1], -t[2]],
            q: inv.q,
        }
    }

    /// Heading of the frame's axis `axis` (0 = x, 2 = z) projected on the parent's xy plane.
    pub fn axis_yaw(&self, axis: usize) -> f64 {
        let mut e = [0.0; 3];
        e[axis] = 1.0;
        let d = self.rotate(e);
        d[1].atan2(d[0])
    }

    /// Linear in translation, shortest-arc slerp in rotation, `s` in [0, 1] from `self`.
    pub fn interpolate(&self, other: &Rigid, s: f64) -> Rigid {
        let lerp = |a: f64, b: f64| a + (b - a) * s;
        let mut b = other.q;
        let mut dot: f64 = self.q.iter().zip(&b).map(|(a, b)| a * b).sum();
        if dot < 0.0 {
            b = b.map(|v| -v);
            dot = -dot;
        }
        let q = if dot > 0.9995 {
            let q = [
                lerp(self.q[0], b[0]),
                lerp(self.q[1], b[1]),
                lerp(self.q[2], b[2]),
                lerp(self.q[3], b[3]),
            ];
            Rigid::new([0.0; 3], q).q
        } else {
            let theta = dot.clamp(-1.0, 1.0).acos();
            let (wa, wb) = (
                ((1.0 - s) * theta).sin() / theta.sin(),
                (s * theta).sin() / theta.sin(),
            );
            [
                wa * self.q[0] + wb * b[0],
                wa * self.q[1] + wb * b[1],
                wa * self.q[2] + wb * b[2],
                wa * self.q[3] + wb * b[3],
            ]
        };
        Rigid {
            t: [
                lerp(self.t[0], other.t[0]),
                lerp(self.t[1], other.t[1]),
                lerp(self.t[2], other.t[2]),
            ],
            q,
        }
    }
}

/// Why a transform between two frames at a stamp is not known.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LookupError {
    /// No transform (static or stamped) has this frame as its child, and it is not the
    /// target frame.
    #[error(
        "frame `{frame}` is not in the transform tree (no /tf or /tf_static edge to `{target}`)"
    )]
    MissingFrame {
        /// The frame.
        frame: String,
        /// The frame looked up to.
        target: String,
    },
    /// The chain from the frame to its root never reaches the target frame.
    #[error("frame `{target}` is not an ancestor of `{frame}` in the transform tree")]
    NotAncestor {
        /// The frame.
        frame: String,
        /// The frame looked up to.
        target: String,
    },
    /// A stamped edge has no samples around the stamp within the gap.
    #[error(
        "no `{parent}` → `{child}` transform within {max_gap_s} s around the stamp (nearest before: {before}, after: {after})"
    )]
    NoPoseWithinGap {
        /// Parent frame.
        parent: String,
        /// Child frame.
        child: String,
        /// The gap allowed, seconds.
        max_gap_s: f64,
        /// Seconds from the nearest earlier sample to the stamp, or `none`.
        before: String,
        /// Seconds from the stamp to the nearest later sample, or `none`.
        after: String,
    },
    /// A cycle in the parent links.
    #[error("the transform tree has a cycle through `{0}`")]
    Cycle(String),
}

/// Whether a lookup failed for good, or might succeed once later messages arrive.
#[derive(Debug, Clone, PartialEq)]
pub enum Lookup {
    /// The transform.
    Found(Rigid),
    /// Not yet known: a stamped edge's samples end before the stamp, or a frame has not been
    /// seen yet.
    Pending(LookupError),
    /// Will not be known: the samples around the stamp are farther apart than the gap.
    Failed(LookupError),
}

#[derive(Debug, Default)]
struct Edge {
    parent: String,
    fixed: Option<Rigid>,
    /// `(stamp ns, transform)`, in stamp order.
    samples: VecDeque<(u64, Rigid)>,
}

/// The transform tree as the bag streams by.
#[derive(Debug)]
pub struct TfTree {
    edges: HashMap<String, Edge>,
    max_gap_ns: u64,
    window_ns: u64,
    newest_ns: u64,
}

impl TfTree {
    /// A tree interpolating stamped edges across at most `max_gap_ns`, keeping samples for
    /// `window_ns` behind the newest.
    pub fn new(max_gap_ns: u64, window_ns: u64) -> Self {
        Self {
            edges: HashMap::new(),
            max_gap_ns,
            window_ns: window_ns.max(max_gap_ns),
            newest_ns: 0,
        }
    }

    /// Newest stamp of any stamped sample seen, ns.
    pub fn newest_ns(&self) -> u64 {
        self.newest_ns
    }

    /// A fixed edge (`/tf_static`).
    pub fn set_static(&mut self, parent: &str, child: &str, t: Rigid) {
        let e = self.edges.entry(child.to_string()).or_default();
        e.parent = parent.to_string();
        e.fixed = Some(t);
        e.samples.clear();
    }

    /// Whether `child` has a stamped edge.
    pub fn has_stamped(&self, child: &str) -> bool {
        self.edges.get(child).is_some_and(|e| e.fixed.is_none())
    }

    /// A stamped sample of an edge (`/tf`, odometry, a pose); samples older than the window
    /// are dropped.
    pub fn add(&mut self, parent: &str, child: &str, stamp_ns: u64, t: Rigid) {
        let e = self.edges.entry(child.to_string()).or_default();
        if e.fixed.is_some() {
            return; // a static edge stays static
        }
        if e.parent != parent {
            e.parent = parent.to_string();
            e.samples.clear();
        }
        // Keep stamp order; an out-of-order sample is inserted in place (bags interleave
        // publishers).
        let at = e.samples.partition_point(|(s, _)| *s <= stamp_ns);
        if at > 0 && e.samples[at - 1].0 == stamp_ns {
            e.samples[at - 1].1 = t;
        } else {
            e.samples.insert(at, (stamp_ns, t));
        }
        self.newest_ns = self.newest_ns.max(stamp_ns);
        let horizon = self.newest_ns.saturating_sub(self.window_ns);
        // Keep one sample at or before the horizon so that stamps inside the window bracket.
        while e.samples.len() > 2 && e.samples[1].0 <= horizon {
            e.samples.pop_front();
        }
    }

    fn edge_at(&self, child: &str, e: &Edge, stamp_ns: u64) -> Lookup {
        if let Some(f) = e.fixed {
            return Lookup::Found(f);
        }
        let at = e.samples.partition_point(|(s, _)| *s < stamp_ns);
        if let Some(&(s, t)) = e.samples.get(at)
            && s == stamp_ns
        {
            return Lookup::Found(t);
        }
        let before = at.checked_sub(1).map(|i| e.samples[i]);
        let after = e.samples.get(at).copied();
        let gap = self.max_gap_ns;
        if let (Some((s0, t0)), Some((s1, t1))) = (before, after)
            && s1 - s0 <= gap
        {
            let s = (stamp_ns - s0) as f64 / (s1 - s0) as f64;
            return Lookup::Found(t0.interpolate(&t1, s));
        }
        let secs = |d: u64| format!("{:.3}", d as f64 * 1e-9);
        let err = LookupError::NoPoseWithinGap {
            parent: e.parent.clone(),
            child: child.to_string(),
            max_gap_s: gap as f64 * 1e-9,
            before: before.map_or("none".into(), |(s, _)| secs(stamp_ns - s)),
            after: after.map_or("none".into(), |(s, _)| secs(s - stamp_ns)),
        };
        // With no later sample yet, one within the gap may still come.
        let can_come = after.is_none()
            && before.is_none_or(|(s0, _)| stamp_ns - s0 <= gap)
            && self.newest_ns <= stamp_ns.saturating_add(gap);
        if can_come {
            Lookup::Pending(err)
        } else {
            Lookup::Failed(err)
        }
    }

    /// `frame`'s pose in `target` at `stamp_ns`.
    pub fn lookup(&self, target: &str, frame: &str, stamp_ns: u64) -> Lookup {
        let mut t = Rigid::IDENTITY;
        let mut at = frame;
        for _ in 0..64 {
            if at == target {
                return Lookup::Found(t);
            }
            let Some(e) = self.edges.get(at) else {
                let err = if at == frame {
                    LookupError::MissingFrame {
                        frame: frame.to_string(),
                        target: target.to_string(),
                    }
                } else {
                    LookupError::NotAncestor {
                        frame: frame.to_string(),
                        target: target.to_string(),
                    }
                };
                return Lookup::Pending(err);
            };
            match self.edge_at(at, e, stamp_ns) {
                Lookup::Found(edge) => t = edge.then(&t),
                other => return other,
            }
            at = &e.parent;
        }
        Lookup::Failed(LookupError::Cycle(frame.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn composition_inverse_and_axes() {
        let a = Rigid::planar(1.0, 2.0, 0.0, 0.5);
        let b = Rigid::new([0.3, -0.2, 1.5], [0.1, -0.3, 0.2, 0.9]);
        let id = a.then(&b).then(&b.inverse()).then(&a.inverse());
        assert!(close(id.t, [0.0; 3]), "{id:?}");
        assert!((a.axis_yaw(0) - 0.5).abs() < 1e-15);
        // A ROS optical frame on a base looking along +x: z forward, x right, y down.
        let optical = Rigid::new([0.0; 3], [-0.5, 0.5, -0.5, 0.5]);
        assert!(close(optical.rotate([0.0, 0.0, 1.0]), [1.0, 0.0, 0.0]));
        assert!(close(optical.rotate([1.0, 0.0, 0.0]), [0.0, -1.0, 0.0]));
        assert!((a.then(&optical).axis_yaw(2) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn stamped_edges_interpolate_within_the_gap_only() {
        let mut tree = TfTree::new(100, 1_000);
        tree.set_static("base", "cam", Rigid::planar(1.0, 0.0, 1.5, 0.0));
        tree.add("odom", "base", 0, Rigid::planar(0.0, 0.0, 0.0, 3.0));
        // Not yet: the edge's samples end before the stamp.
        assert!(matches!(tree.lookup("odom", "cam", 50), Lookup::Pending(_)));
        tree.add("odom", "base", 100, Rigid::planar(10.0, 0.0, 0.0, -3.0));
        let Lookup::Found(t) = tree.lookup("odom", "cam", 50) else {
            panic!()
        };
        // Halfway, and yaw by the shortest arc: 3 → −3 passes through π, not 0.
        let yaw = t.axis_yaw(0);
        assert!((yaw.abs() - std::f64::consts::PI).abs() < 1e-9, "{yaw}");
        assert!((t.t[0] - (5.0 - 1.0)).abs() < 1e-9, "{:?}", t.t);
        tree.add("odom", "base", 300, Rigid::planar(0.0, 0.0, 0.0, 0.0));
        assert!(matches!(
            tree.lookup("odom", "cam", 200),
            Lookup::Failed(LookupError::NoPoseWithinGap { .. })
        ));
        assert!(matches!(
            tree.lookup("odom", "nowhere", 300),
            Lookup::Pending(LookupError::MissingFrame { .. })
        ));
        assert!(matches!(
            tree.lookup("map", "cam", 300),
            Lookup::Pending(LookupError::NotAncestor { .. })
        ));
    }

    #[test]
    fn the_window_bounds_the_history() {
        let mut tree = TfTree::new(10, 100);
        for s in 0..10_000u64 {
            tree.add("odom", "base", s * 10, Rigid::IDENTITY);
        }
        assert!(tree.edges["base"].samples.len() <= 12);
        assert!(matches!(
            tree.lookup("odom", "base", 99_985),
            Lookup::Found(_)
        ));
    }
}
