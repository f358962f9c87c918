//! [`CameraInput`]: raw camera frames as the node's input. It owns the camera in force (from
//! `--camera CAM.yaml`, or the intrinsics of `sensor_msgs/CameraInfo` with the extrinsics of
//! that file or of `/tf_static`) and its ground-plane warp into the BEV footprint, the
//! library's one [`GroundWarp`]. The warp's lookup table is built once per camera and rebuilt
//! only when the calibration or the mount changes, not for every CameraInfo (drivers repeat it
//! with every frame). A calibration that does not make a camera (a focal length that is not
//! finite and positive, an unknown distortion model, a camera that sees no ground of the
//! footprint) is refused with the reason, and the last good camera stays in force.

use std::collections::HashMap;

use pacer_data::camera::warp::ChannelOrder;
use pacer_data::camera::{Camera, Distortion, GroundWarp, Intrinsics, Mount, WarpedBev};
use pacer_data::footprint::Footprint;

use crate::msg::{CameraInfo, Image, TfMessage};

/// Share of the footprint below which a camera is worth a warning (as `pacer bev`'s).
pub const LOW_COVERAGE: f64 = 0.10;

/// The calibration part of a CameraInfo: what a new message must change to rebuild the warp.
#[derive(Debug, Clone, PartialEq)]
struct Calibration {
    width: u32,
    height: u32,
    model: String,
    d: Vec<f64>,
    k: [f64; 9],
}

impl Calibration {
    fn of(info: &CameraInfo) -> Calibration {
        Calibration {
            width: info.width,
            height: info.height,
            model: info.distortion_model.clone(),
            d: info.d.clone(),
            k: info.k,
        }
    }

    /// Intrinsics and lens of the calibration, checked as a camera file's are.
    fn lens(&self) -> Result<(Intrinsics, Distortion), String> {
        let k = &self.k;
        if k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            return Err(format!(
                "k's last two rows are [{}, {}, {}], [{}, {}, {}]; a camera matrix has [0, fy, cy], [0, 0, 1]",
                k[3], k[4], k[5], k[6], k[7], k[8]
            ));
        }
        let intr = Intrinsics {
            width: self.width,
            height: self.height,
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            skew: k[1],
        };
        let dist = Distortion::from_ros(&self.model, &self.d).map_err(|e| e.to_string())?;
        Ok((intr, dist))
    }
}

/// Where the camera's pose in `base_link` comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum MountSource {
    /// The camera file's `camera_pose`.
    File(Mount),
    /// `/tf_static`: the transform from the base frame to the camera's optical frame
    /// (`--camera-frame`, else the CameraInfo's `frame_id`).
    TfStatic {
        /// Parent frame of the transform (`base_link`).
        base_frame: String,
        /// The optical frame, if given; else the CameraInfo's.
        camera_frame: Option<String>,
    },
}

/// The camera in force and its warp; see the module doc.
#[derive(Debug, Clone)]
pub struct CameraInput {
    source: MountSource,
    /// The calibration of the last CameraInfo taken (good or not), to skip repeats.
    last_info: Option<(Calibration, String)>,
    /// The intrinsics in force: the file's, then the last good CameraInfo's.
    lens: Option<(Intrinsics, Distortion)>,
    /// Optical frame of the last CameraInfo.
    info_frame: Option<String>,
    /// Transforms from the base frame seen on `/tf_static`, by child frame.
    tf: HashMap<String, Mount>,
    /// The camera in force and its warp.
    current: Option<(Camera, GroundWarp)>,
}

/// What a message did to the camera in force.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraChange {
    /// Nothing: a repeat, or a transform of another frame.
    Same,
    /// A new camera is in force (its description).
    New(String),
    /// The calibration is kept; the camera waits for its other half (extrinsics or intrinsics).
    Waiting(String),
}

impl CameraInput {
    /// The camera of a camera file, in force at once. A CameraInfo later replaces its
    /// intrinsics; the mount stays the file's.
    pub fn from_file(cam: Camera) -> Result<CameraInput, String> {
        let warp = GroundWarp::new(&cam, &Footprint::PACER).map_err(|e| e.to_string())?;
        Ok(CameraInput {
            source: MountSource::File(*cam.mount()),
            last_info: None,
            lens: Some((*cam.intrinsics(), *cam.distortion())),
            info_frame: None,
            tf: HashMap::new(),
            current: Some((cam, warp)),
        })
    }

