//! [`crate::PrefMatchNet`] for inference: the same computation as `matchnet.rs`, folded and
//! fused (see the parent module's docs for the folds).

use gemm::Parallelism;
use multiversion::multiversion;
use rayon::prelude::*;

use super::conv::{
    epilogue, gemm_rows, lane_stats, linear, matmul, normalise, strided_gemm, to_channels_last,
    Conv, Pool, Post, UpConv,
};
use super::{math, Source};
use crate::error::Result;
use crate::matchnet::MatchConfig;
use crate::readout::Mix;

/// Conv + channel norm + ReLU.
struct Cna {
    conv: Conv,
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl Cna {
    fn load(
        src: &mut dyn Source,
        name: &str,
        ci: usize,
        co: usize,
        k: usize,
        stride: usize,
    ) -> Result<Self> {
        let shape = [co, ci, k, k];
        let w = src.get(&format!("{name}.conv.weight"), &shape)?;
        let b = src.get(&format!("{name}.conv.bias"), &[co])?;
        Ok(Cna {
            conv: Conv::from_burn(&w, &shape, Some(&b), stride).with_winograd(),
            gamma: src.get(&format!("{name}.norm.gamma"), &[co])?,
            beta: src.get(&format!("{name}.norm.beta"), &[co])?,
        })
    }

    fn forward(&self, x: &[f32], h: usize, w: usize, out: &mut [f32], threads: usize) {
        self.conv.forward(
            x,
            h,
            w,
            out,
            Post::NormRelu(&self.gamma, &self.beta),
            threads,
        );
    }
}

fn conv1x1(src: &mut dyn Source, name: &str, ci: usize, co: usize) -> Result<Conv> {
    let shape = [co, ci, 1, 1];
    let w = src.get(&format!("{name}.weight"), &shape)?;
    let b = src.get(&format!("{name}.bias"), &[co])?;
    Ok(Conv::from_burn(&w, &shape, Some(&b), 1))
}

struct Linear {
    w: Vec<f32>,
    b: Vec<f32>,
}

impl Linear {
    fn load(src: &mut dyn Source, name: &str, di: usize, d_out: usize) -> Result<Self> {
        Ok(Linear {
            w: src.get(&format!("{name}.weight"), &[di, d_out])?,
            b: src.get(&format!("{name}.bias"), &[d_out])?,
        })
    }

    fn apply(&self, x: &[f32]) -> Vec<f32> {
        linear(x, &self.w, &self.b)
    }
}

struct Norm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl Norm {
    fn load(src: &mut dyn Source, name: &str, d: usize) -> Result<Self> {
        Ok(Norm {
            gamma: src.get(&format!("{name}.gamma"), &[d])?,
            beta: src.get(&format!("{name}.beta"), &[d])?,
        })
    }

    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let mut y = vec![0.0; x.len()];
        normalise(x, &mut y);
        for ((v, g), b) in y.iter_mut().zip(&self.gamma).zip(&self.beta) {
            *v = *v * g + b;
        }
        y
    }
}

struct TokenLayer {
    ln1: Norm,
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    ln2: Norm,
    ff1: Linear,
    ff2: Linear,
}

struct Encoder {
    s1: Cna,
    s2a: Cna,
    s2b: Cna,
    s3a: Cna,
    s3b: Cna,
    lat2: Conv,
    lat3: Conv,
    smooth: Cna,
}

/// Buffers of one encoder pass.
struct EncOut {
    /// `[H/4, W/4, d]`.
    f: Vec<f32>,
    /// `[H/2, W/2, c]`.
    s1: Vec<f32>,
}

