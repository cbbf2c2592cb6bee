//! A robot's own drives: rosbag2 MCAP recordings (ROS 2 CDR messages) into fitam's drive logs
//! ([`mod@import`]), and drives out as rosbag2 MCAP ([`export`]), with nothing but cargo: no ROS
//! installation.
//!
//! The messages are serde structs ([`msgs`]) in the field order of the ROS 2 `.msg` files
//! committed in `msg/` ([`schema`]), encoded by `cdr-encoding`; the bag is read and written by
//! Foxglove's `mcap` crate, streamed in file order (memory bounded by the transform window, the
//! images waiting for a pose and the observed area, never the bag's length).

pub mod camera;
pub mod export;
pub mod grid;
pub mod import;
pub mod msgs;
pub mod schema;
pub mod tf;

pub use import::{Frame, ImportConfig, ImportError, ImportReport, Imported, import};

/// One topic of a bag as `fitam import --list` prints it.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicSummary {
    /// Topic.
    pub topic: String,
    /// Schema name (empty: none).
    pub schema: String,
    /// Message encoding.
    pub encoding: String,
    /// Messages.
    pub count: u64,
    /// First and last log time, ns.
    pub first_ns: u64,
    /// Last log time, ns.
    pub last_ns: u64,
}

/// Every topic of a bag with its counts and log-time span, streamed; a read error ends the
/// listing and is returned beside what was read.
pub fn list(reader: impl std::io::Read) -> (Vec<TopicSummary>, Option<mcap::McapError>) {
    let mut topics: std::collections::BTreeMap<String, TopicSummary> = Default::default();
    for m in mcap::io::MessageReader::new(reader) {
        let m = match m {
            Ok(m) => m,
            Err(e) => return (topics.into_values().collect(), Some(e)),
        };
        let t = topics
            .entry(m.channel.topic.clone())
            .or_insert_with(|| TopicSummary {
                topic: m.channel.topic.clone(),
                schema: m
                    .channel
                    .schema
                    .as_ref()
                    .map_or(String::new(), |s| s.name.clone()),
                encoding: m.channel.message_encoding.clone(),
                count: 0,
                first_ns: u64::MAX,
                last_ns: 0,
            });
        t.count += 1;
        t.first_ns = t.first_ns.min(m.log_time);
        t.last_ns = t.last_ns.max(m.log_time);
    }
    (topics.into_values().collect(), None)
}
