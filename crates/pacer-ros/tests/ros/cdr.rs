//! Our CDR bytes of each message equal those of `rosbags` (an implementation we did not
//! write; `tools/reference/ros_cdr.py` made the fixtures, registering map_msgs' and nav2_msgs'
//! two types from their .msg text), for both distros, and read back; the camera input's
//! CameraInfo and TFMessage too.
//! Serialised with `cdr-encoding`, the serializer RustDDS's `DataWriterCdr` uses, after the
//! 4-byte CDR_LE encapsulation header it writes.

use byteorder::LittleEndian;
use pacer_ros::msg::*;
use pacer_ros::nav_msg::*;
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
    let cov: Vec<f64> = (0..36).map(|i| f64::from(i) * 0.5).collect();
    let cov36 = |v: &[f64]| Covariance36 {
        head: v[..18].try_into().unwrap(),
        tail: v[18..].try_into().unwrap(),
    };
    let reversed: Vec<f64> = cov.iter().rev().copied().collect();
    check(
        &Odometry {
            header: Header {
                stamp: Time { sec: 7, nanosec: 8 },
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point {
                        x: 1.5,
                        y: -2.25,
                        z: 0.0,
                    },
                    orientation: Quaternion {
                        x: 0.0,
                        y: 0.0,
                        z: 0.6,
                        w: 0.8,
                    },
                },
                covariance: cov36(&cov),
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: Point {
                        x: 1.0,
                        y: 0.0,
                        z: 0.0,
                    },
                    angular: Point {
                        x: 0.0,
                        y: 0.0,
                        z: 0.3,
                    },
                },
                covariance: cov36(&reversed),
            },
        },
        "odometry",
    );
    check(
        &OccupancyGridUpdate {
            header: Header {
                stamp: Time {
                    sec: 9,
                    nanosec: 10,
                },
                frame_id: "odom".into(),
            },
            x: 3,
            y: 5,
            width: 2,
            height: 2,
            data: vec![49, 49, 98, -1],
        },
        "occupancy_grid_update",
    );
    check(
        &CostmapFilterInfo {
            header: Header {
                stamp: Time::default(),
                frame_id: "odom".into(),
            },
            filter_type: SPEED_FILTER_PERCENT,
            filter_mask_topic: "/pacer/speed_mask".into(),
            base: 0.0,
            multiplier: 1.0,
        },
        "costmap_filter_info",
    );
    check(
        &StringMsg {
            data: "pairs:\n  - preferred: {file: a.png}\n    other: {file: b.png}\n".into(),
        },
        "string",
    );
}

/// The camera input's two messages, as the Cyclone DDS peer and a camera driver send them.
#[test]
fn camera_messages_match_rosbags_byte_for_byte() {
    check(
        &CameraInfo {
            header: Header {
                stamp: Time {
                    sec: 11,
                    nanosec: 12,
                },
                frame_id: "cam_optical".into(),
            },
            height: 240,
            width: 320,
            distortion_model: "plumb_bob".into(),
            d: vec![-0.04, 0.01, 0.0, 0.0, 0.0],
            k: [170.0, 0.0, 161.0, 0.0, 168.0, 118.5, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                170.0, 0.0, 161.0, 0.0, 0.0, 168.0, 118.5, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest {
                x_offset: 1,
                y_offset: 2,
                height: 3,
                width: 4,
                do_rectify: true,
            },
        },
        "camera_info",
    );
    check(
        &TfMessage {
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
                        x: -0.5,
                        y: 0.5,
                        z: -0.5,
                        w: 0.5,
                    },
                },
            }],
        },
        "tf_message",
    );
}

/// The grid as serde derives it without the bulk path: `data` element by element. The
/// reference for [`the_bulk_grid_data_serialises_as_element_wise`].
#[derive(Serialize)]
struct ElementWiseGrid<'a> {
    header: &'a Header,
    info: &'a MapMetaData,
    data: &'a Vec<i8>,
}

/// The update the same way.
#[derive(Serialize)]
struct ElementWiseUpdate<'a> {
    header: &'a Header,
    x: i32,
    y: i32,
    width: u32,
    height: u32,
    data: &'a Vec<i8>,
}

fn cdr<T: Serialize>(msg: &T) -> Vec<u8> {
    cdr_encoding::to_vec::<T, LittleEndian>(msg).unwrap()
}

/// A xorshift stream of `n` values over the whole `i8` range.
fn random_i8(seed: u64, n: usize) -> Vec<i8> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 32) as u8 as i8
        })
        .collect()
}

/// The grid's and the update's `int8[]` written as one byte copy gives the element-wise
/// bytes, for a full fused-size grid and for odd sizes after frame ids of every length mod 4
/// (so the count's alignment padding is exercised), and reads back.
#[test]
fn the_bulk_grid_data_serialises_as_element_wise() {
    for (i, (w, h)) in [(400u32, 400u32), (3, 1), (7, 5), (1, 1), (0, 0)]
        .into_iter()
        .enumerate()
    {
        for frame in ["odom", "map", "base_link", "ab"] {
            let header = Header {
                stamp: Time {
                    sec: 11,
                    nanosec: 12,
                },
                frame_id: frame.into(),
            };
            let data = random_i8(0x9E37_79B9_7F4A_7C15 ^ i as u64, (w * h) as usize);
            let grid = OccupancyGrid {
                header: header.clone(),
                info: MapMetaData {
                    resolution: 0.05,
                    width: w,
                    height: h,
                    ..MapMetaData::default()
                },
                data: data.clone(),
            };
            let reference = ElementWiseGrid {
                header: &grid.header,
                info: &grid.info,
                data: &grid.data,
            };
            let fast = cdr(&grid);
            assert_eq!(fast, cdr(&reference), "grid {w} x {h} after {frame:?}");
            let (back, _) = cdr_encoding::from_bytes::<OccupancyGrid, LittleEndian>(&fast).unwrap();
            assert_eq!(back, grid);
            let update = OccupancyGridUpdate {
                header,
                x: -3,
                y: 17,
                width: w,
                height: h,
                data,
            };
            let reference = ElementWiseUpdate {
                header: &update.header,
                x: update.x,
                y: update.y,
                width: w,
                height: h,
                data: &update.data,
            };
            let fast = cdr(&update);
            assert_eq!(fast, cdr(&reference), "update {w} x {h} after {frame:?}");
            let (back, _) =
                cdr_encoding::from_bytes::<OccupancyGridUpdate, LittleEndian>(&fast).unwrap();
            assert_eq!(back, update);
        }
    }
}