impl Encoder {
    /// `x: [h, w, 3]` (channels last).
    fn forward(&self, x: &[f32], h: usize, w: usize, pool: &mut Pool, threads: usize) -> EncOut {
        let c = self.s1.conv.co;
        let d = self.smooth.conv.co;
        let (h2, w2, h4, w4, h8, w8) = (h / 2, w / 2, h / 4, w / 4, h / 8, w / 8);
        let mut s1 = pool.take(h2 * w2 * c);
        self.s1.forward(x, h, w, &mut s1, threads);
        let mut t2 = pool.take(h4 * w4 * 2 * c);
        self.s2a.forward(&s1, h2, w2, &mut t2, threads);
        let mut s2 = pool.take(h4 * w4 * 2 * c);
        self.s2b.forward(&t2, h4, w4, &mut s2, threads);
        let mut t3 = pool.take(h8 * w8 * 4 * c);
        self.s3a.forward(&s2, h4, w4, &mut t3, threads);
        let mut s3 = pool.take(h8 * w8 * 4 * c);
        self.s3b.forward(&t3, h8, w8, &mut s3, threads);
        let mut l3 = pool.take(h8 * w8 * d);
        self.lat3
            .forward(&s3, h8, w8, &mut l3, Post::Linear, threads);
        let mut merged = pool.take(h4 * w4 * d);
        self.lat2
            .forward(&s2, h4, w4, &mut merged, Post::Linear, threads);
        // FPN merge: nearest x2 upsampling of the coarse lateral, added in place.
        for (p, px) in merged.chunks_exact_mut(d).enumerate() {
            let (y, xx) = (p / w4, p % w4);
            let src = &l3[((y / 2) * w8 + xx / 2) * d..][..d];
            for (v, s) in px.iter_mut().zip(src) {
                *v += s;
            }
        }
        let mut f = pool.take(h4 * w4 * d);
        self.smooth.forward(&merged, h4, w4, &mut f, threads);
        pool.give([t2, s2, t3, s3, l3, merged]);
        EncOut { f, s1 }
    }
}

/// Per 4x4 cell of `x: [3, h, w]` (channels first): mean of each channel, then the standard
/// deviation of each, as `[h/4 * w/4, 6]`.
#[multiversion(targets("x86_64+avx2+fma"))]
fn colour_stats(x: &[f32], h: usize, w: usize) -> Vec<f32> {
    let (h4, w4) = (h / 4, w / 4);
    let plane = h * w;
    let mut out = vec![0.0; h4 * w4 * 6];
    for cy in 0..h4 {
        for cx in 0..w4 {
            let o = &mut out[(cy * w4 + cx) * 6..][..6];
            for c in 0..3 {
                let at = |i: usize| x[c * plane + (cy * 4 + i / 4) * w + cx * 4 + i % 4];
                let mean = (0..16).map(at).sum::<f32>() / 16.0;
                let var = (0..16)
                    .map(|i| (at(i) - mean) * (at(i) - mean))
                    .sum::<f32>()
                    / 16.0;
                o[c] = mean;
                o[3 + c] = var.sqrt();
            }
        }
    }
    out
}

/// A context encoded for the match network.
#[derive(Debug, Clone)]
pub(crate) struct MatchContext {
    /// Tokens `T = 2n + 1` (the last is the null token).
    t: usize,
    /// The keys as the scores' GEMM operand: `[d, heads * T]`, block-diagonal (row `h dh + e`,
    /// column `h T + j` holds element `e` of head `h` of key `j`, scaled per head by
    /// `temperature / sqrt(d / heads)`; zero across heads).
    score_w: Vec<f32>,
    /// `[2n, 6]` colour statistics of the patches.
    stats: Vec<f32>,
    /// `[d + heads * T, d]`: the `matched` unit's weights on `F`, then for each (head, token)
    /// what one unit of attention weight adds to its pre-activation (value, output
    /// projection, side evidence folded).
    w_matched: Vec<f32>,
    /// `[d]`: the `matched` unit's bias plus the output projection's bias through it.
    b_matched: Vec<f32>,
    /// The context's modulation of the prior (`context_prior`): per-channel gain
    /// (`1 + scale`) and shift.
    prior_film: Option<(Vec<f32>, Vec<f32>)>,
    /// A readout ([`crate::readout`]): each real token's implied cost, `[2n]`, and how it is
    /// mixed with the network's costs.
    readout: Option<(Vec<f32>, Mix)>,
}

/// The fast match network.
pub(crate) struct FastMatch {
    c: usize,
    d: usize,
    heads: usize,
    dw: usize,
    enc: Encoder,
    side: Vec<f32>,
    tokens: Vec<TokenLayer>,
    /// `match_proj` with `match_norm`'s affine folded in: `[d, d]` and `[d]`.
    proj_w: Vec<f32>,
    proj_b: Vec<f32>,
    value_proj: Linear,
    out_proj: Linear,
    null_key: Vec<f32>,
    null_value: Vec<f32>,
    prior: Cna,
    /// `prior_film` (`[2d, 2d]`), if the network has it.
    prior_film: Option<Linear>,
    /// The `matched` unit's 1x1 weights `[2d + heads, d]`, bias and norm.
    matched: Cna,
    temperature: Vec<f32>,
    colour_scale: Vec<f32>,
    up1: UpConv,
    dec1: Cna,
    /// `up0` folded into `dec0`: `[dw, 4 * dw/2]` by tap, the BEV part `[3, dw/2]`, bias.
    dec0_w: Vec<f32>,
    dec0_rgb: Vec<f32>,
    dec0_b: Vec<f32>,
    dec0_norm: Norm,
    head_w: Vec<f32>,
    head_b: f32,
}

