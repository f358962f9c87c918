//! `fastgrad`: the training path's own forward and backward of [`PrefMatchNet`]'s
//! convolutional parts, with burn kept for the rest and as the reference.
//!
//! burn's flex backend runs a training step op by op: every op allocates its output, a
//! convolution is lowered through layout copies, and a channel norm is eight elementwise
//! passes. For this network that made a step 2-3x slower than eager PyTorch (issue #15).
//! Everything that runs per pixel (the encoder, the cross-attention of every BEV location to
//! the context, the prior and matched paths, the decoder: nearly all the FLOPs) therefore runs
//! here on channels-last activations with fused kernels (`ops`), while the context's tokens
//! ([`PrefMatchNet::context_tokens`]: a few vectors per sample) and the loss stay in burn's
//! autodiff. The pieces meet at a few tensors:
//!
//! 1. own encoder forward on the BEVs and the patches -> `F` and the pooled patch embeddings;
//!    the embeddings enter burn as a leaf that requires gradients;
//! 2. burn's token stage -> keys and values (the null token's last), the per-head temperature
//!    and colour weight, the prior's modulation, and two constants (colour distances, key
//!    mask), read back;
//! 3. own cross-attention, mix ([`PrefMatchNet::mix`]) and decoder forward -> logits, which
//!    enter burn as a leaf; `loss.backward()` gives the logits' gradient;
//! 4. own decoder, mix and cross-attention backward -> the gradients of the token stage's
//!    outputs; that stage's vector-Jacobian product is `backward` of `sum(output * gradient)`
//!    over them, which gives its parameters' gradients and the embeddings'; the match norm
//!    and projection serve the keys (burn) and the queries (here), so their two shares add;
//! 5. own encoder backward from them (and from the decoder's share of `S1`).
//!
//! The parameters' gradients are returned as one [`GradientsParams`], so burn's optimizer,
//! gradient clipping and checkpoints are used exactly as before. Samples run in parallel in
//! fixed groups whose partial gradients are summed in order, so a step's result does not
//! depend on the number of threads.

mod ops;

use burn::module::Param;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::Linear;
use burn::optim::GradientsParams;
use burn::prelude::*;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::blocks::ConvNormAct;
use crate::error::{ModelError, Result};
use crate::input::ModelInput;
use crate::matchnet::{AppearanceEncoder, PrefMatchNet};
use crate::model::PacerModel;
use ops::{add_into, concat, split, upsample2, upsample2_backward, Act, Conv, ConvGrad, ConvT2};
use ops::{norm_backward, norm_forward, NormCache};

/// BEV samples per group of the parallel passes (and so per partial gradient).
const BEV_GROUP: usize = 1;
/// Patch samples per group: patches are small, so a group of them is one worker's task.
const PATCH_GROUP: usize = 8;

fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::Input(format!("tensor read-back: {e:?}")))
}

fn param_values<const D: usize>(p: &Param<Tensor<D>>) -> Result<Vec<f32>> {
    values(p.val())
}

/// A convolution's weights from its burn module.
fn conv_of(c: &Conv2d) -> Result<Conv> {
    let w = param_values(&c.weight)?;
    let shape = c.weight.val().dims();
    let bias = match &c.bias {
        Some(b) => param_values(b)?,
        None => vec![0.0; shape[0]],
    };
    Ok(Conv::from_burn(&w, shape, &bias, c.stride[0]))
}

fn convt_of(c: &ConvTranspose2d) -> Result<ConvT2> {
    let w = param_values(&c.weight)?;
    let shape = c.weight.val().dims();
    let bias = match &c.bias {
        Some(b) => param_values(b)?,
        None => vec![0.0; shape[1]],
    };
    Ok(ConvT2::from_burn(&w, shape, &bias))
}

