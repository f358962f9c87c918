//! `match`: [`PrefMatchNet`], a context-matching costmap network (ours; not in the paper).
//!
//! The paper's network squeezes the whole context into one vector and the whole BEV into
//! another, so it must learn *which* BEV regions a context patch refers to through a global
//! bottleneck, and it takes a fixed number of pairs in a fixed order. PrefMatchNet instead
//! embeds BEV pixels and context patches with **one shared appearance encoder** and lets every
//! BEV location **attend** to the context's patches, so it can read "this region looks like the
//! less-preferred patch of pair k". Attention without positional encoding over a masked token set
//! makes it invariant to the order of the pairs and lets one batch mix 1..8 (or more) pairs.
//!
//! # Design and shapes
//!
//! `B` batch, `P` pair slots, `(H, W)` BEV size, `(h, w)` patch size (all multiples of 8),
//! `c` = `enc_width`, `d` = `embed_dim`, `N = H/4 * W/4` BEV locations, `T = 2P + 1` tokens.
//!
//! 1. **Appearance encoder** `E` (shared): three stride-2 stages of
//!    `Conv3x3 -> ChannelNorm -> ReLU` units: one unit of `c` channels at 1/2 resolution, two
//!    of `2c` at 1/4 and two of `4c` at 1/8 (the 1/2 stage is kept to one unit because
//!    convolutions over many pixels and few channels dominate the CPU cost), then an FPN
//!    merge: `1x1(4c -> d)` upsampled x2 (nearest) plus `1x1(2c -> d)`, smoothed by one more
//!    unit. `E(bev)` gives `F: [B, d, H/4, W/4]` and the 1/2-resolution
//!    stage `S1: [B, c, H/2, W/2]` (a decoder skip). The norm is per pixel over channels
//!    ([`crate::blocks::ChannelNorm`]), not batch norm, so padding patches cannot change real
//!    samples through batch statistics and a terrain is normalised alike in a patch and in a BEV.
//! 2. **Patch tokens**: the `2P` patches of each sample, `[B*P*2, 3, h, w]`, go through the same
//!    `E`; their `F` is averaged over space: appearance `e: [B, 2P, d]`. Each token adds a learned
//!    **side embedding** (`preferred` / `less preferred`, `[2, d]`), then `token_layers`
//!    pre-norm set-attention layers (self-attention + MLP over the `2P` tokens, padding masked,
//!    no positional encoding) let a terrain that appears in several pairs gather its standing
//!    across them (e.g. preferred in one pair, less preferred in another): `t: [B, 2P, d]`.
//! 3. **Cross-attention** (`heads` heads, softmax over the `T` tokens): queries
//!    `q = Wm LN(F)` per BEV location `[B, N, d]`; keys from appearance only, `k = Wm LN(e)`
//!    with the *same* `LN` and `Wm` as the queries; values `v = Wv t` (appearance + side +
//!    cross-pair context). A learned **null token** (own key and value) is appended and never
//!    masked; padding tokens get a `-1e9` bias. The score of location `i` and token `j` in
//!    head `h` is
//!    `tau_h q_i.k_j / sqrt(d/heads) - beta_h |c_i - c_j|^2` with learned `tau_h` (starts
//!    at 1) and `beta_h` (starts at 30); `c_i` holds the per-channel mean and standard
//!    deviation of BEV cell `i` (4x4 pixels), `c_j` the same statistics averaged over the
//!    patch's 4x4 cells (distance 0 for the null token). This colour term is what makes the
//!    network learn to read the context at all: at initialisation the learned features barely
//!    tell two terrains apart, attention is nearly uniform, the output hardly depends on the
//!    pair order and nothing is learned from it. On `examples/context_toy.rs` (two of six
//!    noisy colours per BEV, one pair in random order) the loss sat at `ln 2` for 1500 steps
//!    without it; with it, held-out accuracy is 100% after 400 steps of batch 8. The learned
//!    features refine the match (texture) once it works; terrains that differ in neither
//!    colour nor roughness get no such head start.
//!    Outputs: `A = Wo(attn v): [B, d, H/4, W/4]`; the **side evidence**
//!    `s: [B, heads, H/4, W/4]`, per head the attention mass on less-preferred minus
//!    preferred patches (a direct "how costly does this look" signal); and `a0: [B, 1, H/4, W/4]`,
//!    the attention mass on the null token (mean over heads).
//! 4. **Prior path and fallback**: `prior = U(F)` (a 3x3 unit) sees only the BEV;
//!    `matched = U'(cat[F, A, s])` (a pointwise unit: the match is per pixel, and `F` already
//!    carries the neighbourhood) sees the match. They mix as
//!    `a0 * prior + (1 - a0) * matched`: where no context patch matches (the paper's
//!    uninformative-context case) attention falls on the null token and the output is the
//!    learned realistic prior.
//!    With `context_prior` the prior's features are first scaled and shifted per channel by
//!    a linear map of the mean preferred and mean less-preferred token (zero-initialised):
//!    without it a terrain no patch matches keeps its realistic cost under an inverted
//!    context, which is where the benchmark's inverted rows lose most.
//! 5. **Decoder**: `UpConv 2x2 (d -> c_dec)`, concat `S1`, unit `-> c_dec` at 1/2 resolution;
//!    `UpConv 2x2 (c_dec -> c_dec/2)`, concat the RGB BEV itself (sharp terrain boundaries),
//!    a pointwise (1x1) unit `-> c_dec/2` at full resolution (a 3x3 one there cost as much as
//!    the whole encoder); `1x1 -> 1` logits, times the mask: `[B, 1, H, W]`.
//!
//! # Ties
//!
//! Only strict pairs ("top preferred to bottom") are represented: the side table has two rows.
//! A pair the user marks as equal should be left out of the context (pair mask 0); a third side
//! row for "equal" is the natural extension if the data ever carries ties.