impl FastMatch {
    pub fn new(cfg: &MatchConfig, src: &mut dyn Source) -> Result<Self> {
        cfg.validate()?;
        let (c, d, dw, heads) = (cfg.enc_width, cfg.embed_dim, cfg.dec_width, cfg.heads);
        let enc = Encoder {
            s1: Cna::load(src, "enc.s1", 3, c, 3, 2)?,
            s2a: Cna::load(src, "enc.s2a", c, 2 * c, 3, 2)?,
            s2b: Cna::load(src, "enc.s2b", 2 * c, 2 * c, 3, 1)?,
            s3a: Cna::load(src, "enc.s3a", 2 * c, 4 * c, 3, 2)?,
            s3b: Cna::load(src, "enc.s3b", 4 * c, 4 * c, 3, 1)?,
            lat2: conv1x1(src, "enc.lat2", 2 * c, d)?,
            lat3: conv1x1(src, "enc.lat3", 4 * c, d)?,
            smooth: Cna::load(src, "enc.smooth", d, d, 3, 1)?,
        };
        let side = src.get("side", &[2, d])?;
        let mut tokens = Vec::new();
        for i in 0..cfg.token_layers {
            let n = |s: &str| format!("tokens.{i}.{s}");
            tokens.push(TokenLayer {
                ln1: Norm::load(src, &n("ln1"), d)?,
                q: Linear::load(src, &n("q"), d, d)?,
                k: Linear::load(src, &n("k"), d, d)?,
                v: Linear::load(src, &n("v"), d, d)?,
                o: Linear::load(src, &n("o"), d, d)?,
                ln2: Norm::load(src, &n("ln2"), d)?,
                ff1: Linear::load(src, &n("ff1"), d, 2 * d)?,
                ff2: Linear::load(src, &n("ff2"), 2 * d, d)?,
            });
        }
        let match_norm = Norm::load(src, "match_norm", d)?;
        let match_proj = Linear::load(src, "match_proj", d, d)?;
        // LN(x) W + b = xhat (diag(gamma) W) + (beta W + b).
        let mut proj_w = match_proj.w.clone();
        for (row, g) in proj_w.chunks_exact_mut(d).zip(&match_norm.gamma) {
            row.iter_mut().for_each(|v| *v *= g);
        }
        let proj_b = linear(&match_norm.beta, &match_proj.w, &match_proj.b);
        let value_proj = Linear::load(src, "value_proj", d, d)?;
        let out_proj = Linear::load(src, "out_proj", d, d)?;
        let null_key = src.get("null_key", &[d])?;
        let null_value = src.get("null_value", &[d])?;
        let prior = Cna::load(src, "prior", d, d, 3, 1)?;
        let prior_film = cfg
            .context_prior
            .then(|| Linear::load(src, "prior_film", 2 * d, 2 * d))
            .transpose()?;
        let matched = Cna::load(src, "matched", 2 * d + heads, d, 1, 1)?;
        let temperature = src
            .get("log_temperature", &[heads])?
            .iter()
            .map(|v| v.exp())
            .collect();
        let colour_scale = src
            .get("log_colour_scale", &[heads])?
            .iter()
            .map(|v| v.exp())
            .collect();
        let w = src.get("up1.weight", &[d, dw, 2, 2])?;
        let b = src.get("up1.bias", &[dw])?;
        let up1 = UpConv::from_burn(&w, &[d, dw, 2, 2], &b);
        let dec1 = Cna::load(src, "dec1", dw + c, dw, 3, 1)?;
        let dh = dw / 2;
        let w = src.get("up0.weight", &[dw, dh, 2, 2])?;
        let b = src.get("up0.bias", &[dh])?;
        let up0 = UpConv::from_burn(&w, &[dw, dh, 2, 2], &b);
        let dec0 = Cna::load(src, "dec0", dh + 3, dh, 1, 1)?;
        // dec0(cat[up0(x), rgb]) pre-activation, per tap (u, v):
        //   x (W0_uv Wd_up) + rgb Wd_rgb + (b0 Wd_up + bd).
        let wd = &dec0.conv.w; // [dh + 3, dh]
        let mut dec0_w = vec![0.0; dw * 4 * dh];
        for ci in 0..dw {
            for uv in 0..4 {
                for co in 0..dh {
                    dec0_w[(ci * 4 + uv) * dh + co] = (0..dh)
                        .map(|o| up0.w[(ci * 4 + uv) * dh + o] * wd[o * dh + co])
                        .sum();
                }
            }
        }
        let dec0_rgb = wd[dh * dh..].to_vec();
        let dec0_b = (0..dh)
            .map(|co| dec0.conv.b[co] + (0..dh).map(|o| up0.b[o] * wd[o * dh + co]).sum::<f32>())
            .collect();
        let dec0_norm = Norm {
            gamma: dec0.gamma,
            beta: dec0.beta,
        };
        let head_w = src.get("head.weight", &[1, dh, 1, 1])?;
        let head_b = src.get("head.bias", &[1])?[0];
        Ok(FastMatch {
            c,
            d,
            heads,
            dw,
            enc,
            side,
            tokens,
            proj_w,
            proj_b,
            value_proj,
            out_proj,
            null_key,
            null_value,
            prior,
            prior_film,
            matched,
            temperature,
            colour_scale,
            up1,
            dec1,
            dec0_w,
            dec0_rgb,
            dec0_b,
            dec0_norm,
            head_w,
            head_b,
        })
    }

