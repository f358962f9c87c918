//! Camera model, file, warp and render: a hand-computed homography, OpenCV as the reference
//! for the lens models, and the round trip render -> warp -> the engine's BEV.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use image::RgbImage;
use pacer_core::terrain::bundled_terrain_dir;
use pacer_core::TerrainLibrary;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::bev::{BevRenderer, Pose};
use crate::layout::WorldStyle;
use crate::splits::{Split, TerrainSplits};
use crate::world::{World, WorldConfig};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        let lib = TerrainLibrary::load(&bundled_terrain_dir()).unwrap();
        let cfg = WorldConfig {
            style: WorldStyle::Campus,
            seed: 11,
            width: 640,
            height: 640,
            ..WorldConfig::default()
        };
        World::generate(&lib, &TerrainSplits::new(&lib), Split::All, &cfg).unwrap()
    })
}

/// The second camera of the round trip: another resolution and principal point, higher,
/// steeper, mounted ahead of base_link, with strong barrel distortion.
fn second_camera() -> Camera {
    Camera::from_yaml(
        "image_width: 1280\nimage_height: 720\ncamera_name: second\n\
         camera_matrix: {rows: 3, cols: 3, data: [700.0, 0.0, 652.3, 0.0, 704.0, 351.8, 0.0, 0.0, 1.0]}\n\
         distortion_model: plumb_bob\n\
         distortion_coefficients: {rows: 1, cols: 5, data: [-0.25, 0.07, 0.0008, -0.0005, -0.008]}\n\
         camera_pose: {translation: [0.2, 0.03, 0.9], rpy_deg: [0.5, 38.0, 1.0]}\n",
    )
    .unwrap()
}

fn fisheye_camera() -> Camera {
    Camera::from_yaml(
        "image_width: 800\nimage_height: 600\n\
         camera_matrix: {data: [300.0, 0.0, 401.0, 0.0, 301.0, 298.0, 0.0, 0.0, 1.0]}\n\
         distortion_model: equidistant\n\
         distortion_coefficients: {data: [0.05, -0.01, 0.002, -0.0003]}\n\
         camera_pose: {height: 0.6, rpy: [0.0, 0.6, -0.1]}\n",
    )
    .unwrap()
}

#[test]
fn shipped_training_camera_is_the_engines_camera() {
    let path = repo().join("examples/camera/pacer_training_camera.yaml");
    let shipped = Camera::load_yaml(&path).unwrap();
    let cam = Camera::training();
    let (a, b) = (shipped.intrinsics(), cam.intrinsics());
    assert_eq!(
        (a.width, a.height, a.cx, a.cy, a.skew),
        (b.width, b.height, b.cx, b.cy, b.skew)
    );
    assert!(
        (a.fx - b.fx).abs() < 1e-9 && (a.fy - b.fy).abs() < 1e-9,
        "{a:?} {b:?}"
    );
    assert_eq!(shipped.distortion(), &Distortion::None);
    for (a, b) in shipped
        .mount()
        .rotation
        .iter()
        .flatten()
        .zip(cam.mount().rotation.iter().flatten())
    {
        assert!((a - b).abs() < 1e-12);
    }
    assert_eq!(shipped.mount().translation, [0.0, 0.0, 0.75]);
    // The written file reads back as the same camera.
    let back = Camera::from_yaml(&cam.to_yaml()).unwrap();
    assert_eq!(back.intrinsics(), cam.intrinsics());
    assert_eq!(back.mount().translation, cam.mount().translation);
    for (a, b) in back
        .mount()
        .rotation
        .iter()
        .flatten()
        .zip(cam.mount().rotation.iter().flatten())
    {
        assert!((a - b).abs() < 1e-12);
    }
    // Its projection is the engine's, half a pixel up-left (pixel centres at integers).
    let bev = BevCamera::default();
    for (f, l) in [(0.5, 0.0), (3.0, -1.0), (6.7, 5.9), (1.2, 0.4)] {
        let (u0, v0) = bev.project(f, l).unwrap();
        let (u1, v1) = shipped.project([f, l, 0.0]).unwrap();
        assert!(
            (u0 - 0.5 - u1).abs() < 1e-9 && (v0 - 0.5 - v1).abs() < 1e-9,
            "{f} {l}"
        );
        let (gf, gl) = shipped.ground_at_pixel(u1, v1).unwrap();
        assert!((gf - f).abs() < 1e-9 && (gl - l).abs() < 1e-9);
    }
    // One footprint: the warp's mask is the engine's.
    let warp = GroundWarp::new(&shipped, &bev.footprint()).unwrap();
    assert_eq!(warp.valid(), &bev.valid_mask()[..]);
    assert_eq!(bev.footprint(), Footprint::PACER);
}