use burn::module::Param;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, softmax};
use burn::tensor::Distribution;
use serde::{Deserialize, Serialize};

use crate::blocks::{conv1x1, up2x2, up2x2_params, ConvNormAct, NORM_EPS};
use crate::error::{ModelError, Result};

/// Additive attention bias of a padding token: far enough below any score that its softmax
/// weight underflows to exactly zero in f32.
const MASKED: f32 = -1e9;

/// Initial weight `beta` of the squared RGB distance in the cross-attention scores: a colour
/// difference of 0.1 on every channel (distance^2 0.03) then costs about one unit of score.
const COLOUR_SCALE_INIT: f32 = 30.0;

/// Name of the module that `context_prior` adds (its tensors are what a warm start from a
/// network without it may lack).
pub(crate) const CONTEXT_PRIOR_TENSORS: &str = "prior_film";

/// Hyper-parameters of [`PrefMatchNet`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MatchConfig {
    /// Channels `c` of the encoder's first stage (then `2c`, `4c`).
    pub enc_width: usize,
    /// Embedding width `d` shared by pixels and patches.
    pub embed_dim: usize,
    /// Attention heads; must divide `embed_dim`.
    pub heads: usize,
    /// Set-attention layers over the context tokens (0 = none).
    pub token_layers: usize,
    /// Decoder channels at 1/2 resolution (half of it at full resolution); even, >= 2.
    pub dec_width: usize,
    /// Let the context modulate the prior path too ([`PrefMatchNet`], step 4): a per-channel
    /// scale and shift of the prior's features from the mean preferred and mean
    /// less-preferred token, zero-initialised so a warm start begins at the old network.
    /// Without it a terrain that no context patch matches gets the BEV-only prior, which is
    /// the realistic ordering's cost even when the context's pairs are all inverted.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub context_prior: bool,
}

impl Default for MatchConfig {
    fn default() -> Self {
        MatchConfig {
            enc_width: 16,
            embed_dim: 32,
            heads: 4,
            token_layers: 1,
            dec_width: 16,
            context_prior: false,
        }
    }
}

fn cna(c_in: usize, c_out: usize) -> usize {
    ConvNormAct::params(c_in, c_out)
}

fn linear(a: usize, b: usize) -> usize {
    a * b + b
}

impl MatchConfig {
    /// The narrowest widths that exercise every part (tests, examples).
    pub fn tiny() -> Self {
        MatchConfig {
            enc_width: 4,
            embed_dim: 8,
            heads: 2,
            token_layers: 1,
            dec_width: 4,
            context_prior: false,
        }
    }