    /// Patch tokens, keys and the folded matrices of one context (`pairs: [P, 2, 3, ph, pw]`;
    /// pairs whose mask is 0 are left out, which is what the burn network's -1e9 bias does).
    /// `readout` (`[P, 2]`, the implied cost of every patch, and its mix with the network)
    /// turns a readout on.
    #[allow(clippy::too_many_arguments)]
    pub fn encode_context(
        &self,
        pairs: &[f32],
        mask: &[f32],
        ph: usize,
        pw: usize,
        readout: Option<(&[f32], Mix)>,
        threads: usize,
    ) -> MatchContext {
        let (d, heads) = (self.d, self.heads);
        let patch = 3 * ph * pw;
        let real: Vec<usize> = (0..mask.len()).filter(|&k| mask[k] == 1.0).collect();
        let n_tok = 2 * real.len();
        // Patches in token order (pair, side); each encoded on one thread, patches in parallel.
        let encode = |j: usize| {
            let (k, side) = (real[j / 2], j % 2);
            let x = &pairs[(k * 2 + side) * patch..][..patch];
            let mut pool = Pool::default();
            let mut nhwc = vec![0.0; patch];
            to_channels_last(x, 3, ph, pw, &mut nhwc);
            let out = self.enc.forward(&nhwc, ph, pw, &mut pool, 1);
            let emb = super::conv::spatial_mean(&out.f, d);
            let cells = colour_stats(x, ph, pw);
            let stats = super::conv::spatial_mean(&cells, 6);
            (emb, stats)
        };
        let per: Vec<(Vec<f32>, Vec<f32>)> = if threads > 1 {
            (0..n_tok).into_par_iter().map(encode).collect()
        } else {
            (0..n_tok).map(encode).collect()
        };
        let emb: Vec<&[f32]> = per.iter().map(|(e, _)| e.as_slice()).collect();
        let stats: Vec<f32> = per.iter().flat_map(|(_, s)| s.iter().copied()).collect();

        // Set attention over the real tokens (padding tokens would get weight exactly 0).
        let mut tok: Vec<Vec<f32>> = emb
            .iter()
            .enumerate()
            .map(|(j, e)| {
                e.iter()
                    .zip(&self.side[(j % 2) * d..][..d])
                    .map(|(a, b)| a + b)
                    .collect()
            })
            .collect();
        let dh = d / heads;
        let scale = 1.0 / (dh as f32).sqrt();
        for layer in &self.tokens {
            let x: Vec<Vec<f32>> = tok.iter().map(|t| layer.ln1.apply(t)).collect();
            let q: Vec<Vec<f32>> = x.iter().map(|v| layer.q.apply(v)).collect();
            let k: Vec<Vec<f32>> = x.iter().map(|v| layer.k.apply(v)).collect();
            let v: Vec<Vec<f32>> = x.iter().map(|v| layer.v.apply(v)).collect();
            for (i, t) in tok.iter_mut().enumerate() {
                let mut a = vec![0.0; d];
                for h in 0..heads {
                    let r = h * dh..(h + 1) * dh;
                    let s: Vec<f32> = k
                        .iter()
                        .map(|kj| {
                            q[i][r.clone()]
                                .iter()
                                .zip(&kj[r.clone()])
                                .map(|(x, y)| x * y)
                                .sum::<f32>()
                                * scale
                        })
                        .collect();
                    let p = softmax(&s);
                    for (pj, vj) in p.iter().zip(&v) {
                        for (o, vv) in a[r.clone()].iter_mut().zip(&vj[r.clone()]) {
                            *o += pj * vv;
                        }
                    }
                }
                for (tv, ov) in t.iter_mut().zip(layer.o.apply(&a)) {
                    *tv += ov;
                }
                let hidden: Vec<f32> = layer
                    .ff1
                    .apply(&layer.ln2.apply(t))
                    .iter()
                    .map(|v| v.max(0.0))
                    .collect();
                for (tv, fv) in t.iter_mut().zip(layer.ff2.apply(&hidden)) {
                    *tv += fv;
                }
            }
        }

        // The prior's modulation from the mean preferred and mean other token.
        let prior_film = self.prior_film.as_ref().map(|film| {
            let mut sides = vec![0.0f32; 2 * d];
            for (j, tv) in tok.iter().enumerate() {
                for (sv, v) in sides[(j % 2) * d..][..d].iter_mut().zip(tv) {
                    *sv += v;
                }
            }
            let count = (n_tok / 2).max(1) as f32;
            sides.iter_mut().for_each(|v| *v /= count);
            let v = film.apply(&sides);
            (v[..d].iter().map(|s| 1.0 + s).collect(), v[d..].to_vec())
        });

        let t = n_tok + 1;
        let mut keys = Vec::with_capacity(t * d);
        for e in &emb {
            let mut xh = vec![0.0; d];
            normalise(e, &mut xh);
            keys.extend(linear(&xh, &self.proj_w, &self.proj_b));
        }
        keys.extend_from_slice(&self.null_key);
        for row in keys.chunks_exact_mut(d) {
            for h in 0..heads {
                let s = self.temperature[h] * scale;
                row[h * dh..(h + 1) * dh].iter_mut().for_each(|v| *v *= s);
            }
        }
        let mut score_w = vec![0.0f32; d * heads * t];
        for (j, key) in keys.chunks_exact(d).enumerate() {
            for (c, &k) in key.iter().enumerate() {
                score_w[c * heads * t + (c / dh) * t + j] = k;
            }
        }
        let mut values: Vec<Vec<f32>> = tok.iter().map(|v| self.value_proj.apply(v)).collect();
        values.push(self.null_value.clone());

        // matched pre-activation = F Wf + A Wa + s Ws + b, with A = (sum_j w_hj v_j)_h Wo + bo
        // and s_h = sum_j w_hj sign_j: each attention weight w_hj contributes the row
        // (v_j[h] Wo[h rows]) Wa + sign_j Ws[h].
        let mw = &self.matched.conv.w; // [2d + heads, d]
        let mut w_matched = Vec::with_capacity((d + heads * t) * d);
        w_matched.extend_from_slice(&mw[..d * d]);
        let wa = &mw[d * d..2 * d * d];
        for h in 0..heads {
            for (j, vj) in values.iter().enumerate() {
                let mut u = vec![0.0; d];
                for (r, vr) in vj.iter().enumerate().take((h + 1) * dh).skip(h * dh) {
                    for (uo, wo) in u.iter_mut().zip(&self.out_proj.w[r * d..(r + 1) * d]) {
                        *uo += vr * wo;
                    }
                }
                let mut row = linear(&u, wa, &vec![0.0; d]);
                let sign = if j == t - 1 {
                    0.0
                } else if j % 2 == 0 {
                    -1.0
                } else {
                    1.0
                };
                for (rv, ws) in row
                    .iter_mut()
                    .zip(&mw[(2 * d + h) * d..(2 * d + h + 1) * d])
                {
                    *rv += sign * ws;
                }
                w_matched.extend(row);
            }
        }
        let b_matched = linear(&self.out_proj.b, wa, &self.matched.conv.b);
        let readout = readout.map(|(c, mix)| {
            let real_costs = real
                .iter()
                .flat_map(|&k| [c[2 * k], c[2 * k + 1]])
                .collect();
            (real_costs, mix)
        });
        MatchContext {
            t,
            score_w,
            stats,
            w_matched,
            b_matched,
            prior_film,
            readout,
        }
    }

