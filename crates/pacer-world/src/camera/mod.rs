//! A calibrated robot camera: intrinsics and lens distortion as ROS `camera_calibration` /
//! `sensor_msgs/CameraInfo` give them, and the camera's pose in `base_link` (REP 103).
//!
//! - [`file`]: the camera YAML (read with serde, checked, written back);
//! - [`distortion`]: the `plumb_bob` and `equidistant` lens models, forward and inverse;
//! - [`warp`]: the ground-plane warp of a camera frame into the BEV [`Footprint`]
//!   (a per-camera lookup table, bilinear, supersampled, with a validity mask);
//! - [`render`]: a perspective frame of a [`World`](crate::World) seen through a camera, the
//!   data engine's test input for the warp.
//!
//! Conventions: `base_link` is x forward, y left, z up, with its origin on the ground (the
//! ground plane is z = 0). The camera body frame is x along the optical axis, y left, z up;
//! the optical frame (the one the intrinsics act in) is z along the optical axis, x right,
//! y down. Pixel coordinates are OpenCV's and ROS's: the centre of the top-left pixel is
//! (0, 0).

pub mod distortion;
pub mod file;
pub mod render;
pub mod warp;

use std::path::PathBuf;

pub use distortion::Distortion;
pub use render::{render_camera, CameraFrame, NO_GROUND};
pub use warp::{GroundWarp, WarpedBev};

use crate::bev::BevCamera;
use crate::footprint::Footprint;

/// Errors of camera files, camera geometry and the warp. Each message names the value.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// A camera file that cannot be read.
    #[error("{path}: cannot read the camera file: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A problem in a camera file.
    #[error("{path}: {problem}")]
    File {
        /// The file.
        path: PathBuf,
        /// The problem (names the key and value).
        problem: Box<CameraError>,
    },
    /// YAML that does not parse into a camera file.
    #[error("not a camera file: {0}")]
    Yaml(String),
    /// A value out of range (non-finite or non-positive focal length, bad matrix...).
    #[error("{0}")]
    Invalid(String),
    /// A distortion model pacer does not know.
    #[error("unknown distortion_model {0:?} (pacer knows plumb_bob and equidistant)")]
    UnknownModel(String),
    /// An image whose size does not fit the calibration.
    #[error("the image is {got_w} x {got_h} but the camera was calibrated at {cal_w} x {cal_h} (width x height){hint}")]
    ImageSize {
        /// Image width.
        got_w: u32,
        /// Image height.
        got_h: u32,
        /// Calibrated width.
        cal_w: u32,
        /// Calibrated height.
        cal_h: u32,
        /// What to do.
        hint: &'static str,
    },
    /// A camera that sees no ground cell of the footprint.
    #[error("the camera sees no ground in the BEV footprint ({0})")]
    NoGround(String),
}

impl CameraError {
    /// This error as a problem of the file `path`.
    pub fn in_file(self, path: impl Into<PathBuf>) -> CameraError {
        match self {
            e @ (CameraError::Io { .. } | CameraError::File { .. }) => e,
            e => CameraError::File {
                path: path.into(),
                problem: Box::new(e),
            },
        }
    }
}

/// Result alias of the camera module.
pub type Result<T> = std::result::Result<T, CameraError>;

/// Pinhole intrinsics of the calibrated image (`camera_matrix`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
    /// Skew (`camera_matrix[0][1]`), almost always 0.
    pub skew: f64,
}

/// The camera's pose in `base_link`: `p_base = rotation * p_body + translation`, with
/// `p_body` in the camera body frame (x along the optical axis, y left, z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount {
    /// Camera centre in `base_link`, metres; z is the height above the ground.
    pub translation: [f64; 3],
    /// Rotation from the camera body frame to `base_link` (row-major).
    pub rotation: [[f64; 3]; 3],
}

