//! `fastgrad`: the training path's own forward and backward of [`PrefMatchNet`]'s
//! convolutional parts, with burn kept for the rest and as the reference.
//!
//! burn's flex backend runs a training step op by op: every op allocates its output, a
//! convolution is lowered through layout copies, and a channel norm is eight elementwise
//! passes. For this network that made a step 2-3x slower than eager PyTorch (issue #15). Every
//! convolution (the encoder, the prior and matched paths, the decoder: nearly all the FLOPs)
//! therefore runs here on channels-last activations with fused kernels (`ops`), while the
//! tokens and the cross-attention ([`PrefMatchNet::attend_context`]) and the loss stay in
//! burn's autodiff. The pieces meet at a few tensors:
//!
//! 1. own encoder forward on the BEVs and the patches -> `F` and the pooled patch embeddings,
//!    which enter burn as leaves that require gradients;
//! 2. burn's attention stage -> the attended values, the side evidence, the null weight (and
//!    the prior's modulation), read back;
//! 3. own mix ([`PrefMatchNet::mix`]) and decoder forward -> logits, which enter burn as a
//!    leaf; `loss.backward()` gives the logits' gradient;
//! 4. own decoder and mix backward -> the gradients of the attention stage's outputs; that
//!    stage's vector-Jacobian product is `backward` of `sum(output * gradient)` over them,
//!    which gives its parameters' gradients and those of the two leaves;
//! 5. own encoder backward from them (and from the mix's and the decoder's share of `F` and
//!    `S1`).
//!
//! The parameters' gradients are returned as one [`GradientsParams`], so burn's optimizer,
//! gradient clipping and checkpoints are used exactly as before. Samples run in parallel in
//! fixed groups whose partial gradients are summed in order, so a step's result does not
//! depend on the number of threads.

mod ops;

