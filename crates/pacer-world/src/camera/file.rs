//! The camera file: a ROS `camera_calibration` / `CameraInfo` YAML (read as is; keys pacer
//! does not use, such as `rectification_matrix` and `projection_matrix`, are ignored) plus a
//! `camera_pose` block with the camera's pose in `base_link`:
//!
//! ```yaml
//! camera_pose:            # pose of the camera in base_link (REP 103: x forward, z up)
//!   height: 0.75          # or translation: [x, y, z], metres
//!   rpy: [0.0, 0.5236, 0.0]   # or rpy_deg, or quaternion [x, y, z, w] (camera body frame:
//!                         # x along the optical axis, y left, z up; pitch > 0 looks down),
//!                         # or optical_quaternion [x, y, z, w] (the *_optical_frame of TF)
//! ```

use std::path::Path;

use serde::Deserialize;

use super::{Camera, CameraError, Distortion, Intrinsics, Mount, Result};

#[derive(Debug, Deserialize)]
struct CameraFile {
    image_width: Option<i64>,
    image_height: Option<i64>,
    #[serde(default)]
    camera_name: Option<String>,
    camera_matrix: Option<Matrix>,
    #[serde(default)]
    distortion_model: Option<String>,
    #[serde(default)]
    distortion_coefficients: Option<Matrix>,
    camera_pose: Option<PoseFile>,
}

#[derive(Debug, Deserialize)]
struct Matrix {
    #[serde(default)]
    rows: Option<usize>,
    #[serde(default)]
    cols: Option<usize>,
    data: Vec<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseFile {
    #[serde(default)]
    parent_frame: Option<String>,
    height: Option<f64>,
    translation: Option<[f64; 3]>,
    rpy: Option<[f64; 3]>,
    rpy_deg: Option<[f64; 3]>,
    quaternion: Option<[f64; 4]>,
    optical_quaternion: Option<[f64; 4]>,
}

fn invalid(msg: String) -> CameraError {
    CameraError::Invalid(msg)
}

impl Camera {
    /// Reads and checks a camera file; every error names `path`.
    pub fn load_yaml(path: &Path) -> Result<Camera> {
        let text = std::fs::read_to_string(path).map_err(|source| CameraError::Io {
            path: path.to_owned(),
            source,
        })?;
        Camera::from_yaml(&text).map_err(|e| e.in_file(path))
    }

    /// Parses and checks camera-file text.
    pub fn from_yaml(text: &str) -> Result<Camera> {
        let f: CameraFile = serde_yaml::from_str(text)
            .map_err(|e| CameraError::Yaml(e.to_string().replace('\n', " ")))?;
        let size = |v: Option<i64>, key: &str| -> Result<u32> {
            let v = v.ok_or_else(|| invalid(format!("no {key}")))?;
            u32::try_from(v).ok().filter(|v| *v >= 2).ok_or_else(|| {
                invalid(format!(
                    "{key} {v}: must be a whole number of pixels, at least 2"
                ))
            })
        };
        let width = size(f.image_width, "image_width")?;
        let height = size(f.image_height, "image_height")?;
        let k = f
            .camera_matrix
            .ok_or_else(|| invalid("no camera_matrix".into()))?;
        if k.data.len() != 9 || k.rows.is_some_and(|r| r != 3) || k.cols.is_some_and(|c| c != 3) {
            return Err(invalid(format!(
                "camera_matrix has {} values; it must be 3 x 3 (9 values, row by row)",
                k.data.len()
            )));
        }
        let d = &k.data;
        if d[3] != 0.0 || d[6] != 0.0 || d[7] != 0.0 || d[8] != 1.0 {
            return Err(invalid(format!(
                "camera_matrix's last two rows are [{}, {}, {}], [{}, {}, {}]; a camera matrix has [0, fy, cy], [0, 0, 1]",
                d[3], d[4], d[5], d[6], d[7], d[8]
            )));
        }
        let intr = Intrinsics {
            width,
            height,
            fx: d[0],
            fy: d[4],
            cx: d[2],
            cy: d[5],
            skew: d[1],
        };
        let model = f.distortion_model.as_deref().unwrap_or("plumb_bob");
        let coeffs = f
            .distortion_coefficients
            .map(|m| m.data)
            .unwrap_or_default();
        let dist = Distortion::from_ros(model, &coeffs)?;
        let pose = f.camera_pose.ok_or_else(|| {
            invalid(
                "no camera_pose: add the camera's pose in base_link (height or translation, and \
                 rpy, rpy_deg, quaternion or optical_quaternion; see docs/CAMERA.md)"
                    .into(),
            )
        })?;
        Camera::new(f.camera_name, intr, dist, mount_of(&pose)?)
    }