impl Mount {
    /// The mount from translation and roll, pitch, yaw (radians; ROS's fixed-axis
    /// `R = Rz(yaw) Ry(pitch) Rx(roll)`; pitch > 0 looks down).
    pub fn from_rpy(translation: [f64; 3], rpy: [f64; 3]) -> Mount {
        let (sr, cr) = rpy[0].sin_cos();
        let (sp, cp) = rpy[1].sin_cos();
        let (sy, cy) = rpy[2].sin_cos();
        Mount {
            translation,
            rotation: [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
        }
    }

    /// The mount from translation and a unit quaternion `[x, y, z, w]` of the body frame.
    pub fn from_quaternion(translation: [f64; 3], q: [f64; 4]) -> Mount {
        let [x, y, z, w] = q;
        Mount {
            translation,
            rotation: [
                [
                    1.0 - 2.0 * (y * y + z * z),
                    2.0 * (x * y - z * w),
                    2.0 * (x * z + y * w),
                ],
                [
                    2.0 * (x * y + z * w),
                    1.0 - 2.0 * (x * x + z * z),
                    2.0 * (y * z - x * w),
                ],
                [
                    2.0 * (x * z - y * w),
                    2.0 * (y * z + x * w),
                    1.0 - 2.0 * (x * x + y * y),
                ],
            ],
        }
    }

    /// The mount from translation and the quaternion `[x, y, z, w]` of the *optical* frame
    /// (z along the optical axis, x right, y down), as `/tf_static` gives `*_optical_frame`.
    pub fn from_optical_quaternion(translation: [f64; 3], q: [f64; 4]) -> Mount {
        let r_opt = Mount::from_quaternion(translation, q).rotation;
        // body = (z_opt, -x_opt, -y_opt): R_body = R_opt * OPT_FROM_BODY.
        let mut rotation = [[0.0; 3]; 3];
        for (i, row) in rotation.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| r_opt[i][k] * OPT_FROM_BODY[k][j]).sum();
            }
        }
        Mount {
            translation,
            rotation,
        }
    }

    /// Roll, pitch, yaw (radians) of the rotation (the inverse of [`Mount::from_rpy`]).
    pub fn rpy(&self) -> [f64; 3] {
        let r = &self.rotation;
        [
            r[2][1].atan2(r[2][2]),
            (-r[2][0]).clamp(-1.0, 1.0).asin(),
            r[1][0].atan2(r[0][0]),
        ]
    }

    /// Height of the camera centre above the ground, metres.
    pub fn height_m(&self) -> f64 {
        self.translation[2]
    }
}

/// Optical-frame coordinates of a body-frame vector: x_opt = -y, y_opt = -z, z_opt = x.
const OPT_FROM_BODY: [[f64; 3]; 3] = [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]];

/// A calibrated camera on the robot. Build one with [`Camera::new`] (checks every value),
/// [`Camera::load_yaml`] or [`Camera::training`].
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// `camera_name` of the file, if any.
    pub name: Option<String>,
    intr: Intrinsics,
    dist: Distortion,
    mount: Mount,
    /// Rows: the optical axes (x right, y down, z forward) in `base_link`.
    opt_in_base: [[f64; 3]; 3],
    /// Largest undistorted radius (tan of the angle off axis) where the lens model is
    /// one-to-one; beyond it a model folds back and its projection means nothing.
    max_r: f64,
}

impl Camera {
    /// A camera from checked parts: focal lengths finite and positive, the principal point
    /// and every coefficient finite, a proper rotation.
    pub fn new(
        name: Option<String>,
        intr: Intrinsics,
        dist: Distortion,
        mount: Mount,
    ) -> Result<Camera> {
        check_intrinsics(&intr)?;
        dist.check()?;
        check_mount(&mount)?;
        let r = &mount.rotation;
        // Optical axis k in base_link = sum_j R[.][j] * BODY_FROM_OPT[j][k], i.e. row k of
        // OPT_FROM_BODY applied to R's columns.
        let mut opt_in_base = [[0.0; 3]; 3];
        for (k, axis) in opt_in_base.iter_mut().enumerate() {
            for (i, v) in axis.iter_mut().enumerate() {
                *v = (0..3).map(|j| r[i][j] * OPT_FROM_BODY[k][j]).sum();
            }
        }
        let max_r = dist.max_radius();
        Ok(Camera {
            name,
            intr,
            dist,
            mount,
            opt_in_base,
            max_r,
        })
    }

    /// The camera the data engine's BEVs were made with ([`BevCamera::default`]).
    pub fn training() -> Camera {
        BevCamera::default()
            .camera_model()
            .expect("the default BEV camera is a valid camera")
    }

