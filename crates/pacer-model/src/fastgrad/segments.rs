//! The network's pieces that run on the kernels, each with its forward (which keeps a tape),
//! its backward (which reads the tape and accumulates the parameters' gradients) and the
//! registration of those gradients: the conv + norm + ReLU unit, the encoder, the
//! cross-attention, the mix of the prior and matched paths, and the decoder.

use burn::nn::conv::ConvTranspose2d;
use burn::optim::GradientsParams;
use burn::prelude::*;

use super::bridge::{
    add_grad, bias_of, conv_of, convt_of, linear_of, param_values, register, register_bias,
    register_conv,
};
use super::ops::{
    add_into, concat, split, upsample2, upsample2_backward, Act, Conv, ConvGrad, UpConv,
};
use super::ops::{norm_backward, norm_forward, NormCache};
use crate::blocks::ConvNormAct;
use crate::error::Result;
use crate::matchnet::{AppearanceEncoder, PrefMatchNet};

/// A `ConvNormAct` unit's weights.
pub(super) struct Unit {
    pub(super) conv: Conv,
    pub(super) gamma: Vec<f32>,
    pub(super) beta: Vec<f32>,
}

pub(super) struct UnitOut {
    pub(super) out: Act,
    pub(super) cache: NormCache,
}

#[derive(Clone)]
pub(super) struct UnitGrad {
    pub(super) conv: ConvGrad,
    pub(super) gamma: Vec<f32>,
    pub(super) beta: Vec<f32>,
}

impl UnitGrad {
    pub(super) fn add(&mut self, o: &UnitGrad) {
        self.conv.add(&o.conv);
        add_into(&mut self.gamma, &o.gamma);
        add_into(&mut self.beta, &o.beta);
    }
}

impl Unit {
    pub(super) fn of(u: &ConvNormAct) -> Result<Unit> {
        Ok(Unit {
            conv: conv_of(&u.conv)?,
            gamma: param_values(&u.norm.gamma)?,
            beta: param_values(&u.norm.beta)?,
        })
    }

    pub(super) fn zero_grad(&self) -> UnitGrad {
        UnitGrad {
            conv: self.conv.zero_grad(),
            gamma: vec![0.0; self.gamma.len()],
            beta: vec![0.0; self.beta.len()],
        }
    }

    pub(super) fn forward_act(&self, x: &Act, col: &mut Vec<f32>) -> UnitOut {
        let mut out = self.conv.forward_act(x, col);
        let cache = norm_forward(&mut out, &self.gamma, &self.beta, true);
        UnitOut { out, cache }
    }

    pub(super) fn backward(
        &self,
        x: &Act,
        o: &UnitOut,
        mut dout: Act,
        g: &mut UnitGrad,
        need_dx: bool,
        col: &mut Vec<f32>,
    ) -> Option<Act> {
        norm_backward(
            &o.cache,
            &self.gamma,
            &self.beta,
            true,
            &mut dout,
            &mut g.gamma,
            &mut g.beta,
        );
        self.conv.backward(x, &dout, &mut g.conv, need_dx, col)
    }
}

pub(super) fn register_unit(
    grads: &mut GradientsParams,
    u: &ConvNormAct,
    w: &Unit,
    g: &UnitGrad,
    dev: &Device,
) {
    register_conv(grads, &u.conv, &w.conv, &g.conv, dev);
    register(grads, &u.norm.gamma, g.gamma.clone(), dev);
    register(grads, &u.norm.beta, g.beta.clone(), dev);
}

/// The appearance encoder ([`AppearanceEncoder`]).
pub(super) struct Encoder {
    pub(super) s1: Unit,
    pub(super) s2a: Unit,
    pub(super) s2b: Unit,
    pub(super) s3a: Unit,
    pub(super) s3b: Unit,
    pub(super) lat2: Conv,
    pub(super) lat3: Conv,
    pub(super) smooth: Unit,
}

/// Everything the encoder's backward reads.
pub(super) struct EncTape {
    pub(super) x: Act,
    pub(super) s1: UnitOut,
    pub(super) s2a: UnitOut,
    pub(super) s2b: UnitOut,
    pub(super) s3a: UnitOut,
    pub(super) s3b: UnitOut,
    pub(super) merged: Act,
    pub(super) smooth: UnitOut,
}