#[test]
fn hand_computed_homography() {
    // 100 x 80 image, f = 100 px, principal point at the centre, 1 m up, pitched 45 deg down.
    // A ground point (f, l) is at X = -l, Y = (1 - f) / sqrt 2, Z = (1 + f) / sqrt 2 in the
    // optical frame, so u = 49.5 - 100 sqrt2 l / (1 + f), v = 39.5 + 100 (1 - f) / (1 + f).
    let cam = Camera::from_yaml(
        "image_width: 100\nimage_height: 80\n\
         camera_matrix: {data: [100, 0, 49.5, 0, 100, 39.5, 0, 0, 1]}\n\
         camera_pose: {height: 1.0, rpy_deg: [0, 45, 0]}\n",
    )
    .unwrap();
    // 1 cm cells, smaller than a pixel there, so each cell samples its centre alone; centres
    // at f = 0.5 + (150 - row) cm, l = (50 - col) cm.
    let fp = Footprint {
        rows: 151,
        cols: 101,
        cell_m: 0.01,
        near_m: 0.495,
    };
    let warp = GroundWarp::new(&cam, &fp).unwrap();
    let s2 = std::f64::consts::SQRT_2;
    // (row, col) -> (u, v), worked out by hand from the formulas above.
    let cases = [
        ((100, 50), (49.5, 39.5)),                                 // f 1.0, l 0
        ((0, 0), (49.5 - 50.0 * s2 / 3.0, 39.5 - 100.0 / 3.0)),    // f 2.0, l 0.5: (25.93, 6.17)
        ((150, 100), (49.5 + 50.0 * s2 / 1.5, 39.5 + 50.0 / 1.5)), // f 0.5, l -0.5: (96.64, 72.83)
    ];
    // An image whose red is 2u and green 3v: the warp reads back where it sampled.
    let img = RgbImage::from_fn(100, 80, |x, y| {
        image::Rgb([(2 * x) as u8, (3 * y) as u8, 7])
    });
    let bev = warp.warp(&img).unwrap();
    for ((r, c), (u, v)) in cases {
        let (pu, pv) = cam
            .project({
                let (f, l) = fp.cell_center(r, c);
                [f, l, 0.0]
            })
            .unwrap();
        assert!(
            (pu - u).abs() < 1e-9 && (pv - v).abs() < 1e-9,
            "({r},{c}): {pu} {pv}"
        );
        let taps = warp.cell_taps(r, c).unwrap();
        // The four pixels around (u, v), with bilinear weights.
        let (x0, y0) = (u.floor() as u32, v.floor() as u32);
        let (tx, ty) = (u - x0 as f64, v - y0 as f64);
        let want = [
            (x0, y0, (1.0 - tx) * (1.0 - ty)),
            (x0 + 1, y0, tx * (1.0 - ty)),
            (x0, y0 + 1, (1.0 - tx) * ty),
            (x0 + 1, y0 + 1, tx * ty),
        ];
        for (x, y, wt) in want.into_iter().filter(|w| w.2 > 0.0) {
            let got = taps.iter().find(|t| (t.0, t.1) == (x, y));
            assert!(
                got.is_some_and(|t| (f64::from(t.2) - wt).abs() < 1e-5),
                "({r},{c}) pixel ({x},{y}) weight {wt}: taps {taps:?}"
            );
        }
        let px = bev.rgb.get_pixel(c as u32, r as u32);
        assert!(
            (f64::from(px[0]) - 2.0 * u).abs() <= 0.51,
            "({r},{c}) red {px:?} u {u}"
        );
        assert!(
            (f64::from(px[1]) - 3.0 * v).abs() <= 0.51,
            "({r},{c}) green {px:?} v {v}"
        );
        assert_eq!(px[2], 7);
    }
    assert!(warp.valid().iter().all(|v| *v));
    // Pitched up, the same camera sees no ground.
    let up = Camera::from_yaml(
        "image_width: 100\nimage_height: 80\ncamera_matrix: {data: [100, 0, 49.5, 0, 100, 39.5, 0, 0, 1]}\n\
         camera_pose: {height: 1.0, rpy_deg: [0, -45, 0]}\n",
    )
    .unwrap();
    let e = GroundWarp::new(&up, &Footprint::PACER)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no ground") && e.contains("looks level or up"),
        "{e}"
    );
}

