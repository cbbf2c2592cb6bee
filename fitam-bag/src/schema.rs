//! The ROS 2 `.msg` definitions of the messages fitam reads and writes (committed in `msg/`,
//! verbatim from ROS 2 Jazzy's common_interfaces, rcl_interfaces, geometry2 and grid_map; see
//! `msg/SOURCES.md`), and the `ros2msg` schema text rosbag2 writes: the type's own definition,
//! then every type it depends on after a line of 80 `=` and `MSG: pkg/Type`.

/// `(pkg/Type, definition)` of every message here.
const DEFINITIONS: &[(&str, &str)] = &[
    (
        "builtin_interfaces/Time",
        include_str!("../msg/builtin_interfaces/Time.msg"),
    ),
    (
        "std_msgs/Header",
        include_str!("../msg/std_msgs/Header.msg"),
    ),
    (
        "std_msgs/Float32MultiArray",
        include_str!("../msg/std_msgs/Float32MultiArray.msg"),
    ),
    (
        "std_msgs/MultiArrayLayout",
        include_str!("../msg/std_msgs/MultiArrayLayout.msg"),
    ),
    (
        "std_msgs/MultiArrayDimension",
        include_str!("../msg/std_msgs/MultiArrayDimension.msg"),
    ),
    (
        "sensor_msgs/Image",
        include_str!("../msg/sensor_msgs/Image.msg"),
    ),
    (
        "sensor_msgs/CompressedImage",
        include_str!("../msg/sensor_msgs/CompressedImage.msg"),
    ),
    (
        "sensor_msgs/CameraInfo",
        include_str!("../msg/sensor_msgs/CameraInfo.msg"),
    ),
    (
        "sensor_msgs/RegionOfInterest",
        include_str!("../msg/sensor_msgs/RegionOfInterest.msg"),
    ),
    (
        "geometry_msgs/Pose",
        include_str!("../msg/geometry_msgs/Pose.msg"),
    ),
    (
        "geometry_msgs/Point",
        include_str!("../msg/geometry_msgs/Point.msg"),
    ),
    (
        "geometry_msgs/Quaternion",
        include_str!("../msg/geometry_msgs/Quaternion.msg"),
    ),
    (
        "geometry_msgs/PoseWithCovariance",
        include_str!("../msg/geometry_msgs/PoseWithCovariance.msg"),
    ),
    (
        "geometry_msgs/Twist",
        include_str!("../msg/geometry_msgs/Twist.msg"),
    ),
    (
        "geometry_msgs/TwistWithCovariance",
        include_str!("../msg/geometry_msgs/TwistWithCovariance.msg"),
    ),
    (
        "geometry_msgs/Vector3",
        include_str!("../msg/geometry_msgs/Vector3.msg"),
    ),
    (
        "geometry_msgs/PoseStamped",
        include_str!("../msg/geometry_msgs/PoseStamped.msg"),
    ),
    (
        "geometry_msgs/TransformStamped",
        include_str!("../msg/geometry_msgs/TransformStamped.msg"),
    ),
    (
        "geometry_msgs/Transform",
        include_str!("../msg/geometry_msgs/Transform.msg"),
    ),
    (
        "nav_msgs/Odometry",
        include_str!("../msg/nav_msgs/Odometry.msg"),
    ),
    (
        "nav_msgs/OccupancyGrid",
        include_str!("../msg/nav_msgs/OccupancyGrid.msg"),
    ),
    (
        "nav_msgs/MapMetaData",
        include_str!("../msg/nav_msgs/MapMetaData.msg"),
    ),
    (
        "tf2_msgs/TFMessage",
        include_str!("../msg/tf2_msgs/TFMessage.msg"),
    ),
    (
        "grid_map_msgs/GridMap",
        include_str!("../msg/grid_map_msgs/GridMap.msg"),
    ),
    (
        "grid_map_msgs/GridMapInfo",
        include_str!("../msg/grid_map_msgs/GridMapInfo.msg"),
    ),
];