    /// Logits of one BEV (`[3, h, w]`) under each context into `out` (`[n_ctx, h, w]`).
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        bev: &[f32],
        mask: &[f32],
        h: usize,
        w: usize,
        contexts: &[&MatchContext],
        out: &mut [f32],
        pool: &mut Pool,
        threads: usize,
    ) {
        let (c, d, dw) = (self.c, self.d, self.dw);
        let (h2, w2, h4, w4) = (h / 2, w / 2, h / 4, w / 4);
        let n = h4 * w4;
        let n2 = h2 * w2;
        let plane = h * w;
        let mut x = pool.take(plane * 3);
        to_channels_last(bev, 3, h, w, &mut x);
        let EncOut { f, s1 } = self.enc.forward(&x, h, w, pool, threads);
        let cells = colour_stats(bev, h, w);
        // Queries: LN (affine folded) then the projection, as one GEMM.
        let mut qhat = pool.take(n * d);
        for (src, dst) in f.chunks_exact(d).zip(qhat.chunks_exact_mut(d)) {
            normalise(src, dst);
        }
        let mut q = pool.take(n * d);
        gemm_rows(n, d, d, &qhat, &self.proj_w, &mut q, threads);
        epilogue(&mut q, d, &self.proj_b, Post::Linear);
        let mut prior = pool.take(n * d);
        self.prior.forward(&f, h4, w4, &mut prior, threads);
        // Decoder input at 1/2 resolution: [up1 (dw) | S1 (c)]; S1 is the same for all contexts.
        let ld1 = dw + c;
        let mut cat1 = pool.take(n2 * ld1);
        for (dst, src) in cat1.chunks_exact_mut(ld1).zip(s1.chunks_exact(c)) {
            dst[dw..].copy_from_slice(src);
        }
        let mut mixed = pool.take(n * d);
        // Per 1/4-resolution cell: attention-weighted implied cost and null mass (readout).
        let mut named = pool.take(n * 2);
        let mut up_tmp = pool.take(n * 4 * dw);
        let mut d1 = pool.take(n2 * dw);
        let feats = Feats {
            f: &f,
            q: &q,
            cells: &cells,
            prior: &prior,
        };
        for (ci, ctx) in contexts.iter().enumerate() {
            // Attention, matched unit and the prior/matched mix, fused per chunk of pixels.
            let chunk = 64usize;
            let body = |i: usize, (mix, rd): (&mut [f32], &mut [f32])| {
                attend_chunk(self, ctx, &feats, i * chunk, mix, rd)
            };
            if threads > 1 {
                mixed
                    .par_chunks_mut(chunk * d)
                    .zip(named.par_chunks_mut(chunk * 2))
                    .enumerate()
                    .for_each(|(i, m)| body(i, m));
            } else {
                mixed
                    .chunks_mut(chunk * d)
                    .zip(named.chunks_mut(chunk * 2))
                    .enumerate()
                    .for_each(|(i, m)| body(i, m));
            }
            self.up1
                .forward(&mixed, h4, w4, &mut up_tmp, &mut cat1, ld1, 0, threads);
            self.dec1.forward(&cat1, h2, w2, &mut d1, threads);
            let logits = &mut out[ci * plane..(ci + 1) * plane];
            self.full_res(&d1, bev, mask, h, w, logits, threads);
            if let Some((_, mix)) = &ctx.readout {
                crate::readout::compose(logits, mask, h, w, &named, *mix);
            }
        }
        pool.give([x, f, s1, qhat, q, prior, cat1, mixed, named, up_tmp, d1]);
    }

    /// `up0 -> dec0 -> head`, folded: one GEMM per row of 1/2-resolution pixels gives the
    /// `dec0` pre-activations of its four children, then the RGB term (from `bev: [3, h, w]`),
    /// norm, ReLU, head, mask.
    #[allow(clippy::too_many_arguments)]
    fn full_res(
        &self,
        d1: &[f32],
        bev: &[f32],
        mask: &[f32],
        h: usize,
        w: usize,
        logits: &mut [f32],
        threads: usize,
    ) {
        let body = |i: usize, rows: &mut [f32]| full_res_rows(self, d1, bev, mask, h, w, i, rows);
        let logits = &mut logits[..h * w];
        if threads > 1 {
            logits
                .par_chunks_mut(2 * w)
                .enumerate()
                .for_each(|(i, r)| body(i, r));
        } else {
            logits
                .chunks_mut(2 * w)
                .enumerate()
                .for_each(|(i, r)| body(i, r));
        }
    }
}

