//! Our CDR bytes of each message equal those of `rosbags` (an implementation we did not
//! write; `tools/reference/ros_cdr.py` made the fixtures), for both distros, and read back.
//! Serialised with `cdr-encoding`, the serializer RustDDS's `DataWriterCdr` uses, after the
//! 4-byte CDR_LE encapsulation header it writes.

use byteorder::LittleEndian;
use pacer_ros::msg::*;
use serde::{de::DeserializeOwned, Serialize};

fn fixture(name: &str) -> Vec<u8> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn check<T: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug>(msg: &T, name: &str) {
    let mut ours = vec![0x00, 0x01, 0x00, 0x00];
    ours.extend(cdr_encoding::to_vec::<T, LittleEndian>(msg).unwrap());
    for distro in ["jazzy", "humble"] {
        let theirs = fixture(&format!("{name}_{distro}.cdr"));
        // rosbags pads the payload to a multiple of 4 bytes; CDR readers ignore the tail.
        assert!(
            theirs.len() >= ours.len() && theirs.len() - ours.len() < 4,
            "{name}: {} vs {} bytes",
            ours.len(),
            theirs.len()
        );
        assert_eq!(
            &theirs[..ours.len()],
            &ours[..],
            "{name} ({distro}): CDR bytes differ"
        );
        assert!(theirs[ours.len()..].iter().all(|&b| b == 0));
        let (back, _) = cdr_encoding::from_bytes::<T, LittleEndian>(&theirs[4..]).unwrap();
        assert_eq!(&back, msg, "{name} ({distro}) reads back");
    }
}

#[test]
fn messages_match_rosbags_byte_for_byte() {
    check(
        &Image {
            header: Header {
                stamp: Time {
                    sec: 1_700_000_000,
                    nanosec: 123_456_789,
                },
                frame_id: "bev_cam".into(),
            },
            height: 2,
            width: 3,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 9,
            data: (0..18).collect(),
        },
        "image",
    );
    let t = Time { sec: 5, nanosec: 6 };
    check(
        &OccupancyGrid {
            header: Header {
                stamp: t,
                frame_id: "base_link".into(),
            },
            info: MapMetaData {
                map_load_time: t,
                resolution: 0.05,
                width: 3,
                height: 2,
                origin: Pose {
                    position: Point {
                        x: 0.4,
                        y: -6.4,
                        z: 0.0,
                    },
                    orientation: Quaternion::default(),
                },
            },
            data: vec![-1, 0, 20, 39, 59, 98],
        },
        "occupancy_grid",
    );
    check(
        &StringMsg {
            data: "pairs:\n  - preferred: {file: a.png}\n    other: {file: b.png}\n".into(),
        },
        "string",
    );
}
