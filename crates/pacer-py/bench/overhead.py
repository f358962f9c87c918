"""The Python call's overhead over the Rust fast path, per costmap: 2 threads, cached context.

Runs `pacer bench --only infer` (the Rust fast path, `infer/fast/2t/cached`) and the same
model through `pacer.Model.costmap` on a 256 x 128 frame with an `EncodedContext`, in one run,
and prints both medians and their difference. PACER_BIN names the CLI; build both in release
for figures to quote (`cargo build --release -p pacer-cli`, `pip install ./crates/pacer-py`).

    PACER_BIN=target/release/pacer python crates/pacer-py/bench/overhead.py [--samples N]
"""

import argparse
import json
import os
import pathlib
import subprocess
import tempfile
import time

import numpy as np

import pacer

REPO = pathlib.Path(__file__).resolve().parents[3]


def rust_fast_path_ms(pacer_bin, samples):
    with tempfile.TemporaryDirectory() as d:
        out = pathlib.Path(d) / "bench.json"
        subprocess.run(
            [pacer_bin, "bench", "--only", "infer", "--samples", str(samples), "--json", str(out)],
            check=True, capture_output=True,
        )
        figures = json.loads(out.read_text())
    items = figures["figures"] if isinstance(figures, dict) else figures
    for f in items:
        if f["name"] == "infer/fast/2t/cached":
            return f["median_ms"]
    raise SystemExit("pacer bench gave no infer/fast/2t/cached figure")


def python_ms(samples):
    model = pacer.Model.load(threads=2)
    world = pacer.World.generate("campus", seed=0, size=1024)
    view = world.bev(world.random_pose(seed=0))
    enc = pacer.Context.from_yaml(REPO / "examples/context/context.yaml").encode(model)
    for _ in range(5):
        model.costmap(view.rgb, enc, view.mask)
    times = []
    for _ in range(samples):
        t = time.perf_counter()
        model.costmap(view.rgb, enc, view.mask)
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=30)
    a = ap.parse_args()
    pacer_bin = os.environ.get("PACER_BIN") or str(REPO / "target/release/pacer")
    rust = rust_fast_path_ms(pacer_bin, a.samples)
    py = python_ms(a.samples)
    load = os.getloadavg()[0]
    print(f"Rust fast path (pacer bench infer/fast/2t/cached): {rust:.2f} ms per costmap")
    print(f"pacer.Model.costmap (2 threads, EncodedContext):   {py:.2f} ms per costmap")
    print(f"Python call overhead: {py - rust:+.2f} ms (load average {load:.1f})")


if __name__ == "__main__":
    main()