/// The BEV side's per-pixel features at 1/4 resolution that the attention reads.
struct Feats<'a> {
    /// `[n, d]` encoder features.
    f: &'a [f32],
    /// `[n, d]` queries.
    q: &'a [f32],
    /// `[n, 6]` colour statistics of each 4x4 cell.
    cells: &'a [f32],
    /// `[n, d]` the prior path's output.
    prior: &'a [f32],
}

/// Attention, `matched` unit and the prior/matched mix for the pixels `p0..` of `mix`
/// (`[m, d]`), fused while they are in cache. With the pairs readout, `rd` (`[m, 2]`) gets
/// each pixel's attention-weighted implied cost (mean over heads, null token excluded) and
/// its null mass.
#[multiversion(targets("x86_64+avx2+fma"))]
fn attend_chunk<'a>(
    net: &FastMatch,
    ctx: &MatchContext,
    fe: &Feats<'a>,
    p0: usize,
    mix: &mut [f32],
    rd: &mut [f32],
) {
    let (d, heads, t) = (net.d, net.heads, ctx.t);
    let (f, q, cells, prior) = (fe.f, fe.q, fe.cells, fe.prior);
    let kz = d + heads * t;
    let m = mix.len() / d;
    let mut z = vec![0.0f32; m * kz];
    let mut null_w = vec![0.0f32; m];
    // Every (head, token) score of the chunk in one GEMM, written beside each pixel's features.
    for (zr, fr) in z
        .chunks_exact_mut(kz)
        .zip(f[p0 * d..(p0 + m) * d].chunks_exact(d))
    {
        zr[..d].copy_from_slice(fr);
    }
    matmul(
        m,
        heads * t,
        d,
        &q[p0 * d..],
        d,
        &ctx.score_w,
        &mut z[d..],
        kz,
        false,
        Parallelism::None,
    );
    // Colour distances to the tokens; the null token's stays 0.
    let mut dist = vec![0.0f32; t];
    for (r, zr) in z.chunks_exact_mut(kz).enumerate() {
        let cell = &cells[(p0 + r) * 6..(p0 + r + 1) * 6];
        for (j, dj) in dist.iter_mut().enumerate().take(t - 1) {
            *dj = cell
                .iter()
                .zip(&ctx.stats[j * 6..(j + 1) * 6])
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
        }
        let scores = &mut zr[d..];
        // Softmax per head: shift by the head's largest score, exp over the whole row at once
        // (it vectorises), then scale by the head's sum.
        for (hh, sh) in scores.chunks_exact_mut(t).enumerate() {
            let cs = net.colour_scale[hh];
            sh.iter_mut().zip(&dist).for_each(|(s, dj)| *s -= cs * dj);
            let mx = sh.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
            sh.iter_mut().for_each(|s| *s -= mx);
        }
        math::exp_in_place(scores);
        let mut nw = 0.0;
        for sh in scores.chunks_exact_mut(t) {
            let inv = 1.0 / sh.iter().sum::<f32>();
            sh.iter_mut().for_each(|s| *s *= inv);
            nw += sh[t - 1];
        }
        null_w[r] = nw / heads as f32;
        if let Some((costs, _)) = &ctx.readout {
            let named: f32 = scores
                .chunks_exact(t)
                .map(|sh| sh.iter().zip(costs).map(|(w, c)| w * c).sum::<f32>())
                .sum();
            rd[2 * r] = named / heads as f32;
            rd[2 * r + 1] = null_w[r];
        }
    }
    matmul(
        m,
        d,
        kz,
        &z,
        kz,
        &ctx.w_matched,
        mix,
        d,
        false,
        Parallelism::None,
    );
    epilogue(
        mix,
        d,
        &ctx.b_matched,
        Post::NormRelu(&net.matched.gamma, &net.matched.beta),
    );
    for (r, px) in mix.chunks_exact_mut(d).enumerate() {
        let nw = null_w[r];
        let pr = &prior[(p0 + r) * d..(p0 + r + 1) * d];
        match &ctx.prior_film {
            None => {
                for (v, pv) in px.iter_mut().zip(pr) {
                    *v = pv * nw + *v * (1.0 - nw);
                }
            }
            Some((gain, shift)) => {
                for (((v, pv), g), b) in px.iter_mut().zip(pr).zip(gain).zip(shift) {
                    *v = (pv * g + b) * nw + *v * (1.0 - nw);
                }
            }
        }
    }
}

