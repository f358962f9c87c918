"""Latency benchmark of the pacer node against a Cyclone DDS peer: BEV frames at RATE Hz for
SECONDS, each stamped with its sequence number; the latency of a frame is the time from its
publication to the arrival of the grid with its stamp. Frames the node skipped (it keeps the
newest) have no grid and count as dropped.

With `odom` as the sixth argument it also publishes nav_msgs/Odometry before each frame, the
robot driving a circle (1 m/s, 0.3 rad/s), for a node run with `--fuse`: its fused grid and
updates then move and change with every frame.

usage: bench.py BEV.rgb WIDTH HEIGHT [RATE] [SECONDS] [odom]
"""

import math

import os
import statistics
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from ros_types import (Header, Image, OccupancyGrid, Odometry, Point, Pose, PoseWithCovariance, Quaternion, Time,
                       Twist, TwistWithCovariance, Vector3)

XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)


def main():
    bev, width, height = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    rate = float(sys.argv[4]) if len(sys.argv) > 4 else 30.0
    seconds = float(sys.argv[5]) if len(sys.argv) > 5 else 60.0
    with_odom = len(sys.argv) > 6 and sys.argv[6] == "odom"
    data = list(open(bev, "rb").read())
    # The node reads ROS_DOMAIN_ID too, so tests run side by side on separate domains.
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    w = DataWriter(dp, Topic(dp, "rt/pacer/bev", Image), qos=Qos(Policy.Reliability.BestEffort, XCDR1))
    r = DataReader(dp, Topic(dp, "rt/pacer/costmap", OccupancyGrid),
                   qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                           Policy.History.KeepLast(64), XCDR1))
    odom_w = DataWriter(dp, Topic(dp, "rt/odom", Odometry), qos=Qos(Policy.Reliability.BestEffort, XCDR1))
    sent, lat, writes, after_write, written = {}, [], [], [], {}

    def odom(seq):
        t = seq / rate
        yaw = 0.3 * t
        x, y = math.sin(yaw) / 0.3, (1 - math.cos(yaw)) / 0.3
        zero = Vector3(x=0.0, y=0.0, z=0.0)
        return Odometry(
            header=Header(stamp=Time(sec=seq, nanosec=0), frame_id="odom"), child_frame_id="base_link",
            pose=PoseWithCovariance(pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=Quaternion(
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))), covariance=[0.0] * 36),
            twist=TwistWithCovariance(twist=Twist(linear=zero, angular=zero), covariance=[0.0] * 36))

    def frame(seq):
        return Image(header=Header(stamp=Time(sec=seq, nanosec=0), frame_id="bev"), height=height, width=width,
                     encoding="rgb8", is_bigendian=0, step=width * 3, data=data)

    # Warm up until the node answers (discovery, first inference).
    t0 = time.time()
    while not r.take(N=64):
        if with_odom:
            odom_w.write(odom(0))
        w.write(frame(0))
        time.sleep(0.1)
        if time.time() - t0 > 60:
            raise SystemExit("the node does not answer")
    period, seq, start = 1.0 / rate, 1, time.time()
    while time.time() - start < seconds or (time.time() - start < seconds + 1.0):
        now = time.time()
        if now - start < seconds and now >= start + (seq - 1) * period:
            msg = frame(seq)
            if with_odom:
                odom_w.write(odom(seq))
            sent[seq] = time.time()
            w.write(msg)
            writes.append((time.time() - sent[seq]) * 1e3)
            written[seq] = time.time()
            seq += 1
        for g in r.take(N=64):
            s = g.header.stamp.sec
            if s in sent:
                now = time.time()
                lat.append((now - sent.pop(s)) * 1e3)
                after_write.append((now - written.pop(s)) * 1e3)
        time.sleep(0.0005)
    lat.sort()
    n = seq - 1
    print(f"{n} frames at {rate:g} Hz for {seconds:g} s: {len(lat)} costmaps back, {n - len(lat)} dropped; "
          f"latency median {statistics.median(lat):.1f} ms, p99 {lat[int(0.99 * (len(lat) - 1))]:.1f} ms, "
          f"max {lat[-1]:.1f} ms; of which the Python peer's own write (serialising the frame) "
          f"median {statistics.median(writes):.1f} ms; from the write's return: median "
          f"{statistics.median(after_write):.1f} ms, p99 {sorted(after_write)[int(0.99 * (len(after_write) - 1))]:.1f} ms")


if __name__ == "__main__":
    main()