#[derive(Clone)]
pub(super) struct EncGrad {
    pub(super) s1: UnitGrad,
    pub(super) s2a: UnitGrad,
    pub(super) s2b: UnitGrad,
    pub(super) s3a: UnitGrad,
    pub(super) s3b: UnitGrad,
    pub(super) lat2: ConvGrad,
    pub(super) lat3: ConvGrad,
    pub(super) smooth: UnitGrad,
}

impl EncGrad {
    pub(super) fn add(&mut self, o: &EncGrad) {
        self.s1.add(&o.s1);
        self.s2a.add(&o.s2a);
        self.s2b.add(&o.s2b);
        self.s3a.add(&o.s3a);
        self.s3b.add(&o.s3b);
        self.lat2.add(&o.lat2);
        self.lat3.add(&o.lat3);
        self.smooth.add(&o.smooth);
    }
}

impl Encoder {
    pub(super) fn of(e: &AppearanceEncoder) -> Result<Encoder> {
        Ok(Encoder {
            s1: Unit::of(&e.s1)?,
            s2a: Unit::of(&e.s2a)?,
            s2b: Unit::of(&e.s2b)?,
            s3a: Unit::of(&e.s3a)?,
            s3b: Unit::of(&e.s3b)?,
            lat2: conv_of(&e.lat2)?,
            lat3: conv_of(&e.lat3)?,
            smooth: Unit::of(&e.smooth)?,
        })
    }

    pub(super) fn zero_grad(&self) -> EncGrad {
        EncGrad {
            s1: self.s1.zero_grad(),
            s2a: self.s2a.zero_grad(),
            s2b: self.s2b.zero_grad(),
            s3a: self.s3a.zero_grad(),
            s3b: self.s3b.zero_grad(),
            lat2: self.lat2.zero_grad(),
            lat3: self.lat3.zero_grad(),
            smooth: self.smooth.zero_grad(),
        }
    }

    pub(super) fn forward(&self, x: Act) -> EncTape {
        let col = &mut Vec::new();
        let s1 = self.s1.forward_act(&x, col);
        let s2a = self.s2a.forward_act(&s1.out, col);
        let s2b = self.s2b.forward_act(&s2a.out, col);
        let s3a = self.s3a.forward_act(&s2b.out, col);
        let s3b = self.s3b.forward_act(&s3a.out, col);
        let mut merged = upsample2(&self.lat3.forward_act(&s3b.out, col));
        add_into(&mut merged.data, &self.lat2.forward_act(&s2b.out, col).data);
        let smooth = self.smooth.forward_act(&merged, col);
        EncTape {
            x,
            s1,
            s2a,
            s2b,
            s3a,
            s3b,
            merged,
            smooth,
        }
    }

    /// Accumulates the parameters' gradients given those of `F` and (BEVs only) of `S1`.
    pub(super) fn backward(&self, t: &EncTape, df: Act, ds1_skip: Option<&Act>, g: &mut EncGrad) {
        let col = &mut Vec::new();
        let dm = self
            .smooth
            .backward(&t.merged, &t.smooth, df, &mut g.smooth, true, col)
            .expect("dx requested");
        let dl3 = upsample2_backward(&dm);
        let ds3 = self
            .lat3
            .backward(&t.s3b.out, &dl3, &mut g.lat3, true, col)
            .expect("dx requested");
        let ds2_lat = self
            .lat2
            .backward(&t.s2b.out, &dm, &mut g.lat2, true, col)
            .expect("dx requested");
        let ds3a = self
            .s3b
            .backward(&t.s3a.out, &t.s3b, ds3, &mut g.s3b, true, col)
            .expect("dx requested");
        let mut ds2 = self
            .s3a
            .backward(&t.s2b.out, &t.s3a, ds3a, &mut g.s3a, true, col)
            .expect("dx requested");
        add_into(&mut ds2.data, &ds2_lat.data);
        let ds2a = self
            .s2b
            .backward(&t.s2a.out, &t.s2b, ds2, &mut g.s2b, true, col)
            .expect("dx requested");
        let mut ds1 = self
            .s2a
            .backward(&t.s1.out, &t.s2a, ds2a, &mut g.s2a, true, col)
            .expect("dx requested");
        if let Some(skip) = ds1_skip {
            add_into(&mut ds1.data, &skip.data);
        }
        self.s1.backward(&t.x, &t.s1, ds1, &mut g.s1, false, col);
    }

