//! [`crate::PacerUnet`] for inference: batch norm folded into the convolutions, ReLU fused,
//! the BEV encoder run once per BEV whatever the number of contexts, and the context encoder
//! plus the context half of the first FC layer cached per context.

use super::conv::{linear, maxpool2, spatial_mean, Conv, Pool, Post, UpConv};
use super::Source;
use crate::blocks::NORM_EPS;
use crate::error::{ModelError, Result};
use crate::unet::{CtxPool, Fusion, UnetConfig};

/// `(Conv3x3 -> BatchNorm -> ReLU) x 2` with each batch norm folded into its convolution.
struct Block {
    c1: Conv,
    c2: Conv,
}

fn folded_conv(src: &mut dyn Source, conv: &str, bn: &str, ci: usize, co: usize) -> Result<Conv> {
    let shape = [co, ci, 3, 3];
    let w = src.get(&format!("{conv}.weight"), &shape)?;
    let mut c = Conv::from_burn(&w, &shape, None, 1).with_winograd();
    let gamma = src.get(&format!("{bn}.gamma"), &[co])?;
    let beta = src.get(&format!("{bn}.beta"), &[co])?;
    let mean = src.get(&format!("{bn}.running_mean"), &[co])?;
    let var = src.get(&format!("{bn}.running_var"), &[co])?;
    let scale: Vec<f32> = gamma
        .iter()
        .zip(&var)
        .map(|(g, v)| g / (v + NORM_EPS as f32).sqrt())
        .collect();
    let shift: Vec<f32> = beta
        .iter()
        .zip(&mean)
        .zip(&scale)
        .map(|((b, m), s)| b - m * s)
        .collect();
    c.fold_affine(&scale, &shift);
    Ok(c)
}

impl Block {
    fn load(src: &mut dyn Source, name: &str, ci: usize, co: usize) -> Result<Self> {
        Ok(Block {
            c1: folded_conv(
                src,
                &format!("{name}.conv1"),
                &format!("{name}.bn1"),
                ci,
                co,
            )?,
            c2: folded_conv(
                src,
                &format!("{name}.conv2"),
                &format!("{name}.bn2"),
                co,
                co,
            )?,
        })
    }

    fn forward(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        out: &mut [f32],
        pool: &mut Pool,
        threads: usize,
    ) {
        let mut t = pool.take(h * w * self.c1.co);
        self.c1.forward(x, h, w, &mut t, Post::Relu, threads);
        self.c2.forward(&t, h, w, out, Post::Relu, threads);
        pool.give([t]);
    }
}

/// A context encoded for the U-Net: the context vector through the context half of `fc1`,
/// plus `fc1`'s bias.
#[derive(Debug, Clone)]
pub(crate) struct UnetContext {
    fc1_partial: Vec<f32>,
}

/// The fast U-Net.
pub(crate) struct FastUnet {
    cfg: UnetConfig,
    enc: Vec<Block>,
    ctx: Vec<Block>,
    /// `fc1` rows for the BEV vector `[wD, fc]`, for the context vector `[ctx_out, fc]`, bias.
    fc1_bev: Vec<f32>,
    fc1_ctx: Vec<f32>,
    fc1_b: Vec<f32>,
    fc2_w: Vec<f32>,
    fc2_b: Vec<f32>,
    up: Vec<UpConv>,
    dec: Vec<Block>,
    /// Per decoder block, the FiLM layer's weights `[wD, 2 w_i]` and bias; empty without.
    film: Vec<(Vec<f32>, Vec<f32>)>,
    head_w: Vec<f32>,
    head_b: f32,
}