#[test]
fn supersampling_averages_what_the_camera_saw_of_a_cell() {
    // Near cells of a 1280 x 720 camera span tens of pixels: they get a grid of points, and
    // a pixel checkerboard averages to its mean there, where a point sample would alias.
    let cam = second_camera();
    let warp = GroundWarp::new(&cam, &Footprint::PACER).unwrap();
    let img = RgbImage::from_fn(1280, 720, |x, y| {
        let v = if (x + y) % 2 == 0 { 0 } else { 200 };
        image::Rgb([v, v, v])
    });
    let bev = warp.warp(&img).unwrap();
    let fp = Footprint::PACER;
    // The nearest row of which the camera sees 20 cells or more.
    let near_row = (0..fp.rows)
        .rev()
        .find(|r| (0..fp.cols).filter(|c| bev.valid[r * fp.cols + c]).count() >= 20)
        .unwrap();
    let mut n = 0;
    for c in 0..fp.cols {
        let i = near_row * fp.cols + c;
        if bev.valid[i] {
            let v = bev.rgb.as_raw()[i * 3];
            assert!((70..=130).contains(&v), "near cell {c}: {v}");
            let nt = warp.cell_taps(near_row, c).unwrap().len();
            assert!(nt > 16, "row {near_row} col {c}: {nt} taps");
            n += 1;
        }
    }
    assert!(n > 10);
    // Weights of every cell sum to 1.
    for r in (0..fp.rows).step_by(9) {
        for c in (0..fp.cols).step_by(7) {
            if let Some(t) = warp.cell_taps(r, c) {
                let s: f32 = t.iter().map(|t| t.2).sum();
                assert!((s - 1.0).abs() < 1e-4, "({r},{c}) {s}");
            }
        }
    }
}

#[test]
fn undistort_inverts_distort_and_models_fold_back_nowhere_used() {
    for cam in [second_camera(), fisheye_camera()] {
        let d = *cam.distortion();
        let rmax = d.max_radius();
        for i in 0..200 {
            let t = i as f64 / 200.0;
            let (a, b) = ((t * 7.3).sin() * 0.9 * t, (t * 5.1).cos() * 0.7 * t);
            if a.hypot(b) >= rmax {
                continue;
            }
            let (xd, yd) = d.distort(a, b);
            let (ua, ub) = d.undistort(xd, yd).unwrap();
            assert!((ua - a).abs() < 1e-9 && (ub - b).abs() < 1e-9, "{a} {b}");
        }
        // Every pixel of the image undistorts, and projects back onto itself.
        let (w, h) = cam.image_size();
        for (u, v) in [
            (0.0, 0.0),
            (w as f64 - 1.0, 0.0),
            (3.0, h as f64 - 1.0),
            (600.0, 300.0),
        ] {
            let (a, b) = cam.normalized(u, v).unwrap();
            let i = cam.intrinsics();
            let (xd, yd) = d.distort(a, b);
            let (pu, pv) = (i.fx * xd + i.cx, i.fy * yd + i.cy);
            assert!((pu - u).abs() < 1e-6 && (pv - v).abs() < 1e-6);
        }
    }
    // A barrel polynomial turns round: points past that radius are not projected.
    let d = Distortion::from_ros("plumb_bob", &[-0.4, 0.0, 0.0, 0.0, 0.0]).unwrap();
    let r = d.max_radius();
    // d/dr r (1 - 0.4 r^2) = 1 - 1.2 r^2 = 0 at r = 1 / sqrt 1.2.
    assert!((r - 1.0 / 1.2f64.sqrt()).abs() < 1e-6, "{r}");
}

#[test]
fn rotations_agree_between_rpy_quaternion_and_optical_quaternion() {
    let t = [0.1, 0.2, 0.7];
    let rpy = [0.1, 0.5, -0.3];
    let a = Mount::from_rpy(t, rpy);
    // The same rotation as a quaternion: q = qz(yaw) qy(pitch) qx(roll).
    let h = |x: f64| (0.5 * x).sin_cos();
    let ((sr, cr), (sp, cp), (sy, cy)) = (h(rpy[0]), h(rpy[1]), h(rpy[2]));
    let q = [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ];
    let b = Mount::from_quaternion(t, q);
    for (x, y) in a.rotation.iter().flatten().zip(b.rotation.iter().flatten()) {
        assert!((x - y).abs() < 1e-12);
    }
    let back = a.rpy();
    for k in 0..3 {
        assert!((back[k] - rpy[k]).abs() < 1e-12);
    }
    // ROS's optical frame of a level camera is [-0.5, 0.5, -0.5, 0.5] in its body frame.
    let level = Mount::from_optical_quaternion(t, [-0.5, 0.5, -0.5, 0.5]);
    let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for (x, y) in level.rotation.iter().flatten().zip(id.iter().flatten()) {
        assert!((x - y).abs() < 1e-12, "{:?}", level.rotation);
    }
}