use burn::module::Param;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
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
use ops::{norm_relu_backward, norm_relu_forward, NormCache};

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
        let cache = norm_relu_forward(&mut out, &self.gamma, &self.beta);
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
        norm_relu_backward(
            &o.cache,
            &self.gamma,
            &self.beta,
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

/// Channels-first batch `[n, c, h, w]` from per-sample activations.
fn batch_chw(acts: &[&Act]) -> Vec<f32> {
    let per = acts.first().map_or(0, |a| a.data.len());
    let mut out = vec![0.0; acts.len() * per];
    for (a, dst) in acts.iter().zip(out.chunks_exact_mut(per.max(1))) {
        a.write_chw(dst);
    }
    out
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
    let f_vals = batch_chw(&bev_tapes.iter().map(|t| &t.smooth.out).collect::<Vec<_>>());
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

    // 2. burn's attention stage on leaves.
    let f_leaf =
        Tensor::<4>::from_data(TensorData::new(f_vals, [b, d, h4, w4]), &dev).require_grad();
    let emb_leaf =
        Tensor::<3>::from_data(TensorData::new(emb_vals, [b, t, d]), &dev).require_grad();
    let patches = input.context.clone().reshape([b * t, 3, ph, pw]);
    let attended = net.attend_context(
        input.bev.clone(),
        f_leaf.clone(),
        emb_leaf.clone(),
        patches,
        input.pair_mask.clone(),
    );
    let heads = attended.evidence.dims()[1];
    let n = h4 * w4;
    let att = values(attended.att.clone())?;
    let evidence = values(attended.evidence.clone())?;
    let null_weight = values(attended.null_weight.clone())?;
    let film = match &attended.film {
        Some((scale, shift)) => Some((values(scale.clone())?, values(shift.clone())?)),
        None => None,
    };
    let per_sample: Vec<Attention> = (0..b)
        .map(|i| Attention {
            att: Act::from_chw(&att[i * d * n..(i + 1) * d * n], d, h4, w4),
            evidence: Act::from_chw(&evidence[i * heads * n..(i + 1) * heads * n], heads, h4, w4),
            null_weight: null_weight[i * n..(i + 1) * n].to_vec(),
            film: film.as_ref().map(|(sc, sh)| {
                (
                    sc[i * d..(i + 1) * d].to_vec(),
                    sh[i * d..(i + 1) * d].to_vec(),
                )
            }),
        })
        .collect();

    // 3. Mix and decoder forward, loss in burn.
    let heads_in: Vec<(Attention, &EncTape)> = per_sample.into_iter().zip(&bev_tapes).collect();
    let decoded: Vec<(MixTape, DecTape, Act)> = heads_in
        .into_par_iter()
        .map(|(a, tape)| {
            let (mt, x) = mix.forward(&tape.smooth.out, a);
            let (dt, logits) = dec.forward(x, &tape.s1.out, &tape.x);
            (mt, dt, logits)
        })
        .collect();
    let logit_vals: Vec<f32> = decoded
        .iter()
        .flat_map(|(_, _, l)| l.data.clone())
        .collect();
    let logits_leaf =
        Tensor::<4>::from_data(TensorData::new(logit_vals, [b, 1, h, w]), &dev).require_grad();
    let loss = loss_fn(logits_leaf.clone() * input.mask.clone());
    let dlogits = match logits_leaf.grad(&loss.backward()) {
        Some(g) => values(g)?,
        None => vec![0.0; b * h * w],
    };

    // 4. Decoder and mix backward, then the attention stage's vector-Jacobian product.
    let back_items: Vec<(&MixTape, &DecTape, &EncTape, &[f32])> = decoded
        .iter()
        .zip(&bev_tapes)
        .zip(dlogits.chunks_exact(h * w))
        .map(|(((mt, dt, _), et), g)| (mt, dt, et, g))
        .collect();
    let (back, (mix_grad, dec_grad)) = grouped(
        &back_items,
        BEV_GROUP,
        || (mix.zero_grad(), dec.zero_grad()),
        |&(mt, dt, et, g), (mg, dg)| {
            let dlogits = Act {
                h,
                w,
                c: 1,
                data: g.to_vec(),
            };
            let (dx, ds1) = dec.backward(dt, &dlogits, dg);
            (mix.backward(mt, &et.smooth.out, &dx, mg), ds1)
        },
        |(ma, da), (mb, db)| {
            ma.prior.add(&mb.prior);
            ma.matched.add(&mb.matched);
            da.add(db);
        },
    );
    let gather = |pick: &dyn Fn(&MixGradOut) -> Vec<f32>, c: usize| -> Vec<f32> {
        let mut out = vec![0.0; b * c * n];
        for ((m, _), dst) in back.iter().zip(out.chunks_exact_mut(c * n)) {
            Act {
                h: h4,
                w: w4,
                c,
                data: pick(m),
            }
            .write_chw(dst);
        }
        out
    };
    let tensor4 =
        |v: Vec<f32>, shape: [usize; 4]| Tensor::<4>::from_data(TensorData::new(v, shape), &dev);
    let datt = tensor4(gather(&|m| m.att.clone(), d), [b, d, h4, w4]);
    let devid = tensor4(gather(&|m| m.evidence.clone(), heads), [b, heads, h4, w4]);
    let dnull = tensor4(
        back.iter()
            .flat_map(|(m, _)| m.null_weight.clone())
            .collect(),
        [b, 1, h4, w4],
    );
    let mut vjp = (attended.att * datt).sum()
        + (attended.evidence * devid).sum()
        + (attended.null_weight * dnull).sum();
    if let Some((scale, shift)) = attended.film {
        let (mut dsc, mut dsh) = (Vec::with_capacity(b * d), Vec::with_capacity(b * d));
        for (m, _) in &back {
            let (a, c) = m.film.as_ref().expect("film gradients with a film");
            dsc.extend_from_slice(a);
            dsh.extend_from_slice(c);
        }
        vjp = vjp
            + (scale * tensor4(dsc, [b, d, 1, 1])).sum()
            + (shift * tensor4(dsh, [b, d, 1, 1])).sum();
    }
    let mut grads2 = vjp.backward();
    let mut df = match f_leaf.grad(&grads2) {
        Some(g) => values(g)?,
        None => vec![0.0; b * d * n],
    };
    add_into(&mut df, &gather(&|m| m.df.data.clone(), d));
    let demb = match emb_leaf.grad(&grads2) {
        Some(g) => values(g)?,
        None => vec![0.0; b * t * d],
    };
    let mut grads = GradientsParams::from_module(&mut grads2, net);

    // 5. Encoder backward: BEVs (F and the decoder's skip), then patches (the pooled mean).
    let bev_items: Vec<(&EncTape, Act, &Act)> = bev_tapes
        .iter()
        .zip(df.chunks_exact(d * h4 * w4))
        .zip(&back)
        .map(|((tape, g), (_, ds1))| (tape, Act::from_chw(g, d, h4, w4), ds1))
        .collect();
    let (_, mut enc_grad) = grouped(
        &bev_items,
        BEV_GROUP,
        || enc.zero_grad(),
        |(tape, df, ds1), acc| enc.backward(tape, df.clone(), Some(ds1), acc),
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
    mix.register(&mut grads, net, &mix_grad, &inner);
    dec.register(&mut grads, net, &dec_grad, &inner);
    Ok((loss, grads))
}

#[cfg(test)]
mod tests;