    /// No camera yet: CameraInfo brings the intrinsics, `/tf_static` the mount.
    pub fn from_tf(base_frame: String, camera_frame: Option<String>) -> CameraInput {
        CameraInput {
            source: MountSource::TfStatic {
                base_frame,
                camera_frame,
            },
            last_info: None,
            lens: None,
            info_frame: None,
            tf: HashMap::new(),
            current: None,
        }
    }

    /// The camera in force.
    pub fn camera(&self) -> Option<&Camera> {
        self.current.as_ref().map(|(c, _)| c)
    }

    /// The warp in force.
    pub fn warp(&self) -> Option<&GroundWarp> {
        self.current.as_ref().map(|(_, w)| w)
    }

    /// A warning when the camera in force sees less than [`LOW_COVERAGE`] of the footprint.
    pub fn low_coverage(&self) -> Option<String> {
        let c = self.warp()?.coverage();
        (c < LOW_COVERAGE).then(|| {
            format!(
                "the camera sees {:.1} % of the BEV footprint (less than {:.0} %); most of the \
                 costmap will be unknown",
                100.0 * c,
                100.0 * LOW_COVERAGE
            )
        })
    }

    /// Takes a CameraInfo. A repeat of the last one changes nothing (no rebuild); a bad one
    /// is refused with the reason, the camera in force staying.
    pub fn offer_info(&mut self, info: &CameraInfo) -> Result<CameraChange, String> {
        let cal = Calibration::of(info);
        let key = (cal.clone(), info.header.frame_id.clone());
        if self.last_info.as_ref() == Some(&key) {
            return Ok(CameraChange::Same);
        }
        self.last_info = Some(key);
        let lens = cal.lens()?;
        let mount = self.mount_for(Some(&info.header.frame_id));
        let Some(mount) = mount else {
            // Checked as far as it goes without a mount.
            Camera::new(
                None,
                lens.0,
                lens.1,
                Mount::from_rpy([0.0, 0.0, 1.0], [0.0; 3]),
            )
            .map_err(|e| e.to_string())?;
            self.lens = Some(lens);
            self.info_frame = Some(info.header.frame_id.clone());
            return Ok(CameraChange::Waiting(format!(
                "calibration of {} x {} taken; waiting for the transform to `{}` on /tf_static",
                cal.width,
                cal.height,
                self.camera_frame().unwrap_or("?")
            )));
        };
        let built = self.build(lens, mount)?;
        self.lens = Some(lens);
        self.info_frame = Some(info.header.frame_id.clone());
        Ok(if built {
            CameraChange::New(self.describe())
        } else {
            CameraChange::Same
        })
    }