impl FastUnet {
    pub fn new(cfg: &UnetConfig, src: &mut dyn Source) -> Result<Self> {
        cfg.validate()?;
        let width = |i: usize| cfg.base_width << i;
        let d = cfg.depth;
        let mut enc = Vec::new();
        let mut ci = 3;
        for i in 0..=d {
            enc.push(Block::load(src, &format!("enc.{i}"), ci, width(i))?);
            ci = width(i);
        }
        let mut ctx = Vec::new();
        let mut ci = 3 * cfg.n_pairs;
        for k in 0..cfg.ctx_depth {
            ctx.push(Block::load(
                src,
                &format!("ctx.{k}"),
                ci,
                cfg.ctx_width << k,
            )?);
            ci = cfg.ctx_width << k;
        }
        let bott = width(d);
        let fc1_w = src.get("fc1.weight", &[bott + cfg.ctx_out(), cfg.fc_dim])?;
        let fc1_b = src.get("fc1.bias", &[cfg.fc_dim])?;
        let fc2_w = src.get("fc2.weight", &[cfg.fc_dim, bott])?;
        let fc2_b = src.get("fc2.bias", &[bott])?;
        let (fc1_bev, fc1_ctx) = fc1_w.split_at(bott * cfg.fc_dim);
        let mut up = Vec::new();
        let mut dec = Vec::new();
        let mut film = Vec::new();
        let mut up_in = match cfg.fusion {
            Fusion::Concat => 2 * bott,
            Fusion::Add => bott,
        };
        for (j, i) in (0..d).rev().enumerate() {
            let shape = [up_in, width(i), 2, 2];
            let w = src.get(&format!("up.{j}.weight"), &shape)?;
            let b = src.get(&format!("up.{j}.bias"), &[width(i)])?;
            up.push(UpConv::from_burn(&w, &shape, &b));
            dec.push(Block::load(
                src,
                &format!("dec.{j}"),
                2 * width(i),
                width(i),
            )?);
            if cfg.film {
                film.push((
                    src.get(&format!("film.{j}.weight"), &[bott, 2 * width(i)])?,
                    src.get(&format!("film.{j}.bias"), &[2 * width(i)])?,
                ));
            }
            up_in = width(i);
        }
        let head_w = src.get("head.weight", &[1, width(0), 1, 1])?;
        let head_b = src.get("head.bias", &[1])?[0];
        Ok(FastUnet {
            cfg: cfg.clone(),
            enc,
            ctx,
            fc1_bev: fc1_bev.to_vec(),
            fc1_ctx: fc1_ctx.to_vec(),
            fc1_b,
            fc2_w,
            fc2_b,
            up,
            dec,
            film,
            head_w,
            head_b,
        })
    }

    /// Packs the pairs as the paper does (padding pairs and missing ones zero), runs the
    /// context encoder and the context half of `fc1`.
    pub fn encode_context(
        &self,
        pairs: &[f32],
        mask: &[f32],
        ph: usize,
        pw: usize,
        threads: usize,
    ) -> Result<UnetContext> {
        let n = self.cfg.n_pairs;
        let p = mask.len();
        if p > n {
            return Err(ModelError::Input(format!(
                "{p} pair slots, this unet takes n = {n}"
            )));
        }
        let mult = 1 << (self.cfg.ctx_depth - 1);
        let (h, w) = (2 * ph, pw);
        if !h.is_multiple_of(mult) || !w.is_multiple_of(mult) {
            return Err(ModelError::Input(format!(
                "patches {pw} x {ph} (width x height): unet needs a context of sides multiple of {mult} ({w} x {h} here)"
            )));
        }
        if self.cfg.ctx_pool == CtxPool::Halves && !ph.is_multiple_of(mult) {
            return Err(ModelError::Input(format!(
                "patches {pw} x {ph} (width x height): this unet pools each patch apart and \
                 needs patch sides that are multiples of {mult}"
            )));
        }
        let c = 3 * n;
        let plane = ph * pw;
        let mut x = vec![0.0f32; h * w * c];
        for k in 0..p {
            if mask[k] == 0.0 {
                continue;
            }
            for side in 0..2 {
                for ch in 0..3 {
                    let src = &pairs[((k * 2 + side) * 3 + ch) * plane..][..plane];
                    for (q, v) in src.iter().enumerate() {
                        let (y, xx) = (side * ph + q / pw, q % pw);
                        x[(y * w + xx) * c + 3 * k + ch] = v * mask[k];
                    }
                }
            }
        }
        let mut pool = Pool::default();
        let (mut hh, mut ww, mut cc) = (h, w, c);
        for (k, block) in self.ctx.iter().enumerate() {
            if k > 0 {
                let mut pooled = pool.take((hh / 2) * (ww / 2) * cc);
                maxpool2(&x, hh, ww, cc, &mut pooled, threads);
                pool.give([std::mem::replace(&mut x, pooled)]);
                hh /= 2;
                ww /= 2;
            }
            let mut y = pool.take(hh * ww * block.c2.co);
            block.forward(&x, hh, ww, &mut y, &mut pool, threads);
            pool.give([std::mem::replace(&mut x, y)]);
            cc = block.c2.co;
        }
        let v = match self.cfg.ctx_pool {
            CtxPool::Global => spatial_mean(&x[..hh * ww * cc], cc),
            CtxPool::Halves => {
                // Rows are outermost (HWC), so the top half is the first hh/2 rows.
                let half = hh / 2 * ww * cc;
                let mut v = spatial_mean(&x[..half], cc);
                v.extend(spatial_mean(&x[half..2 * half], cc));
                v
            }
        };
        Ok(UnetContext {
            fc1_partial: linear(&v, &self.fc1_ctx, &self.fc1_b),
        })
    }