/// Full-resolution rows `2 i` and `2 i + 1` of the logits (see [`FastMatch::full_res`]).
#[multiversion(targets("x86_64+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
fn full_res_rows(
    net: &FastMatch,
    d1: &[f32],
    bev: &[f32],
    mask: &[f32],
    h: usize,
    w: usize,
    i: usize,
    rows: &mut [f32],
) {
    let dw = net.dw;
    let dh = dw / 2;
    let w2 = w / 2;
    let plane = h * w;
    let d1row = &d1[i * w2 * dw..][..w2 * dw];
    // The pre-activations come out of the GEMM channel-major, `[(v, co), j]` for the children
    // `(2 i + u, 2 j + v)`, so that every step below is a loop over the row's pixels that
    // vectorises (one lane per pixel); only the logits are written interleaved.
    let mut pre = vec![0.0f32; 2 * dh * w2];
    let (mut mean, mut inv, mut acc) = (vec![0.0f32; w2], vec![0.0f32; w2], vec![0.0f32; w2]);
    let mut rgb = vec![0.0f32; 3 * w2];
    for u in 0..2 {
        let y = 2 * i + u;
        // `pre[m, n] = sum_k dec0_w[k * 4 dh + 2 u dh + m] d1row[n * dw + k]`: both operands
        // are read transposed, in place.
        strided_gemm(
            2 * dh,
            w2,
            dw,
            &mut pre,
            w2,
            &net.dec0_w[2 * u * dh..],
            1,
            4 * dh,
            d1row,
            1,
            dw,
            false,
        );
        for v in 0..2 {
            for (c, dst) in rgb.chunks_exact_mut(w2).enumerate() {
                let src = &bev[c * plane + y * w..][..w];
                for (d, s) in dst.iter_mut().zip(src.iter().skip(v).step_by(2)) {
                    *d = *s;
                }
            }
            let (r, rest) = rgb.split_at(w2);
            let (g, bl) = rest.split_at(w2);
            let pv = &mut pre[v * dh * w2..(v + 1) * dh * w2];
            for (co, row) in pv.chunks_exact_mut(w2).enumerate() {
                let (b, k0, k1, k2) = (
                    net.dec0_b[co],
                    net.dec0_rgb[co],
                    net.dec0_rgb[dh + co],
                    net.dec0_rgb[2 * dh + co],
                );
                for (((x, &r), &g), &bl) in row.iter_mut().zip(r).zip(g).zip(bl) {
                    *x = *x + b + r * k0 + g * k1 + bl * k2;
                }
            }
            lane_stats(pv, dh, &mut mean, &mut inv);
            acc.fill(-0.0);
            for (co, row) in pv.chunks_exact(w2).enumerate() {
                let (g, b, hw) = (
                    net.dec0_norm.gamma[co],
                    net.dec0_norm.beta[co],
                    net.head_w[co],
                );
                for (((a, &x), &m), &k) in acc.iter_mut().zip(row).zip(&mean).zip(&inv) {
                    *a += ((x - m) * k * g + b).max(0.0) * hw;
                }
            }
            let out = &mut rows[u * w..(u + 1) * w];
            let mk = &mask[y * w..(y + 1) * w];
            for ((o, &a), &m) in out
                .iter_mut()
                .skip(v)
                .step_by(2)
                .zip(&acc)
                .zip(mk.iter().skip(v).step_by(2))
            {
                *o = (a + net.head_b) * m;
            }
        }
    }
}

fn softmax(s: &[f32]) -> Vec<f32> {
    let mut v = s.to_vec();
    softmax_in_place(&mut v);
    v
}

fn softmax_in_place(s: &mut [f32]) {
    let m = s.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    let mut sum = 0.0;
    for v in s.iter_mut() {
        *v = (*v - m).exp();
        sum += *v;
    }
    let inv = 1.0 / sum;
    s.iter_mut().for_each(|v| *v *= inv);
}