    /// Checks that every width is usable.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("enc_width", self.enc_width),
            ("embed_dim", self.embed_dim),
            ("heads", self.heads),
        ] {
            if v == 0 {
                return Err(ModelError::Config(format!("match: {name} must be >= 1")));
            }
        }
        if !self.embed_dim.is_multiple_of(self.heads) {
            return Err(ModelError::Config(format!(
                "match: heads {} does not divide embed_dim {}",
                self.heads, self.embed_dim
            )));
        }
        if self.dec_width < 2 || !self.dec_width.is_multiple_of(2) {
            return Err(ModelError::Config(format!(
                "match: dec_width {} must be even and >= 2",
                self.dec_width
            )));
        }
        Ok(())
    }

    /// Number of trainable parameters, from the formulas.
    pub fn param_count(&self) -> usize {
        let (c, d, dw) = (self.enc_width, self.embed_dim, self.dec_width);
        let encoder = cna(3, c)
            + cna(c, 2 * c)
            + cna(2 * c, 2 * c)
            + cna(2 * c, 4 * c)
            + cna(4 * c, 4 * c)
            + linear(2 * c, d)
            + linear(4 * c, d)
            + cna(d, d);
        let token_layer = 4 * d + 4 * linear(d, d) + linear(d, 2 * d) + linear(2 * d, d);
        let attention = 2 * d + 3 * linear(d, d) + 2 * d;
        let heads =
            cna(d, d) + ConvNormAct::pointwise_params(2 * d + self.heads, d) + 2 * self.heads;
        let decoder = up2x2_params(d, dw)
            + cna(dw + c, dw)
            + up2x2_params(dw, dw / 2)
            + ConvNormAct::pointwise_params(dw / 2 + 3, dw / 2)
            + dw / 2
            + 1;
        let film = if self.context_prior {
            linear(2 * d, 2 * d)
        } else {
            0
        };
        encoder + 2 * d + self.token_layers * token_layer + attention + heads + decoder + film
    }

    /// Builds the network.
    pub fn init(&self, dev: &Device) -> Result<PrefMatchNet> {
        self.validate()?;
        let (c, d, dw) = (self.enc_width, self.embed_dim, self.dec_width);
        let ln = |n| LayerNormConfig::new(n).with_epsilon(NORM_EPS).init(dev);
        // Unit-variance side and null vectors: they must stand out from the start against
        // layer-normed appearance features of the same scale.
        let normal = Distribution::Normal(0.0, 1.0);
        Ok(PrefMatchNet {
            enc: AppearanceEncoder {
                s1: ConvNormAct::new(3, c, 2, dev),
                s2a: ConvNormAct::new(c, 2 * c, 2, dev),
                s2b: ConvNormAct::new(2 * c, 2 * c, 1, dev),
                s3a: ConvNormAct::new(2 * c, 4 * c, 2, dev),
                s3b: ConvNormAct::new(4 * c, 4 * c, 1, dev),
                lat2: conv1x1(2 * c, d, dev),
                lat3: conv1x1(4 * c, d, dev),
                smooth: ConvNormAct::new(d, d, 1, dev),
            },
            side: Param::from_tensor(Tensor::random([2, d], normal, dev)),
            tokens: (0..self.token_layers)
                .map(|_| TokenLayer {
                    ln1: ln(d),
                    q: LinearConfig::new(d, d).init(dev),
                    k: LinearConfig::new(d, d).init(dev),
                    v: LinearConfig::new(d, d).init(dev),
                    o: LinearConfig::new(d, d).init(dev),
                    ln2: ln(d),
                    ff1: LinearConfig::new(d, 2 * d).init(dev),
                    ff2: LinearConfig::new(2 * d, d).init(dev),
                })
                .collect(),
            match_norm: ln(d),
            match_proj: LinearConfig::new(d, d).init(dev),
            value_proj: LinearConfig::new(d, d).init(dev),
            out_proj: LinearConfig::new(d, d).init(dev),
            null_key: Param::from_tensor(Tensor::random([d], normal, dev)),
            null_value: Param::from_tensor(Tensor::random([d], normal, dev)),
            prior: ConvNormAct::new(d, d, 1, dev),
            prior_film: self.context_prior.then(|| {
                LinearConfig::new(2 * d, 2 * d)
                    .with_initializer(burn::nn::Initializer::Zeros)
                    .init(dev)
            }),
            matched: ConvNormAct::pointwise(2 * d + self.heads, d, dev),
            log_temperature: Param::from_tensor(Tensor::zeros([self.heads], dev)),
            log_colour_scale: Param::from_tensor(Tensor::full(
                [self.heads],
                COLOUR_SCALE_INIT.ln(),
                dev,
            )),
            up1: up2x2(d, dw, dev),
            dec1: ConvNormAct::new(dw + c, dw, 1, dev),
            up0: up2x2(dw, dw / 2, dev),
            dec0: ConvNormAct::pointwise(dw / 2 + 3, dw / 2, dev),
            head: conv1x1(dw / 2, 1, dev),
            heads: self.heads,
        })
    }
}

/// The shared pixel / patch encoder: three stride-2 stages and an FPN merge at 1/4 resolution.
#[derive(Module, Debug)]
pub(crate) struct AppearanceEncoder {
    pub(crate) s1: ConvNormAct,
    pub(crate) s2a: ConvNormAct,
    pub(crate) s2b: ConvNormAct,
    pub(crate) s3a: ConvNormAct,
    pub(crate) s3b: ConvNormAct,
    pub(crate) lat2: Conv2d,
    pub(crate) lat3: Conv2d,
    pub(crate) smooth: ConvNormAct,
}

