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

mod bridge;
mod ops;
mod segments;

use burn::optim::GradientsParams;
use burn::prelude::*;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};
use crate::fast::conv::spatial_mean;
use crate::input::ModelInput;
use crate::matchnet::PrefMatchNet;
use crate::model::PacerModel;
use bridge::values;
use ops::{add_into, Act};
use segments::{
    Cross, CrossGrad, CrossGradOut, CrossTape, DecGrad, DecTape, Decoder, EncGrad, EncTape,
    Encoder, Mix, MixGrad, MixTape, SampleTokens,
};

/// BEV samples per group of the parallel passes (and so per partial gradient).
const BEV_GROUP: usize = 1;
/// Patch samples per group: patches are small, so a group of them is one worker's task.
const PATCH_GROUP: usize = 8;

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

impl GradPath {
    /// Its name in `train.toml` and in `pacer bench`'s figures.
    pub fn name(self) -> &'static str {
        match self {
            GradPath::Fast => "fast",
            GradPath::Burn => "burn",
        }
    }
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

/// The loss and every parameter's gradient of one training step of a match network whose
/// loss also reads the cross-attention: `loss_fn` maps (logits `[B, 1, H, W]`, attention
/// weights `[B, heads, H/4 * W/4, T]`, as [`PrefMatchNet::forward_parts`] returns them) to
/// the scalar loss. burn's autodiff computes it all: this module's backward does not cover
/// the attention weights as an output. Other networks have no such attention and are refused.
pub fn gradients_with_attention(
    model: &PacerModel,
    input: &ModelInput,
    loss_fn: impl FnOnce(Tensor<4>, Tensor<4>) -> Tensor<1>,
) -> Result<(Tensor<1>, GradientsParams)> {
    let PacerModel::Match(net) = model else {
        return Err(ModelError::Input(
            "an attention loss needs the match network's cross-attention".into(),
        ));
    };
    let out = net.forward_parts(
        input.bev.clone(),
        input.mask.clone(),
        input.context.clone(),
        input.pair_mask.clone(),
    );
    let loss = loss_fn(out.logits, out.attention);
    let grads = GradientsParams::from_grads(loss.backward(), model);
    Ok((loss, grads))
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
    if b == 0 || p == 0 {
        return Err(ModelError::Input(format!(
            "training step on {b} samples of {p} pairs"
        )));
    }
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
        .flat_map(|t| spatial_mean(&t.smooth.out.data, d))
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
            keys: &keys[i * t1 * d..(i + 1) * t1 * d],
            values: &vals[i * t1 * d..(i + 1) * t1 * d],
            dist: &dist[i * n * t1..(i + 1) * n * t1],
            key_bias: &key_bias[i * t1..(i + 1) * t1],
            film: film
                .as_ref()
                .map(|(sc, sh)| (&sc[i * d..(i + 1) * d], &sh[i * d..(i + 1) * d])),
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