/// A `ConvNormAct` unit's weights.
struct Unit {
    conv: Conv,
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

struct UnitOut {
    out: Act,
    cache: NormCache,
}

#[derive(Clone)]
struct UnitGrad {
    conv: ConvGrad,
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl UnitGrad {
    fn add(&mut self, o: &UnitGrad) {
        self.conv.add(&o.conv);
        add_into(&mut self.gamma, &o.gamma);
        add_into(&mut self.beta, &o.beta);
    }
}

impl Unit {
    fn of(u: &ConvNormAct) -> Result<Unit> {
        Ok(Unit {
            conv: conv_of(&u.conv)?,
            gamma: param_values(&u.norm.gamma)?,
            beta: param_values(&u.norm.beta)?,
        })
    }

    fn zero_grad(&self) -> UnitGrad {
        UnitGrad {
            conv: self.conv.zero_grad(),
            gamma: vec![0.0; self.gamma.len()],
            beta: vec![0.0; self.beta.len()],
        }
    }

    fn forward(&self, x: &Act, col: &mut Vec<f32>) -> UnitOut {
        let mut out = self.conv.forward(x, col);
        let cache = norm_forward(&mut out, &self.gamma, &self.beta, true);
        UnitOut { out, cache }
    }

    fn backward(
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

/// Registers a gradient in this layout under the parameter's id, as a tensor of its shape.
fn register<const D: usize>(
    grads: &mut GradientsParams,
    p: &Param<Tensor<D>>,
    g: Vec<f32>,
    dev: &Device,
) {
    let shape = p.val().dims();
    grads.register(p.id, Tensor::<D>::from_data(TensorData::new(g, shape), dev));
}

fn register_conv(grads: &mut GradientsParams, c: &Conv2d, w: &Conv, g: &ConvGrad, dev: &Device) {
    register(grads, &c.weight, w.weight_to_burn(&g.w), dev);
    if let Some(b) = &c.bias {
        register(grads, b, g.b.clone(), dev);
    }
}

fn register_unit(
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
struct Encoder {
    s1: Unit,
    s2a: Unit,
    s2b: Unit,
    s3a: Unit,
    s3b: Unit,
    lat2: Conv,
    lat3: Conv,
    smooth: Unit,
}

/// Everything the encoder's backward reads.
struct EncTape {
    x: Act,
    s1: UnitOut,
    s2a: UnitOut,
    s2b: UnitOut,
    s3a: UnitOut,
    s3b: UnitOut,
    merged: Act,
    smooth: UnitOut,
}

#[derive(Clone)]
struct EncGrad {
    s1: UnitGrad,
    s2a: UnitGrad,
    s2b: UnitGrad,
    s3a: UnitGrad,
    s3b: UnitGrad,
    lat2: ConvGrad,
    lat3: ConvGrad,
    smooth: UnitGrad,
}

impl EncGrad {
    fn add(&mut self, o: &EncGrad) {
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
    fn of(e: &AppearanceEncoder) -> Result<Encoder> {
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

    fn zero_grad(&self) -> EncGrad {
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

    fn forward(&self, x: Act) -> EncTape {
        let col = &mut Vec::new();
        let s1 = self.s1.forward(&x, col);
        let s2a = self.s2a.forward(&s1.out, col);
        let s2b = self.s2b.forward(&s2a.out, col);
        let s3a = self.s3a.forward(&s2b.out, col);
        let s3b = self.s3b.forward(&s3a.out, col);
        let mut merged = upsample2(&self.lat3.forward(&s3b.out, col));
        add_into(&mut merged.data, &self.lat2.forward(&s2b.out, col).data);
        let smooth = self.smooth.forward(&merged, col);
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
    fn backward(&self, t: &EncTape, df: Act, ds1_skip: Option<&Act>, g: &mut EncGrad) {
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

    fn register(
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

/// A linear layer as a 1x1 convolution: burn's `[d_in, d_out]` weight is already the GEMM's.
fn linear_of(l: &Linear) -> Result<Conv> {
    let w = param_values(&l.weight)?;
    let [ci, co] = l.weight.val().dims();
    let b = match &l.bias {
        Some(b) => param_values(b)?,
        None => vec![0.0; co],
    };
    Ok(Conv {
        k: 1,
        stride: 1,
        ci,
        co,
        w,
        b,
    })
}

/// Adds `g` to the gradient `grads` already holds for `p` (or registers it).
fn add_grad<const D: usize>(
    grads: &mut GradientsParams,
    p: &Param<Tensor<D>>,
    g: Vec<f32>,
    dev: &Device,
) {
    let shape = p.val().dims();
    let mut t = Tensor::<D>::from_data(TensorData::new(g, shape), dev);
    if let Some(have) = grads.remove::<D>(p.id) {
        t = t + have;
    }
    grads.register(p.id, t);
}

/// The cross-attention of the BEV locations to the context's tokens
/// ([`PrefMatchNet::cross_attend`]); the tokens themselves come from burn.
struct Cross {
    /// The match norm's affine.
    gamma: Vec<f32>,
    beta: Vec<f32>,
    proj: Conv,
    out: Conv,
    heads: usize,
}

/// One sample's share of [`Tokens`](crate::matchnet::Tokens), read back.
struct SampleTokens {
    /// `[T, d]`, the null token's last.
    keys: Vec<f32>,
    values: Vec<f32>,
    /// `[N, T]`.
    dist: Vec<f32>,
    /// `[T]`.
    key_bias: Vec<f32>,
    film: Option<(Vec<f32>, Vec<f32>)>,
}

struct CrossTape {
    norm: NormCache,
    normed: Act,
    q: Act,
    /// `[N, heads, T]` attention weights.
    w: Vec<f32>,
    o: Act,
}

/// One sample's gradients of the token-side inputs.
struct CrossGradOut {
    df: Act,
    keys: Vec<f32>,
    values: Vec<f32>,
    temperature: Vec<f32>,
    colour_scale: Vec<f32>,
}

#[derive(Clone)]
struct CrossGrad {
    gamma: Vec<f32>,
    beta: Vec<f32>,
    proj: ConvGrad,
    out: ConvGrad,
}

impl CrossGrad {
    fn add(&mut self, o: &CrossGrad) {
        add_into(&mut self.gamma, &o.gamma);
        add_into(&mut self.beta, &o.beta);
        self.proj.add(&o.proj);
        self.out.add(&o.out);
    }
}

/// The side evidence's weight of token `j` of `t` (`t - 1` is the null token): -1 for a
/// preferred patch, +1 for a less-preferred one, 0 for the null token.
fn sign(j: usize, t: usize) -> f32 {
    if j + 1 == t {
        0.0
    } else if j.is_multiple_of(2) {
        -1.0
    } else {
        1.0
    }
}

impl Cross {
    fn of(net: &PrefMatchNet) -> Result<Cross> {
        let d = net.match_norm.gamma.val().dims()[0];
        Ok(Cross {
            gamma: param_values(&net.match_norm.gamma)?,
            beta: match &net.match_norm.beta {
                Some(b) => param_values(b)?,
                None => vec![0.0; d],
            },
            proj: linear_of(&net.match_proj)?,
            out: linear_of(&net.out_proj)?,
            heads: net.heads,
        })
    }

    fn zero_grad(&self) -> CrossGrad {
        CrossGrad {
            gamma: vec![0.0; self.gamma.len()],
            beta: vec![0.0; self.beta.len()],
            proj: self.proj.zero_grad(),
            out: self.out.zero_grad(),
        }
    }

    /// `temperature / sqrt(d / heads)` per head.
    fn scales(&self, d: usize, temperature: &[f32]) -> Vec<f32> {
        let r = 1.0 / ((d / self.heads) as f32).sqrt();
        temperature.iter().map(|t| t * r).collect()
    }

    fn forward(
        &self,
        f: &Act,
        tk: &SampleTokens,
        temperature: &[f32],
        colour_scale: &[f32],
    ) -> (CrossTape, Attention) {
        let (d, n, hh) = (f.c, f.pixels(), self.heads);
        let (dh, t) = (d / hh, tk.key_bias.len());
        let col = &mut Vec::new();
        let mut normed = f.clone();
        let norm = norm_forward(&mut normed, &self.gamma, &self.beta, false);
        let q = self.proj.forward(&normed, col);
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
        let att = self.out.forward(&o, col);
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
            film: tk.film.clone(),
        };
        (tape, a)
    }

    #[allow(clippy::too_many_arguments)]
    fn backward(
        &self,
        tape: &CrossTape,
        tk: &SampleTokens,
        temperature: &[f32],
        up: &MixGradOut,
        g: &mut CrossGrad,
    ) -> CrossGradOut {
        let col = &mut Vec::new();
        let q = &tape.q;
        let (d, n, hh) = (q.c, q.pixels(), self.heads);
        let (dh, t) = (d / hh, tk.key_bias.len());
        let datt = Act {
            h: q.h,
            w: q.w,
            c: d,
            data: up.att.clone(),
        };
        let dout = self
            .out
            .backward(&tape.o, &datt, &mut g.out, true, col)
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
                    x += up.evidence[i * hh + h] * sign(j, t);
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

    fn register(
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
        if let Some(b) = &net.out_proj.bias {
            register(grads, b, g.out.b.clone(), dev);
        }
    }
}

/// The prior and matched paths and their mix ([`PrefMatchNet::mix`]).
struct Mix {
    prior: Unit,
    matched: Unit,
}

/// One sample's inputs to [`Mix`] from the attention stage.
struct Attention {
    att: Act,
    evidence: Act,
    /// `[N]`: the null weight per location.
    null_weight: Vec<f32>,
    /// With `context_prior`: `(scale - 1, shift)`, `[d]` each.
    film: Option<(Vec<f32>, Vec<f32>)>,
}

struct MixTape {
    a: Attention,
    prior: UnitOut,
    /// The prior after the context modulation.
    modulated: Act,
    cat: Act,
    matched: UnitOut,
}

/// What the mix's backward hands on: gradients of `F` and of the attention stage's outputs.
struct MixGradOut {
    df: Act,
    att: Vec<f32>,
    evidence: Vec<f32>,
    null_weight: Vec<f32>,
    film: Option<(Vec<f32>, Vec<f32>)>,
}

#[derive(Clone)]
struct MixGrad {
    prior: UnitGrad,
    matched: UnitGrad,
}

impl Mix {
    fn of(net: &PrefMatchNet) -> Result<Mix> {
        Ok(Mix {
            prior: Unit::of(&net.prior)?,
            matched: Unit::of(&net.matched)?,
        })
    }

    fn zero_grad(&self) -> MixGrad {
        MixGrad {
            prior: self.prior.zero_grad(),
            matched: self.matched.zero_grad(),
        }
    }

    fn forward(&self, f: &Act, a: Attention) -> (MixTape, Act) {
        let col = &mut Vec::new();
        let d = f.c;
        let prior = self.prior.forward(f, col);
        let mut modulated = prior.out.clone();
        if let Some((scale, shift)) = &a.film {
            for px in modulated.data.chunks_exact_mut(d) {
                for ((v, s), t) in px.iter_mut().zip(scale).zip(shift) {
                    *v += *v * s + t;
                }
            }
        }
        let cat = concat(&concat(f, &a.att), &a.evidence);
        let matched = self.matched.forward(&cat, col);
        let mut x = Act::zeros(f.h, f.w, d);
        for (((xp, pp), mp), &w) in x
            .data
            .chunks_exact_mut(d)
            .zip(modulated.data.chunks_exact(d))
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

    fn backward(&self, t: &MixTape, f: &Act, dx: &Act, g: &mut MixGrad) -> MixGradOut {
        let col = &mut Vec::new();
        let d = f.c;
        let mut dnull = vec![0.0f32; f.pixels()];
        let mut dmod = Act::zeros(f.h, f.w, d);
        let mut dmatched = Act::zeros(f.h, f.w, d);
        for (p, &w) in t.a.null_weight.iter().enumerate() {
            let r = p * d..(p + 1) * d;
            let (gx, pm, mm) = (
                &dx.data[r.clone()],
                &t.modulated.data[r.clone()],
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
            att: datt.data,
            evidence: dev.data,
            null_weight: dnull,
            film,
        }
    }

    fn register(&self, grads: &mut GradientsParams, net: &PrefMatchNet, g: &MixGrad, dev: &Device) {
        register_unit(grads, &net.prior, &self.prior, &g.prior, dev);
        register_unit(grads, &net.matched, &self.matched, &g.matched, dev);
    }
}

/// The decoder ([`PrefMatchNet::decode`]).
struct Decoder {
    up1: ConvT2,
    dec1: Unit,
    up0: ConvT2,
    dec0: Unit,
    head: Conv,
}

struct DecTape {
    x: Act,
    c1: Act,
    d1: UnitOut,
    c0: Act,
    d0: UnitOut,
}

#[derive(Clone)]
struct DecGrad {
    up1: ConvGrad,
    dec1: UnitGrad,
    up0: ConvGrad,
    dec0: UnitGrad,
    head: ConvGrad,
}

impl DecGrad {
    fn add(&mut self, o: &DecGrad) {
        self.up1.add(&o.up1);
        self.dec1.add(&o.dec1);
        self.up0.add(&o.up0);
        self.dec0.add(&o.dec0);
        self.head.add(&o.head);
    }
}

impl Decoder {
    fn of(net: &PrefMatchNet) -> Result<Decoder> {
        Ok(Decoder {
            up1: convt_of(&net.up1)?,
            dec1: Unit::of(&net.dec1)?,
            up0: convt_of(&net.up0)?,
            dec0: Unit::of(&net.dec0)?,
            head: conv_of(&net.head)?,
        })
    }

    fn zero_grad(&self) -> DecGrad {
        DecGrad {
            up1: self.up1.zero_grad(),
            dec1: self.dec1.zero_grad(),
            up0: self.up0.zero_grad(),
            dec0: self.dec0.zero_grad(),
            head: self.head.zero_grad(),
        }
    }

    /// Logits `[H, W, 1]` from the mixed features, the encoder's `S1` and the RGB BEV.
    fn forward(&self, x: Act, s1: &Act, rgb: &Act) -> (DecTape, Act) {
        let scratch = &mut Vec::new();
        let c1 = concat(&self.up1.forward(&x, scratch), s1);
        let d1 = self.dec1.forward(&c1, scratch);
        let c0 = concat(&self.up0.forward(&d1.out, scratch), rgb);
        let d0 = self.dec0.forward(&c0, scratch);
        let logits = self.head.forward(&d0.out, scratch);
        (DecTape { x, c1, d1, c0, d0 }, logits)
    }

    /// The gradients of the mixed features and of `S1`, accumulating the parameters'.
    fn backward(&self, t: &DecTape, dlogits: &Act, g: &mut DecGrad) -> (Act, Act) {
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

    fn register(&self, grads: &mut GradientsParams, net: &PrefMatchNet, g: &DecGrad, dev: &Device) {
        let convt = |grads: &mut GradientsParams, m: &ConvTranspose2d, w: &ConvT2, g: &ConvGrad| {
            register(grads, &m.weight, w.weight_to_burn(&g.w), dev);
            if let Some(b) = &m.bias {
                register(grads, b, g.b.clone(), dev);
            }
        };
        convt(grads, &net.up1, &self.up1, &g.up1);
        register_unit(grads, &net.dec1, &self.dec1, &g.dec1, dev);
        convt(grads, &net.up0, &self.up0, &g.up0);
        register_unit(grads, &net.dec0, &self.dec0, &g.dec0, dev);
        register_conv(grads, &net.head, &self.head, &g.head, dev);
    }
}

/// `f` over `items` in parallel groups of `group`, each group summing into its own gradient
/// accumulator; the groups' accumulators are then added in order (a fixed summation order
/// whatever the threads).
fn grouped<T, O, G>(
    items: &[T],
    group: usize,
    zero: impl Fn() -> G + Sync,
    f: impl Fn(&T, &mut G) -> O + Sync,
    add: impl Fn(&mut G, &G),
) -> (Vec<O>, G)
where
    T: Sync,
    O: Send,
    G: Send,
{
    let parts: Vec<(Vec<O>, G)> = items
        .par_chunks(group.max(1))
        .map(|chunk| {
            let mut g = zero();
            let outs = chunk.iter().map(|it| f(it, &mut g)).collect();
            (outs, g)
        })
        .collect();
    let mut total = zero();
    let mut outs = Vec::with_capacity(items.len());
    for (o, g) in parts {
        add(&mut total, &g);
        outs.extend(o);
    }
    (outs, total)
}

/// How a training step computes its gradients.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GradPath {
    /// This module's encoder and decoder for the match network (burn for the paper U-Net,
    /// which it does not cover).
    #[default]
    Fast,
    /// burn's autodiff for the whole network: the reference.
    Burn,
}

/// The loss and every parameter's gradient of one training step of `model` on `input`, by
/// `path`; `loss_fn` maps the network's output (`[B, 1, H, W]` logits) to the scalar loss.
pub fn gradients(
    model: &PacerModel,
    input: &ModelInput,
    path: GradPath,
    loss_fn: impl FnOnce(Tensor<4>) -> Tensor<1>,
) -> Result<(Tensor<1>, GradientsParams)> {
    match (model, path) {
        (PacerModel::Match(net), GradPath::Fast) => match_gradients(net, input, loss_fn),
        _ => {
            let loss = loss_fn(model.forward(input));
            let grads = GradientsParams::from_grads(loss.backward(), model);
            Ok((loss, grads))
        }
    }
}

impl GradPath {
    /// Whether this is the default (serde's `skip_serializing_if`).
    pub fn is_default(&self) -> bool {
        *self == GradPath::default()
    }
}

/// The loss and every parameter's gradient of one training step of `net` on `input`, with the
/// encoder and decoder run by this module; `loss_fn` maps the network's output (the masked
/// logits, `[B, 1, H, W]`, as [`PrefMatchNet::forward`] returns them) to the scalar loss.
///
/// `input` lives on an autodiff device. The result equals burn's
/// `GradientsParams::from_grads(loss_fn(net.forward(..)).backward(), net)` up to float
/// rounding (the tests hold it to 1e-4 of each parameter's largest gradient).
pub fn match_gradients(
    net: &PrefMatchNet,
    input: &ModelInput,
    loss_fn: impl FnOnce(Tensor<4>) -> Tensor<1>,
) -> Result<(Tensor<1>, GradientsParams)> {
    let dev = input.bev.device();
    let inner = dev.clone().inner();
    let [b, _, h, w] = input.bev.dims();
    let [_, p, _, _, ph, pw] = input.context.dims();
    let t = 2 * p;
    let enc = Encoder::of(&net.enc)?;
    let cross = Cross::of(net)?;
    let mix = Mix::of(net)?;
    let dec = Decoder::of(net)?;

    // 1. Encoder forward on the BEVs and the patches.
    let bev = values(input.bev.clone())?;
    let ctx = values(input.context.clone())?;
    let bev_in: Vec<Act> = bev
        .chunks_exact(3 * h * w)
        .map(|x| Act::from_chw(x, 3, h, w))
        .collect();
    let patch_in: Vec<Act> = ctx
        .chunks_exact(3 * ph * pw)
        .map(|x| Act::from_chw(x, 3, ph, pw))
        .collect();
    let bev_tapes: Vec<EncTape> = bev_in.into_par_iter().map(|x| enc.forward(x)).collect();
    let patch_tapes: Vec<EncTape> = patch_in.into_par_iter().map(|x| enc.forward(x)).collect();
    let d = enc.smooth.conv.co;
    let (h4, w4) = (bev_tapes[0].smooth.out.h, bev_tapes[0].smooth.out.w);
    let emb_vals: Vec<f32> = patch_tapes
        .iter()
        .flat_map(|t| {
            let n = t.smooth.out.pixels() as f32;
            let mut m = vec![0.0f32; d];
            for px in t.smooth.out.data.chunks_exact(d) {
                add_into(&mut m, px);
            }
            m.into_iter().map(move |v| v / n)
        })
        .collect();

    // 2. burn's token stage on the patch embeddings (a leaf).
    let emb_leaf =
        Tensor::<3>::from_data(TensorData::new(emb_vals, [b, t, d]), &dev).require_grad();
    let patches = input.context.clone().reshape([b * t, 3, ph, pw]);
    let tk = net.context_tokens(
        input.bev.clone(),
        emb_leaf.clone(),
        patches,
        input.pair_mask.clone(),
    );
    let n = h4 * w4;
    let t1 = t + 1;
    let keys = values(tk.keys.clone())?;
    let vals = values(tk.values.clone())?;
    let temperature = values(tk.temperature.clone())?;
    let colour_scale = values(tk.colour_scale.clone())?;
    let dist = values(tk.dist.clone())?;
    let key_bias = values(tk.key_bias.clone())?;
    let film = match &tk.film {
        Some((scale, shift)) => Some((values(scale.clone())?, values(shift.clone())?)),
        None => None,
    };
    let per_sample: Vec<SampleTokens> = (0..b)
        .map(|i| SampleTokens {
            keys: keys[i * t1 * d..(i + 1) * t1 * d].to_vec(),
            values: vals[i * t1 * d..(i + 1) * t1 * d].to_vec(),
            dist: dist[i * n * t1..(i + 1) * n * t1].to_vec(),
            key_bias: key_bias[i * t1..(i + 1) * t1].to_vec(),
            film: film.as_ref().map(|(sc, sh)| {
                (
                    sc[i * d..(i + 1) * d].to_vec(),
                    sh[i * d..(i + 1) * d].to_vec(),
                )
            }),
        })
        .collect();

    // 3. Cross-attention, mix and decoder forward; the loss in burn.
    let heads_in: Vec<(&SampleTokens, &EncTape)> = per_sample.iter().zip(&bev_tapes).collect();
    let decoded: Vec<(CrossTape, MixTape, DecTape, Act)> = heads_in
        .into_par_iter()
        .map(|(tk, tape)| {
            let f = &tape.smooth.out;
            let (ct, a) = cross.forward(f, tk, &temperature, &colour_scale);
            let (mt, x) = mix.forward(f, a);
            let (dt, logits) = dec.forward(x, &tape.s1.out, &tape.x);
            (ct, mt, dt, logits)
        })
        .collect();
    let logit_vals: Vec<f32> = decoded
        .iter()
        .flat_map(|(_, _, _, l)| l.data.iter().copied())
        .collect();
    let logits_leaf =
        Tensor::<4>::from_data(TensorData::new(logit_vals, [b, 1, h, w]), &dev).require_grad();
    let loss = loss_fn(logits_leaf.clone() * input.mask.clone());
    let dlogits = match logits_leaf.grad(&loss.backward()) {
        Some(g) => values(g)?,
        None => vec![0.0; b * h * w],
    };

    // 4. Decoder, mix and cross-attention backward, then the token stage's vector-Jacobian
    //    product.
    type Acc = (CrossGrad, MixGrad, DecGrad);
    let back_items: Vec<_> = decoded
        .iter()
        .zip(&bev_tapes)
        .zip(&per_sample)
        .zip(dlogits.chunks_exact(h * w))
        .map(|((((ct, mt, dt, _), et), tk), g)| (ct, mt, dt, et, tk, g))
        .collect();
    let (back, (cross_grad, mix_grad, dec_grad)) = grouped(
        &back_items,
        BEV_GROUP,
        || -> Acc { (cross.zero_grad(), mix.zero_grad(), dec.zero_grad()) },
        |&(ct, mt, dt, et, tk, g), (cg, mg, dg)| {
            let dlogits = Act {
                h,
                w,
                c: 1,
                data: g.to_vec(),
            };
            let (dx, ds1) = dec.backward(dt, &dlogits, dg);
            let f = &et.smooth.out;
            let m = mix.backward(mt, f, &dx, mg);
            let mut c = cross.backward(ct, tk, &temperature, &m, cg);
            add_into(&mut c.df.data, &m.df.data);
            (c, m.film, ds1)
        },
        |(ca, ma, da), (cb, mb, db)| {
            ca.add(cb);
            ma.prior.add(&mb.prior);
            ma.matched.add(&mb.matched);
            da.add(db);
        },
    );
    let t3 = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [b, t1, d]), &dev);
    let t1h = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [net.heads]), &dev);
    let flat = |pick: &dyn Fn(&CrossGradOut) -> &[f32]| -> Vec<f32> {
        back.iter()
            .flat_map(|(c, _, _)| pick(c).iter().copied())
            .collect()
    };
    let sum_heads = |pick: &dyn Fn(&CrossGradOut) -> &[f32]| -> Vec<f32> {
        let mut out = vec![0.0f32; net.heads];
        for (c, _, _) in &back {
            add_into(&mut out, pick(c));
        }
        out
    };
    let mut vjp = (tk.keys * t3(flat(&|c| &c.keys))).sum()
        + (tk.values * t3(flat(&|c| &c.values))).sum()
        + (tk.temperature * t1h(sum_heads(&|c| &c.temperature))).sum()
        + (tk.colour_scale * t1h(sum_heads(&|c| &c.colour_scale))).sum();
    if let Some((scale, shift)) = tk.film {
        let (mut dsc, mut dsh) = (Vec::with_capacity(b * d), Vec::with_capacity(b * d));
        for (_, f, _) in &back {
            let (a, c) = f.as_ref().expect("film gradients with a film");
            dsc.extend_from_slice(a);
            dsh.extend_from_slice(c);
        }
        let t4 = |v: Vec<f32>| Tensor::<4>::from_data(TensorData::new(v, [b, d, 1, 1]), &dev);
        vjp = vjp + (scale * t4(dsc)).sum() + (shift * t4(dsh)).sum();
    }
    let mut grads2 = vjp.backward();
    let demb = match emb_leaf.grad(&grads2) {
        Some(g) => values(g)?,
        None => vec![0.0; b * t * d],
    };
    let mut grads = GradientsParams::from_module(&mut grads2, net);

    // 5. Encoder backward: BEVs (F and the decoder's skip), then patches (the pooled mean).
    let bev_items: Vec<(&EncTape, &Act, &Act)> = bev_tapes
        .iter()
        .zip(&back)
        .map(|(tape, (c, _, ds1))| (tape, &c.df, ds1))
        .collect();
    let (_, mut enc_grad) = grouped(
        &bev_items,
        BEV_GROUP,
        || enc.zero_grad(),
        |&(tape, df, ds1), acc| enc.backward(tape, df.clone(), Some(ds1), acc),
        EncGrad::add,
    );
    let patch_items: Vec<(&EncTape, &[f32])> =
        patch_tapes.iter().zip(demb.chunks_exact(d)).collect();
    let (_, patch_grad) = grouped(
        &patch_items,
        PATCH_GROUP,
        || enc.zero_grad(),
        |(tape, g), acc| {
            let out = &tape.smooth.out;
            let n = out.pixels() as f32;
            let per: Vec<f32> = g.iter().map(|v| v / n).collect();
            let mut df = Act::zeros(out.h, out.w, d);
            for px in df.data.chunks_exact_mut(d) {
                px.copy_from_slice(&per);
            }
            enc.backward(tape, df, None, acc)
        },
        EncGrad::add,
    );
    enc_grad.add(&patch_grad);
    enc.register(&mut grads, &net.enc, &enc_grad, &inner);
    cross.register(&mut grads, net, &cross_grad, &inner);
    mix.register(&mut grads, net, &mix_grad, &inner);
    dec.register(&mut grads, net, &dec_grad, &inner);
    Ok((loss, grads))
}

#[cfg(test)]
mod tests;
