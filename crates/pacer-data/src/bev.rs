//! Bird's-eye views rendered from a robot pose in a [`World`](crate::World).

use image::RgbImage;

/// A robot pose in the world frame (metres, radians; yaw 0 = facing +x, counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// x in metres.
    pub x: f64,
    /// y in metres.
    pub y: f64,
    /// Heading in radians.
    pub yaw: f64,
}

/// Geometry of the forward camera whose ground-plane homography produces the BEV.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BevCamera {
    /// BEV height in pixels (the paper: 128).
    pub height: usize,
    /// BEV width in pixels (the paper: 256).
    pub width: usize,
}

/// What the robot sees: BEV image, validity mask and the labels under the same warp.
///
/// Row 0 is the far edge, the last row is just in front of the robot; columns run left to right
/// across the robot's view.
#[derive(Debug, Clone)]
pub struct BevView {
    /// RGB image, `width x height`.
    pub rgb: RgbImage,
    /// Row-major validity mask (inside the camera's trapezoid).
    pub valid: Vec<bool>,
    /// Row-major world label per pixel; meaningless where `valid` is false.
    pub labels: Vec<u16>,
}
