"""The Python call's overhead over the Rust fast path, per costmap: 2 threads, cached context.

Runs `pacer bench --only infer` (the Rust fast path, `infer/fast/2t/cached`) and the same
model through `pacer.Model.costmap` on the same frame (read back from `pacer bench --dump`)
with an `EncodedContext`, alternately in one run, and prints both medians and their
difference. PACER_BIN names the CLI; build both in release
for figures to quote (`cargo build --release -p pacer-cli`, `pip install ./crates/pacer-py`).

With `--torch`, each round also times the same weights on the same frame in PyTorch eager and
torch.compile (inductor) from Python, 2 threads, the context encoded once, with the networks of
`bench/reference/torch_reference.py`; their costs are checked against `pacer`'s (max abs
difference <= 1e-4 on valid cells) before anything is timed. That needs a Python with torch
and safetensors (bench/reference/README.md) and the `pacer` wheel installed in it.

    PACER_BIN=target/release/pacer python crates/pacer-py/bench/overhead.py [--samples N] [--torch]
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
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


class TorchPeers:
    """PyTorch eager and torch.compile on the dumped weights and frame, 2 threads, cached."""

    def __init__(self, dump, frame):
        import torch

        sys.path.insert(0, str(REPO / "bench" / "reference"))
        import torch_reference as tr

        self.torch, self.tr = torch, tr
        torch.set_num_threads(2)
        cfg, p = tr.load(dump)
        t = {k: torch.from_numpy(v.copy()) for k, v in tr.load_file(os.path.join(dump, "io.safetensors")).items()}
        kind = cfg["kind"]
        with torch.inference_mode():
            if kind == "match":
                ctx = tr.match_context(p, cfg, t["context"], t["pair_mask"])
                dec = lambda b, m, e: tr.match_bev(p, cfg, b, m, e)
            else:
                ctx = tr.unet_context(p, cfg, t["context"], t["pair_mask"])
                dec = lambda b, m, e: tr.unet_bev(p, cfg, b, m, e)
        bev, mask = t["bev"], t["mask"]

        def cached(b, m, *e):
            return torch.sigmoid(dec(b, m, e))

        self.eager = lambda: cached(bev, mask, *ctx)
        compiled = torch.compile(cached)
        self.compiled = lambda: compiled(bev, mask, *ctx)
        # The peers must compute what pacer computes before their times mean anything.
        bev_u8, mask_np, context = frame
        model = pacer.Model.load(threads=2)
        ours = model.costmap(bev_u8, context.encode(model), mask_np)
        for name, fn in (("PyTorch eager", self.eager), ("torch.compile", self.compiled)):
            with torch.inference_mode():
                got = fn()[0, 0].numpy()
            diff = float(np.nanmax(np.abs(np.where(mask_np, got - ours, np.nan))))
            print(f"check: max |{name} - pacer| = {diff:.2e} on valid cells")
            if not diff <= 1e-4:
                raise SystemExit(f"MISMATCH: {name} does not compute what pacer does")

    def ms(self, samples):
        out = {}
        with self.torch.inference_mode():
            for name, fn in (("eager", self.eager), ("compile", self.compiled)):
                out[name] = self.tr.median_ms(fn, samples, warmup=5)
        return out


def rounds_text(xs):
    return ", ".join(f"{x:.2f}" for x in xs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=3, help="alternating Rust / Python rounds")
    ap.add_argument("--torch", action="store_true", help="also PyTorch eager and torch.compile")
    a = ap.parse_args()
    if a.torch and a.rounds < 2:
        ap.error("--torch needs --rounds 2 or more (the first round writes the peers' frame)")
    pacer_bin = os.environ.get("PACER_BIN") or str(REPO / "target/release/pacer")
    rust, py, eager, compiled = [], [], [], []
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as dump:
        peers = None
        # Alternated, and the best round of each kept: the machine's load moves between runs.
        for i in range(a.rounds):
            # The peers go first in a round (after the first, which writes the frame they
            # read), so the Rust process separates their OpenMP threads' spinning from pacer's.
            if a.torch and i > 0:
                t = peers.ms(a.samples)
                eager.append(t["eager"])
                compiled.append(t["compile"])
            rust.append(rust_fast_path_ms(pacer_bin, a.samples, dump))
            frame = bench_frame(dump)
            py.append(python_ms(a.samples, frame))
            if a.torch and i == 0:
                peers = TorchPeers(dump, frame)
    load = os.getloadavg()[0]
    r, p = min(rust), min(py)
    print(f"Rust fast path (pacer bench infer/fast/2t/cached): {r:.2f} ms per costmap "
          f"(rounds: {rounds_text(rust)})")
    print(f"pacer.Model.costmap (2 threads, EncodedContext):   {p:.2f} ms per costmap "
          f"(rounds: {rounds_text(py)})")
    if a.torch:
        print(f"PyTorch eager from Python (2 threads, cached):     {min(eager):.2f} ms per costmap "
              f"(rounds: {rounds_text(eager)}; torch {peers.torch.__version__})")
        print(f"torch.compile from Python (2 threads, cached):     {min(compiled):.2f} ms per costmap "
              f"(rounds: {rounds_text(compiled)})")
    print(f"Python call overhead: {p - r:+.2f} ms per costmap (best rounds; medians of the rounds "
          f"{float(np.median(py)) - float(np.median(rust)):+.2f} ms; load average {load_before:.1f} "
          f"before, {load:.1f} after)")


if __name__ == "__main__":
    main()