/// Nearest-neighbour x2 upsampling.
fn upsample2(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    x.reshape([b, c, h, 1, w, 1])
        .expand([b, c, h, 2, w, 2])
        .reshape([b, c, 2 * h, 2 * w])
}

impl AppearanceEncoder {
    /// # Shapes
    /// - `x`: `[B, 3, H, W]`, `H` and `W` multiples of 8
    /// - output: (`F`: `[B, d, H/4, W/4]`, `S1`: `[B, c, H/2, W/2]`)
    fn forward(&self, x: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
        let s1 = self.s1.forward(x); // [B, c, H/2, W/2]
        let s2 = self.s2b.forward(self.s2a.forward(s1.clone())); // [B, 2c, H/4, W/4]
        let s3 = self.s3b.forward(self.s3a.forward(s2.clone())); // [B, 4c, H/8, W/8]
        let merged = upsample2(self.lat3.forward(s3)) + self.lat2.forward(s2); // [B, d, H/4, W/4]
        (self.smooth.forward(merged), s1)
    }
}

/// Per 4x4 cell: the mean of each colour channel and its standard deviation in the cell.
///
/// # Shapes
/// - `x`: `[B, 3, H, W]`, `H` and `W` multiples of 4
/// - output: `[B, 6, H/4, W/4]` (means, then standard deviations)
fn colour_stats(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    let cells = x.reshape([b, c, h / 4, 4, w / 4, 4]);
    let mean = cells.clone().mean_dim(5).mean_dim(3); // [B, 3, H/4, 1, W/4, 1]
                                                      // Two-pass variance: E[x^2] - E[x]^2 cancels to noise on flat cells.
    let var = (cells - mean.clone()).square().mean_dim(5).mean_dim(3);
    let std = var.sqrt();
    Tensor::cat(vec![mean, std], 1).reshape([b, 2 * c, h / 4, w / 4])
}

/// Multi-head scaled dot-product attention with an additive bias on the scores.
///
/// # Shapes
/// - `q`: `[B, N, d]`, `k`: `[B, T, d]`, `v`: `[B, T, d]`
/// - `bias`: broadcastable to `[B, heads, N, T]` (e.g. `[B, 1, 1, T]` for a key mask)
/// - `temperature`: `[heads]`, multiplies the scaled dot products
/// - output: (`[B, N, d]`, attention weights `[B, heads, N, T]`)
fn attend(
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    bias: Tensor<4>,
    heads: usize,
    temperature: Option<Tensor<1>>,
) -> (Tensor<3>, Tensor<4>) {
    let [b, n, d] = q.dims();
    let [_, t, _] = k.dims();
    let dh = d / heads;
    let split = |x: Tensor<3>, len| x.reshape([b, len, heads, dh]).swap_dims(1, 2); // [B, h, len, dh]
    let (q, k, v) = (split(q, n), split(k, t), split(v, t));
    let mut scores = q
        .matmul(k.swap_dims(2, 3))
        .mul_scalar(1.0 / (dh as f64).sqrt()); // [B, h, N, T]
    if let Some(temp) = temperature {
        scores = scores * temp.reshape([1, heads, 1, 1]);
    }
    let weights = softmax(scores + bias, 3);
    let out = weights.clone().matmul(v).swap_dims(1, 2).reshape([b, n, d]); // [B, N, d]
    (out, weights)
}

/// One pre-norm set-attention layer over the context tokens.
#[derive(Module, Debug)]
struct TokenLayer {
    ln1: LayerNorm,
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    ln2: LayerNorm,
    ff1: Linear,
    ff2: Linear,
}

impl TokenLayer {
    /// # Shapes
    /// - `t`: `[B, T, d]`, `bias`: `[B, T]` (0 real, [`MASKED`] padding)
    /// - output: `[B, T, d]`
    fn forward(&self, t: Tensor<3>, bias: Tensor<2>, heads: usize) -> Tensor<3> {
        let [b, t_len, _] = t.dims();
        let x = self.ln1.forward(t.clone());
        let (a, _) = attend(
            self.q.forward(x.clone()),
            self.k.forward(x.clone()),
            self.v.forward(x),
            bias.reshape([b, 1, 1, t_len]),
            heads,
            None,
        );
        let t = t + self.o.forward(a);
        let x = self
            .ff2
            .forward(relu(self.ff1.forward(self.ln2.forward(t.clone()))));
        t + x
    }
}

