"""A Cyclone DDS peer for the pacer node's camera input (`--camera-info-topic`, mount from
`/tf_static`).

It latches the camera's transform base_link -> optical frame on rt/tf_static, then sends a raw
camera frame (bgr8) on rt/pacer/camera with its sensor_msgs/CameraInfo on
rt/pacer/camera_info, as a driver does, until the grid of that stamp comes back. Then bad
input: a CameraInfo with a zero focal length and a frame of another size than the
calibration's, both of which the node must refuse while it keeps the good camera; the same
frame again (stamp 2) must come back as the same grid. Writes both grids as JSON.

With `file` as the third argument the node has the camera from its file (`--camera`): the peer
sends the frames alone, on the BEV topic rt/pacer/bev, and no CameraInfo or transform.

usage: camera_peer.py CAMERA.json OUT.json [file]
  CAMERA.json: {"frame": FRAME.bgr, "width", "height", "frame_id", "distortion_model", "d",
                "k", "translation", "rotation" (x, y, z, w of the optical frame in base_link)}
"""

import json
import os
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from ros_types import (CameraInfo, Header, Image, OccupancyGrid, Quaternion, RegionOfInterest, TFMessage, Time,
                       Transform, TransformStamped, Vector3)

XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)


def main():
    cam, out = json.load(open(sys.argv[1])), sys.argv[2]
    from_file = len(sys.argv) > 3 and sys.argv[3] == "file"
    width, height = cam["width"], cam["height"]
    bgr = list(open(cam["frame"], "rb").read())
    assert len(bgr) == width * height * 3
    # The node reads ROS_DOMAIN_ID too, so tests run side by side on separate domains.
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    best_effort = Qos(Policy.Reliability.BestEffort, XCDR1)
    latched = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                  Policy.History.KeepLast(1), XCDR1)
    tf_w = DataWriter(dp, Topic(dp, "rt/tf_static", TFMessage), qos=latched)
    info_w = DataWriter(dp, Topic(dp, "rt/pacer/camera_info", CameraInfo), qos=best_effort)
    img_w = DataWriter(dp, Topic(dp, "rt/pacer/bev" if from_file else "rt/pacer/camera", Image), qos=best_effort)
    grid_r = DataReader(
        dp,
        Topic(dp, "rt/pacer/costmap", OccupancyGrid),
        qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                Policy.History.KeepLast(8), XCDR1),
    )
    frame_id = cam["frame_id"]
    t, q = cam["translation"], cam["rotation"]
    if not from_file:
        tf_w.write(TFMessage(transforms=[TransformStamped(
            header=Header(stamp=Time(sec=0, nanosec=0), frame_id="base_link"), child_frame_id=frame_id,
            transform=Transform(translation=Vector3(x=t[0], y=t[1], z=t[2]),
                                rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))]))

    def info(sec, k):
        return CameraInfo(header=Header(stamp=Time(sec=sec, nanosec=0), frame_id=frame_id), height=height, width=width,
                          distortion_model=cam["distortion_model"], d=cam["d"], k=k,
                          r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                          p=[k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, 0.0, 0.0, 1.0, 0.0],
                          binning_x=0, binning_y=0,
                          roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))

    def frame(sec, w=width, h=height, data=bgr):
        return Image(header=Header(stamp=Time(sec=sec, nanosec=0), frame_id=frame_id), height=h, width=w,
                     encoding="bgr8", is_bigendian=0, step=w * 3, data=data)

    def until(sec, k, deadline_s):
        """Sends the CameraInfo `k` and the frame of stamp `sec` until the grid of that stamp comes back."""
        t0 = time.time()
        while time.time() - t0 < deadline_s:
            if not from_file:
                info_w.write(info(sec, k))
            img_w.write(frame(sec))
            for g in grid_r.take(N=16):
                if g.header.stamp.sec == sec:
                    return g
            time.sleep(0.15)
        raise SystemExit(f"no costmap with stamp {sec} within {deadline_s} s")

    good = list(cam["k"])
    first = until(1, good, 60)
    # Bad input: a zero focal length, then a frame smaller than the calibration.
    bad = list(good)
    bad[0] = 0.0
    for _ in range(0 if from_file else 3):
        info_w.write(info(50, bad))
        time.sleep(0.1)
    half = bgr[: (width // 2) * (height // 2) * 3]
    img_w.write(frame(51, width // 2, height // 2, half))
    time.sleep(0.3)
    alive = until(2, bad, 30)

    def dump(g):
        return {"stamp": [g.header.stamp.sec, g.header.stamp.nanosec], "frame_id": g.header.frame_id,
                "width": g.info.width, "height": g.info.height, "data": list(g.data)}

    json.dump({"first": dump(first), "alive": dump(alive)}, open(out, "w"))


if __name__ == "__main__":
    main()