    /// Intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intr
    }

    /// Lens distortion.
    pub fn distortion(&self) -> &Distortion {
        &self.dist
    }

    /// Pose in `base_link`.
    pub fn mount(&self) -> &Mount {
        &self.mount
    }

    /// Image size (width, height) of the calibration.
    pub fn image_size(&self) -> (u32, u32) {
        (self.intr.width, self.intr.height)
    }

    /// Optical-frame coordinates of a `base_link` point.
    pub fn to_optical(&self, p: [f64; 3]) -> [f64; 3] {
        let t = self.mount.translation;
        let d = [p[0] - t[0], p[1] - t[1], p[2] - t[2]];
        let a = &self.opt_in_base;
        [
            a[0][0] * d[0] + a[0][1] * d[1] + a[0][2] * d[2],
            a[1][0] * d[0] + a[1][1] * d[1] + a[1][2] * d[2],
            a[2][0] * d[0] + a[2][1] * d[1] + a[2][2] * d[2],
        ]
    }

    /// Image point (u, v), pixels, of a `base_link` point, with lens distortion; `None` when
    /// the point is behind the camera or outside the angle where the lens model is valid.
    /// The point may still fall outside the image: see [`Camera::in_image`].
    pub fn project(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        let [x, y, z] = self.to_optical(p);
        if z <= 1e-9 {
            return None;
        }
        let (a, b) = (x / z, y / z);
        if a.hypot(b) > self.max_r {
            return None;
        }
        let (xd, yd) = self.dist.distort(a, b);
        Some(self.to_pixel(xd, yd))
    }

    /// Image point of a distorted normalised point.
    fn to_pixel(&self, xd: f64, yd: f64) -> (f64, f64) {
        let i = &self.intr;
        (i.fx * xd + i.skew * yd + i.cx, i.fy * yd + i.cy)
    }

    /// Undistorted normalised coordinates (x/z, y/z in the optical frame) of image point
    /// (u, v); `None` where the lens model cannot be inverted.
    pub fn normalized(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let i = &self.intr;
        let yd = (v - i.cy) / i.fy;
        let xd = (u - i.cx - i.skew * yd) / i.fx;
        let (a, b) = self.dist.undistort(xd, yd)?;
        (a.hypot(b) <= self.max_r).then_some((a, b))
    }

    /// `base_link` direction of the optical-frame vector (a, b, 1).
    pub fn ray_in_base(&self, a: f64, b: f64) -> [f64; 3] {
        let o = &self.opt_in_base;
        [
            o[0][0] * a + o[1][0] * b + o[2][0],
            o[0][1] * a + o[1][1] * b + o[2][1],
            o[0][2] * a + o[1][2] * b + o[2][2],
        ]
    }

    /// Ground point (forward, left) of `base_link` hit by the ray of undistorted normalised
    /// coordinates (a, b), if it goes down.
    pub fn ground_of_normalized(&self, a: f64, b: f64) -> Option<(f64, f64)> {
        let d = self.ray_in_base(a, b);
        let t0 = self.mount.translation;
        if d[2] >= -1e-12 {
            return None;
        }
        let t = -t0[2] / d[2];
        Some((t0[0] + t * d[0], t0[1] + t * d[1]))
    }

    /// Ground point (forward, left) seen at image point (u, v), if that ray hits the ground.
    pub fn ground_at_pixel(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let (a, b) = self.normalized(u, v)?;
        self.ground_of_normalized(a, b)
    }

    /// Whether image point (u, v) lies on the image (the area of its pixels).
    pub fn in_image(&self, u: f64, v: f64) -> bool {
        u >= -0.5
            && v >= -0.5
            && u < self.intr.width as f64 - 0.5
            && v < self.intr.height as f64 - 0.5
    }

    /// This camera for an image of `width x height`: the same camera when that is the
    /// calibrated size; intrinsics scaled when the aspect ratio is the same (within 0.5 %),
    /// with `Some(scale)` so the caller can warn; else [`CameraError::ImageSize`].
    pub fn for_image(&self, width: u32, height: u32) -> Result<(Camera, Option<f64>)> {
        let (cw, ch) = self.image_size();
        if (width, height) == (cw, ch) {
            return Ok((self.clone(), None));
        }
        let (sx, sy) = (width as f64 / cw as f64, height as f64 / ch as f64);
        if width == 0 || height == 0 || (sx / sy - 1.0).abs() > 0.005 {
            return Err(CameraError::ImageSize {
                got_w: width,
                got_h: height,
                cal_w: cw,
                cal_h: ch,
                hint: "; give a frame of the calibrated size or with its aspect ratio",
            });
        }
        let i = self.intr;
        // Pixel centres sit at integers: the image edge is at -0.5, which must stay there.
        let intr = Intrinsics {
            width,
            height,
            fx: i.fx * sx,
            fy: i.fy * sy,
            cx: (i.cx + 0.5) * sx - 0.5,
            cy: (i.cy + 0.5) * sy - 0.5,
            skew: i.skew * sx,
        };
        let cam = Camera::new(self.name.clone(), intr, self.dist, self.mount)?;
        Ok((cam, Some(sx)))
    }

    /// Whether this camera's image sees the centre of footprint cell `(row, col)`.
    pub fn sees_cell(&self, fp: &Footprint, row: usize, col: usize) -> bool {
        let (f, l) = fp.cell_center(row, col);
        self.project([f, l, 0.0])
            .is_some_and(|(u, v)| self.in_image(u, v))
    }
}