/// The context-matching network; built by [`MatchConfig::init`]. See the module docs.
#[derive(Module, Debug)]
pub struct PrefMatchNet {
    pub(crate) enc: AppearanceEncoder,
    /// Row 0: preferred side, row 1: less-preferred side. `[2, d]`.
    side: Param<Tensor<2>>,
    tokens: Vec<TokenLayer>,
    pub(crate) match_norm: LayerNorm,
    pub(crate) match_proj: Linear,
    value_proj: Linear,
    pub(crate) out_proj: Linear,
    null_key: Param<Tensor<1>>,
    null_value: Param<Tensor<1>>,
    pub(crate) prior: ConvNormAct,
    /// Context modulation of the prior (`MatchConfig::context_prior`): `[mean preferred token,
    /// mean other token] -> [scale - 1, shift]` per channel.
    prior_film: Option<Linear>,
    pub(crate) matched: ConvNormAct,
    /// Per-head log of the cross-attention temperature (multiplies the scaled scores).
    log_temperature: Param<Tensor<1>>,
    /// Per-head log of `beta`, the weight of the colour-distance term of the scores.
    log_colour_scale: Param<Tensor<1>>,
    pub(crate) up1: ConvTranspose2d,
    pub(crate) dec1: ConvNormAct,
    pub(crate) up0: ConvTranspose2d,
    pub(crate) dec0: ConvNormAct,
    pub(crate) head: Conv2d,
    pub(crate) heads: usize,
}

/// What the context gives the cross-attention ([`PrefMatchNet::context_tokens`]).
#[derive(Debug, Clone)]
pub(crate) struct Tokens {
    /// `[B, T, d]` keys, the null token's last (`T = 2P + 1`).
    pub keys: Tensor<3>,
    /// `[B, T, d]` values, the null token's last.
    pub values: Tensor<3>,
    /// `[heads]`: multiplies the scaled dot products.
    pub temperature: Tensor<1>,
    /// `[heads]`: `beta`, the weight of the colour distance.
    pub colour_scale: Tensor<1>,
    /// `[B, N, T]` colour distance of each BEV cell to each patch (0 for the null token); a
    /// function of the inputs only.
    pub dist: Tensor<3>,
    /// `[B, T]`: 0 for real tokens, `MASKED` for padding.
    pub key_bias: Tensor<2>,
    /// With `context_prior`: the prior's per-channel `(scale - 1, shift)`, `[B, d, 1, 1]` each.
    pub film: Option<(Tensor<4>, Tensor<4>)>,
}

/// What the cross-attention gives the prior and matched paths ([`PrefMatchNet::mix`]).
#[derive(Debug, Clone)]
pub(crate) struct Attended {
    /// `[B, d, H/4, W/4]`: the attended values after the output projection.
    pub att: Tensor<4>,
    /// `[B, heads, H/4, W/4]`: the side evidence.
    pub evidence: Tensor<4>,
    /// `[B, 1, H/4, W/4]`: the attention mass on the null token.
    pub null_weight: Tensor<4>,
    /// With `context_prior`: the prior's per-channel `(scale - 1, shift)`, `[B, d, 1, 1]` each.
    pub film: Option<(Tensor<4>, Tensor<4>)>,
    /// `[B, heads, H/4 * W/4, T]`: the attention weights (the null token's last).
    pub weights: Tensor<4>,
}

/// What [`PrefMatchNet::forward_parts`] returns besides the logits.
#[derive(Debug, Clone)]
pub struct MatchOutput {
    /// `[B, 1, H, W]` cost logits, zero where the mask is zero.
    pub logits: Tensor<4>,
    /// `[B, 1, H/4, W/4]` attention mass on the null token: 1 = "no context patch looks like
    /// this", where the output is the BEV-only prior.
    pub null_weight: Tensor<4>,
    /// `[B, heads, H/4 * W/4, T]` cross-attention weights, `T = 2P + 1` tokens in (pair, side)
    /// order and the null token last (what the pairs readout reads, [`crate::readout`]).
    pub attention: Tensor<4>,
}

impl PrefMatchNet {
    /// Cost logits of every BEV pixel, zero where `mask` is zero.
    ///
    /// # Shapes
    /// - `bev`: `[B, 3, H, W]`, `mask`: `[B, 1, H, W]` (`H`, `W` multiples of 8)
    /// - `context`: `[B, P, 2, 3, h, w]` (side 0 preferred; `h`, `w` multiples of 8)
    /// - `pair_mask`: `[B, P]`, 1 real / 0 padding, at least one real pair per sample
    /// - output: `[B, 1, H, W]`
    pub fn forward(
        &self,
        bev: Tensor<4>,
        mask: Tensor<4>,
        context: Tensor<6>,
        pair_mask: Tensor<2>,
    ) -> Tensor<4> {
        self.forward_parts(bev, mask, context, pair_mask).logits
    }

