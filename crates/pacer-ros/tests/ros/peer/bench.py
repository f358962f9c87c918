"""Latency benchmark of the pacer node against a Cyclone DDS peer: BEV frames at RATE Hz for
SECONDS, each stamped with its sequence number; the latency of a frame is the time from its
publication to the arrival of the grid with its stamp. Frames the node skipped (it keeps the
newest) have no grid and count as dropped.

With `odom` as the sixth argument it also publishes nav_msgs/Odometry before each frame, the
robot driving a circle (1 m/s, 0.3 rad/s), for a node run with `--fuse`: its fused grid and
updates then move and change with every frame.

With `--camera-info FX,FY,CX,CY[,K1,K2,P1,P2,K3]` it sends raw camera frames instead, for a node
run with `--camera CAM.yaml --camera-info-topic /pacer/camera_info` (the same calibration): a
sensor_msgs/CameraInfo (plumb_bob) on rt/pacer/camera_info before each frame, as a camera
driver does, and the frame on `--topic` (default rt/pacer/bev). A frame of a camera's size is
megabytes, and serialising it in Python takes longer than a 30 Hz period (~120 ms for 1280 x
720), so in this mode each frame is serialised once and written as CDR bytes with its stamp
patched in. FRAME may be `synthetic`: a gradient of WIDTH x HEIGHT (the warp and the network
cost the same whatever the pixels).

usage: bench.py FRAME.rgb WIDTH HEIGHT [RATE] [SECONDS] [odom] [--camera-info FX,FY,CX,CY] [--topic T]
"""

import argparse
import math
import struct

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

from cyclonedds._clayer import ddspy_write

from ros_types import (CameraInfo, Header, Image, OccupancyGrid, Odometry, Point, Pose, PoseWithCovariance, Quaternion,
                       RegionOfInterest, Time, Twist, TwistWithCovariance, Vector3)

XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)


def prepared(writer, msg):
    """A writer of `msg` (stamp first, as in every stamped ROS message) with the stamp's sec
    replaced: serialised once, then the 4 bytes after the CDR header patched per write."""
    ser = msg.serialize(use_version_2=writer._use_version_2)
    ser = bytearray(ser.ljust((len(ser) + 3) & ~3, b"\0"))
    little = ser[1] == 1  # CDR_LE

    def write(sec):
        struct.pack_into("<i" if little else ">i", ser, 4, sec)
        ret = ddspy_write(writer._ref, bytes(ser))
        if ret < 0:
            raise SystemExit(f"write failed: {ret}")
    return write


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("frame")
    ap.add_argument("width", type=int)
    ap.add_argument("height", type=int)
    ap.add_argument("rate", type=float, nargs="?", default=30.0)
    ap.add_argument("seconds", type=float, nargs="?", default=60.0)
    ap.add_argument("odom", nargs="?", choices=["odom"])
    ap.add_argument("--camera-info", help="FX,FY,CX,CY[,K1,K2,P1,P2,K3]: send camera frames with this CameraInfo")
    ap.add_argument("--topic", default="rt/pacer/bev")
    a = ap.parse_args()
    bev, width, height, rate, seconds, with_odom = a.frame, a.width, a.height, a.rate, a.seconds, a.odom == "odom"
    if bev == "synthetic":
        raw = bytes((x * 255 // width + 64 * c + (y * 255 // height)) % 256
                    for y in range(height) for x in range(width) for c in range(3))
    else:
        raw = open(bev, "rb").read()
    assert len(raw) == width * height * 3, f"{bev}: {len(raw)} bytes, not {width} x {height} x 3"
    data = list(raw)
    # The node reads ROS_DOMAIN_ID too, so tests run side by side on separate domains.
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    w = DataWriter(dp, Topic(dp, a.topic, Image), qos=Qos(Policy.Reliability.BestEffort, XCDR1))
    info_w = DataWriter(dp, Topic(dp, "rt/pacer/camera_info", CameraInfo), qos=Qos(Policy.Reliability.BestEffort, XCDR1))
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

    def send_frame(seq):
        w.write(frame(seq))

    if a.camera_info:
        v = [float(x) for x in a.camera_info.split(",")]
        fx, fy, cx, cy, d = v[0], v[1], v[2], v[3], (v[4:] + [0.0] * 5)[:5]
        k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
        info = CameraInfo(header=Header(stamp=Time(sec=0, nanosec=0), frame_id="camera_optical"), height=height,
                          width=width, distortion_model="plumb_bob", d=d, k=k,
                          r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                          p=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0], binning_x=0, binning_y=0,
                          roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
        write_info, write_frame = prepared(info_w, info), prepared(w, frame(0))

        def send_frame(seq):  # noqa: F811
            write_info(seq)
            write_frame(seq)

    # Warm up until the node answers (discovery, first inference).
    t0 = time.time()
    while not r.take(N=64):
        if with_odom:
            odom_w.write(odom(0))
        send_frame(0)
        time.sleep(0.1)
        if time.time() - t0 > 60:
            raise SystemExit("the node does not answer")
    period, seq, start = 1.0 / rate, 1, time.time()
    while time.time() - start < seconds or (time.time() - start < seconds + 1.0):
        now = time.time()
        if now - start < seconds and now >= start + (seq - 1) * period:
            if with_odom:
                odom_w.write(odom(seq))
            sent[seq] = time.time()
            send_frame(seq)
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