fn check_intrinsics(i: &Intrinsics) -> Result<()> {
    let bad = |what: &str, v: f64| {
        Err(CameraError::Invalid(format!(
            "{what} {v} in camera_matrix: it must be a finite number of pixels greater than 0"
        )))
    };
    if !(i.fx.is_finite() && i.fx > 0.0) {
        return bad("focal length fx", i.fx);
    }
    if !(i.fy.is_finite() && i.fy > 0.0) {
        return bad("focal length fy", i.fy);
    }
    for (what, v) in [
        ("principal point cx", i.cx),
        ("principal point cy", i.cy),
        ("skew", i.skew),
    ] {
        if !v.is_finite() {
            return Err(CameraError::Invalid(format!(
                "{what} {v} in camera_matrix is not a finite number"
            )));
        }
    }
    if i.width < 2 || i.height < 2 {
        return Err(CameraError::Invalid(format!(
            "image size {} x {}: image_width and image_height must be at least 2",
            i.width, i.height
        )));
    }
    Ok(())
}

fn check_mount(m: &Mount) -> Result<()> {
    if let Some(v) = m.translation.iter().find(|v| !v.is_finite()) {
        return Err(CameraError::Invalid(format!(
            "camera_pose translation {v} is not a finite number of metres"
        )));
    }
    let r = &m.rotation;
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    if !det.is_finite() || (det - 1.0).abs() > 1e-6 {
        return Err(CameraError::Invalid(format!(
            "camera_pose orientation is not a rotation (determinant {det})"
        )));
    }
    Ok(())
}

impl BevCamera {
    /// This camera as a calibrated [`Camera`]: square pixels, the principal point at the
    /// image centre, no distortion, `cam_height_m` above `base_link`'s origin, pitched down
    /// by `pitch_rad`. Its projection is [`BevCamera::project`]'s (in pixel-centre
    /// coordinates, half a pixel lower).
    pub fn camera_model(&self) -> Result<Camera> {
        let f = self.image_width_px as f64 * 0.5 / (self.hfov_rad * 0.5).tan();
        let intr = Intrinsics {
            width: self.image_width_px as u32,
            height: self.image_height_px as u32,
            fx: f,
            fy: f,
            cx: self.image_width_px as f64 * 0.5 - 0.5,
            cy: self.image_height_px as f64 * 0.5 - 0.5,
            skew: 0.0,
        };
        let mount = Mount::from_rpy([0.0, 0.0, self.cam_height_m], [0.0, self.pitch_rad, 0.0]);
        Camera::new(
            Some("pacer_training_camera".into()),
            intr,
            Distortion::None,
            mount,
        )
    }

    /// The footprint of this camera's BEV.
    pub fn footprint(&self) -> Footprint {
        Footprint {
            rows: self.height,
            cols: self.width,
            cell_m: self.cell_m,
            near_m: self.near_m,
        }
    }
}

#[cfg(test)]
mod tests;