    /// [`Self::forward`], also returning the null-token attention map (for diagnostics).
    ///
    /// # Shapes
    /// As [`Self::forward`]; see [`MatchOutput`].
    pub fn forward_parts(
        &self,
        bev: Tensor<4>,
        mask: Tensor<4>,
        context: Tensor<6>,
        pair_mask: Tensor<2>,
    ) -> MatchOutput {
        let [b, p, _, _, ph, pw] = context.dims();
        let (f, s1) = self.enc.forward(bev.clone()); // [B, d, H/4, W/4], [B, c, H/2, W/2]
        let d = f.dims()[1];
        let patches = context.reshape([b * 2 * p, 3, ph, pw]);
        let (fp, _) = self.enc.forward(patches.clone()); // [B*2P, d, h/4, w/4]
        let emb = fp.mean_dim(3).mean_dim(2).reshape([b, 2 * p, d]); // [B, 2P, d], order (pair, side)
        let tk = self.context_tokens(bev.clone(), emb, patches, pair_mask);
        let a = self.cross_attend(f.clone(), tk);
        let null_weight = a.null_weight.clone();
        let attention = a.weights.clone();
        let x = self.mix(f, a);
        MatchOutput {
            logits: self.decode(x, s1, bev) * mask, // [B, 1, H, W]
            null_weight,
            attention,
        }
    }

    /// Step 2 of the module docs and what step 3 needs from the context: the keys and values
    /// (the null token's last), the per-head temperature and colour weight, the colour
    /// distances and the key mask (the part the training path of [`crate::fastgrad`] leaves to
    /// burn).
    ///
    /// # Shapes
    /// - `bev`: `[B, 3, H, W]`, `emb`: `[B, 2P, d]`, `patches`: `[B*2P, 3, h, w]`,
    ///   `pair_mask`: `[B, P]`
    pub(crate) fn context_tokens(
        &self,
        bev: Tensor<4>,
        emb: Tensor<3>,
        patches: Tensor<4>,
        pair_mask: Tensor<2>,
    ) -> Tokens {
        let [b, p] = pair_mask.dims();
        let dev = bev.device();
        let [_, _, d] = emb.dims();
        let [_, _, hb, wb] = bev.dims();
        let n = (hb / 4) * (wb / 4);
        let t = 2 * p;

        let patch_stats = colour_stats(patches)
            .mean_dim(3)
            .mean_dim(2)
            .reshape([b, t, 6]); // [B, 2P, 6]
        let token_mask = pair_mask
            .clone()
            .reshape([b, p, 1])
            .expand([b, p, 2])
            .reshape([b, t]);
        let token_bias = token_mask.sub_scalar(1.0).mul_scalar(-MASKED); // 0 real, MASKED padding
        let side = self
            .side
            .val()
            .reshape([1, 1, 2, d])
            .expand([b, p, 2, d])
            .reshape([b, t, d]);
        let mut tokens = emb.clone() + side; // [B, 2P, d]
        for layer in &self.tokens {
            tokens = layer.forward(tokens, token_bias.clone(), self.heads);
        }

        let keys = self.match_proj.forward(self.match_norm.forward(emb)); // [B, 2P, d]
        let film = self.prior_film.as_ref().map(|film| {
            // Mean preferred and mean less-preferred token over the real pairs.
            let real = pair_mask.clone().reshape([b, p, 1, 1]);
            let count = pair_mask
                .clone()
                .sum_dim(1)
                .clamp_min(1.0)
                .reshape([b, 1, 1]);
            let sides = (tokens.clone().reshape([b, p, 2, d]) * real)
                .sum_dim(1)
                .reshape([b, 2, d])
                / count;
            let v = film.forward(sides.reshape([b, 2 * d])); // [B, 2d]
            (
                v.clone().narrow(1, 0, d).reshape([b, d, 1, 1]),
                v.narrow(1, d, d).reshape([b, d, 1, 1]),
            )
        });
        let values = self.value_proj.forward(tokens); // [B, 2P, d]
        let null_k = self.null_key.val().reshape([1, 1, d]).expand([b, 1, d]);
        let null_v = self.null_value.val().reshape([1, 1, d]).expand([b, 1, d]);
        let keys = Tensor::cat(vec![keys, null_k], 1); // [B, T, d]
        let values = Tensor::cat(vec![values, null_v], 1); // [B, T, d]
        let key_bias = Tensor::cat(vec![token_bias, Tensor::zeros([b, 1], &dev)], 1); // [B, T]

        // Colour prior on the scores: -beta * |stats of the 4x4 cell - stats of the patch|^2
        // (0 for the null token), stats = per-channel mean and 4x4-cell standard deviation.
        // Learned features start out nearly blind to colour, and a matcher that cannot tell the
        // patches apart gets no gradient to learn to; this term makes the first match right
        // wherever colour or roughness differ, and beta is learned.
        let cell = colour_stats(bev).reshape([b, 6, n]).swap_dims(1, 2); // [B, N, 6]
                                                                         // The direct difference, not |a|^2 + |b|^2 - 2ab, which cancels badly in f32.
        let diff = cell.reshape([b, n, 1, 6]) - patch_stats.reshape([b, 1, t, 6]); // [B, N, 2P, 6]
        let dist = diff.square().sum_dim(3).reshape([b, n, t]); // [B, N, 2P]
        let dist = Tensor::cat(vec![dist, Tensor::zeros([b, n, 1], &dev)], 2); // [B, N, T]
        Tokens {
            keys,
            values,
            // exp keeps both positive; the temperature starts at 1.
            temperature: self.log_temperature.val().exp(),
            colour_scale: self.log_colour_scale.val().exp(),
            dist,
            key_bias,
            film,
        }
    }

