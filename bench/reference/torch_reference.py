#!/usr/bin/env python3
"""PyTorch side of the side-by-side benchmark (see README.md beside this file).

Builds pacer's two networks (`match` = PrefMatchNet, `unet` = the paper's U-Net) in PyTorch
from their layer formulas, loads *our* safetensors weights (burn's names and layouts), checks
that its logits match the ones `pacer bench --dump DIR` wrote (max abs diff <= 1e-4), then
times, with torch.set_num_threads equal to ours:
  - costmap inference of the dumped frame (batch 1), the context encoded every call
    ("uncached") and encoded once ("cached", the BEV side only), on 1 and 2 threads;
  - the same inference with the two strongest CPU peers of eager PyTorch: torch.compile
    (inductor, compiled once per thread count) and ONNX Runtime (the graph exported by
    torch.onnx.export), each checked against our logits before it is timed;
  - a training step (forward, backward, AdamW) on a batch of 16 copies of the frame with
    the same loss as ours (soft-target BCE on valid pixels);
and prints ours / peer for each item it finds in DIR/ours.json (`pacer bench --json`).

Usage: python torch_reference.py DIR [--samples N] [--no-peers]
       python torch_reference.py DIR --report   (ratios from DIR's ours*.json and torch.json)
"""

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.numpy import load_file

EPS = 1e-5
MASKED = -1e9


# ---------------------------------------------------------------- shared layers


