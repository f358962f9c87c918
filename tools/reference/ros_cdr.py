"""Reference CDR bytes of the ROS 2 messages the pacer node speaks, from the pure-Python
`rosbags` serialiser (an implementation we did not write), for crates/pacer-ros/tests.

usage: python tools/reference/ros_cdr.py crates/pacer-ros/tests/fixtures
(needs `pip install rosbags numpy`). The messages are the ones the Rust test builds.
"""

import sys
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

# Not in rosbags' stores: registered from their .msg definitions (map_msgs, nav2_msgs).
EXTRA = {
    "map_msgs/msg/OccupancyGridUpdate": "std_msgs/Header header\nint32 x\nint32 y\nuint32 width\n"
                                        "uint32 height\nint8[] data\n",
    "nav2_msgs/msg/CostmapFilterInfo": "std_msgs/Header header\nuint8 type\nstring filter_mask_topic\n"
                                       "float32 base\nfloat32 multiplier\n",
}


def main(out: Path):
    out.mkdir(parents=True, exist_ok=True)
    for store, suffix in [(Stores.ROS2_JAZZY, "jazzy"), (Stores.ROS2_HUMBLE, "humble")]:
        ts = get_typestore(store)
        for name, text in EXTRA.items():
            ts.register(get_types_from_msg(text, name))
        T = ts.types
        Time = T["builtin_interfaces/msg/Time"]
        Header = T["std_msgs/msg/Header"]
        image = T["sensor_msgs/msg/Image"](
            header=Header(stamp=Time(sec=1700000000, nanosec=123456789), frame_id="bev_cam"),
            height=2, width=3, encoding="rgb8", is_bigendian=0, step=9,
            data=np.arange(18, dtype=np.uint8),
        )
        Pose = T["geometry_msgs/msg/Pose"]
        grid = T["nav_msgs/msg/OccupancyGrid"](
            header=Header(stamp=Time(sec=5, nanosec=6), frame_id="base_link"),
            info=T["nav_msgs/msg/MapMetaData"](
                map_load_time=Time(sec=5, nanosec=6), resolution=np.float32(0.05), width=3, height=2,
                origin=Pose(position=T["geometry_msgs/msg/Point"](x=0.4, y=-6.4, z=0.0),
                            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
            ),
            data=np.array([-1, 0, 20, 39, 59, 98], dtype=np.int8),
        )
        cov = np.arange(36, dtype=np.float64) * 0.5
        odom = T["nav_msgs/msg/Odometry"](
            header=Header(stamp=Time(sec=7, nanosec=8), frame_id="odom"), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=Pose(position=T["geometry_msgs/msg/Point"](x=1.5, y=-2.25, z=0.0),
                          orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8)),
                covariance=cov),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=1.0, y=0.0, z=0.0),
                                                   angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.3)),
                covariance=cov[::-1].copy()),
        )
        update = T["map_msgs/msg/OccupancyGridUpdate"](
            header=Header(stamp=Time(sec=9, nanosec=10), frame_id="odom"), x=3, y=5, width=2, height=2,
            data=np.array([49, 49, 98, -1], dtype=np.int8))
        info = T["nav2_msgs/msg/CostmapFilterInfo"](
            header=Header(stamp=Time(sec=0, nanosec=0), frame_id="odom"), type=1,
            filter_mask_topic="/pacer/speed_mask", base=np.float32(0.0), multiplier=np.float32(1.0))
        cam_info = T["sensor_msgs/msg/CameraInfo"](
            header=Header(stamp=Time(sec=11, nanosec=12), frame_id="cam_optical"), height=240, width=320,
            distortion_model="plumb_bob", d=np.array([-0.04, 0.01, 0.0, 0.0, 0.0]),
            k=np.array([170.0, 0.0, 161.0, 0.0, 168.0, 118.5, 0.0, 0.0, 1.0]),
            r=np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
            p=np.array([170.0, 0.0, 161.0, 0.0, 0.0, 168.0, 118.5, 0.0, 0.0, 0.0, 1.0, 0.0]),
            binning_x=0, binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=1, y_offset=2, height=3, width=4, do_rectify=True))
        tf = T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
            header=Header(stamp=Time(sec=0, nanosec=0), frame_id="base_link"), child_frame_id="cam_optical",
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=0.1, y=0.0, z=0.75),
                rotation=T["geometry_msgs/msg/Quaternion"](x=-0.5, y=0.5, z=-0.5, w=0.5)))])
        text = T["std_msgs/msg/String"](data="pairs:\n  - preferred: {file: a.png}\n    other: {file: b.png}\n")
        for name, msg, typ in [("image", image, "sensor_msgs/msg/Image"),
                               ("occupancy_grid", grid, "nav_msgs/msg/OccupancyGrid"),
                               ("string", text, "std_msgs/msg/String"),
                               ("odometry", odom, "nav_msgs/msg/Odometry"),
                               ("occupancy_grid_update", update, "map_msgs/msg/OccupancyGridUpdate"),
                               ("costmap_filter_info", info, "nav2_msgs/msg/CostmapFilterInfo"),
                               ("camera_info", cam_info, "sensor_msgs/msg/CameraInfo"),
                               ("tf_message", tf, "tf2_msgs/msg/TFMessage")]:
            (out / f"{name}_{suffix}.cdr").write_bytes(bytes(ts.serialize_cdr(msg, typ)))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