    pub(super) fn register(
        &self,
        grads: &mut GradientsParams,
        e: &AppearanceEncoder,
        g: &EncGrad,
        dev: &Device,
    ) {
        register_unit(grads, &e.s1, &self.s1, &g.s1, dev);
        register_unit(grads, &e.s2a, &self.s2a, &g.s2a, dev);
        register_unit(grads, &e.s2b, &self.s2b, &g.s2b, dev);
        register_unit(grads, &e.s3a, &self.s3a, &g.s3a, dev);
        register_unit(grads, &e.s3b, &self.s3b, &g.s3b, dev);
        register_conv(grads, &e.lat2, &self.lat2, &g.lat2, dev);
        register_conv(grads, &e.lat3, &self.lat3, &g.lat3, dev);
        register_unit(grads, &e.smooth, &self.smooth, &g.smooth, dev);
    }
}

/// The cross-attention of the BEV locations to the context's tokens
/// ([`PrefMatchNet::cross_attend`]); the tokens themselves come from burn.
pub(super) struct Cross {
    /// The match norm's affine.
    pub(super) gamma: Vec<f32>,
    pub(super) beta: Vec<f32>,
    pub(super) proj: Conv,
    pub(super) out: Conv,
    pub(super) heads: usize,
}

/// One sample's share of [`Tokens`](crate::matchnet::Tokens), read back (slices of the batch).
pub(super) struct SampleTokens<'a> {
    /// `[T, d]`, the null token's last.
    pub(super) keys: &'a [f32],
    pub(super) values: &'a [f32],
    /// `[N, T]`.
    pub(super) dist: &'a [f32],
    /// `[T]`.
    pub(super) key_bias: &'a [f32],
    pub(super) film: Option<(&'a [f32], &'a [f32])>,
}

pub(super) struct CrossTape {
    pub(super) norm: NormCache,
    pub(super) normed: Act,
    pub(super) q: Act,
    /// `[N, heads, T]` attention weights.
    pub(super) w: Vec<f32>,
    pub(super) o: Act,
}

/// One sample's gradients of the token-side inputs.
pub(super) struct CrossGradOut {
    pub(super) df: Act,
    pub(super) keys: Vec<f32>,
    pub(super) values: Vec<f32>,
    pub(super) temperature: Vec<f32>,
    pub(super) colour_scale: Vec<f32>,
}

#[derive(Clone)]
pub(super) struct CrossGrad {
    pub(super) gamma: Vec<f32>,
    pub(super) beta: Vec<f32>,
    pub(super) proj: ConvGrad,
    pub(super) out: ConvGrad,
}

impl CrossGrad {
    pub(super) fn add(&mut self, o: &CrossGrad) {
        add_into(&mut self.gamma, &o.gamma);
        add_into(&mut self.beta, &o.beta);
        self.proj.add(&o.proj);
        self.out.add(&o.out);
    }
}

/// The side evidence's weight of token `j` of `t` (`t - 1` is the null token): -1 for a
/// preferred patch, +1 for a less-preferred one, 0 for the null token.
pub(super) fn sign(j: usize, t: usize) -> f32 {
    if j + 1 == t {
        0.0
    } else if j.is_multiple_of(2) {
        -1.0
    } else {
        1.0
    }
}

impl Cross {
    pub(super) fn of(net: &PrefMatchNet) -> Result<Cross> {
        let d = net.match_norm.gamma.val().dims()[0];
        Ok(Cross {
            gamma: param_values(&net.match_norm.gamma)?,
            beta: bias_of(&net.match_norm.beta, d)?,
            proj: linear_of(&net.match_proj)?,
            out: linear_of(&net.out_proj)?,
            heads: net.heads,
        })
    }

    pub(super) fn zero_grad(&self) -> CrossGrad {
        CrossGrad {
            gamma: vec![0.0; self.gamma.len()],
            beta: vec![0.0; self.beta.len()],
            proj: self.proj.zero_grad(),
            out: self.out.zero_grad(),
        }
    }