#[test]
fn bad_camera_files_name_the_value() {
    let base = |k: &str, model: &str, pose: &str| {
        format!(
            "image_width: 640\nimage_height: 480\ncamera_matrix: {{data: [{k}]}}\n\
             distortion_model: {model}\ndistortion_coefficients: {{data: [0.1, 0.0, 0.0, 0.0, 0.0]}}\n{pose}"
        )
    };
    let pose = "camera_pose: {height: 0.7, rpy: [0, 0.5, 0]}\n";
    let k = "500, 0, 320, 0, 500, 240, 0, 0, 1";
    assert!(Camera::from_yaml(&base(k, "plumb_bob", pose)).is_ok());
    for (text, needle) in [
        (
            base("0, 0, 320, 0, 500, 240, 0, 0, 1", "plumb_bob", pose),
            "focal length fx 0",
        ),
        (
            base("500, 0, 320, 0, -3, 240, 0, 0, 1", "plumb_bob", pose),
            "focal length fy -3",
        ),
        (
            base(".nan, 0, 320, 0, 500, 240, 0, 0, 1", "plumb_bob", pose),
            "focal length fx NaN",
        ),
        (
            base(".inf, 0, 320, 0, 500, 240, 0, 0, 1", "plumb_bob", pose),
            "focal length fx inf",
        ),
        (
            base(k, "rational_polynomial", pose),
            "unknown distortion_model \"rational_polynomial\"",
        ),
        (base(k, "equidistant", pose), "equidistant takes 4"),
        (base(k, "plumb_bob", ""), "no camera_pose"),
        (
            base(
                k,
                "plumb_bob",
                "camera_pose: {height: 0.7, rpy: [0, 0.5, 0], quaternion: [0, 0, 0, 1]}\n",
            ),
            "exactly one of rpy",
        ),
        (
            base(
                k,
                "plumb_bob",
                "camera_pose: {height: 0.7, quaternion: [0, 0, 0, 2]}\n",
            ),
            "norm 2",
        ),
        (
            base(k, "plumb_bob", "camera_pose: {height: 0.7, pitch: 3}\n"),
            "pitch",
        ),
        (
            base("500, 0, 320, 0, 500, 240", "plumb_bob", pose),
            "camera_matrix has 6 values",
        ),
    ] {
        let e = Camera::from_yaml(&text).unwrap_err().to_string();
        assert!(e.contains(needle), "{needle:?} not in {e:?}");
    }
    let e = Camera::load_yaml(Path::new("/nonexistent/cam.yaml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/cam.yaml"), "{e}");
}

#[test]
fn frames_of_another_size_scale_when_the_aspect_ratio_matches() {
    let cam = Camera::training();
    let (half, scale) = cam.for_image(480, 360).unwrap();
    assert_eq!(scale, Some(0.5));
    assert!((half.intrinsics().fx - 240.0).abs() < 1e-9);
    assert_eq!(half.intrinsics().cx, 239.5);
    // The same ground point lands on the same place of the image.
    let (u0, v0) = cam.project([2.0, 0.3, 0.0]).unwrap();
    let (u1, v1) = half.project([2.0, 0.3, 0.0]).unwrap();
    assert!(
        ((u0 + 0.5) * 0.5 - 0.5 - u1).abs() < 1e-9 && ((v0 + 0.5) * 0.5 - 0.5 - v1).abs() < 1e-9
    );
    assert_eq!(cam.for_image(960, 720).unwrap().1, None);
    let e = cam.for_image(640, 640).unwrap_err().to_string();
    assert!(e.contains("640 x 640") && e.contains("960 x 720"), "{e}");
}

// ----- OpenCV reference -----

fn skip_or_fail(why: &str) {
    assert!(
        std::env::var_os("CI").is_none(),
        "{why}; CI must provide it (.ci/run does)"
    );
    eprintln!("SKIPPED the OpenCV reference test: {why}");
}

