"""A ROS 2 peer on Eclipse Cyclone DDS (not written by us) for the pacer node's interop test.

It publishes BEV frames on rt/pacer/bev, reads rt/pacer/costmap, sends bad input (a mono8
frame, a frame whose data is short, a malformed context YAML) and checks the node still answers,
then swaps the context on rt/pacer/context and keeps sending frames. It writes what it received
as JSON: the first grid (stamp 1) and the last grid after the swap.

usage: peer.py BEV.rgb WIDTH HEIGHT CONTEXT_B.yaml OUT.json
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

from ros_types import Header, Image, OccupancyGrid, String, Time

XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)


def main():
    bev_path, width, height, ctx_b, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
    rgb = open(bev_path, "rb").read()
    assert len(rgb) == width * height * 3
    # The node reads ROS_DOMAIN_ID too, so tests run side by side on separate domains.
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(8), XCDR1)
    bev_w = DataWriter(dp, Topic(dp, "rt/pacer/bev", Image), qos=Qos(Policy.Reliability.BestEffort, XCDR1))
    ctx_w = DataWriter(dp, Topic(dp, "rt/pacer/context", String), qos=reliable)
    grid_r = DataReader(
        dp,
        Topic(dp, "rt/pacer/costmap", OccupancyGrid),
        qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                Policy.History.KeepLast(8), XCDR1),
    )

    def frame(sec, encoding="rgb8", data=rgb, step=width * 3):
        return Image(header=Header(stamp=Time(sec=sec, nanosec=7), frame_id="bev"), height=height, width=width,
                     encoding=encoding, is_bigendian=0, step=step, data=list(data))

    def grids():
        return [g for g in grid_r.take(N=16)]

    def until(sec, deadline_s):
        """Sends frames of stamp `sec` until a grid of that stamp comes back."""
        t0 = time.time()
        while time.time() - t0 < deadline_s:
            bev_w.write(frame(sec))
            for g in grids():
                if g.header.stamp.sec == sec:
                    return g
            time.sleep(0.1)
        raise SystemExit(f"no costmap with stamp {sec} within {deadline_s} s")

    first = until(1, 60)
    # Bad input: the node logs it and goes on.
    bev_w.write(frame(50, encoding="mono8", data=rgb[: width * height], step=width))
    bev_w.write(frame(51, data=rgb[:-9]))
    ctx_w.write(String(data="pairs: [this is not: a context"))
    time.sleep(0.3)
    alive = until(2, 30)
    # The swap: frames keep coming; the last grids are under the new context.
    ctx_w.write(String(data=open(ctx_b).read()))
    last = None
    t0 = time.time()
    sec = 10
    while time.time() - t0 < 3.0:
        bev_w.write(frame(sec))
        for g in grids():
            if g.header.stamp.sec >= 10:
                last = g
        sec += 1
        time.sleep(0.1)
    if last is None:
        raise SystemExit("no costmap after the context swap")

    def dump(g):
        return {"stamp": [g.header.stamp.sec, g.header.stamp.nanosec], "frame_id": g.header.frame_id,
                "width": g.info.width, "height": g.info.height, "resolution": g.info.resolution,
                "origin": [g.info.origin.position.x, g.info.origin.position.y], "data": list(g.data)}

    json.dump({"first": dump(first), "alive": dump(alive), "after_swap": dump(last)}, open(out, "w"))


if __name__ == "__main__":
    main()
