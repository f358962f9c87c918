"""Reference CDR bytes of the ROS 2 messages the pacer node speaks, from the pure-Python
`rosbags` serialiser (an implementation we did not write), for crates/pacer-ros/tests.

usage: python tools/reference/ros_cdr.py crates/pacer-ros/tests/fixtures
(needs `pip install rosbags numpy`). The messages are the ones the Rust test builds.
"""

import sys
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore


def main(out: Path):
    out.mkdir(parents=True, exist_ok=True)
    for store, suffix in [(Stores.ROS2_JAZZY, "jazzy"), (Stores.ROS2_HUMBLE, "humble")]:
        ts = get_typestore(store)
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
        text = T["std_msgs/msg/String"](data="pairs:\n  - preferred: {file: a.png}\n    other: {file: b.png}\n")
        for name, msg, typ in [("image", image, "sensor_msgs/msg/Image"),
                               ("occupancy_grid", grid, "nav_msgs/msg/OccupancyGrid"),
                               ("string", text, "std_msgs/msg/String")]:
            (out / f"{name}_{suffix}.cdr").write_bytes(bytes(ts.serialize_cdr(msg, typ)))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