/// Schema names (`pkg/msg/Type`, as rosbag2 writes them) of the messages fitam reads.
pub mod names {
    /// `sensor_msgs/msg/Image`.
    pub const IMAGE: &str = "sensor_msgs/msg/Image";
    /// `sensor_msgs/msg/CompressedImage`.
    pub const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
    /// `sensor_msgs/msg/CameraInfo`.
    pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
    /// `nav_msgs/msg/Odometry`.
    pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
    /// `geometry_msgs/msg/PoseStamped`.
    pub const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
    /// `tf2_msgs/msg/TFMessage`.
    pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
    /// `nav_msgs/msg/OccupancyGrid`.
    pub const OCCUPANCY_GRID: &str = "nav_msgs/msg/OccupancyGrid";
    /// `grid_map_msgs/msg/GridMap`.
    pub const GRID_MAP: &str = "grid_map_msgs/msg/GridMap";
}

/// `pkg/Type` of a schema name, with or without the `msg/` (`sensor_msgs/msg/Image` →
/// `sensor_msgs/Image`).
pub fn short_name(name: &str) -> String {
    match name.split('/').collect::<Vec<_>>()[..] {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
];

/// The message types a definition's fields name, as `pkg/Type` (`pkg` of a bare name is the
/// definition's own package; `Header` alone is `std_msgs/Header`).
fn field_types(pkg: &str, text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        let Some(ty) = line.split_whitespace().next() else {
            continue;
        };
        // Constants (`uint8 X=1`) name primitives only.
        let base = ty.split(['[', '<']).next().unwrap_or(ty);
        if PRIMITIVES.contains(&base) {
            continue;
        }
        let full = if base.contains('/') {
            short_name(base)
        } else if base == "Header" {
            "std_msgs/Header".to_string()
        } else {
            format!("{pkg}/{base}")
        };
        out.push(full);
    }
    out
}

/// The `ros2msg` schema text of `name` (`pkg/msg/Type` or `pkg/Type`) as rosbag2 writes it, or
/// None for a type not committed here.
pub fn ros2msg_definition(name: &str) -> Option<String> {
    let find = |n: &str| DEFINITIONS.iter().find(|(k, _)| *k == n).map(|(_, t)| *t);
    let root = short_name(name);
    let mut text = find(&root)?.to_string();
    // Dependencies breadth-first, each once, in the order they are first named.
    let mut seen = vec![root.clone()];
    let mut queue = std::collections::VecDeque::from([root]);
    while let Some(t) = queue.pop_front() {
        let pkg = t.split('/').next().unwrap_or("");
        for dep in field_types(pkg, find(&t)?) {
            if !seen.contains(&dep) {
                seen.push(dep.clone());
                queue.push_back(dep.clone());
                if !text.ends_with('\n') {
                    text.push('\n');
                }
                text.push_str(&"=".repeat(80));
                text.push_str("\nMSG: ");
                text.push_str(&dep);
                text.push('\n');
                text.push_str(find(&dep)?);
            }
        }
    }
    Some(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_dependency_of_every_message_is_committed() {
        for (name, _) in DEFINITIONS {
            let text = ros2msg_definition(name).unwrap_or_else(|| panic!("{name}"));
            assert!(text.len() > 10, "{name}");
        }
        let odom = ros2msg_definition(names::ODOMETRY).unwrap();
        for dep in [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/PoseWithCovariance",
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
            "geometry_msgs/TwistWithCovariance",
            "geometry_msgs/Twist",
            "geometry_msgs/Vector3",
        ] {
            assert_eq!(
                odom.matches(&format!("\nMSG: {dep}\n")).count(),
                1,
                "{dep} in\n{odom}"
            );
        }
        // A bare name resolves in the definition's package.
        let grid = ros2msg_definition(names::GRID_MAP).unwrap();
        assert!(grid.contains("\nMSG: grid_map_msgs/GridMapInfo\n"));
        assert!(grid.contains("\nMSG: std_msgs/MultiArrayDimension\n"));
        assert!(ros2msg_definition("sensor_msgs/msg/PointCloud2").is_none());
    }
}
