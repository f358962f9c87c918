"""The Python call's overhead over the Rust fast path, per costmap: 2 threads, cached context.

Runs `pacer bench --only infer` (the Rust fast path, `infer/fast/2t/cached`) and the same
model through `pacer.Model.costmap` on the same frame (read back from `pacer bench --dump`)
with an `EncodedContext`, alternately in one run, and prints both medians and their
difference. PACER_BIN names the CLI; build both in release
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


def read_safetensors(path):
    """{name: float32 array} of a safetensors file (8-byte header length, JSON, raw data)."""
    raw = pathlib.Path(path).read_bytes()
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8 : 8 + n])
    out = {}
    for name, t in header.items():
        if name == "__metadata__":
            continue
        a, b = t["data_offsets"]
        out[name] = np.frombuffer(raw[8 + n + a : 8 + n + b], "<f4").reshape(t["shape"])
    return out


def rust_fast_path_ms(pacer_bin, samples, dump):
    """`pacer bench --only infer`'s cached 2-thread fast path, and its frame (--dump)."""
    with tempfile.TemporaryDirectory() as d:
        out = pathlib.Path(d) / "bench.json"
        subprocess.run(
            [pacer_bin, "bench", "--only", "infer", "--samples", str(samples), "--json", str(out),
             "--model", str(REPO / "models" / "default"), "--dump", str(dump)],
            check=True, capture_output=True,
        )
        figures = json.loads(out.read_text())
    items = figures["figures"] if isinstance(figures, dict) else figures
    for f in items:
        if f["name"] == "infer/fast/2t/cached":
            return f["median_ms"]
    raise SystemExit("pacer bench gave no infer/fast/2t/cached figure")


def bench_frame(dump):
    """The frame `pacer bench` times, from its --dump: BEV, mask and context as arrays."""
    t = read_safetensors(pathlib.Path(dump) / "io.safetensors")
    to_u8 = lambda a: np.ascontiguousarray(np.rint(a * 255).clip(0, 255).astype(np.uint8))
    bev = to_u8(t["bev"][0].transpose(1, 2, 0))
    mask = t["mask"][0, 0] > 0.5
    pairs = [(to_u8(p[0].transpose(1, 2, 0)), to_u8(p[1].transpose(1, 2, 0)))
             for p, real in zip(t["context"][0], t["pair_mask"][0]) if real > 0.5]
    return bev, mask, pacer.Context(pairs)


def python_ms(samples, frame):
    bev, mask, context = frame
    model = pacer.Model.load(threads=2)
    enc = context.encode(model)
    for _ in range(5):
        model.costmap(bev, enc, mask)
    times = []
    for _ in range(samples):
        t = time.perf_counter()
        model.costmap(bev, enc, mask)
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=3, help="alternating Rust / Python rounds")
    a = ap.parse_args()
    pacer_bin = os.environ.get("PACER_BIN") or str(REPO / "target/release/pacer")
    rust, py = [], []
    with tempfile.TemporaryDirectory() as dump:
        # Alternated, and the best round of each kept: the machine's load moves between runs.
        for _ in range(a.rounds):
            rust.append(rust_fast_path_ms(pacer_bin, a.samples, dump))
            py.append(python_ms(a.samples, bench_frame(dump)))
    load = os.getloadavg()[0]
    r, p = min(rust), min(py)
    print(f"Rust fast path (pacer bench infer/fast/2t/cached): {r:.2f} ms per costmap "
          f"(rounds: {', '.join(f'{x:.2f}' for x in rust)})")
    print(f"pacer.Model.costmap (2 threads, EncodedContext):   {p:.2f} ms per costmap "
          f"(rounds: {', '.join(f'{x:.2f}' for x in py)})")
    print(f"Python call overhead: {p - r:+.2f} ms per costmap (load average {load:.1f})")


if __name__ == "__main__":
    main()
