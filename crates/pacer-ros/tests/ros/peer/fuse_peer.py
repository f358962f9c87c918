"""A Cyclone DDS peer for the pacer node's fused map (`--fuse`) and speed zones.

It drives a robot that does not move but turns: odometry (nav_msgs/Odometry, in `odom`) and the
same BEV frame, first facing +x, then, after a 90 degree turn to the left, facing +y. Between
them it sends bad odometry (a NaN pose, a stamp older than the last), which the node must refuse.
It records the fused grids (rt/pacer/costmap_fused), their updates (..._updates), the speed mask
and the CostmapFilterInfo, with Nav2's message layouts, and writes them as JSON.

usage: fuse_peer.py BEV.rgb WIDTH HEIGHT OUT.json
"""

import json
import math
import os
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from ros_types import (CostmapFilterInfo, Header, Image, OccupancyGrid, OccupancyGridUpdate, Odometry, Point,
                       Pose, PoseWithCovariance, Quaternion, Time, Twist, TwistWithCovariance, Vector3)

XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)


def main():
    bev_path, width, height, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    rgb = list(open(bev_path, "rb").read())
    assert len(rgb) == width * height * 3
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    best_effort = Qos(Policy.Reliability.BestEffort, XCDR1)
    latched = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                  Policy.History.KeepLast(1), XCDR1)
    bev_w = DataWriter(dp, Topic(dp, "rt/pacer/bev", Image), qos=best_effort)
    odom_w = DataWriter(dp, Topic(dp, "rt/odom", Odometry), qos=best_effort)
    grid_r = DataReader(dp, Topic(dp, "rt/pacer/costmap_fused", OccupancyGrid), qos=latched)
    upd_r = DataReader(dp, Topic(dp, "rt/pacer/costmap_fused_updates", OccupancyGridUpdate),
                       qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(64), XCDR1))
    mask_r = DataReader(dp, Topic(dp, "rt/pacer/speed_mask", OccupancyGrid), qos=latched)
    info_r = DataReader(dp, Topic(dp, "rt/pacer/costmap_filter_info", CostmapFilterInfo), qos=latched)

    def odom(sec, x, y, yaw):
        return Odometry(
            header=Header(stamp=Time(sec=sec, nanosec=0), frame_id="odom"), child_frame_id="base_link",
            pose=PoseWithCovariance(pose=Pose(position=Point(x=x, y=y, z=0.0),
                                              orientation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                                     w=math.cos(yaw / 2))),
                                    covariance=[0.0] * 36),
            twist=TwistWithCovariance(twist=Twist(linear=Vector3(x=0.0, y=0.0, z=0.0),
                                                  angular=Vector3(x=0.0, y=0.0, z=0.0)),
                                      covariance=[0.0] * 36))

    def frame(sec):
        return Image(header=Header(stamp=Time(sec=sec, nanosec=0), frame_id="bev"), height=height, width=width,
                     encoding="rgb8", is_bigendian=0, step=width * 3, data=rgb)

    got = {"grids": [], "updates": [], "masks": [], "infos": []}

    def drain():
        got["grids"] += grid_r.take(N=64)
        got["updates"] += upd_r.take(N=64)
        got["masks"] += mask_r.take(N=64)
        got["infos"] += info_r.take(N=8)

    def drive(first_sec, yaw, until_sec_seen, deadline_s, min_s):
        """Odometry then a frame, 10 Hz, until a fused grid stamped `until_sec_seen` or later came
        back and `min_s` passed."""
        sec, t0 = first_sec, time.time()
        while time.time() - t0 < deadline_s:
            odom_w.write(odom(sec, 0.0, 0.0, yaw))
            time.sleep(0.02)
            bev_w.write(frame(sec))
            time.sleep(0.08)
            drain()
            sec += 1
            if time.time() - t0 >= min_s and any(g.header.stamp.sec >= until_sec_seen for g in got["grids"]):
                return sec
        raise SystemExit(f"no fused grid stamped {until_sec_seen} or later within {deadline_s} s")

    sec = drive(1, 0.0, 1, 90, 1.0)
    before = max(got["grids"], key=lambda g: g.header.stamp.sec)
    # Bad odometry: a NaN pose, then one older than the last.
    odom_w.write(odom(sec, float("nan"), 0.0, 0.0))
    odom_w.write(odom(1, 0.0, 0.0, 0.0))
    time.sleep(0.2)
    turn = sec + 1
    drive(turn, math.pi / 2, turn, 30, 1.5)
    # Frames stop: the last grid and mask published are the same frame's.
    time.sleep(0.5)
    drain()
    after = max(got["grids"], key=lambda g: g.header.stamp.sec)

    def grid(g):
        return {"stamp": g.header.stamp.sec, "frame_id": g.header.frame_id, "width": g.info.width,
                "height": g.info.height, "resolution": g.info.resolution,
                "origin": [g.info.origin.position.x, g.info.origin.position.y], "data": list(g.data)}

    json.dump({
        "before": grid(before), "after": grid(after), "turn_sec": turn,
        "updates": [{"stamp": u.header.stamp.sec, "frame_id": u.header.frame_id, "x": u.x, "y": u.y,
                     "width": u.width, "height": u.height, "n": len(u.data)} for u in got["updates"]],
        "mask": grid(max(got["masks"], key=lambda g: g.header.stamp.sec)) if got["masks"] else None,
        "info": [{"type": i.type, "topic": i.filter_mask_topic, "base": i.base, "multiplier": i.multiplier,
                  "frame_id": i.header.frame_id} for i in got["infos"]],
    }, open(out, "w"))


if __name__ == "__main__":
    main()