    /// `temperature / sqrt(d / heads)` per head.
    pub(super) fn scales(&self, d: usize, temperature: &[f32]) -> Vec<f32> {
        let r = 1.0 / ((d / self.heads) as f32).sqrt();
        temperature.iter().map(|t| t * r).collect()
    }

    pub(super) fn forward(
        &self,
        f: &Act,
        tk: &SampleTokens<'_>,
        temperature: &[f32],
        colour_scale: &[f32],
    ) -> (CrossTape, Attention) {
        let (d, n, hh) = (f.c, f.pixels(), self.heads);
        let (dh, t) = (d / hh, tk.key_bias.len());
        let col = &mut Vec::new();
        let mut normed = f.clone();
        let norm = norm_forward(&mut normed, &self.gamma, &self.beta, false);
        let q = self.proj.forward_act(&normed, col);
        let scale = self.scales(d, temperature);
        let mut w = vec![0.0f32; n * hh * t];
        let mut o = Act::zeros(f.h, f.w, d);
        let mut evidence = Act::zeros(f.h, f.w, hh);
        let mut null_weight = vec![0.0f32; n];
        for i in 0..n {
            let qi = &q.data[i * d..(i + 1) * d];
            for h in 0..hh {
                let qh = &qi[h * dh..(h + 1) * dh];
                let wi = &mut w[(i * hh + h) * t..(i * hh + h + 1) * t];
                let mut max = f32::NEG_INFINITY;
                for (j, s) in wi.iter_mut().enumerate() {
                    let kh = &tk.keys[j * d + h * dh..j * d + (h + 1) * dh];
                    let dot: f32 = qh.iter().zip(kh).map(|(a, b)| a * b).sum();
                    *s = scale[h] * dot - colour_scale[h] * tk.dist[i * t + j] + tk.key_bias[j];
                    max = max.max(*s);
                }
                let mut z = 0.0f32;
                for s in wi.iter_mut() {
                    *s = (*s - max).exp();
                    z += *s;
                }
                let oh = &mut o.data[i * d + h * dh..i * d + (h + 1) * dh];
                let mut ev = 0.0f32;
                for (j, s) in wi.iter_mut().enumerate() {
                    *s /= z;
                    let vh = &tk.values[j * d + h * dh..j * d + (h + 1) * dh];
                    for (a, &v) in oh.iter_mut().zip(vh) {
                        *a += *s * v;
                    }
                    ev += *s * sign(j, t);
                }
                evidence.data[i * hh + h] = ev;
                null_weight[i] += wi[t - 1] / hh as f32;
            }
        }
        let att = self.out.forward_act(&o, col);
        let tape = CrossTape {
            norm,
            normed,
            q,
            w,
            o,
        };
        let a = Attention {
            att,
            evidence,
            null_weight,
            film: tk.film.map(|(sc, sh)| (sc.to_vec(), sh.to_vec())),
        };
        (tape, a)
    }

