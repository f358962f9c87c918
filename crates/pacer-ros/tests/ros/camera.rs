//! Raw camera frames in: the node's [`CameraInput`] (calibration from CameraInfo, mount from
//! `/tf_static`, bad calibrations refused with the last good camera kept), and the node end to
//! end against the Cyclone DDS peer (`peer/camera_peer.py`): a perspective frame the data
//! engine renders, sent as bgr8 with its CameraInfo and transform, comes back as the grid that
//! `pacer costmap --image FRAME --camera CAM.yaml` makes of it (the CLI run on the same frame,
//! its costmap through the node's value mapping), with CameraInfo and `/tf_static` and again
//! with the camera file (`--camera`, frames on the BEV topic).

use std::path::Path;

use pacer_data::camera::{render_camera, Camera, GroundWarp};
use pacer_data::footprint::Footprint;
use pacer_data::world::{Legend, LegendEntry, World};
use pacer_data::Pose;
use pacer_ros::camera_input::{CameraChange, CameraInput};
use pacer_ros::convert::{occupancy_grid, GridGeometry};
use pacer_ros::msg::{
    CameraInfo, Header, Image, Point, Quaternion, TfMessage, Time, Transform, TransformStamped,
};
use serde_json::Value;

use crate::interop::{context_yaml, dds_peer, finish, grid_data, DdsPeer};

/// The optical frame's quaternion `[x, y, z, w]` in `base_link` of a camera looking ahead,
/// pitched `pitch` down (by hand: the optical axes are x = (0, -1, 0), y = (-sin, 0, -cos),
/// z = (cos, 0, -sin), the columns of the rotation; then the usual matrix-to-quaternion).
fn optical_quaternion(pitch: f64) -> [f64; 4] {
    let (s, c) = pitch.sin_cos();
    let w = (1.0 - s).sqrt() / 2.0;
    [-c / (4.0 * w), c / (4.0 * w), (s - 1.0) / (4.0 * w), w]
}

const FX: f64 = 170.0;
const WIDTH: u32 = 320;
const HEIGHT: u32 = 240;

/// The test camera's file: not the training camera (other intrinsics, lens distortion, a
/// mount given as the optical frame's quaternion, as TF gives it).
fn camera_yaml() -> String {
    let q = optical_quaternion(30f64.to_radians());
    format!(
        "image_width: {WIDTH}\nimage_height: {HEIGHT}\ncamera_name: test_cam\n\
         camera_matrix: {{rows: 3, cols: 3, data: [{FX}, 0.0, 161.0, 0.0, 168.0, 118.5, 0.0, 0.0, 1.0]}}\n\
         distortion_model: plumb_bob\n\
         distortion_coefficients: {{rows: 1, cols: 5, data: [-0.04, 0.01, 0.0, 0.0, 0.0]}}\n\
         camera_pose:\n  translation: [0.1, 0.0, 0.75]\n  optical_quaternion: [{}, {}, {}, {}]\n",
        q[0], q[1], q[2], q[3]
    )
}

fn info(k0: f64, model: &str) -> CameraInfo {
    CameraInfo {
        header: Header {
            stamp: Time::default(),
            frame_id: "cam_optical".into(),
        },
        width: WIDTH,
        height: HEIGHT,
        distortion_model: model.into(),
        d: vec![-0.04, 0.01, 0.0, 0.0, 0.0],
        k: [k0, 0.0, 161.0, 0.0, 168.0, 118.5, 0.0, 0.0, 1.0],
        ..CameraInfo::default()
    }
}

fn tf(pitch: f64) -> TfMessage {
    let q = optical_quaternion(pitch);
    TfMessage {
        transforms: vec![TransformStamped {
            header: Header {
                stamp: Time::default(),
                frame_id: "base_link".into(),
            },
            child_frame_id: "cam_optical".into(),
            transform: Transform {
                translation: Point {
                    x: 0.1,
                    y: 0.0,
                    z: 0.75,
                },
                rotation: Quaternion {
                    x: q[0],
                    y: q[1],
                    z: q[2],
                    w: q[3],
                },
            },
        }],
    }
}

