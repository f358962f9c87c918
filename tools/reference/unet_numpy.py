#!/usr/bin/env python3
"""Independent NumPy forward passes of pacer-model's two networks, for the Rust reference tests.

What it checks
--------------
`crates/pacer-model/tests/numpy_reference.rs` builds each network from the fixture's
`config.json`, loads the fixture weights (written here, under burn's parameter names), runs the
fixture inputs through it in evaluation mode, and compares the logits with the ones computed
here (max abs diff <= 1e-4). Every layer is written from its formula below (conv, batch norm
with running statistics, ReLU, 2x2 max-pool, 2x2 transposed conv, linear, global average pool,
channel norm, layer norm, nearest upsampling, scaled dot-product attention with the colour-statistics
term and side evidence), in float64, with no
deep-learning library: a mistake would have to be made twice, the same way, to go unnoticed.

Networks (see the Rust module docs of `unet.rs` and `matchnet.rs` for the architecture):
  unet_concat  small `unet` (base 4, depth 2, ctx 4 x 2, fc 8, n = 2, fusion concat)
  unet_add     the same with fusion add
  unet_film    the same with fusion concat, each patch pooled apart and FiLM on the decoder
  match        small `match` (enc 8, embed 16, 2 heads, 1 token layer, dec 8)

Inputs: batch 2, BEV 16 x 32, patches 8 x 8, 2 pair slots for unet (sample 1 has its second pair
masked out), 3 pair slots for match (sample 1 has one padding pair).

Files written, per network, in crates/pacer-model/tests/fixtures/<name>/:
  config.json        the ModelConfig
  model.safetensors  float32 weights under burn's names and layouts
  io.safetensors     float32 inputs `bev` [B,3,H,W], `mask` [B,1,H,W],
                     `context` [B,P,2,3,h,w], `pair_mask` [B,P], and the expected `logits`
                     [B,1,H,W]

How to regenerate (from the repository root; needs only numpy and safetensors):
  pip install numpy safetensors
  python3 tools/reference/unet_numpy.py
  cargo test -p pacer-model --test numpy_reference

The seed is fixed (20250501), so running it again rewrites identical files.

Precision: the unet fixtures agree to ~1e-6. The match fixture's tiny random network is badly
conditioned (channel norms over 4 channels, random attention temperatures): perturbing its
weights and inputs by one float32 rounding each moves its logits by ~3e-5 in float64, so its
observed ~4e-5 is float32 noise, still under the 1e-4 bound.
"""

import json
import os
import sys

import numpy as np
from safetensors.numpy import save_file

SEED = 20250501
EPS = 1e-5
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
OUT = os.path.join(ROOT, "crates", "pacer-model", "tests", "fixtures")


# ---------------------------------------------------------------- layers, from their formulas


def conv2d(x, w, b=None, stride=1, pad=0):
    """x [B,Ci,H,W], w [Co,Ci,kh,kw]: out[b,o,i,j] = sum_{c,u,v} w[o,c,u,v] x[b,c,s*i+u,s*j+v]."""
    bsz, ci, h, wd = x.shape
    co, ci2, kh, kw = w.shape
    assert ci == ci2
    xp = np.pad(x, ((0, 0), (0, 0), (pad, pad), (pad, pad)))
    ho = (h + 2 * pad - kh) // stride + 1
    wo = (wd + 2 * pad - kw) // stride + 1
    out = np.zeros((bsz, co, ho, wo))
    for u in range(kh):
        for v in range(kw):
            patch = xp[:, :, u : u + stride * ho : stride, v : v + stride * wo : stride]
            out += np.einsum("bchw,oc->bohw", patch, w[:, :, u, v])
    if b is not None:
        out += b[None, :, None, None]
    return out