    pub(super) fn backward(
        &self,
        tape: &CrossTape,
        tk: &SampleTokens<'_>,
        temperature: &[f32],
        up: &MixGradOut,
        g: &mut CrossGrad,
    ) -> CrossGradOut {
        let col = &mut Vec::new();
        let q = &tape.q;
        let (d, n, hh) = (q.c, q.pixels(), self.heads);
        let (dh, t) = (d / hh, tk.key_bias.len());
        let dout = self
            .out
            .backward(&tape.o, &up.att, &mut g.out, true, col)
            .expect("dx requested");
        let scale = self.scales(d, temperature);
        let r = 1.0 / (dh as f32).sqrt();
        let mut dq = Act::zeros(q.h, q.w, d);
        let (mut dkeys, mut dvalues) = (vec![0.0f32; t * d], vec![0.0f32; t * d]);
        let (mut dtemp, mut dbeta) = (vec![0.0f32; hh], vec![0.0f32; hh]);
        let mut dw = vec![0.0f32; t];
        for i in 0..n {
            for h in 0..hh {
                let span = i * d + h * dh..i * d + (h + 1) * dh;
                let wi = &tape.w[(i * hh + h) * t..(i * hh + h + 1) * t];
                let doh = &dout.data[span.clone()];
                let qh = &q.data[span.clone()];
                let mut sdot = 0.0f32;
                for j in 0..t {
                    let vs = j * d + h * dh..j * d + (h + 1) * dh;
                    let vh = &tk.values[vs.clone()];
                    let mut x: f32 = doh.iter().zip(vh).map(|(a, b)| a * b).sum();
                    x += up.evidence.data[i * hh + h] * sign(j, t);
                    if j + 1 == t {
                        x += up.null_weight[i] / hh as f32;
                    }
                    dw[j] = x;
                    sdot += wi[j] * x;
                    for (dv, &a) in dvalues[vs].iter_mut().zip(doh) {
                        *dv += wi[j] * a;
                    }
                }
                let dqh = &mut dq.data[span];
                for j in 0..t {
                    let ds = wi[j] * (dw[j] - sdot);
                    let ks = j * d + h * dh..j * d + (h + 1) * dh;
                    let kh = &tk.keys[ks.clone()];
                    let dot: f32 = qh.iter().zip(kh).map(|(a, b)| a * b).sum();
                    dtemp[h] += ds * dot * r;
                    dbeta[h] -= ds * tk.dist[i * t + j];
                    for (a, &k) in dqh.iter_mut().zip(kh) {
                        *a += scale[h] * ds * k;
                    }
                    for (dk, &qv) in dkeys[ks].iter_mut().zip(qh) {
                        *dk += scale[h] * ds * qv;
                    }
                }
            }
        }
        let mut dn = self
            .proj
            .backward(&tape.normed, &dq, &mut g.proj, true, col)
            .expect("dx requested");
        norm_backward(
            &tape.norm,
            &self.gamma,
            &self.beta,
            false,
            &mut dn,
            &mut g.gamma,
            &mut g.beta,
        );
        CrossGradOut {
            df: dn,
            keys: dkeys,
            values: dvalues,
            temperature: dtemp,
            colour_scale: dbeta,
        }
    }

    pub(super) fn register(
        &self,
        grads: &mut GradientsParams,
        net: &PrefMatchNet,
        g: &CrossGrad,
        dev: &Device,
    ) {
        // The match norm and projection also make the keys (burn's side): add to those.
        add_grad(grads, &net.match_norm.gamma, g.gamma.clone(), dev);
        if let Some(b) = &net.match_norm.beta {
            add_grad(grads, b, g.beta.clone(), dev);
        }
        add_grad(grads, &net.match_proj.weight, g.proj.w.clone(), dev);
        if let Some(b) = &net.match_proj.bias {
            add_grad(grads, b, g.proj.b.clone(), dev);
        }
        register(grads, &net.out_proj.weight, g.out.w.clone(), dev);
        register_bias(grads, &net.out_proj.bias, &g.out.b, dev);
    }
}

/// The prior and matched paths and their mix ([`PrefMatchNet::mix`]).
pub(super) struct Mix {
    pub(super) prior: Unit,
    pub(super) matched: Unit,
}

/// One sample's inputs to [`Mix`] from the attention stage.
pub(super) struct Attention {
    pub(super) att: Act,
    pub(super) evidence: Act,
    /// `[N]`: the null weight per location.
    pub(super) null_weight: Vec<f32>,
    /// With `context_prior`: `(scale - 1, shift)`, `[d]` each.
    pub(super) film: Option<(Vec<f32>, Vec<f32>)>,
}

pub(super) struct MixTape {
    pub(super) a: Attention,
    pub(super) prior: UnitOut,
    /// The prior after the context modulation (with `context_prior` only; else the prior's
    /// output is used as it is).
    pub(super) modulated: Option<Act>,
    pub(super) cat: Act,
    pub(super) matched: UnitOut,
}

/// What the mix's backward hands on: gradients of `F` and of the attention stage's outputs.
pub(super) struct MixGradOut {
    pub(super) df: Act,
    pub(super) att: Act,
    pub(super) evidence: Act,
    pub(super) null_weight: Vec<f32>,
    pub(super) film: Option<(Vec<f32>, Vec<f32>)>,
}

#[derive(Clone)]
pub(super) struct MixGrad {
    pub(super) prior: UnitGrad,
    pub(super) matched: UnitGrad,
}

impl Mix {
    pub(super) fn of(net: &PrefMatchNet) -> Result<Mix> {
        Ok(Mix {
            prior: Unit::of(&net.prior)?,
            matched: Unit::of(&net.matched)?,
        })
    }

