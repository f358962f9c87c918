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