def conv_transpose2x2(x, w, b):
    """Stride-2, 2x2 kernel, w [Ci,Co,2,2]: out[b,o,2i+u,2j+v] = sum_c x[b,c,i,j] w[c,o,u,v] + b."""
    bsz, ci, h, wd = x.shape
    co = w.shape[1]
    out = np.zeros((bsz, co, 2 * h, 2 * wd))
    for u in range(2):
        for v in range(2):
            out[:, :, u::2, v::2] = np.einsum("bchw,co->bohw", x, w[:, :, u, v])
    return out + b[None, :, None, None]


def batchnorm_eval(x, gamma, beta, mean, var):
    inv = gamma / np.sqrt(var + EPS)
    return (x - mean[None, :, None, None]) * inv[None, :, None, None] + beta[None, :, None, None]


def relu(x):
    return np.maximum(x, 0.0)


def maxpool2(x):
    b, c, h, w = x.shape
    return x.reshape(b, c, h // 2, 2, w // 2, 2).max(axis=(3, 5))


def linear(x, w, b):
    """burn's layout: w [d_in, d_out], y = x w + b."""
    return x @ w + b


def channel_norm(x, gamma, beta):
    mean = x.mean(axis=1, keepdims=True)
    var = ((x - mean) ** 2).mean(axis=1, keepdims=True)
    return (x - mean) / np.sqrt(var + EPS) * gamma[None, :, None, None] + beta[None, :, None, None]


def layer_norm(x, gamma, beta):
    mean = x.mean(axis=-1, keepdims=True)
    var = ((x - mean) ** 2).mean(axis=-1, keepdims=True)
    return (x - mean) / np.sqrt(var + EPS) * gamma + beta


def upsample2(x):
    return x.repeat(2, axis=2).repeat(2, axis=3)


def softmax(x, axis):
    e = np.exp(x - x.max(axis=axis, keepdims=True))
    return e / e.sum(axis=axis, keepdims=True)


def attention(q, k, v, bias, heads, temperature=None):
    """q [B,N,d], k/v [B,T,d], bias broadcastable to [B,heads,N,T], temperature [heads];
    heads split d into contiguous chunks."""
    b, n, d = q.shape
    t = k.shape[1]
    dh = d // heads
    qh = q.reshape(b, n, heads, dh).transpose(0, 2, 1, 3)
    kh = k.reshape(b, t, heads, dh).transpose(0, 2, 1, 3)
    vh = v.reshape(b, t, heads, dh).transpose(0, 2, 1, 3)
    scores = qh @ kh.transpose(0, 1, 3, 2) / np.sqrt(dh)
    if temperature is not None:
        scores = scores * temperature[None, :, None, None]
    scores = scores + bias
    wts = softmax(scores, axis=3)
    out = (wts @ vh).transpose(0, 2, 1, 3).reshape(b, n, d)
    return out, wts


# ---------------------------------------------------------------- random weights, burn names


class Weights:
    """Draws float32 weights in burn's layouts and keeps them under burn's parameter paths."""

    def __init__(self, rng, variant):
        self.rng = rng
        # burn names a tensor by its module path, starting with the PacerModel enum variant.
        self.prefix = variant + "."
        self.p = {}

    def _put(self, name, arr):
        name = self.prefix + name
        assert name not in self.p, name
        self.p[name] = arr.astype(np.float32)

    # He-style scales (and a wide head) keep activations and logits of order 1, so the 1e-4
    # tolerance of the Rust test is tight relative to the values compared.
    def conv(self, name, ci, co, k, bias, gain=1.0):
        self._put(f"{name}.weight", self.rng.normal(0, gain / np.sqrt(ci * k * k), (co, ci, k, k)))
        if bias:
            self._put(f"{name}.bias", self.rng.normal(0, 0.1, (co,)))

    def bn(self, name, c):
        self._put(f"{name}.gamma", self.rng.uniform(0.8, 1.5, (c,)))
        self._put(f"{name}.beta", self.rng.normal(0, 0.2, (c,)))
        self._put(f"{name}.running_mean", self.rng.normal(0, 0.2, (c,)))
        self._put(f"{name}.running_var", self.rng.uniform(0.5, 2.0, (c,)))

    def norm(self, name, c):
        self._put(f"{name}.gamma", self.rng.uniform(0.5, 1.5, (c,)))
        self._put(f"{name}.beta", self.rng.normal(0, 0.1, (c,)))

    def linear(self, name, di, do):
        self._put(f"{name}.weight", self.rng.normal(0, np.sqrt(2.0 / di), (di, do)))
        self._put(f"{name}.bias", self.rng.normal(0, 0.1, (do,)))

    def up(self, name, ci, co):
        self._put(f"{name}.weight", self.rng.normal(0, np.sqrt(2.0 / ci), (ci, co, 2, 2)))
        self._put(f"{name}.bias", self.rng.normal(0, 0.1, (co,)))

    def log_scale(self, name, n, around):
        """Logs of positive scales spread around `around` (x0.5 .. x2)."""
        self._put(name, np.log(around) + self.rng.uniform(-0.7, 0.7, (n,)))

    def vec(self, name, shape):
        self._put(name, self.rng.normal(0, 1, shape))

    def __getitem__(self, name):
        return self.p[self.prefix + name].astype(np.float64)


# ---------------------------------------------------------------- unet


def unet_weights(wt, cfg):
    bw, depth = cfg["base_width"], cfg["depth"]
    width = lambda i: bw << i

    def block(name, ci, co):
        wt.conv(f"{name}.conv1", ci, co, 3, bias=False)
        wt.bn(f"{name}.bn1", co)
        wt.conv(f"{name}.conv2", co, co, 3, bias=False)
        wt.bn(f"{name}.bn2", co)

    ci = 3
    for i in range(depth + 1):
        block(f"enc.{i}", ci, width(i))
        ci = width(i)
    ci = 3 * cfg["n_pairs"]
    for k in range(cfg["ctx_depth"]):
        block(f"ctx.{k}", ci, cfg["ctx_width"] << k)
        ci = cfg["ctx_width"] << k
    bott = width(depth)
    halves = cfg.get("ctx_pool", "global") == "halves"
    wt.linear("fc1", bott + (2 * ci if halves else ci), cfg["fc_dim"])
    wt.linear("fc2", cfg["fc_dim"], bott)
    up_in = 2 * bott if cfg["fusion"] == "concat" else bott
    for j, i in enumerate(reversed(range(depth))):
        wt.up(f"up.{j}", up_in, width(i))
        block(f"dec.{j}", 2 * width(i), width(i))
        if cfg.get("film", False):
            wt.linear(f"film.{j}", bott, 2 * width(i))
        up_in = width(i)
    wt.conv("head", width(0), 1, 1, bias=True, gain=8.0)


def unet_forward(wt, cfg, bev, mask, context, pair_mask):
    depth = cfg["depth"]

    def block(name, x):
        for j in (1, 2):
            x = conv2d(x, wt[f"{name}.conv{j}.weight"], None, 1, 1)
            x = relu(batchnorm_eval(x, *(wt[f"{name}.bn{j}.{s}"] for s in ("gamma", "beta", "running_mean", "running_var"))))
        return x

    # The paper's packing: pair k's channel ch at channel 3k+ch, preferred rows on top; padding
    # pairs zeroed, missing pairs (P < n) zero.
    b, p, _, _, ph, pw = context.shape
    n = cfg["n_pairs"]
    packed = np.zeros((b, 3 * n, 2 * ph, pw))
    for bi in range(b):
        for k in range(p):
            for side in range(2):
                for ch in range(3):
                    packed[bi, 3 * k + ch, side * ph : (side + 1) * ph] = (
                        context[bi, k, side, ch] * pair_mask[bi, k]
                    )

    skips = []
    x = bev
    for i in range(depth + 1):
        x = block(f"enc.{i}", x)
        if i < depth:
            skips.append(x)
            x = maxpool2(x)
    bev_vec = x.mean(axis=(2, 3))
    y = packed
    for k in range(cfg["ctx_depth"]):
        if k > 0:
            y = maxpool2(y)
        y = block(f"ctx.{k}", y)
    if cfg.get("ctx_pool", "global") == "halves":
        # The preferred patch's rows are the top half of the packed map, the other's the bottom.
        r = y.shape[2] // 2
        ctx_vec = np.concatenate([y[:, :, :r].mean(axis=(2, 3)), y[:, :, r:].mean(axis=(2, 3))], axis=1)
    else:
        ctx_vec = y.mean(axis=(2, 3))
    z = relu(linear(np.concatenate([bev_vec, ctx_vec], axis=1), wt["fc1.weight"], wt["fc1.bias"]))
    z = relu(linear(z, wt["fc2.weight"], wt["fc2.bias"]))
    zmap = np.broadcast_to(z[:, :, None, None], x.shape)
    x = np.concatenate([x, zmap], axis=1) if cfg["fusion"] == "concat" else x + zmap
    for j in range(depth):
        x = conv_transpose2x2(x, wt[f"up.{j}.weight"], wt[f"up.{j}.bias"])
        x = block(f"dec.{j}", np.concatenate([x, skips[depth - 1 - j]], axis=1))
        if cfg.get("film", False):
            # FiLM: x * (1 + gamma) + beta per channel, gamma and beta from the fused vector.
            gb = linear(z, wt[f"film.{j}.weight"], wt[f"film.{j}.bias"])
            c = x.shape[1]
            x = x * (1.0 + gb[:, :c, None, None]) + gb[:, c:, None, None]
    return conv2d(x, wt["head.weight"], wt["head.bias"]) * mask


# ---------------------------------------------------------------- match


def match_weights(wt, cfg):
    c, d, dw = cfg["enc_width"], cfg["embed_dim"], cfg["dec_width"]

    def cna(name, ci, co, k=3):
        wt.conv(f"{name}.conv", ci, co, k, bias=True)
        wt.norm(f"{name}.norm", co)

    for name, ci, co in [("s1", 3, c), ("s2a", c, 2 * c), ("s2b", 2 * c, 2 * c),
                         ("s3a", 2 * c, 4 * c), ("s3b", 4 * c, 4 * c)]:
        cna(f"enc.{name}", ci, co)
    wt.conv("enc.lat2", 2 * c, d, 1, bias=True)
    wt.conv("enc.lat3", 4 * c, d, 1, bias=True)
    cna("enc.smooth", d, d)
    wt.vec("side", (2, d))
    for i in range(cfg["token_layers"]):
        wt.norm(f"tokens.{i}.ln1", d)
        for m in "qkvo":
            wt.linear(f"tokens.{i}.{m}", d, d)
        wt.norm(f"tokens.{i}.ln2", d)
        wt.linear(f"tokens.{i}.ff1", d, 2 * d)
        wt.linear(f"tokens.{i}.ff2", 2 * d, d)
    wt.norm("match_norm", d)
    for m in ("match_proj", "value_proj", "out_proj"):
        wt.linear(m, d, d)
    wt.vec("null_key", (d,))
    wt.vec("null_value", (d,))
    cna("prior", d, d)
    cna("matched", 2 * d + cfg["heads"], d, k=1)
    wt.log_scale("log_temperature", cfg["heads"], 1.0)
    wt.log_scale("log_colour_scale", cfg["heads"], 30.0)
    wt.up("up1", d, dw)
    cna("dec1", dw + c, dw)
    wt.up("up0", dw, dw // 2)
    cna("dec0", dw // 2 + 3, dw // 2, k=1)
    wt.conv("head", dw // 2, 1, 1, bias=True, gain=3.0)


def match_forward(wt, cfg, bev, mask, context, pair_mask):
    heads = cfg["heads"]

    def cna(name, x, stride=1, pad=1):
        x = conv2d(x, wt[f"{name}.conv.weight"], wt[f"{name}.conv.bias"], stride, pad)
        return relu(channel_norm(x, wt[f"{name}.norm.gamma"], wt[f"{name}.norm.beta"]))

    def lin(name, x):
        return linear(x, wt[f"{name}.weight"], wt[f"{name}.bias"])

    def ln(name, x):
        return layer_norm(x, wt[f"{name}.gamma"], wt[f"{name}.beta"])

    def encoder(x):
        s1 = cna("enc.s1", x, 2)
        s2 = cna("enc.s2b", cna("enc.s2a", s1, 2))
        s3 = cna("enc.s3b", cna("enc.s3a", s2, 2))
        lat3 = conv2d(s3, wt["enc.lat3.weight"], wt["enc.lat3.bias"])
        lat2 = conv2d(s2, wt["enc.lat2.weight"], wt["enc.lat2.bias"])
        return cna("enc.smooth", upsample2(lat3) + lat2), s1

    b, p, _, _, ph, pw = context.shape
    f, s1 = encoder(bev)
    _, d, h4, w4 = f.shape
    fp, _ = encoder(context.reshape(b * p * 2, 3, ph, pw))
    emb = fp.mean(axis=(2, 3)).reshape(b, 2 * p, d)
    token_bias = np.repeat((pair_mask - 1.0) * 1e9, 2, axis=1)
    tokens = emb + np.tile(wt["side"], (p, 1))[None]
    for i in range(cfg["token_layers"]):
        x = ln(f"tokens.{i}.ln1", tokens)
        a, _ = attention(lin(f"tokens.{i}.q", x), lin(f"tokens.{i}.k", x), lin(f"tokens.{i}.v", x),
                         token_bias[:, None, None, :], heads)
        tokens = tokens + lin(f"tokens.{i}.o", a)
        tokens = tokens + lin(f"tokens.{i}.ff2", relu(lin(f"tokens.{i}.ff1", ln(f"tokens.{i}.ln2", tokens))))
    keys = lin("match_proj", ln("match_norm", emb))
    values = lin("value_proj", tokens)
    keys = np.concatenate([keys, np.broadcast_to(wt["null_key"], (b, 1, d))], axis=1)
    values = np.concatenate([values, np.broadcast_to(wt["null_value"], (b, 1, d))], axis=1)
    key_bias = np.concatenate([token_bias, np.zeros((b, 1))], axis=1)
    # Colour term: squared distance between colour statistics (per-channel mean and 4x4-cell
    # standard deviation) of each BEV cell and of each patch (its cells' statistics averaged).
    def stats(x):
        n_, c_, hh, ww = x.shape
        cells = x.reshape(n_, c_, hh // 4, 4, ww // 4, 4)
        return np.concatenate([cells.mean(axis=(3, 5)), cells.std(axis=(3, 5))], axis=1)

    cell_st = stats(bev).reshape(b, 6, -1).transpose(0, 2, 1)
    patch_st = stats(context.reshape(b * 2 * p, 3, ph, pw)).mean(axis=(2, 3)).reshape(b, 2 * p, 6)
    dist = ((cell_st[:, :, None, :] - patch_st[:, None, :, :]) ** 2).sum(axis=3)
    dist = np.concatenate([dist, np.zeros((b, h4 * w4, 1))], axis=2)
    beta = np.exp(wt["log_colour_scale"])
    bias = -dist[:, None] * beta[None, :, None, None] + key_bias[:, None, None, :]
    pixels = f.reshape(b, d, h4 * w4).transpose(0, 2, 1)
    queries = lin("match_proj", ln("match_norm", pixels))
    att, wts = attention(queries, keys, values, bias, heads, np.exp(wt["log_temperature"]))
    # Side evidence: mass on less-preferred minus preferred patches, per head.
    signs = np.concatenate([np.tile([-1.0, 1.0], p), [0.0]])
    evidence = (wts * signs).sum(axis=3).reshape(b, heads, h4, w4)
    att = lin("out_proj", att).transpose(0, 2, 1).reshape(b, d, h4, w4)
    null_w = wts[:, :, :, -1].mean(axis=1).reshape(b, 1, h4, w4)
    prior = cna("prior", f)
    matched = cna("matched", np.concatenate([f, att, evidence], axis=1), pad=0)
    x = null_w * prior + (1.0 - null_w) * matched
    x = cna("dec1", np.concatenate([conv_transpose2x2(x, wt["up1.weight"], wt["up1.bias"]), s1], axis=1))
    x = cna("dec0", np.concatenate([conv_transpose2x2(x, wt["up0.weight"], wt["up0.bias"]), bev], axis=1), pad=0)
    return conv2d(x, wt["head.weight"], wt["head.bias"]) * mask


# ---------------------------------------------------------------- fixtures


def inputs(rng, b, p, h, w, ph, pw, pair_mask):
    bev = rng.uniform(0, 1, (b, 3, h, w))
    mask = (rng.uniform(0, 1, (b, 1, h, w)) > 0.2).astype(np.float64)
    context = rng.uniform(0, 1, (b, p, 2, 3, ph, pw))
    return bev.astype(np.float32), mask.astype(np.float32), context.astype(np.float32), np.array(pair_mask, dtype=np.float32)


def write(name, cfg, wt, io):
    d = os.path.join(OUT, name)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "config.json"), "w") as fh:
        json.dump(cfg, fh, indent=2)
        fh.write("\n")
    save_file(wt.p, os.path.join(d, "model.safetensors"))
    save_file({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in io.items()},
              os.path.join(d, "io.safetensors"))
    print(f"{name}: {sum(a.size for a in wt.p.values())} params, "
          f"logits range [{io['logits'].min():.3f}, {io['logits'].max():.3f}], written to {d}")


def main():
    rng = np.random.default_rng(SEED)
    b, h, w, ph, pw = 2, 16, 32, 8, 8
    for fusion in ("concat", "add"):
        cfg = {"kind": "unet", "base_width": 4, "depth": 2, "ctx_width": 4, "ctx_depth": 2,
               "fc_dim": 8, "n_pairs": 2, "fusion": fusion}
        wt = Weights(rng, "Unet")
        unet_weights(wt, cfg)
        bev, mask, context, pm = inputs(rng, b, 2, h, w, ph, pw, [[1, 1], [1, 0]])
        f64 = lambda a: a.astype(np.float64)
        logits = unet_forward(wt, cfg, f64(bev), f64(mask), f64(context), f64(pm))
        write(f"unet_{fusion}", cfg, wt, {"bev": bev, "mask": mask, "context": context,
                                          "pair_mask": pm, "logits": logits})
    cfg = {"kind": "match", "enc_width": 8, "embed_dim": 16, "heads": 2, "token_layers": 1,
           "dec_width": 8}
    wt = Weights(rng, "Match")
    match_weights(wt, cfg)
    bev, mask, context, pm = inputs(rng, b, 3, h, w, ph, pw, [[1, 1, 1], [1, 0, 1]])
    f64 = lambda a: a.astype(np.float64)
    logits = match_forward(wt, cfg, f64(bev), f64(mask), f64(context), f64(pm))
    write("match", cfg, wt, {"bev": bev, "mask": mask, "context": context, "pair_mask": pm,
                             "logits": logits})
    # Written last so the fixtures above keep their random draws.
    cfg = {"kind": "unet", "base_width": 4, "depth": 2, "ctx_width": 4, "ctx_depth": 2,
           "fc_dim": 8, "n_pairs": 2, "fusion": "concat", "ctx_pool": "halves", "film": True}
    wt = Weights(rng, "Unet")
    unet_weights(wt, cfg)
    bev, mask, context, pm = inputs(rng, b, 2, h, w, ph, pw, [[1, 1], [1, 0]])
    logits = unet_forward(wt, cfg, f64(bev), f64(mask), f64(context), f64(pm))
    write("unet_film", cfg, wt, {"bev": bev, "mask": mask, "context": context, "pair_mask": pm,
                                 "logits": logits})
    return 0


if __name__ == "__main__":
    sys.exit(main())
