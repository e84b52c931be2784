//! `[source]` (frames from outside: a rosbag2 recording or a live ROS 2
//! camera) and the ROS 2 names its topics are.

use serde::{Deserialize, Serialize};

/// What a ROS 2 name (a topic, or a namespace) of ours is made of.
pub const ROS_NAME_RULE: &str = "must be a ROS 2 name: / then names of letters, digits and _ between single slashes, none starting with a digit";

/// Whether `s` is a fully qualified ROS 2 name as `ROS_NAME_RULE` says
/// (`/camera/image_raw`): the topics of a `[source]`, `anticipate ros2`'s
/// prefix.
pub fn is_ros_name(s: &str) -> bool {
    let Some(rest) = s.strip_prefix('/') else {
        return false;
    };
    rest.split('/').all(|n| {
        !n.is_empty()
            && !n.starts_with(|c: char| c.is_ascii_digit())
            && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    })
}

/// `[source]`: where the camera's frames come from when no process of ours
/// simulates the world (docs/ros2.md). The run then has no ground truth:
/// no `drive`, no `truth`, and `[world]` is not used.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceConfig {
    /// A rosbag2 MCAP file, run open loop in lock-step (`launch --bag`);
    /// none: a live camera on ROS 2, in real time (`launch --camera`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bag: Option<std::path::PathBuf>,
    /// The camera's `sensor_msgs/msg/Image` topic (the bag's, or the one a
    /// live camera publishes on).
    pub camera_topic: String,
    /// The `geometry_msgs/msg/Vector3Stamped` control topic: in a bag, what
    /// moved the camera (none: it stood still); live, where the control
    /// goes out to the pan-tilt (none: nothing steers the camera).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_topic: Option<String>,
}

impl SourceConfig {
    /// Whether the frames come from a live camera (no bag): real time only.
    pub fn is_live(&self) -> bool {
        self.bag.is_none()
    }
}