    /// The camera file of this camera (`camera_calibration`'s layout plus `camera_pose`), which
    /// [`Camera::from_yaml`] reads back.
    pub fn to_yaml(&self) -> String {
        let i = &self.intr;
        let (model, d) = self.dist.to_ros();
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let t = self.mount.translation;
        let rpy = self.mount.rpy();
        format!(
            "# A pacer camera file: ROS camera_calibration's YAML plus camera_pose (docs/CAMERA.md).\n\
             image_width: {w}\n\
             image_height: {h}\n\
             camera_name: {name}\n\
             camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{k}]\n\
             distortion_model: {model}\n\
             distortion_coefficients:\n  rows: 1\n  cols: {nd}\n  data: [{d}]\n\
             rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n\
             projection_matrix:\n  rows: 3\n  cols: 4\n  data: [{p}]\n\
             # Pose of the camera in base_link (REP 103: x forward, y left, z up; base_link's\n\
             # origin on the ground). rpy in radians of the camera body frame (x along the\n\
             # optical axis): pitch > 0 looks down.\n\
             camera_pose:\n  parent_frame: base_link\n  translation: [{t}]\n  rpy: [{rpy}]\n",
            w = i.width,
            h = i.height,
            name = self.name.as_deref().unwrap_or("camera"),
            k = list(&[i.fx, i.skew, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0]),
            nd = d.len(),
            d = list(&d),
            p = list(&[i.fx, i.skew, i.cx, 0.0, 0.0, i.fy, i.cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
            t = list(&t),
            rpy = list(&rpy),
        )
    }
}

fn mount_of(p: &PoseFile) -> Result<Mount> {
    let _ = &p.parent_frame;
    let translation = match (p.height, p.translation) {
        (Some(h), None) => [0.0, 0.0, h],
        (None, Some(t)) => t,
        _ => {
            return Err(invalid(
                "camera_pose needs exactly one of height and translation".into(),
            ))
        }
    };
    let given = [
        p.rpy.is_some(),
        p.rpy_deg.is_some(),
        p.quaternion.is_some(),
        p.optical_quaternion.is_some(),
    ];
    if given.iter().filter(|g| **g).count() != 1 {
        return Err(invalid(
            "camera_pose needs exactly one of rpy, rpy_deg, quaternion and optical_quaternion"
                .into(),
        ));
    }
    let finite = |v: &[f64], key: &str| match v.iter().find(|x| !x.is_finite()) {
        Some(x) => Err(invalid(format!(
            "camera_pose {key} has {x}, not a finite number"
        ))),
        None => Ok(()),
    };
    finite(&translation, "translation")?;
    let unit = |q: [f64; 4], key: &str| -> Result<[f64; 4]> {
        finite(&q, key)?;
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return Err(invalid(format!(
                "camera_pose {key} {q:?} has norm {n:.4}; a rotation quaternion [x, y, z, w] has norm 1"
            )));
        }
        Ok(q.map(|v| v / n))
    };
    Ok(if let Some(r) = p.rpy {
        finite(&r, "rpy")?;
        Mount::from_rpy(translation, r)
    } else if let Some(r) = p.rpy_deg {
        finite(&r, "rpy_deg")?;
        Mount::from_rpy(translation, r.map(f64::to_radians))
    } else if let Some(q) = p.quaternion {
        Mount::from_quaternion(translation, unit(q, "quaternion")?)
    } else {
        let q = p.optical_quaternion.unwrap_or([0.0, 0.0, 0.0, 1.0]);
        Mount::from_optical_quaternion(translation, unit(q, "optical_quaternion")?)
    })
}