    /// Logits of one BEV (`[3, h, w]`) under each context into `out` (`[n_ctx, h, w]`).
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        bev: &[f32],
        mask: &[f32],
        h: usize,
        w: usize,
        contexts: &[&UnetContext],
        out: &mut [f32],
        pool: &mut Pool,
        threads: usize,
    ) -> Result<()> {
        let depth = self.cfg.depth;
        let mult = 1 << depth;
        if !h.is_multiple_of(mult) || !w.is_multiple_of(mult) {
            return Err(ModelError::Input(format!(
                "BEV {w} x {h} (width x height): unet needs sides that are multiples of {mult}"
            )));
        }
        let plane = h * w;
        let mut x = pool.take(plane * 3);
        for p in 0..plane {
            for ch in 0..3 {
                x[p * 3 + ch] = bev[ch * plane + p];
            }
        }
        // Encoder, once for all contexts.
        let mut skips = Vec::with_capacity(depth);
        let (mut hh, mut ww) = (h, w);
        for (i, block) in self.enc.iter().enumerate() {
            let co = block.c2.co;
            let mut y = pool.take(hh * ww * co);
            block.forward(&x, hh, ww, &mut y, pool, threads);
            pool.give([std::mem::replace(&mut x, y)]);
            if i < depth {
                let mut pooled = pool.take((hh / 2) * (ww / 2) * co);
                maxpool2(&x, hh, ww, co, &mut pooled, threads);
                skips.push(std::mem::replace(&mut x, pooled));
                hh /= 2;
                ww /= 2;
            }
        }
        let bott = self.cfg.base_width << depth;
        let bev_vec = spatial_mean(&x, bott);
        let bev_fc1 = linear(&bev_vec, &self.fc1_bev, &vec![0.0; self.cfg.fc_dim]);
        let (hd, wd) = (hh, ww);
        for (ci, ctx) in contexts.iter().enumerate() {
            let z: Vec<f32> = bev_fc1
                .iter()
                .zip(&ctx.fc1_partial)
                .map(|(a, b)| (a + b).max(0.0))
                .collect();
            let z: Vec<f32> = linear(&z, &self.fc2_w, &self.fc2_b)
                .iter()
                .map(|v| v.max(0.0))
                .collect();
            let mut u = match self.cfg.fusion {
                Fusion::Concat => {
                    let mut u = pool.take(hd * wd * 2 * bott);
                    for (dst, src) in u.chunks_exact_mut(2 * bott).zip(x.chunks_exact(bott)) {
                        dst[..bott].copy_from_slice(src);
                        dst[bott..].copy_from_slice(&z);
                    }
                    u
                }
                Fusion::Add => {
                    let mut u = pool.take(hd * wd * bott);
                    for (dst, src) in u.chunks_exact_mut(bott).zip(x.chunks_exact(bott)) {
                        for ((d, s), zv) in dst.iter_mut().zip(src).zip(&z) {
                            *d = s + zv;
                        }
                    }
                    u
                }
            };
            let (mut hh, mut ww) = (hd, wd);
            for (j, ((up, block), skip)) in self
                .up
                .iter()
                .zip(&self.dec)
                .zip(skips.iter().rev())
                .enumerate()
            {
                let co = up.co;
                let (h2, w2) = (2 * hh, 2 * ww);
                let mut cat = pool.take(h2 * w2 * 2 * co);
                let mut tmp = pool.take(hh * ww * 4 * co);
                up.forward(&u, hh, ww, &mut tmp, &mut cat, 2 * co, 0, threads);
                for (dst, src) in cat.chunks_exact_mut(2 * co).zip(skip.chunks_exact(co)) {
                    dst[co..].copy_from_slice(src);
                }
                let mut y = pool.take(h2 * w2 * co);
                block.forward(&cat, h2, w2, &mut y, pool, threads);
                if let Some((fw, fb)) = self.film.get(j) {
                    let gb = linear(&z, fw, fb);
                    let (gamma, beta) = gb.split_at(co);
                    for px in y.chunks_exact_mut(co) {
                        for ((v, g), b) in px.iter_mut().zip(gamma).zip(beta) {
                            *v = *v * (g + 1.0) + b;
                        }
                    }
                }
                pool.give([cat, tmp, std::mem::replace(&mut u, y)]);
                hh = h2;
                ww = w2;
            }
            let c0 = self.cfg.base_width;
            let logits = &mut out[ci * plane..(ci + 1) * plane];
            for (p, (l, px)) in logits.iter_mut().zip(u.chunks_exact(c0)).enumerate() {
                let v: f32 =
                    px.iter().zip(&self.head_w).map(|(a, b)| a * b).sum::<f32>() + self.head_b;
                *l = v * mask[p];
            }
            pool.give([u]);
        }
        pool.give(skips);
        pool.give([x]);
        Ok(())
    }
}
