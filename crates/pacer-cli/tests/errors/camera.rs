//! Bad input to `bev` and `costmap --image --camera`: camera files (focal lengths, distortion
//! model, a camera that sees no ground), frames of the wrong size; and the two warnings
//! (a scaled calibration, a camera that covers under 10 % of the footprint).

use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};

use super::{arg, run_pacer, run_table, Case};

const K: &str = "480.0, 0.0, 479.5, 0.0, 480.0, 359.5, 0.0, 0.0, 1.0";

fn camera_file(dir: &Path, name: &str, k: &str, model: &str, pose: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!(
            "image_width: 960\nimage_height: 720\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{k}]\n\
             distortion_model: {model}\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.0, 0.0, 0.0, 0.0, 0.0]\n\
             camera_pose:\n  height: 0.75\n  {pose}\n"
        ),
    )
    .unwrap();
    p
}

struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
}

impl Fixture {
    fn new() -> Fixture {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        let frame = |w: u32, h: u32| RgbImage::from_fn(w, h, |x, y| Rgb([x as u8, y as u8, 77]));
        frame(960, 720).save(root.join("frame.png")).unwrap();
        frame(480, 360).save(root.join("half.png")).unwrap();
        frame(640, 640).save(root.join("square.png")).unwrap();
        let pitch30 = "rpy_deg: [0.0, 30.0, 0.0]";
        camera_file(&root, "ok.yaml", K, "plumb_bob", pitch30);
        camera_file(
            &root,
            "nan_fx.yaml",
            ".nan, 0.0, 479.5, 0.0, 480.0, 359.5, 0.0, 0.0, 1.0",
            "plumb_bob",
            pitch30,
        );
        camera_file(
            &root,
            "zero_fy.yaml",
            "480.0, 0.0, 479.5, 0.0, 0.0, 359.5, 0.0, 0.0, 1.0",
            "plumb_bob",
            pitch30,
        );
        camera_file(
            &root,
            "neg_fx.yaml",
            "-480.0, 0.0, 479.5, 0.0, 480.0, 359.5, 0.0, 0.0, 1.0",
            "plumb_bob",
            pitch30,
        );
        camera_file(&root, "fisheye.yaml", K, "fisheye", pitch30);
        camera_file(
            &root,
            "up.yaml",
            K,
            "plumb_bob",
            // Up by more than the lens's half vertical field (atan(360 / 480) = 36.9 degrees):
            // at 20 degrees up its lowest rays still met the ground 2.5 m ahead.
            "rpy_deg: [0.0, -60.0, 0.0]",
        );
        camera_file(
            &root,
            "back.yaml",
            K,
            "plumb_bob",
            "rpy_deg: [0.0, 30.0, 180.0]",
        );
        // A long lens: sees a few cells straight ahead.
        camera_file(
            &root,
            "narrow.yaml",
            "9000.0, 0.0, 479.5, 0.0, 9000.0, 359.5, 0.0, 0.0, 1.0",
            "plumb_bob",
            "rpy_deg: [0.0, 15.0, 0.0]",
        );
        Fixture { _dir: dir, root }
    }

    fn p(&self, name: &str) -> String {
        arg(&self.root.join(name))
    }