    /// Step 3 of the module docs: every BEV location attends to the context's tokens.
    ///
    /// # Shapes
    /// - `f`: `[B, d, H/4, W/4]`; `tk` from [`Self::context_tokens`] on the same batch
    pub(crate) fn cross_attend(&self, f: Tensor<4>, tk: Tokens) -> Attended {
        let [b, d, h4, w4] = f.dims();
        let dev = f.device();
        let n = h4 * w4;
        let t = tk.key_bias.dims()[1] - 1;
        let p = t / 2;
        let beta = tk.colour_scale.reshape([1, self.heads, 1, 1]);
        let bias =
            tk.dist.reshape([b, 1, n, t + 1]).neg() * beta + tk.key_bias.reshape([b, 1, 1, t + 1]); // [B, heads, N, T]

        let pixels = f.reshape([b, d, n]).swap_dims(1, 2); // [B, N, d]
        let queries = self.match_proj.forward(self.match_norm.forward(pixels)); // [B, N, d]
        let (att, weights) = attend(
            queries,
            tk.keys,
            tk.values,
            bias,
            self.heads,
            Some(tk.temperature),
        ); // [B, N, d]
           // Side evidence per head: attention mass on less-preferred minus preferred patches.
        let signs = Tensor::<1>::from_data(TensorData::new(vec![-1.0f32, 1.0], [2]), &dev)
            .reshape([1, 1, 2])
            .expand([b, p, 2])
            .reshape([b, t]);
        let signs = Tensor::cat(vec![signs, Tensor::zeros([b, 1], &dev)], 1); // [B, T]
        let evidence = weights
            .clone()
            .matmul(
                signs
                    .reshape([b, 1, t + 1, 1])
                    .expand([b, self.heads, t + 1, 1]),
            )
            .reshape([b, self.heads, h4, w4]); // [B, heads, H/4, W/4]
        let att = self
            .out_proj
            .forward(att)
            .swap_dims(1, 2)
            .reshape([b, d, h4, w4]);
        let null_weight = weights
            .clone()
            .narrow(3, t, 1) // [B, heads, N, 1]
            .mean_dim(1)
            .reshape([b, 1, h4, w4]);

        Attended {
            att,
            evidence,
            null_weight,
            film: tk.film,
            weights,
        }
    }

    /// Step 4 of the module docs: the prior path, the matched path and their mix by the null
    /// weight, `[B, d, H/4, W/4]`.
    pub(crate) fn mix(&self, f: Tensor<4>, a: Attended) -> Tensor<4> {
        let mut prior = self.prior.forward(f.clone()); // [B, d, H/4, W/4]
        if let Some((scale, shift)) = a.film {
            prior = prior.clone() + prior * scale + shift;
        }
        let matched = self
            .matched
            .forward(Tensor::cat(vec![f, a.att, a.evidence], 1)); // [B, d, H/4, W/4]
        prior * a.null_weight.clone() + matched * a.null_weight.neg().add_scalar(1.0)
    }