/// A 30 x 30 m world of three terrains in bands of different colours and some texture.
fn world() -> World {
    let n = 600usize;
    let labels: Vec<u16> = (0..n * n)
        .map(|i| (((i / n) / 40 + (i % n) / 90) % 3) as u16)
        .collect();
    let rgb = image::RgbImage::from_fn(n as u32, n as u32, |x, y| {
        let l = labels[y as usize * n + x as usize];
        let ripple = ((x * 7 + y * 3) % 23) as u8;
        let base = [[60, 140, 50], [180, 175, 165], [120, 85, 60]][l as usize];
        image::Rgb([base[0] + ripple, base[1] + ripple, base[2] + ripple])
    });
    let entry = |index, name: &str| LegendEntry {
        index,
        name: name.into(),
        group: pacer_core::TerrainGroup::Campus,
        texture: format!("campus/{name}/x.png"),
    };
    let legend = Legend {
        resolution_m_per_px: 0.05,
        entries: vec![entry(0, "grass"), entry(1, "concrete"), entry(2, "mulch")],
        world: None,
    };
    World::new(rgb, labels, legend).unwrap()
}

#[test]
fn the_quaternion_of_the_test_camera_is_pitched_30_degrees_down() {
    let cam = Camera::from_yaml(&camera_yaml()).unwrap();
    let [r, p, y] = cam.mount().rpy();
    assert!(r.abs() < 1e-9 && (p - 30f64.to_radians()).abs() < 1e-9 && y.abs() < 1e-9);
}

#[test]
fn camera_info_and_tf_make_the_file_camera_and_bad_ones_are_refused() {
    let file = Camera::from_yaml(&camera_yaml()).unwrap();
    let mut input = CameraInput::from_tf("base_link".into(), None);
    let frame = Image {
        width: WIDTH,
        height: HEIGHT,
        encoding: "rgb8".into(),
        step: WIDTH * 3,
        data: vec![128; (WIDTH * HEIGHT * 3) as usize],
        ..Image::default()
    };
    assert!(input
        .warp_frame(&frame)
        .unwrap_err()
        .contains("no camera yet"));
    // The calibration first, then the mount: the camera is the file's.
    assert!(matches!(
        input.offer_info(&info(FX, "plumb_bob")),
        Ok(CameraChange::Waiting(_))
    ));
    assert!(matches!(
        input.offer_tf(&tf(30f64.to_radians())),
        Ok(CameraChange::New(_))
    ));
    let cam = input.camera().unwrap().clone();
    assert_eq!(cam.intrinsics(), file.intrinsics());
    assert_eq!(cam.distortion(), file.distortion());
    for (a, b) in cam
        .mount()
        .rotation
        .iter()
        .zip(file.mount().rotation.iter())
    {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-12);
        }
    }
    let warp = GroundWarp::new(&file, &Footprint::PACER).unwrap();
    assert_eq!(input.warp().unwrap().valid(), warp.valid());
    // A repeat (drivers send one with every frame) changes nothing.
    let mut again = info(FX, "plumb_bob");
    again.header.stamp.sec = 9;
    assert_eq!(input.offer_info(&again), Ok(CameraChange::Same));
    // Bad calibrations and mounts: refused with the reason, the camera stays.
    for (bad, why) in [
        (info(0.0, "plumb_bob"), "focal length fx 0"),
        (info(f64::NAN, "plumb_bob"), "focal length fx NaN"),
        (
            info(FX, "fisheye9"),
            "unknown distortion_model \"fisheye9\"",
        ),
    ] {
        let e = input.offer_info(&bad).unwrap_err();
        assert!(e.contains(why), "{e}");
        assert_eq!(input.camera(), Some(&cam));
    }
    // Back to the good calibration (the camera in force: no rebuild), then a mount pitched
    // up: no ground.
    assert_eq!(
        input.offer_info(&info(FX, "plumb_bob")),
        Ok(CameraChange::Same)
    );
    let mut other = info(FX + 10.0, "plumb_bob");
    assert!(matches!(input.offer_info(&other), Ok(CameraChange::New(_))));
    assert_eq!(input.camera().unwrap().intrinsics().fx, FX + 10.0);
    other.k[0] = FX;
    assert!(matches!(input.offer_info(&other), Ok(CameraChange::New(_))));
    assert_eq!(input.camera(), Some(&cam));
    let e = input.offer_tf(&tf(-60f64.to_radians())).unwrap_err();
    assert!(e.contains("sees no ground"), "{e}");
    assert_eq!(input.camera(), Some(&cam));
    // A frame of another size than the calibration's, or another encoding, is refused.
    let small = Image {
        width: WIDTH / 2,
        height: HEIGHT / 2,
        step: WIDTH / 2 * 3,
        data: vec![0; (WIDTH * HEIGHT * 3 / 4) as usize],
        ..frame.clone()
    };
    let e = input.warp_frame(&small).unwrap_err();
    assert!(
        e.contains("160 x 120") && e.contains("calibrated at 320 x 240"),
        "{e}"
    );
    let mono = Image {
        encoding: "mono8".into(),
        ..frame.clone()
    };
    assert!(input.warp_frame(&mono).unwrap_err().contains("mono8"));
    // Rows padded beyond width x 3 and bgr8 give the packed rgb8 frame's BEV.
    let rgb: Vec<u8> = (0..WIDTH * HEIGHT * 3)
        .map(|i| (i * 7 % 251) as u8)
        .collect();
    let packed = Image {
        data: rgb.clone(),
        ..frame.clone()
    };
    let step = WIDTH * 3 + 5;
    let mut padded = Vec::new();
    for row in rgb.chunks_exact((WIDTH * 3) as usize) {
        for px in row.chunks_exact(3) {
            padded.extend([px[2], px[1], px[0]]);
        }
        padded.extend([0; 5]);
    }
    let bgr = Image {
        encoding: "bgr8".into(),
        step,
        data: padded,
        ..frame
    };
    assert_eq!(
        input.warp_frame(&bgr).unwrap(),
        input.warp_frame(&packed).unwrap()
    );
    // A camera looking nearly straight down sees a sliver of the footprint: a warning.
    assert_eq!(input.low_coverage(), None);
    assert!(matches!(
        input.offer_tf(&tf(80f64.to_radians())),
        Ok(CameraChange::New(_))
    ));
    let w = input.low_coverage().expect("a warning");
    assert!(w.contains("less than 10 %"), "{w}");
}