    fn bev(&self, image: &str, camera: &str) -> Vec<String> {
        [
            "bev",
            "--image",
            &self.p(image),
            "--camera",
            &self.p(camera),
            "--out",
            &self.p("out"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    }
}

fn case(name: &'static str, args: Vec<String>, code: i32, needles: &[&str]) -> Case {
    Case {
        name,
        args,
        code,
        needles: needles.iter().map(|s| s.to_string()).collect(),
    }
}

#[test]
fn camera_bad_inputs_fail_with_one_line_naming_the_file_and_value() {
    let f = Fixture::new();
    let costmap = |image: &str, camera: &str| -> Vec<String> {
        [
            "costmap",
            "--image",
            &f.p(image),
            "--camera",
            &f.p(camera),
            "--context",
            &f.p("no_context.yaml"),
            "--out",
            &f.p("out"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let table = vec![
        case(
            "non-finite fx",
            f.bev("frame.png", "nan_fx.yaml"),
            1,
            &["nan_fx.yaml", "focal length fx NaN"],
        ),
        case(
            "zero fy",
            f.bev("frame.png", "zero_fy.yaml"),
            1,
            &["zero_fy.yaml", "focal length fy 0"],
        ),
        case(
            "negative fx",
            f.bev("frame.png", "neg_fx.yaml"),
            1,
            &["neg_fx.yaml", "focal length fx -480"],
        ),
        case(
            "unknown distortion model",
            f.bev("frame.png", "fisheye.yaml"),
            1,
            &["fisheye.yaml", "unknown distortion_model \"fisheye\""],
        ),
        case(
            "frame size differs, other aspect ratio",
            f.bev("square.png", "ok.yaml"),
            1,
            &["square.png", "640 x 640", "960 x 720", "ok.yaml"],
        ),
        case(
            "camera pitched up",
            f.bev("frame.png", "up.yaml"),
            1,
            &["up.yaml", "sees no ground", "looks level or up"],
        ),
        case(
            "camera facing backwards",
            f.bev("frame.png", "back.yaml"),
            1,
            &["back.yaml", "sees no ground", "backwards"],
        ),
        case(
            "missing camera file",
            f.bev("frame.png", "missing.yaml"),
            1,
            &["missing.yaml"],
        ),
        case(
            "missing frame",
            f.bev("missing.png", "ok.yaml"),
            1,
            &["missing.png"],
        ),
        case(
            "costmap: camera with an unknown model",
            costmap("frame.png", "fisheye.yaml"),
            1,
            &["fisheye.yaml", "unknown distortion_model"],
        ),
        case(
            "costmap: --image without --camera",
            vec![
                "costmap".into(),
                "--image".into(),
                f.p("frame.png"),
                "--context".into(),
                f.p("c.yaml"),
                "--out".into(),
                f.p("out"),
            ],
            2,
            &["--camera"],
        ),
        case(
            "costmap: --bev and --image",
            vec![
                "costmap".into(),
                "--bev".into(),
                f.p("frame.png"),
                "--image".into(),
                f.p("frame.png"),
                "--camera".into(),
                f.p("ok.yaml"),
                "--context".into(),
                f.p("c.yaml"),
                "--out".into(),
                f.p("out"),
            ],
            2,
            &["--bev"],
        ),
    ];
    run_table(&table);
    // Nothing was written by any of them.
    assert!(
        !f.root.join("out").exists(),
        "a failed run wrote {}",
        f.p("out")
    );
}

#[test]
fn camera_warnings_scaled_calibration_and_low_coverage() {
    let f = Fixture::new();
    let out = run_pacer(&f.bev("half.png", "ok.yaml"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("half.png") && err.contains("scaled by 0.5000"),
        "{err}"
    );
    let mask = image::open(f.root.join("out/mask.png")).unwrap().to_luma8();
    assert_eq!(mask.dimensions(), (256, 128));
    let bev = image::open(f.root.join("out/bev.png")).unwrap().to_rgb8();
    assert_eq!(bev.dimensions(), (256, 128));
    // The full-size frame gives the same mask (the calibration scales with the frame).
    std::fs::remove_dir_all(f.root.join("out")).unwrap();
    let out = run_pacer(&f.bev("frame.png", "ok.yaml"));
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).trim().is_empty());
    let full = image::open(f.root.join("out/mask.png")).unwrap().to_luma8();
    assert_eq!(full, mask);

    let out = run_pacer(&f.bev("frame.png", "narrow.yaml"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("narrow.yaml") && err.contains("less than 10 %"),
        "{err}"
    );
    let mask = image::open(f.root.join("out/mask.png")).unwrap().to_luma8();
    let seen = mask.pixels().filter(|p| p[0] == 255).count();
    assert!(seen > 0 && seen * 10 < 256 * 128, "{seen}");
}