    /// Takes a `/tf_static` message: with the mount from TF, the transform from the base frame
    /// to the camera's optical frame (re)builds the camera once the intrinsics are known.
    pub fn offer_tf(&mut self, msg: &TfMessage) -> Result<CameraChange, String> {
        let MountSource::TfStatic { base_frame, .. } = &self.source else {
            return Ok(CameraChange::Same);
        };
        let base = base_frame.trim_start_matches('/').to_string();
        let mut changed = false;
        for t in &msg.transforms {
            if t.header.frame_id.trim_start_matches('/') != base {
                continue;
            }
            let (p, q) = (t.transform.translation, t.transform.rotation);
            let n = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
            if !(n.is_finite() && n > 1e-9 && p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
            {
                return Err(format!(
                    "/tf_static: the transform {} -> {} is not finite or has a zero quaternion",
                    t.header.frame_id, t.child_frame_id
                ));
            }
            let m = Mount::from_optical_quaternion(
                [p.x, p.y, p.z],
                [q.x / n, q.y / n, q.z / n, q.w / n],
            );
            let child = t.child_frame_id.trim_start_matches('/').to_string();
            if self.tf.get(&child) != Some(&m) {
                self.tf.insert(child.clone(), m);
                changed |= Some(child.as_str()) == self.camera_frame();
            }
        }
        let (Some(lens), Some(mount), true) = (self.lens, self.mount_for(None), changed) else {
            return Ok(CameraChange::Same);
        };
        Ok(if self.build(lens, mount)? {
            CameraChange::New(self.describe())
        } else {
            CameraChange::Same
        })
    }

    /// Warps a raw camera frame (`rgb8` or `bgr8`, the calibrated size) into the BEV.
    pub fn warp_frame(&self, msg: &Image) -> Result<WarpedBev, String> {
        let Some((_, warp)) = &self.current else {
            return Err(match &self.source {
                MountSource::TfStatic { .. } if self.lens.is_some() => format!(
                    "no camera yet: waiting for the transform to `{}` on /tf_static",
                    self.camera_frame().unwrap_or("?")
                ),
                _ => "no camera yet: waiting for a good CameraInfo".into(),
            });
        };
        let order = match msg.encoding.as_str() {
            "rgb8" => ChannelOrder::Rgb,
            "bgr8" => ChannelOrder::Bgr,
            other => {
                return Err(format!(
                    "camera frame encoding `{other}` is not supported; send rgb8 or bgr8"
                ))
            }
        };
        let (w, h) = (msg.width, msg.height);
        let (cw, ch) = warp.image_size();
        if (w, h) != (cw, ch) {
            return Err(format!(
                "the camera frame is {w} x {h} but the camera is calibrated at {cw} x {ch} (width x height)"
            ));
        }
        let row = w as usize * 3;
        if (msg.step as usize) < row || msg.data.len() != msg.step as usize * h as usize {
            return Err(format!(
                "camera frame of {w} x {h} {}: step {} and {} data bytes do not fit (rows of {row} bytes)",
                msg.encoding,
                msg.step,
                msg.data.len()
            ));
        }
        let packed;
        let data = if msg.step as usize == row {
            &msg.data[..]
        } else {
            packed = msg
                .data
                .chunks_exact(msg.step as usize)
                .flat_map(|r| &r[..row])
                .copied()
                .collect::<Vec<u8>>();
            &packed[..]
        };
        warp.warp_raw(data, w, h, order).map_err(|e| e.to_string())
    }

    fn camera_frame(&self) -> Option<&str> {
        match &self.source {
            MountSource::TfStatic {
                camera_frame: Some(f),
                ..
            } => Some(f.trim_start_matches('/')),
            _ => self
                .info_frame
                .as_deref()
                .map(|f| f.trim_start_matches('/')),
        }
    }

    /// The mount in force: the file's, or the transform to the camera frame (that of
    /// `info_frame` when a CameraInfo is being taken).
    fn mount_for(&self, info_frame: Option<&str>) -> Option<Mount> {
        match &self.source {
            MountSource::File(m) => Some(*m),
            MountSource::TfStatic { camera_frame, .. } => {
                let f = camera_frame
                    .as_deref()
                    .or(info_frame)
                    .or(self.info_frame.as_deref())?;
                self.tf.get(f.trim_start_matches('/')).copied()
            }
        }
    }

    /// Builds the camera and its warp; on any problem the camera in force stays. False when
    /// the camera is the one in force (the file's, sent again as CameraInfo): no rebuild.
    fn build(
        &mut self,
        (intr, dist): (Intrinsics, Distortion),
        mount: Mount,
    ) -> Result<bool, String> {
        let name = self.camera().and_then(|c| c.name.clone());
        let cam = Camera::new(name, intr, dist, mount).map_err(|e| e.to_string())?;
        if self.camera() == Some(&cam) {
            return Ok(false);
        }
        let warp = GroundWarp::new(&cam, &Footprint::PACER).map_err(|e| e.to_string())?;
        self.current = Some((cam, warp));
        Ok(true)
    }

    fn describe(&self) -> String {
        let Some((cam, warp)) = &self.current else {
            return "no camera".into();
        };
        let i = cam.intrinsics();
        let [r, p, y] = cam.mount().rpy();
        format!(
            "{} x {}, fx {:.1}, fy {:.1}, {:.2} m high, roll/pitch/yaw {:.1}/{:.1}/{:.1} deg; sees {:.1} % of the BEV footprint",
            i.width,
            i.height,
            i.fx,
            i.fy,
            cam.mount().height_m(),
            r.to_degrees(),
            p.to_degrees(),
            y.to_degrees(),
            100.0 * warp.coverage()
        )
    }
}