    /// Step 5 of the module docs, without the mask: logits `[B, 1, H, W]` from the mixed
    /// features `x: [B, d, H/4, W/4]`, the encoder's `s1: [B, c, H/2, W/2]` and the BEV.
    pub(crate) fn decode(&self, x: Tensor<4>, s1: Tensor<4>, bev: Tensor<4>) -> Tensor<4> {
        let x = self
            .dec1
            .forward(Tensor::cat(vec![self.up1.forward(x), s1], 1)); // [B, c_dec, H/2, W/2]
        let x = self
            .dec0
            .forward(Tensor::cat(vec![self.up0.forward(x), bev], 1)); // [B, c_dec/2, H, W]
        self.head.forward(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_param_count_matches_built_network() {
        let dev = Device::flex();
        for cfg in [
            MatchConfig::default(),
            MatchConfig {
                enc_width: 4,
                embed_dim: 8,
                heads: 2,
                token_layers: 2,
                dec_width: 6,
                context_prior: false,
            },
            MatchConfig {
                token_layers: 0,
                ..MatchConfig::default()
            },
            MatchConfig {
                context_prior: true,
                ..MatchConfig::default()
            },
        ] {
            let net = cfg.init(&dev).unwrap();
            assert_eq!(net.num_params(), cfg.param_count(), "{cfg:?}");
        }
    }

    /// Random tensor of `shape` in [0, 1).
    fn rand<const D: usize>(shape: [usize; D], dev: &Device) -> Tensor<D> {
        Tensor::random(shape, Distribution::Uniform(0.0, 1.0), dev)
    }

    #[test]
    fn context_prior_starts_as_identity_and_reads_only_real_pairs_in_any_order() {
        let dev = Device::flex();
        dev.seed(7);
        // Not `tiny`'s 2 full-resolution channels: a channel norm over two channels maps every
        // pixel to +-1, which hides most of what the prior path does from the logits, and with
        // some weight draws (the device's random stream is shared with the tests beside this
        // one) the modulation then moved them by only 1e-5.
        let cfg = MatchConfig {
            dec_width: 8,
            ..MatchConfig::tiny()
        };
        let plain = cfg.init(&dev).unwrap();
        let (bev, mask) = (
            rand([1, 3, 32, 32], &dev),
            Tensor::ones([1, 1, 32, 32], &dev),
        );
        let context = rand([1, 3, 2, 3, 16, 16], &dev);
        let pair_mask =
            Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 1.0, 0.0], [1, 3]), &dev);
        let out = |net: &PrefMatchNet, ctx: Tensor<6>| -> Vec<f32> {
            net.forward(bev.clone(), mask.clone(), ctx, pair_mask.clone())
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        let base = out(&plain, context.clone());

        // Zero-initialised modulation: the same logits as the network without it.
        let mut film = plain.clone();
        film.prior_film = Some(
            LinearConfig::new(16, 16)
                .with_initializer(burn::nn::Initializer::Zeros)
                .init(&dev),
        );
        assert_eq!(out(&film, context.clone()), base);

        // With random weights the output moves, but not with the padding slot's patches nor
        // with the order of the real pairs.
        film.prior_film = Some(LinearConfig::new(16, 16).init(&dev));
        let moved = out(&film, context.clone());
        let diff = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max)
        };
        let scale = base.iter().fold(0.0f32, |m, x| m.max(x.abs()));
        assert!(
            diff(&moved, &base) > 1e-4,
            "moved {} base max {}",
            diff(&moved, &base),
            scale
        );
        let padded = Tensor::cat(
            vec![
                context.clone().narrow(1, 0, 2),
                rand([1, 1, 2, 3, 16, 16], &dev),
            ],
            1,
        );
        assert!(diff(&out(&film, padded), &moved) < 1e-5);
        let swapped = Tensor::cat(
            vec![
                context.clone().narrow(1, 1, 1),
                context.clone().narrow(1, 0, 1),
                context.narrow(1, 2, 1),
            ],
            1,
        );
        assert!(diff(&out(&film, swapped), &moved) < 1e-5);
    }

    #[test]
    fn bad_configs_are_rejected() {
        for cfg in [
            MatchConfig {
                heads: 5,
                ..MatchConfig::default()
            },
            MatchConfig {
                dec_width: 7,
                ..MatchConfig::default()
            },
            MatchConfig {
                enc_width: 0,
                ..MatchConfig::default()
            },
        ] {
            assert!(matches!(cfg.validate(), Err(ModelError::Config(_))));
        }
    }

    #[test]
    fn upsample2_repeats_each_pixel() {
        let dev = Device::flex();
        let x = Tensor::<4>::from_data(
            TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [1, 1, 2, 2]),
            &dev,
        );
        let y: Vec<f32> = upsample2(x).into_data().try_to_vec::<f32>().unwrap();
        let want = [
            1., 1., 2., 2., 1., 1., 2., 2., 3., 3., 4., 4., 3., 3., 4., 4.,
        ];
        assert_eq!(y, want);
    }
}