#[test]
fn the_node_costs_camera_frames_from_a_cyclone_dds_peer_as_pacer_costmap_does() {
    let Some(dds) = dds_peer() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cam_path = dir.path().join("cam.yaml");
    std::fs::write(&cam_path, camera_yaml()).unwrap();
    let cam = Camera::load_yaml(&cam_path).unwrap();
    let pose = Pose {
        x: 11.0,
        y: 14.0,
        yaw: 0.4,
    };
    let frame = render_camera(&world(), &pose, &cam).unwrap().rgb;
    // What `pacer costmap --image FRAME --camera CAM.yaml` makes of the frame, by the CLI
    // itself; the node's value mapping (`occupancy_grid`) turns it into the grid to expect.
    // The context's patches are cut from the frame's BEV, which `pacer bev` writes.
    let frame_path = dir.path().join("frame.png");
    frame.save(&frame_path).unwrap();
    succeeds(
        pacer_cli()
            .args(["bev", "--image"])
            .arg(&frame_path)
            .arg("--camera")
            .arg(&cam_path)
            .arg("--out")
            .arg(dir.path()),
    );
    let ctx = context_yaml(dir.path(), "ctx.yaml", &[([96, 8], [160, 8])]);
    let cli_out = dir.path().join("cli");
    succeeds(
        pacer_cli()
            .args(["costmap", "--image"])
            .arg(&frame_path)
            .arg("--camera")
            .arg(&cam_path)
            .arg("--context")
            .arg(&ctx)
            .arg("--model")
            .arg(pacer_model::bundled_model_dir())
            .arg("--out")
            .arg(&cli_out),
    );
    let map = pacer_core::Costmap::read_npy(&cli_out.join("costmap.npy")).unwrap();
    assert_eq!((map.width(), map.height()), (256, 128));
    let expect = occupancy_grid(&map, Time::default(), &GridGeometry::default()).data;
    // The cells the camera does not see: the warp's mask, which `pacer bev` writes and the
    // CLI's costmap carries.
    let mask = image::open(dir.path().join("mask.png")).unwrap().to_luma8();
    let seen: Vec<bool> = mask.as_raw().iter().map(|&v| v > 0).collect();
    assert_eq!(map.mask(), &seen[..], "the costmap carries the warp's mask");
    let warp = GroundWarp::new(&cam, &Footprint::PACER).unwrap();
    assert_eq!(
        warp.valid(),
        &seen[..],
        "pacer bev's mask is the library warp's"
    );
    let unseen = seen.iter().filter(|v| !**v).count();
    assert!(unseen > 1000 && unseen < seen.len() / 2, "{unseen}");

    let bgr: Vec<u8> = frame
        .as_raw()
        .chunks_exact(3)
        .flat_map(|p| [p[2], p[1], p[0]])
        .collect();
    std::fs::write(dir.path().join("frame.bgr"), bgr).unwrap();
    let i = cam.intrinsics();
    let (model, d) = cam.distortion().to_ros();
    let q = optical_quaternion(30f64.to_radians());
    let spec = serde_json::json!({
        "frame": dir.path().join("frame.bgr"),
        "width": WIDTH, "height": HEIGHT, "frame_id": "cam_optical",
        "distortion_model": model, "d": d,
        "k": [i.fx, i.skew, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0],
        "translation": cam.mount().translation, "rotation": q,
    });
    let spec_path = dir.path().join("camera.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();

    // CameraInfo on its topic and the mount from /tf_static, frames on their own topic.
    let got = node_and_peer(
        &dds,
        &ctx,
        &[
            "--camera-info-topic",
            "/pacer/camera_info",
            "--camera-topic",
            "/pacer/camera",
        ],
        &spec_path,
        false,
    );
    check(&got, &expect, unseen, true);
    // The camera file, frames on the BEV topic.
    let got = node_and_peer(
        &dds,
        &ctx,
        &["--camera", cam_path.to_str().unwrap()],
        &spec_path,
        true,
    );
    check(&got, &expect, unseen, false);
}

/// A command of the `pacer` CLI beside this test binary (`target/<profile>/pacer`, which
/// `cargo test --workspace` builds with the node); a missing CLI fails the test.
fn pacer_cli() -> std::process::Command {
    let exe = std::env::current_exe().unwrap();
    let cli = exe.parent().and_then(Path::parent).map(|d| d.join("pacer"));
    match cli.filter(|p| p.is_file()) {
        Some(p) => std::process::Command::new(p),
        None => panic!(
            "no `pacer` CLI beside {}: build it (`cargo build -p pacer-cli`, or `cargo test --workspace`)",
            exe.display()
        ),
    }
}

/// Runs `cmd` and fails the test with its stderr unless it succeeds.
fn succeeds(cmd: &mut std::process::Command) {
    let out = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{cmd:?}: {err}");
}

/// Runs the node with `args` and the camera peer (`file`: frames only, on the BEV topic);
/// returns the peer's grids and the node's log.
fn node_and_peer(
    dds: &DdsPeer,
    ctx: &Path,
    args: &[&str],
    spec: &Path,
    file: bool,
) -> (Value, String) {
    let node = dds.node(ctx, args, 90);
    let out = spec.with_file_name("out.json");
    let _ = std::fs::remove_file(&out);
    let mut peer_args = vec![spec.as_os_str(), out.as_os_str()];
    if file {
        peer_args.push("file".as_ref());
    }
    let peer = dds.peer("camera_peer.py", peer_args);
    let log = finish(node, &peer, &format!(" ({args:?})"));
    (
        serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap(),
        log,
    )
}

/// The grids are `pacer costmap`'s, the unseen cells unknown, bad input refused and logged.
fn check((got, log): &(Value, String), expect: &[i8], unseen: usize, with_info: bool) {
    let first = &got["first"];
    assert_eq!(
        (first["width"].as_u64(), first["height"].as_u64()),
        (Some(128), Some(256))
    );
    assert_eq!(first["frame_id"], "base_link");
    let first = grid_data(first);
    assert_eq!(
        first.iter().filter(|&&v| v == -1).count(),
        unseen,
        "the cells the camera does not see are unknown"
    );
    assert_eq!(first, *expect, "the grid is pacer costmap's of the frame");
    assert_eq!(got["alive"]["stamp"], serde_json::json!([2, 0]));
    assert_eq!(
        grid_data(&got["alive"]),
        *expect,
        "after a bad CameraInfo the node answers with the last good camera"
    );
    assert!(
        log.contains("calibrated at 320 x 240"),
        "a frame of another size is refused:\n{log}"
    );
    if with_info {
        assert!(
            log.contains("camera refused, the last good camera stays")
                && log.contains("focal length fx 0"),
            "the bad CameraInfo is refused:\n{log}"
        );
    }
}
