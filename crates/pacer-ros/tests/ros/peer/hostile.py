"""A hostile ROS 2 peer on Eclipse Cyclone DDS for the pacer node's robustness test.

In order, checking after each step that the node still answers a good frame:
1. contexts naming files the node must not read (outside its context folder, a symlink out of
   it, a FIFO, /etc/passwd);
2. one 4096 x 2048 rgb8 frame (25 MB, within --max-image-side 4096), sent best effort;
3. a burst of frames wider than --max-image-side (each refused);
4. a mask of the frames' size (right half invalid), then one of another size.
It writes what it saw as JSON: the grid after the contexts, whether the big frame was
answered, and the unknown cells of the grids under the good mask and after the wrong-size one.

usage: hostile.py BEV.rgb WIDTH HEIGHT CONTEXTS.json OUT.json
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
BURST = 30


def main():
    bev_path, width, height, contexts, out = (sys.argv[1], int(sys.argv[2]), int(sys.argv[3]),
                                               sys.argv[4], sys.argv[5])
    rgb = open(bev_path, "rb").read()
    assert len(rgb) == width * height * 3
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(8), XCDR1)
    best_effort = Qos(Policy.Reliability.BestEffort, XCDR1)
    bev_w = DataWriter(dp, Topic(dp, "rt/pacer/bev", Image), qos=best_effort)
    mask_w = DataWriter(dp, Topic(dp, "rt/pacer/mask", Image), qos=best_effort)
    ctx_w = DataWriter(dp, Topic(dp, "rt/pacer/context", String), qos=reliable)
    grid_r = DataReader(
        dp,
        Topic(dp, "rt/pacer/costmap", OccupancyGrid),
        qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                Policy.History.KeepLast(8), XCDR1),
    )
    seen = []

    def image(sec, w, h, data, encoding="rgb8", bpp=3):
        return Image(header=Header(stamp=Time(sec=sec, nanosec=7), frame_id="bev"), height=h, width=w,
                     encoding=encoding, is_bigendian=0, step=w * bpp, data=data)

    def until(sec, deadline_s, accept=lambda g: True):
        """Sends good frames of stamp `sec` until a grid of that stamp that `accept`s comes back."""
        t0 = time.time()
        while time.time() - t0 < deadline_s:
            bev_w.write(image(sec, width, height, rgb))
            for g in grid_r.take(N=16):
                seen.append(g.header.stamp.sec)
                if g.header.stamp.sec == sec and accept(g):
                    return g
            time.sleep(0.1)
        raise SystemExit(f"no costmap with stamp {sec} within {deadline_s} s (seen {seen[-20:]})")

    def unknown(g):
        return sum(1 for v in g.data if v == -1)

    until(1, 60)
    # 1. Contexts naming files the node must not read; each is refused and the old one stays.
    for text in json.load(open(contexts)):
        ctx_w.write(String(data=text))
        time.sleep(0.3)
    after_contexts = until(2, 30)

    # 2. One big frame within the side limit.
    big = bytes(4096 * 2048 * 3)
    bev_w.write(image(60, 4096, 2048, big))
    time.sleep(1.0)
    until(3, 30)
    time.sleep(2.0)
    until(4, 30)
    big_answered = 60 in seen

    # 3. A burst of frames over the side limit (5000 x 1), spaced so the node takes each.
    wide = bytes(5000 * 3)
    for k in range(BURST):
        bev_w.write(image(70, 5000, 1, wide))
        time.sleep(0.05)
    until(5, 30)

    # 4. A mask of the frames' size, right half invalid; then one of another size.
    half = bytes([255 if x < width // 2 else 0 for x in range(width)]) * height
    masked = None
    t0 = time.time()
    while masked is None and time.time() - t0 < 30:
        mask_w.write(image(0, width, height, half, encoding="mono8", bpp=1))
        time.sleep(0.2)
        try:
            masked = until(6, 2, accept=lambda g: unknown(g) > 0)
        except SystemExit:
            pass
    if masked is None:
        raise SystemExit("the mask was never applied")
    small = bytes([255]) * (width // 2 * height // 2)
    for _ in range(3):
        mask_w.write(image(0, width // 2, height // 2, small, encoding="mono8", bpp=1))
        time.sleep(0.2)
    after_bad_mask = until(7, 30)

    json.dump({
        "after_contexts": list(after_contexts.data),
        "big_answered": big_answered,
        "burst": BURST,
        "unknown_masked": unknown(masked),
        "unknown_after_bad_mask": unknown(after_bad_mask),
    }, open(out, "w"))


if __name__ == "__main__":
    main()