    pub(super) fn zero_grad(&self) -> MixGrad {
        MixGrad {
            prior: self.prior.zero_grad(),
            matched: self.matched.zero_grad(),
        }
    }

    pub(super) fn forward(&self, f: &Act, a: Attention) -> (MixTape, Act) {
        let col = &mut Vec::new();
        let d = f.c;
        let prior = self.prior.forward_act(f, col);
        let modulated = a.film.as_ref().map(|(scale, shift)| {
            let mut m = prior.out.clone();
            for px in m.data.chunks_exact_mut(d) {
                for ((v, s), t) in px.iter_mut().zip(scale).zip(shift) {
                    *v += *v * s + t;
                }
            }
            m
        });
        let mixed_prior = modulated.as_ref().unwrap_or(&prior.out);
        let cat = concat(&concat(f, &a.att), &a.evidence);
        let matched = self.matched.forward_act(&cat, col);
        let mut x = Act::zeros(f.h, f.w, d);
        for (((xp, pp), mp), &w) in x
            .data
            .chunks_exact_mut(d)
            .zip(mixed_prior.data.chunks_exact(d))
            .zip(matched.out.data.chunks_exact(d))
            .zip(&a.null_weight)
        {
            for ((x, p), m) in xp.iter_mut().zip(pp).zip(mp) {
                *x = p * w + m * (1.0 - w);
            }
        }
        let tape = MixTape {
            a,
            prior,
            modulated,
            cat,
            matched,
        };
        (tape, x)
    }

    pub(super) fn backward(&self, t: &MixTape, f: &Act, dx: &Act, g: &mut MixGrad) -> MixGradOut {
        let col = &mut Vec::new();
        let d = f.c;
        let mut dnull = vec![0.0f32; f.pixels()];
        let mut dmod = Act::zeros(f.h, f.w, d);
        let mut dmatched = Act::zeros(f.h, f.w, d);
        let mixed_prior = t.modulated.as_ref().unwrap_or(&t.prior.out);
        for (p, &w) in t.a.null_weight.iter().enumerate() {
            let r = p * d..(p + 1) * d;
            let (gx, pm, mm) = (
                &dx.data[r.clone()],
                &mixed_prior.data[r.clone()],
                &t.matched.out.data[r.clone()],
            );
            let mut acc = 0.0f32;
            for c in 0..d {
                acc += gx[c] * (pm[c] - mm[c]);
            }
            dnull[p] = acc;
            for (o, &v) in dmod.data[r.clone()].iter_mut().zip(gx) {
                *o = v * w;
            }
            for (o, &v) in dmatched.data[r].iter_mut().zip(gx) {
                *o = v * (1.0 - w);
            }
        }
        let film = t.a.film.as_ref().map(|(scale, _)| {
            let (mut dscale, mut dshift) = (vec![0.0f32; d], vec![0.0f32; d]);
            for (gp, pp) in dmod
                .data
                .chunks_exact_mut(d)
                .zip(t.prior.out.data.chunks_exact(d))
            {
                for c in 0..d {
                    dscale[c] += gp[c] * pp[c];
                    dshift[c] += gp[c];
                    gp[c] *= 1.0 + scale[c];
                }
            }
            (dscale, dshift)
        });
        let mut df = self
            .prior
            .backward(f, &t.prior, dmod, &mut g.prior, true, col)
            .expect("dx requested");
        let dcat = self
            .matched
            .backward(&t.cat, &t.matched, dmatched, &mut g.matched, true, col)
            .expect("dx requested");
        let (df_cat, rest) = split(&dcat, d);
        add_into(&mut df.data, &df_cat.data);
        let (datt, dev) = split(&rest, d);
        MixGradOut {
            df,
            att: datt,
            evidence: dev,
            null_weight: dnull,
            film,
        }
    }

    pub(super) fn register(
        &self,
        grads: &mut GradientsParams,
        net: &PrefMatchNet,
        g: &MixGrad,
        dev: &Device,
    ) {
        register_unit(grads, &net.prior, &self.prior, &g.prior, dev);
        register_unit(grads, &net.matched, &self.matched, &g.matched, dev);
    }
}

