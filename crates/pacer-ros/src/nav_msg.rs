//! The messages of the fused map and the speed zones, laid out as [`crate::msg`]'s (serde
//! structs in `.msg` field order, so CDR lays them out as ROS does): `nav_msgs/Odometry` in,
//! `map_msgs/OccupancyGridUpdate` and `nav2_msgs/CostmapFilterInfo` out.

use serde::{Deserialize, Serialize};

use crate::msg::{Header, Point, Pose};

/// A `float64[36]` covariance. serde derives arrays up to 32, and CDR writes a fixed array
/// as its elements without a length, so two halves lay out exactly as one `float64[36]`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Covariance36 {
    /// Elements 0..18.
    pub head: [f64; 18],
    /// Elements 18..36.
    pub tail: [f64; 18],
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6 x 6 (x, y, z, roll, pitch, yaw).
    pub covariance: Covariance36,
}

/// `geometry_msgs/msg/Twist` (its `Vector3`s have `Point`'s layout).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// m/s.
    pub linear: Point,
    /// rad/s.
    pub angular: Point,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Row-major 6 x 6.
    pub covariance: Covariance36,
}

/// `nav_msgs/msg/Odometry`: the pose of `child_frame_id` in `header.frame_id` (`odom`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and the odometry frame.
    pub header: Header,
    /// The robot's frame (`base_link`).
    pub child_frame_id: String,
    /// Pose in the header's frame.
    pub pose: PoseWithCovariance,
    /// Velocity in the child frame.
    pub twist: TwistWithCovariance,
}

/// `map_msgs/msg/OccupancyGridUpdate`: a window of a grid published before (costmap_2d's
/// `StaticLayer` reads it with `subscribe_to_updates: true`, on `<map_topic>_updates`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGridUpdate {
    /// Stamp and the grid's frame.
    pub header: Header,
    /// First cell along the grid's x.
    pub x: i32,
    /// First cell along the grid's y.
    pub y: i32,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Row-major, x fastest, as the grid's.
    #[serde(with = "crate::msg::i8_bytes")]
    pub data: Vec<i8>,
}

/// `nav2_msgs/msg/CostmapFilterInfo`: which mask a costmap filter reads and how.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CostmapFilterInfo {
    /// Stamp and frame.
    pub header: Header,
    /// 1: speed limit in percent of the maximum speed (`SPEED_FILTER_PERCENT`).
    #[serde(rename = "type")]
    pub filter_type: u8,
    /// Topic of the mask `nav_msgs/OccupancyGrid`.
    pub filter_mask_topic: String,
    /// Limit = base + multiplier x mask value.
    pub base: f32,
    /// See `base`.
    pub multiplier: f32,
}

/// `CostmapFilterInfo::filter_type` of a speed limit in percent.
pub const SPEED_FILTER_PERCENT: u8 = 1;
