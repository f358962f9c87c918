//! [`Pipeline`] on the shipped model without DDS: frames of a wrong size are refused and 2:1
//! sizes resized, a bad context message leaves the old context in force, a bad mask is
//! refused, and the grid of a frame follows the context in force.

use std::path::Path;

use pacer_core::{InputLimits, PreferenceContext};
use pacer_ros::convert::GridGeometry;
use pacer_ros::msg::{Image, Time};
use pacer_ros::pipeline::Pipeline;

fn frame(w: u32, h: u32) -> Image {
    let img = image::imageops::resize(
        &image::open(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/bev/campus_a.png"))
            .unwrap()
            .to_rgb8(),
        w,
        h,
        image::imageops::FilterType::Triangle,
    );
    Image {
        height: h,
        width: w,
        encoding: "rgb8".into(),
        step: w * 3,
        data: img.into_raw(),
        ..Image::default()
    }
}

#[test]
fn sizes_contexts_and_masks_are_checked_and_the_old_context_stays() {
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/bev");
    let yaml = |a: [u32; 2], b: [u32; 2]| {
        format!(
            "pairs:\n  - preferred: {{ image: campus_a.png, crop: [{}, {}, 32, 32] }}\n    other: {{ image: campus_a.png, crop: [{}, {}, 32, 32] }}\n",
            a[0], a[1], b[0], b[1]
        )
    };
    let (p, q) = ([112, 96], [40, 80]);
    let limits = InputLimits::default();
    let ctx =
        PreferenceContext::from_yaml_text(&yaml(p, q), &examples, Path::new("a"), &limits).unwrap();
    let model = pacer_model::fast::FastGenerator::load(&pacer_model::bundled_model_dir()).unwrap();
    let mut pipe = Pipeline::new(
        model,
        &ctx,
        GridGeometry::default(),
        limits,
        examples.clone(),
    )
    .unwrap();

    let mut f = frame(256, 128);
    f.header.stamp = Time { sec: 3, nanosec: 4 };
    let first = pipe.process(&f).unwrap();
    assert!(!first.resized);
    assert_eq!((first.grid.info.width, first.grid.info.height), (128, 256));
    assert_eq!(first.grid.header.stamp, Time { sec: 3, nanosec: 4 });

    let big = pipe.process(&frame(512, 256)).unwrap();
    assert!(big.resized);
    assert_eq!((big.grid.info.width, big.grid.info.height), (256, 512));
    let e = pipe.process(&frame(100, 100)).unwrap_err();
    assert!(e.contains("100 x 100") || e.contains("2:1"), "{e}");

    // A bad context is refused and the old one stays: the grid is unchanged.
    for bad in [
        "pairs: [",
        "pairs:\n  - preferred: {file: missing.png}\n    other: {file: missing.png}\n",
        "",
    ] {
        assert!(pipe.set_context_yaml(bad).is_err(), "{bad:?} accepted");
    }
    assert_eq!(pipe.process(&f).unwrap().grid.data, first.grid.data);
    // The swapped context changes the grid.
    assert_eq!(pipe.set_context_yaml(&yaml(q, p)).unwrap(), 1);
    assert_ne!(pipe.process(&f).unwrap().grid.data, first.grid.data);

    let mut mask = frame(256, 128);
    assert!(pipe.set_mask(&mask).unwrap_err().contains("mono8"));
    mask.encoding = "mono8".into();
    mask.step = 256;
    mask.data = vec![0; 256 * 128];
    assert!(
        pipe.set_mask(&mask).is_err(),
        "an all-invalid mask is refused"
    );
    mask.data = (0..256 * 128).map(|i| u8::from(i % 256 < 128)).collect();
    pipe.set_mask(&mask).unwrap();
    let masked = pipe.process(&f).unwrap().grid;
    let unknown = masked.data.iter().filter(|&&v| v == -1).count();
    assert_eq!(unknown, 128 * 128, "the right half of the BEV is unknown");
}

/// Contexts arriving as text read patches only from regular files inside the context folder:
/// each hostile path is refused with its reason, a FIFO at once (not blocking), and the old
/// context stays.
#[test]
fn context_messages_read_only_regular_files_inside_the_context_folder() {
    let top = tempfile::tempdir().unwrap();
    let dir = top.path().join("ctx");
    std::fs::create_dir(&dir).unwrap();
    let bev = image::RgbImage::from_fn(256, 128, |x, y| image::Rgb([x as u8, y as u8, 90]));
    bev.save(dir.join("bev.png")).unwrap();
    let secret = top.path().join("secret.png");
    bev.save(&secret).unwrap();
    std::os::unix::fs::symlink(&secret, dir.join("link.png")).unwrap();
    assert!(std::process::Command::new("mkfifo")
        .arg(dir.join("fifo.png"))
        .status()
        .is_ok_and(|s| s.success()));
    let yaml = |image: &str| {
        format!(
            "pairs:\n  - preferred: {{ image: '{image}', crop: [0, 0, 32, 32] }}\n    other: {{ image: '{image}', crop: [64, 64, 32, 32] }}\n"
        )
    };
    let limits = InputLimits::default();
    let ctx =
        PreferenceContext::from_yaml_text(&yaml("bev.png"), &dir, Path::new("a"), &limits).unwrap();
    let model = pacer_model::fast::FastGenerator::load(&pacer_model::bundled_model_dir()).unwrap();
    let pipe = Pipeline::new(model, &ctx, GridGeometry::default(), limits, dir.clone()).unwrap();
    let secret_abs = secret.display().to_string();
    let cases = [
        ("../secret.png", "outside the context folder"),
        (secret_abs.as_str(), "outside the context folder"),
        ("link.png", "outside the context folder"),
        ("fifo.png", "regular file"),
        ("/etc/passwd", "outside the context folder"),
        ("missing.png", "missing.png"),
    ];
    // The pipeline moves to a thread so that a blocking open fails the test instead of hanging it.
    let (tx, rx) = std::sync::mpsc::channel();
    let texts: Vec<String> = cases.iter().map(|(n, _)| yaml(n)).collect();
    std::thread::spawn(move || {
        let mut pipe = pipe;
        for t in texts {
            let _ = tx.send(pipe.set_context_yaml(&t));
        }
        let _ = tx.send(pipe.set_context_yaml(&yaml("./bev.png")).map(|n| n + 100));
    });
    for (name, want) in cases {
        let got = rx
            .recv_timeout(std::time::Duration::from_secs(20))
            .unwrap_or_else(|_| panic!("`{name}` blocked the node"));
        let e = got.expect_err(name);
        assert!(e.contains(want), "{name}: {e}");
    }
    let ok = rx.recv_timeout(std::time::Duration::from_secs(20)).unwrap();
    assert_eq!(ok, Ok(101), "a file inside the folder is still read");
}

/// A mask of another size than the frames is refused with its reason; the old mask stays.
#[test]
fn a_mask_of_the_wrong_size_is_refused_and_the_old_one_stays() {
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/bev");
    let yaml = "pairs:\n  - preferred: { image: campus_a.png, crop: [112, 96, 32, 32] }\n    other: { image: campus_a.png, crop: [40, 80, 32, 32] }\n";
    let limits = InputLimits::default();
    let ctx = PreferenceContext::from_yaml_text(yaml, &examples, Path::new("a"), &limits).unwrap();
    let model = pacer_model::fast::FastGenerator::load(&pacer_model::bundled_model_dir()).unwrap();
    let mut pipe = Pipeline::new(
        model,
        &ctx,
        GridGeometry::default(),
        limits,
        examples.clone(),
    )
    .unwrap();
    let mask = |w: u32, h: u32| Image {
        width: w,
        height: h,
        encoding: "mono8".into(),
        step: w,
        data: (0..w * h).map(|i| u8::from(i % w < w / 2)).collect(),
        ..Image::default()
    };
    let f = frame(256, 128);
    pipe.process(&f).unwrap();
    pipe.set_mask(&mask(256, 128)).unwrap();
    let unknown =
        |p: &pacer_ros::pipeline::Processed| p.grid.data.iter().filter(|&&v| v == -1).count();
    assert_eq!(unknown(&pipe.process(&f).unwrap()), 128 * 128);
    let e = pipe.set_mask(&mask(128, 64)).unwrap_err();
    assert!(e.contains("128 x 64") && e.contains("256 x 128"), "{e}");
    let after = pipe.process(&f).unwrap();
    assert_eq!(unknown(&after), 128 * 128, "the old mask stays");
    assert!(after.unmasked.is_none());
    // A frame of another size is costed unmasked, and says so.
    let other = pipe.process(&frame(512, 256)).unwrap();
    assert!(other.unmasked.is_some_and(|w| w.contains("512 x 256")));
}