/// The decoder ([`PrefMatchNet::decode`]).
pub(super) struct Decoder {
    pub(super) up1: UpConv,
    pub(super) dec1: Unit,
    pub(super) up0: UpConv,
    pub(super) dec0: Unit,
    pub(super) head: Conv,
}

pub(super) struct DecTape {
    pub(super) x: Act,
    pub(super) c1: Act,
    pub(super) d1: UnitOut,
    pub(super) c0: Act,
    pub(super) d0: UnitOut,
}

#[derive(Clone)]
pub(super) struct DecGrad {
    pub(super) up1: ConvGrad,
    pub(super) dec1: UnitGrad,
    pub(super) up0: ConvGrad,
    pub(super) dec0: UnitGrad,
    pub(super) head: ConvGrad,
}

impl DecGrad {
    pub(super) fn add(&mut self, o: &DecGrad) {
        self.up1.add(&o.up1);
        self.dec1.add(&o.dec1);
        self.up0.add(&o.up0);
        self.dec0.add(&o.dec0);
        self.head.add(&o.head);
    }
}

impl Decoder {
    pub(super) fn of(net: &PrefMatchNet) -> Result<Decoder> {
        Ok(Decoder {
            up1: convt_of(&net.up1)?,
            dec1: Unit::of(&net.dec1)?,
            up0: convt_of(&net.up0)?,
            dec0: Unit::of(&net.dec0)?,
            head: conv_of(&net.head)?,
        })
    }

    pub(super) fn zero_grad(&self) -> DecGrad {
        DecGrad {
            up1: self.up1.zero_grad(),
            dec1: self.dec1.zero_grad(),
            up0: self.up0.zero_grad(),
            dec0: self.dec0.zero_grad(),
            head: self.head.zero_grad(),
        }
    }

    /// Logits `[H, W, 1]` from the mixed features, the encoder's `S1` and the RGB BEV.
    pub(super) fn forward(&self, x: Act, s1: &Act, rgb: &Act) -> (DecTape, Act) {
        let scratch = &mut Vec::new();
        let c1 = concat(&self.up1.forward_act(&x, scratch), s1);
        let d1 = self.dec1.forward_act(&c1, scratch);
        let c0 = concat(&self.up0.forward_act(&d1.out, scratch), rgb);
        let d0 = self.dec0.forward_act(&c0, scratch);
        let logits = self.head.forward_act(&d0.out, scratch);
        (DecTape { x, c1, d1, c0, d0 }, logits)
    }

    /// The gradients of the mixed features and of `S1`, accumulating the parameters'.
    pub(super) fn backward(&self, t: &DecTape, dlogits: &Act, g: &mut DecGrad) -> (Act, Act) {
        let scratch = &mut Vec::new();
        let dd0 = self
            .head
            .backward(&t.d0.out, dlogits, &mut g.head, true, scratch)
            .expect("dx requested");
        let dc0 = self
            .dec0
            .backward(&t.c0, &t.d0, dd0, &mut g.dec0, true, scratch)
            .expect("dx requested");
        let (du0, _) = split(&dc0, self.up0.co);
        let dd1 = self.up0.backward(&t.d1.out, &du0, &mut g.up0, scratch);
        let dc1 = self
            .dec1
            .backward(&t.c1, &t.d1, dd1, &mut g.dec1, true, scratch)
            .expect("dx requested");
        let (du1, ds1) = split(&dc1, self.up1.co);
        let dx = self.up1.backward(&t.x, &du1, &mut g.up1, scratch);
        (dx, ds1)
    }

    pub(super) fn register(
        &self,
        grads: &mut GradientsParams,
        net: &PrefMatchNet,
        g: &DecGrad,
        dev: &Device,
    ) {
        let convt = |grads: &mut GradientsParams, m: &ConvTranspose2d, w: &UpConv, g: &ConvGrad| {
            register(grads, &m.weight, w.weight_to_burn(&g.w), dev);
            register_bias(grads, &m.bias, &g.b, dev);
        };
        convt(grads, &net.up1, &self.up1, &g.up1);
        register_unit(grads, &net.dec1, &self.dec1, &g.dec1, dev);
        convt(grads, &net.up0, &self.up0, &g.up0);
        register_unit(grads, &net.dec0, &self.dec0, &g.dec0, dev);
        register_conv(grads, &net.head, &self.head, &g.head, dev);
    }
}