/// A Python with OpenCV: `PACER_CV_PYTHON`.
fn cv_python() -> Option<PathBuf> {
    let p = PathBuf::from(std::env::var_os("PACER_CV_PYTHON")?);
    let ok = Command::new(&p)
        .args(["-c", "import cv2, numpy"])
        .status()
        .ok()?
        .success();
    ok.then_some(p)
}

#[test]
fn lens_models_match_opencv() {
    let Some(py) = cv_python() else {
        skip_or_fail("PACER_CV_PYTHON (a Python with opencv-python-headless and numpy) is not set");
        return;
    };
    let cams = [second_camera(), fisheye_camera(), Camera::training()];
    let mut req = Vec::new();
    let mut pts_of = Vec::new();
    let mut pix_of = Vec::new();
    for cam in &cams {
        // Ground points spread over the footprint and beyond, all within the lens model.
        let mut pts = Vec::new();
        for i in 0..60 {
            let f = 0.5 + (i % 12) as f64 * 0.6;
            let l = -4.0 + (i / 12) as f64 * 2.0 + 0.13 * (i % 5) as f64;
            if cam.project([f, l, 0.0]).is_some() {
                pts.push([f, l, 0.0]);
            }
        }
        pts.push([2.0, 0.5, 0.4]);
        let (w, h) = cam.image_size();
        let pix: Vec<[f64; 2]> = (0..40)
            .map(|i| {
                let t = i as f64 / 39.0;
                [
                    t * (w as f64 - 1.0),
                    ((t * 3.7).sin() * 0.5 + 0.5) * (h as f64 - 1.0),
                ]
            })
            .collect();
        let i = cam.intrinsics();
        let (model, d) = cam.distortion().to_ros();
        let m = cam.mount();
        req.push(serde_json::json!({
            "K": [i.fx, i.skew, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0],
            "D": d, "model": model, "translation": m.translation, "rpy": m.rpy(),
            "points": pts, "pixels": pix,
        }));
        pts_of.push(pts);
        pix_of.push(pix);
    }
    let script = repo().join("tools/reference/opencv_camera.py");
    let mut child = Command::new(&py)
        .arg(&script)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write as _;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(serde_json::json!({ "cameras": req }).to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", script.display());
    let ans: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for (k, cam) in cams.iter().enumerate() {
        let a = &ans["cameras"][k];
        for (j, p) in pts_of[k].iter().enumerate() {
            let (u, v) = cam.project(*p).unwrap();
            let (ou, ov) = (
                a["projected"][j][0].as_f64().unwrap(),
                a["projected"][j][1].as_f64().unwrap(),
            );
            assert!(
                (u - ou).abs() < 1e-6 && (v - ov).abs() < 1e-6,
                "camera {k} point {p:?}: ours ({u}, {v}), OpenCV ({ou}, {ov})"
            );
        }
        for (j, p) in pix_of[k].iter().enumerate() {
            let (x, y) = cam.normalized(p[0], p[1]).unwrap();
            let (ox, oy) = (
                a["undistorted"][j][0].as_f64().unwrap(),
                a["undistorted"][j][1].as_f64().unwrap(),
            );
            assert!(
                (x - ox).abs() < 1e-6 && (y - oy).abs() < 1e-6,
                "camera {k} pixel {p:?}: ours ({x}, {y}), OpenCV ({ox}, {oy})"
            );
        }
    }
}

// ----- Round trip: render a frame, warp it, compare with the engine's BEV -----

/// Mean absolute difference per channel (of 255) over cells valid in both, and mask IoU.
struct RoundTrip {
    mad: [f64; 3],
    iou: f64,
}

/// The cells whose centre some pixel of `cam`'s image covers, found the render's way
/// (inverting the lens model at pixel corners, each pixel a quad on the ground), not the
/// warp's (projecting cell centres).
fn seen_cells(cam: &Camera, fp: &Footprint) -> Vec<bool> {
    let (w, h) = cam.image_size();
    let (w, h) = (w as usize, h as usize);
    let corners: Vec<Option<(f64, f64)>> = (0..=h)
        .flat_map(|j| (0..=w).map(move |i| (i, j)))
        .map(|(i, j)| cam.ground_at_pixel(i as f64 - 0.5, j as f64 - 0.5))
        .collect();
    let mut seen = vec![false; fp.len()];
    // Cell coordinates (row, col) of a ground point, continuous.
    let rc = |(f, l): (f64, f64)| {
        (
            fp.rows as f64 - (f - fp.near_m) / fp.cell_m,
            fp.cols as f64 * 0.5 - l / fp.cell_m,
        )
    };
    for j in 0..h {
        for i in 0..w {
            let c = |di: usize, dj: usize| corners[(j + dj) * (w + 1) + i + di];
            let (Some(a), Some(b), Some(cc), Some(d)) = (c(0, 0), c(1, 0), c(1, 1), c(0, 1)) else {
                continue;
            };
            let q = [rc(a), rc(b), rc(cc), rc(d)];
            let (r0, r1) = q
                .iter()
                .fold((f64::MAX, f64::MIN), |m, p| (m.0.min(p.0), m.1.max(p.0)));
            let (c0, c1) = q
                .iter()
                .fold((f64::MAX, f64::MIN), |m, p| (m.0.min(p.1), m.1.max(p.1)));
            if r1 < 0.0 || c1 < 0.0 || r0 > fp.rows as f64 || c0 > fp.cols as f64 {
                continue;
            }
            let rows =
                (r0.floor().max(0.0) as usize)..=(r1.ceil().min(fp.rows as f64 - 1.0) as usize);
            for r in rows {
                let cols =
                    (c0.floor().max(0.0) as usize)..=(c1.ceil().min(fp.cols as f64 - 1.0) as usize);
                for col in cols {
                    let p = (r as f64 + 0.5, col as f64 + 0.5);
                    let cross = |a: (f64, f64), b: (f64, f64)| {
                        (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0)
                    };
                    let s: Vec<f64> = (0..4).map(|k| cross(q[k], q[(k + 1) % 4])).collect();
                    if s.iter().all(|v| *v >= 0.0) || s.iter().all(|v| *v <= 0.0) {
                        seen[r * fp.cols + col] = true;
                    }
                }
            }
        }
    }
    seen
}

fn round_trip(cam: &Camera, reference_mask: &[bool], poses: usize, seed: u64) -> RoundTrip {
    let w = world();
    let engine = BevRenderer::new(&BevCamera::default()).unwrap();
    let warp = GroundWarp::new(cam, &Footprint::PACER).unwrap();
    let inter = warp
        .valid()
        .iter()
        .zip(reference_mask)
        .filter(|(a, b)| **a && **b)
        .count();
    let union = warp
        .valid()
        .iter()
        .zip(reference_mask)
        .filter(|(a, b)| **a || **b)
        .count();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut sum, mut n) = ([0.0f64; 3], 0usize);
    for _ in 0..poses {
        let pose: Pose = engine.random_pose(w, &mut rng).unwrap();
        let frame = render_camera(w, &pose, cam).unwrap();
        let ours = warp.warp(&frame.rgb).unwrap();
        let theirs = engine.render(w, &pose).unwrap();
        for i in 0..Footprint::PACER.len() {
            if !(ours.valid[i] && theirs.valid[i]) {
                continue;
            }
            n += 1;
            for (ch, s) in sum.iter_mut().enumerate() {
                let (a, b) = (
                    ours.rgb.as_raw()[i * 3 + ch],
                    theirs.rgb.as_raw()[i * 3 + ch],
                );
                *s += f64::from(a.abs_diff(b));
            }
        }
    }
    RoundTrip {
        mad: sum.map(|s| s / n as f64),
        iou: inter as f64 / union as f64,
    }
}

#[test]
fn round_trip_with_the_training_camera() {
    let rt = round_trip(
        &Camera::training(),
        &BevCamera::default().valid_mask(),
        3,
        5,
    );
    eprintln!(
        "training camera: mean abs difference {:?} of 255, mask IoU {:.4}",
        rt.mad, rt.iou
    );
    assert!(rt.mad.iter().all(|m| *m <= 3.0), "{:?}", rt.mad);
    assert!(rt.iou >= 0.98, "{}", rt.iou);
}

#[test]
fn round_trip_with_a_second_distorted_camera() {
    let cam = second_camera();
    let seen = seen_cells(&cam, &Footprint::PACER);
    let rt = round_trip(&cam, &seen, 3, 6);
    eprintln!(
        "second camera: mean abs difference {:?} of 255, mask IoU {:.4}",
        rt.mad, rt.iou
    );
    assert!(rt.mad.iter().all(|m| *m <= 3.0), "{:?}", rt.mad);
    assert!(rt.iou >= 0.98, "{}", rt.iou);
}