def conv(p, name, x, stride=1, pad=None, bias=True):
    w = p[f"{name}.weight"]
    b = p.get(f"{name}.bias") if bias else None
    k = w.shape[-1]
    return F.conv2d(x, w, b, stride=stride, padding=k // 2 if pad is None else pad)


def up(p, name, x):
    return F.conv_transpose2d(x, p[f"{name}.weight"], p[f"{name}.bias"], stride=2)


def linear(p, name, x):
    # burn stores Linear weights as [d_in, d_out].
    return x @ p[f"{name}.weight"] + p[f"{name}.bias"]


def channel_norm(p, name, x):
    mean = x.mean(dim=1, keepdim=True)
    c = x - mean
    var = (c * c).mean(dim=1, keepdim=True)
    g = p[f"{name}.gamma"].view(1, -1, 1, 1)
    b = p[f"{name}.beta"].view(1, -1, 1, 1)
    return c / torch.sqrt(var + EPS) * g + b


def layer_norm(p, name, x):
    return F.layer_norm(x, x.shape[-1:], p[f"{name}.gamma"], p[f"{name}.beta"], EPS)


def softmax_attend(q, k, v, bias, heads, temperature=None):
    b, n, d = q.shape
    t = k.shape[1]
    dh = d // heads
    qh = q.view(b, n, heads, dh).transpose(1, 2)
    kh = k.view(b, t, heads, dh).transpose(1, 2)
    vh = v.view(b, t, heads, dh).transpose(1, 2)
    s = qh @ kh.transpose(2, 3) * (1.0 / dh**0.5)
    if temperature is not None:
        s = s * temperature.view(1, heads, 1, 1)
    w = torch.softmax(s + bias, dim=3)
    return (w @ vh).transpose(1, 2).reshape(b, n, d), w


# ---------------------------------------------------------------- match


def cna(p, name, x, stride=1):
    return F.relu(channel_norm(p, f"{name}.norm", conv(p, f"{name}.conv", x, stride)))


def encoder(p, x):
    s1 = cna(p, "enc.s1", x, 2)
    s2 = cna(p, "enc.s2b", cna(p, "enc.s2a", s1, 2))
    s3 = cna(p, "enc.s3b", cna(p, "enc.s3a", s2, 2))
    lat3 = F.interpolate(conv(p, "enc.lat3", s3), scale_factor=2, mode="nearest")
    return cna(p, "enc.smooth", lat3 + conv(p, "enc.lat2", s2)), s1


def colour_stats(x):
    n, c, h, w = x.shape
    cells = x.view(n, c, h // 4, 4, w // 4, 4)
    mean = cells.mean(dim=(3, 5))
    std = torch.sqrt(((cells - mean[:, :, :, None, :, None]) ** 2).mean(dim=(3, 5)))
    return torch.cat([mean, std], dim=1)


def match_context(p, cfg, context, pair_mask):
    """Everything that depends on the context only."""
    b, np_, _, _, ph, pw = context.shape
    t = 2 * np_
    patches = context.reshape(b * t, 3, ph, pw)
    stats = colour_stats(patches).mean(dim=(2, 3)).view(b, t, 6)
    fp, _ = encoder(p, patches)
    emb = fp.mean(dim=(2, 3)).view(b, t, -1)
    d = emb.shape[-1]
    token_mask = pair_mask.repeat_interleave(2, dim=1)
    token_bias = (token_mask - 1.0) * -MASKED
    tokens = emb + p["side"].repeat(np_, 1)[None]
    for i in range(cfg["token_layers"]):
        x = layer_norm(p, f"tokens.{i}.ln1", tokens)
        a, _ = softmax_attend(linear(p, f"tokens.{i}.q", x), linear(p, f"tokens.{i}.k", x),
                              linear(p, f"tokens.{i}.v", x), token_bias[:, None, None, :], cfg["heads"])
        tokens = tokens + linear(p, f"tokens.{i}.o", a)
        hidden = F.relu(linear(p, f"tokens.{i}.ff1", layer_norm(p, f"tokens.{i}.ln2", tokens)))
        tokens = tokens + linear(p, f"tokens.{i}.ff2", hidden)
    keys = linear(p, "match_proj", layer_norm(p, "match_norm", emb))
    values = linear(p, "value_proj", tokens)
    keys = torch.cat([keys, p["null_key"].view(1, 1, d).expand(b, 1, d)], dim=1)
    values = torch.cat([values, p["null_value"].view(1, 1, d).expand(b, 1, d)], dim=1)
    key_bias = torch.cat([token_bias, torch.zeros(b, 1)], dim=1)
    signs = torch.tensor([-1.0, 1.0]).repeat(np_)
    signs = torch.cat([signs, torch.zeros(1)]).view(1, 1, t + 1, 1)
    return keys, values, key_bias, stats, signs


def match_bev(p, cfg, bev, mask, ctx):
    keys, values, key_bias, stats, signs = ctx
    heads = cfg["heads"]
    f, s1 = encoder(p, bev)
    b, d, h4, w4 = f.shape
    n = h4 * w4
    t = keys.shape[1]
    cell = colour_stats(bev).view(b, 6, n).transpose(1, 2)
    dist = ((cell[:, :, None, :] - stats[:, None, :, :]) ** 2).sum(dim=3)
    dist = torch.cat([dist, torch.zeros(b, n, 1)], dim=2)
    beta = torch.exp(p["log_colour_scale"]).view(1, heads, 1, 1)
    bias = -dist[:, None] * beta + key_bias[:, None, None, :]
    pixels = f.view(b, d, n).transpose(1, 2)
    q = linear(p, "match_proj", layer_norm(p, "match_norm", pixels))
    att, w = softmax_attend(q, keys, values, bias, heads, torch.exp(p["log_temperature"]))
    evidence = (w @ signs.expand(b, heads, t, 1)).view(b, heads, h4, w4)
    att = linear(p, "out_proj", att).transpose(1, 2).reshape(b, d, h4, w4)
    null_w = w[..., t - 1:].mean(dim=1).view(b, 1, h4, w4)
    prior = cna(p, "prior", f)
    matched = cna(p, "matched", torch.cat([f, att, evidence], dim=1))
    x = prior * null_w + matched * (1.0 - null_w)
    x = cna(p, "dec1", torch.cat([up(p, "up1", x), s1], dim=1))
    x = cna(p, "dec0", torch.cat([up(p, "up0", x), bev], dim=1))
    return conv(p, "head", x) * mask


# ---------------------------------------------------------------- unet


def block(p, name, x, training):
    for j in (1, 2):
        x = conv(p, f"{name}.conv{j}", x, bias=False)
        bn = f"{name}.bn{j}"
        x = F.relu(F.batch_norm(x, p[f"{bn}.running_mean"], p[f"{bn}.running_var"],
                                p[f"{bn}.gamma"], p[f"{bn}.beta"], training=training, eps=EPS))
    return x


def unet_packed(cfg, context, pair_mask):
    b, np_, _, _, ph, pw = context.shape
    n = max(cfg["n_pairs"], np_)
    ctx = context * pair_mask.view(b, np_, 1, 1, 1, 1)
    if n > np_:
        ctx = torch.cat([ctx, torch.zeros(b, n - np_, 2, 3, ph, pw)], dim=1)
    return ctx.transpose(2, 3).reshape(b, 3 * n, 2 * ph, pw)


def unet_context(p, cfg, context, pair_mask, training=False):
    y = unet_packed(cfg, context, pair_mask)
    for k in range(cfg["ctx_depth"]):
        if k > 0:
            y = F.max_pool2d(y, 2)
        y = block(p, f"ctx.{k}", y, training)
    return y.mean(dim=(2, 3))


def unet_bev(p, cfg, bev, mask, ctx_vec, training=False):
    depth = cfg["depth"]
    skips = []
    x = bev
    for i in range(depth + 1):
        x = block(p, f"enc.{i}", x, training)
        if i < depth:
            skips.append(x)
            x = F.max_pool2d(x, 2)
    z = F.relu(linear(p, "fc1", torch.cat([x.mean(dim=(2, 3)), ctx_vec], dim=1)))
    z = F.relu(linear(p, "fc2", z))[:, :, None, None].expand_as(x)
    x = torch.cat([x, z], dim=1) if cfg.get("fusion", "concat") == "concat" else x + z
    for j in range(depth):
        x = up(p, f"up.{j}", x)
        x = block(p, f"dec.{j}", torch.cat([x, skips[depth - 1 - j]], dim=1), training)
    return conv(p, "head", x) * mask


# ---------------------------------------------------------------- driver


def unet_defaults(cfg):
    full = {"base_width": 4, "depth": 6, "ctx_width": 8, "ctx_depth": 4, "fc_dim": 128, "n_pairs": 3,
            "fusion": "concat"}
    full.update(cfg)
    return full


def match_defaults(cfg):
    full = {"enc_width": 16, "embed_dim": 32, "heads": 4, "token_layers": 1, "dec_width": 16}
    full.update(cfg)
    return full


def load(dirname):
    with open(os.path.join(dirname, "config.json")) as fh:
        cfg = json.load(fh)
    raw = load_file(os.path.join(dirname, "model.safetensors"))
    prefix = {"match": "Match.", "unet": "Unet."}[cfg["kind"]]
    p = {k[len(prefix):]: torch.from_numpy(v.copy()) for k, v in raw.items()}
    cfg = match_defaults(cfg) if cfg["kind"] == "match" else unet_defaults(cfg)
    return cfg, p


def median_ms(fn, samples, warmup=3):
    for _ in range(warmup):
        fn()
    t = []
    for _ in range(samples):
        t0 = time.perf_counter()
        fn()
        t.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(t)


def check(name, got, want):
    """Refuses to time a peer whose costs differ from ours (sigmoid of our logits)."""
    diff = (torch.as_tensor(got) - want).abs().max().item()
    print(f"check: max |{name} - ours| = {diff:.3e} (costs)")
    if diff > 1e-4:
        raise SystemExit(f"MISMATCH: {name} does not compute what ours does")


def compile_peer(full, cached, inputs, ctx, want, samples):
    """torch.compile (inductor) timings, recompiled for each thread count."""
    out = {}
    for n in (1, 2):
        torch.set_num_threads(n)
        torch._dynamo.reset()
        f_full, f_cached = torch.compile(full), torch.compile(cached)
        with torch.inference_mode():
            check(f"torch.compile {n}t", f_full(*inputs), want)
            check(f"torch.compile {n}t cached", f_cached(inputs[0], inputs[1], ctx), want)
            out[f"infer/{n}t/uncached"] = median_ms(lambda: f_full(*inputs), samples)
            out[f"infer/{n}t/cached"] = median_ms(lambda: f_cached(inputs[0], inputs[1], ctx), samples)
    return out


def onnx_peer(dirname, full, cached, inputs, ctx, want, samples):
    """ONNX Runtime timings of the graphs torch.onnx.export makes of the same functions."""
    import onnxruntime as ort

    class Wrap(torch.nn.Module):
        def __init__(self, fn):
            super().__init__()
            self.fn = fn

        def forward(self, *xs):
            return self.fn(*xs)

    ctx_names = [f"ctx{i}" for i in range(len(ctx))]
    graphs = {
        "uncached": (full, tuple(inputs), ["bev", "mask", "context", "pair_mask"]),
        "cached": (lambda b, m, *e: cached(b, m, e), (inputs[0], inputs[1], *ctx), ["bev", "mask", *ctx_names]),
    }
    out = {}
    for which, (fn, args, names) in graphs.items():
        path = os.path.join(dirname, f"model-{which}.onnx")
        try:
            torch.onnx.export(Wrap(fn), args, path, input_names=names, output_names=["cost"],
                              opset_version=17, dynamo=False)
        except Exception as e:  # newer torch: only the dynamo exporter
            print(f"onnx: TorchScript export failed ({type(e).__name__}); using dynamo=True")
            torch.onnx.export(Wrap(fn), args, path, input_names=names, output_names=["cost"], dynamo=True)
        feed = {k: v.numpy() for k, v in zip(names, args)}
        for n in (1, 2):
            so = ort.SessionOptions()
            so.intra_op_num_threads = n
            so.inter_op_num_threads = 1
            so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
            sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
            check(f"onnxruntime {n}t {which}", sess.run(None, feed)[0], want)
            out[f"infer/{n}t/{which}"] = median_ms(lambda: sess.run(None, feed), samples)
    out["version"] = ort.__version__
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--samples", type=int, default=30)
    ap.add_argument("--no-peers", action="store_true", help="eager PyTorch only (no torch.compile, ONNX Runtime)")
    ap.add_argument("--report", action="store_true", help="only print the ratios of DIR's JSON files")
    args = ap.parse_args()
    if args.report:
        return report(args.dir)
    cfg, p = load(args.dir)
    io = {k: torch.from_numpy(v.copy()) for k, v in load_file(os.path.join(args.dir, "io.safetensors")).items()}
    bev, mask, context, pair_mask = io["bev"], io["mask"], io["context"], io["pair_mask"]
    kind = cfg["kind"]

    def enc(ctx_t=context, pm=pair_mask, training=False):
        return match_context(p, cfg, ctx_t, pm) if kind == "match" else unet_context(p, cfg, ctx_t, pm, training)

    def dec(b, m, e, training=False):
        return match_bev(p, cfg, b, m, e) if kind == "match" else unet_bev(p, cfg, b, m, e, training)

    with torch.inference_mode():
        logits = dec(bev, mask, enc())
    for ref in ("logits_burn", "logits_fast"):
        diff = (logits - io[ref]).abs().max().item()
        print(f"check: max |torch - {ref[7:]}| = {diff:.3e} (max |logit| {io[ref].abs().max().item():.3f})")
        if diff > 1e-4:
            print("MISMATCH: the PyTorch network does not compute what ours does", file=sys.stderr)
            return 1

    torch_ms = {}
    for n in (1, 2):
        torch.set_num_threads(n)
        with torch.inference_mode():
            torch_ms[f"infer/{n}t/uncached"] = median_ms(lambda: torch.sigmoid(dec(bev, mask, enc())), args.samples)
            e = enc()
            torch_ms[f"infer/{n}t/cached"] = median_ms(lambda: torch.sigmoid(dec(bev, mask, e)), args.samples)

    peers = {}
    if not args.no_peers:
        want = torch.sigmoid(io["logits_fast"])
        inputs = (bev, mask, context, pair_mask)
        with torch.inference_mode():
            ctx = tuple(enc())

        def full(b, m, c, pm):
            return torch.sigmoid(dec(b, m, enc(c, pm)))

        def cached(b, m, e):
            return torch.sigmoid(dec(b, m, e))

        peers["torch.compile"] = compile_peer(full, cached, inputs, ctx, want, args.samples)
        peers["onnxruntime"] = onnx_peer(args.dir, full, cached, inputs, ctx, want, args.samples)

    # Training step: batch 16 copies of the frame, target = the red channel (as ours).
    torch.set_num_threads(2)
    bsz = 16
    tb, tm = bev.repeat(bsz, 1, 1, 1), mask.repeat(bsz, 1, 1, 1)
    tc, tp = context.repeat(bsz, 1, 1, 1, 1, 1), pair_mask.repeat(bsz, 1)
    target = tb[:, :1]
    params = {k: v.clone().requires_grad_(not k.endswith(("running_mean", "running_var"))) for k, v in p.items()}
    p.clear()
    p.update(params)
    opt = torch.optim.AdamW([v for v in p.values() if v.requires_grad], lr=1e-3)

    def step():
        out = dec(tb, tm, enc(tc, tp, training=True), training=True)
        # Soft-target BCE with logits, mean over valid pixels (pacer_model::soft_bce_with_logits).
        per = torch.clamp(out, min=0) - out * target + torch.log1p(torch.exp(-out.abs()))
        loss = (per * tm).sum() / tm.sum().clamp(min=1.0)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss.item()

    torch_ms["train/b16"] = median_ms(step, max(args.samples // 3, 3), warmup=2)

    with open(os.path.join(args.dir, "torch.json"), "w") as fh:
        json.dump({"eager": torch_ms, **peers, "torch": torch.__version__, "load": os.getloadavg()}, fh, indent=2)
    return report(args.dir)


def report(dirname):
    """Ours / peer for every item, against each run of ours in DIR (ours.json, ours-after.json)."""
    with open(os.path.join(dirname, "torch.json")) as fh:
        peers = json.load(fh)
    kind = json.load(open(os.path.join(dirname, "config.json")))["kind"]
    print(f"torch {peers['torch']}, onnxruntime {peers.get('onnxruntime', {}).get('version', '-')}, "
          f"load after the peers {peers['load']}")
    for name in ("ours.json", "ours-after.json"):
        path = os.path.join(dirname, name)
        if not os.path.exists(path):
            continue
        with open(path) as fh:
            rep = json.load(fh)
        ours = {f["name"]: f["median_ms"] for f in rep["figures"]}
        print(f"\n{name}: load before {rep['load_before']}, after {rep['load_after']}, "
              f"training running: {rep['training_running']}")
        print(f"{'item':30} {'ours ms':>9} " + " ".join(f"{p:>22}" for p in ("eager", "torch.compile", "onnxruntime")))
        rows = []
        for n in (1, 2):
            for c in ("uncached", "cached"):
                rows.append((f"infer/{n}t/{c} (fast)", f"infer/fast/{n}t/{c}", f"infer/{n}t/{c}"))
            rows.append((f"infer/{n}t/uncached (burn)", f"infer/burn/{n}t/uncached", f"infer/{n}t/uncached"))
        for path in ("fast", "burn"):
            rows.append((f"train/b16 ({path})", f"train/{kind}/b16/{path}", "train/b16"))
        for label, ok, tk in rows:
            o = ours.get(ok)
            if o is None:
                continue
            cells = []
            for peer in ("eager", "torch.compile", "onnxruntime"):
                t = peers.get(peer, {}).get(tk)
                cells.append(f"{t:9.2f} ms = {o / t:5.2f}x" if isinstance(t, float) else f"{'-':>22}")
            print(f"{label:30} {o:9.2f} " + " ".join(f"{c:>22}" for c in cells))
        for k, v in ours.items():
            if "x" in k.rsplit("/", 1)[-1]:
                print(f"{k:30} {v:9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
