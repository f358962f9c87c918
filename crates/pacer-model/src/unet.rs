//! `unet`: the paper's network (section IV-B, Fig. 2) with the topology of the authors' release.
//!
//! Two encoders and one decoder (`D` = `depth`, `K` = `ctx_depth`, `n` pairs):
//!
//! ```text
//! BEV encoder   x_0 = Block(3 -> w_0)(bev)                           [B, w_0, H, W]
//!               x_i = Block(w_{i-1} -> w_i)(pool(x_{i-1})), i = 1..=D  [B, w_i, H/2^i, W/2^i]
//!               g   = GlobalAvgPool(x_D)                             [B, w_D]
//! ctx encoder   y_0 = Block(3n -> c_0)(context)                      [B, c_0, 2h, w]
//!               y_k = Block(c_{k-1} -> c_k)(pool(y_{k-1})), k < K
//!               v   = GlobalAvgPool(y_{K-1})                         [B, c_{K-1}]
//! fusion        z   = ReLU(FC(fc_dim -> w_D)(ReLU(FC(-> fc_dim)(cat[g, v]))))   [B, w_D]
//!               u   = cat[x_D, broadcast(z)]   (Concat)              [B, 2 w_D, H/2^D, W/2^D]
//!                   | x_D + broadcast(z)       (Add)                 [B, w_D, H/2^D, W/2^D]
//! decoder       u   = Block(2w_i -> w_i)(cat[UpConv(u), x_i]), i = D-1..=0   [B, w_i, H/2^i, ..]
//! head          logits = Conv1x1(w_0 -> 1)(u) * mask                 [B, 1, H, W]
//! ```
//!
//! `w_i = base_width * 2^i` for `i = 0..=depth`, `c_k = ctx_width * 2^k` for `k < ctx_depth`.
//! A `ConvBlock` is `(Conv3x3 -> BatchNorm -> ReLU) x 2`, a pool is a 2x2 max-pool, an `UpConv`
//! a 2x2 stride-2 transposed convolution halving the channels. The context input is the paper's
//! packed `(n*3) x 2h x w` tensor (preferred patch on top), built by
//! [`crate::ModelInput::packed_context`].
//!
//! The release's context encoder is a ResNet-50 VAE encoder; ours is the small conv encoder
//! above (same block type as the BEV encoder), whose width and depth are configurable.
//! [`UnetConfig::paper`] gives the release's widths (64 ... 4096, depth 6), about 560 M
//! parameters with [`Fusion::Concat`].
//!
//! `H` and `W` must be multiples of `2^depth`, `2h` and `w` multiples of `2^(ctx_depth-1)`.

use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

use crate::blocks::{conv1x1, up2x2, up2x2_params, ConvBlock};
use crate::error::{ModelError, Result};

/// How the context vector (after the two FC layers) rejoins the BEV bottleneck feature map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Fusion {
    /// Concatenate along channels (the first up-convolution then takes `2 * wD` channels).
    /// This is the paper's "concatenating these embeddings", and the default.
    #[default]
    Concat,
    /// Add to the bottleneck feature map (cheaper; the first up-convolution takes `wD`).
    Add,
}

/// How the context encoder's last feature map becomes the context vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum CtxPool {
    /// One average over the whole packed map: the release's global pooling. With a shallow
    /// encoder it loses which patch of a pair is on top: a convolution computes the same
    /// features for both halves, and the mean of the two is the same when they swap, so only
    /// the zero padding at the map's edges tells the preferred patch from the other. Kept for
    /// `models/unet-v1` (trained with it, and blind to the context as a result).
    #[default]
    Global,
    /// One average over the top (preferred) half and one over the bottom half, concatenated:
    /// the vector says which terrain is preferred, whatever the encoder's depth.
    Halves,
}

/// Hyper-parameters of [`PacerUnet`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UnetConfig {
    /// Channels of the first BEV level `w0`; level `i` has `w0 * 2^i`.
    pub base_width: usize,
    /// Number of 2x2 poolings of the BEV encoder (the bottleneck is at `H / 2^depth`).
    pub depth: usize,
    /// Channels of the first context-encoder level; level `k` has `ctx_width * 2^k`.
    pub ctx_width: usize,
    /// Number of context-encoder conv blocks (a 2x2 pool sits between consecutive ones).
    pub ctx_depth: usize,
    /// Width of the first fully connected layer.
    pub fc_dim: usize,
    /// Number of preference pairs `n` the context encoder's first layer expects (`3n` channels).
    pub n_pairs: usize,
    /// How the context vector rejoins the bottleneck.
    pub fusion: Fusion,
    /// How the context feature map is pooled into the context vector.
    pub ctx_pool: CtxPool,
    /// Whether the fused vector also scales and shifts every decoder level's features
    /// (FiLM, Perez et al. 2018) instead of reaching them only through the bottleneck.
    /// Choosing the cheaper terrain is a product of a pixel's appearance and the context;
    /// concatenation at a 2 x 4 bottleneck leaves the full-resolution levels (4-8 channels at
    /// the CPU widths) to learn that product from sums, which they did not (`models/unet-v1`).
    pub film: bool,
}

impl Default for UnetConfig {
    /// The narrow CPU default: the release's depth (6 poolings, a 2 x 4 bottleneck for a
    /// 128 x 256 BEV) at 1/16 of its widths, 4 ... 256; context widths 8 ... 64; n = 3.
    ///
    /// Width rather than depth was cut because on a CPU the full- and half-resolution levels
    /// cost the most time and the deep levels hold the parameters: `base_width: 8, depth: 4`
    /// has fewer parameters (0.63 M) but trains about 2x slower.
    fn default() -> Self {
        UnetConfig {
            base_width: 4,
            depth: 6,
            ctx_width: 8,
            ctx_depth: 4,
            fc_dim: 128,
            n_pairs: 3,
            fusion: Fusion::Concat,
            ctx_pool: CtxPool::Global,
            film: false,
        }
    }
}

impl UnetConfig {
    /// The authors' release widths: BEV 64 ... 4096 channels over 6 poolings, a 5-level context
    /// encoder of 64 ... 1024 channels, FC width 1024, n = 3, concatenation.
    pub fn paper() -> Self {
        UnetConfig {
            base_width: 64,
            depth: 6,
            ctx_width: 64,
            ctx_depth: 5,
            fc_dim: 1024,
            n_pairs: 3,
            fusion: Fusion::Concat,
            ctx_pool: CtxPool::Global,
            film: false,
        }
    }

    /// The CPU widths with what the paper topology needs to read a context here: each patch
    /// pooled apart ([`CtxPool::Halves`]) and FiLM on the decoder (`film`). The network of
    /// `pacer train --preset unet-film`.
    pub fn reads_context() -> Self {
        UnetConfig {
            ctx_pool: CtxPool::Halves,
            film: true,
            ..UnetConfig::default()
        }
    }

    /// Checks that every width and depth is usable.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("base_width", self.base_width),
            ("depth", self.depth),
            ("ctx_width", self.ctx_width),
            ("ctx_depth", self.ctx_depth),
            ("fc_dim", self.fc_dim),
            ("n_pairs", self.n_pairs),
        ];
        for (name, v) in positive {
            if v == 0 {
                return Err(ModelError::Config(format!("unet: {name} must be >= 1")));
            }
        }
        if self.depth > 10 || self.ctx_depth > 10 {
            return Err(ModelError::Config(format!(
                "unet: depth {} / ctx_depth {} above 10 (widths would overflow any input)",
                self.depth, self.ctx_depth
            )));
        }
        Ok(())
    }

    /// BEV channels at level `i` (`i = depth` is the bottleneck).
    fn width(&self, i: usize) -> usize {
        self.base_width << i
    }

    /// Length of the context vector: channels of the last context block, twice that when
    /// the halves are pooled apart.
    pub fn ctx_out(&self) -> usize {
        let c = self.ctx_width << (self.ctx_depth - 1);
        match self.ctx_pool {
            CtxPool::Global => c,
            CtxPool::Halves => 2 * c,
        }
    }

    /// Number of trainable parameters, computed from the formulas without building the network
    /// (BatchNorm running statistics are state, not parameters, and are not counted).
    pub fn param_count(&self) -> usize {
        let d = self.depth;
        let mut p = 0;
        let mut c_in = 3;
        for i in 0..=d {
            p += ConvBlock::params(c_in, self.width(i));
            c_in = self.width(i);
        }
        let mut c_in = 3 * self.n_pairs;
        for k in 0..self.ctx_depth {
            p += ConvBlock::params(c_in, self.ctx_width << k);
            c_in = self.ctx_width << k;
        }
        let bottleneck = self.width(d);
        p += (bottleneck + self.ctx_out()) * self.fc_dim + self.fc_dim;
        p += self.fc_dim * bottleneck + bottleneck;
        let mut up_in = match self.fusion {
            Fusion::Concat => 2 * bottleneck,
            Fusion::Add => bottleneck,
        };
        for i in (0..d).rev() {
            p += up2x2_params(up_in, self.width(i));
            p += ConvBlock::params(2 * self.width(i), self.width(i));
            if self.film {
                p += bottleneck * 2 * self.width(i) + 2 * self.width(i);
            }
            up_in = self.width(i);
        }
        p + self.width(0) + 1
    }

    /// Number of batch-norm running-statistics values (mean and variance per channel). burn's
    /// `num_params()` counts them with the parameters: it equals
    /// `param_count() + running_stat_count()`.
    pub fn running_stat_count(&self) -> usize {
        let blocks_out: usize = (0..=self.depth).map(|i| self.width(i)).sum::<usize>()
            + (0..self.ctx_depth)
                .map(|k| self.ctx_width << k)
                .sum::<usize>()
            + (0..self.depth).map(|i| self.width(i)).sum::<usize>();
        // Two batch norms per block, two statistics per channel.
        4 * blocks_out
    }

    /// Builds the network (lazily initialised parameters: the memory is allocated on first use).
    pub fn init(&self, dev: &Device) -> Result<PacerUnet> {
        self.validate()?;
        let d = self.depth;
        let mut enc = Vec::with_capacity(d + 1);
        let mut c_in = 3;
        for i in 0..=d {
            enc.push(ConvBlock::new(c_in, self.width(i), dev));
            c_in = self.width(i);
        }
        let mut ctx = Vec::with_capacity(self.ctx_depth);
        let mut c_in = 3 * self.n_pairs;
        for k in 0..self.ctx_depth {
            ctx.push(ConvBlock::new(c_in, self.ctx_width << k, dev));
            c_in = self.ctx_width << k;
        }
        let bottleneck = self.width(d);
        let fc1 = LinearConfig::new(bottleneck + self.ctx_out(), self.fc_dim).init(dev);
        let fc2 = LinearConfig::new(self.fc_dim, bottleneck).init(dev);
        let mut up = Vec::with_capacity(d);
        let mut dec = Vec::with_capacity(d);
        let mut film = Vec::new();
        let mut up_in = match self.fusion {
            Fusion::Concat => 2 * bottleneck,
            Fusion::Add => bottleneck,
        };
        for i in (0..d).rev() {
            up.push(up2x2(up_in, self.width(i), dev));
            dec.push(ConvBlock::new(2 * self.width(i), self.width(i), dev));
            if self.film {
                film.push(LinearConfig::new(bottleneck, 2 * self.width(i)).init(dev));
            }
            up_in = self.width(i);
        }
        Ok(PacerUnet {
            enc,
            ctx,
            fc1,
            fc2,
            up,
            dec,
            film,
            head: conv1x1(self.width(0), 1, dev),
            pool: MaxPool2dConfig::new([2, 2]).init(),
            n_pairs: self.n_pairs,
            fusion: self.fusion,
            ctx_pool: self.ctx_pool,
        })
    }
}

/// The paper's U-Net with a context encoder; built by [`UnetConfig::init`].
#[derive(Module, Debug)]
pub struct PacerUnet {
    /// BEV encoder blocks, `depth + 1` of them (the last is the bottleneck).
    enc: Vec<ConvBlock>,
    /// Context encoder blocks.
    ctx: Vec<ConvBlock>,
    fc1: Linear,
    fc2: Linear,
    /// Up-convolutions, deepest first.
    up: Vec<ConvTranspose2d>,
    /// Decoder blocks, deepest first.
    dec: Vec<ConvBlock>,
    /// Per decoder block, deepest first, the fused vector's scale and shift of its output
    /// (`[wD] -> [2 w_i]`); empty without FiLM.
    film: Vec<Linear>,
    head: Conv2d,
    pool: MaxPool2d,
    n_pairs: usize,
    #[module(skip)]
    fusion: Fusion,
    #[module(skip)]
    ctx_pool: CtxPool,
}

impl PacerUnet {
    /// Number of pairs `n` the context encoder expects.
    pub fn n_pairs(&self) -> usize {
        self.n_pairs
    }

    /// Number of 2x2 poolings of the BEV encoder.
    pub fn depth(&self) -> usize {
        self.up.len()
    }

    /// Number of context-encoder blocks.
    pub fn ctx_depth(&self) -> usize {
        self.ctx.len()
    }

    /// Logits of the cost of every BEV pixel, zero where `mask` is zero.
    ///
    /// # Shapes
    /// - `bev`: `[B, 3, H, W]`, values in `[0, 1]`, `H` and `W` multiples of `2^depth`
    /// - `mask`: `[B, 1, H, W]`, 1 valid / 0 invalid
    /// - `context`: `[B, 3n, 2h, w]`, the paper's packed layout
    /// - output: `[B, 1, H, W]`
    pub fn forward(&self, bev: Tensor<4>, mask: Tensor<4>, context: Tensor<4>) -> Tensor<4> {
        let depth = self.depth();
        let mut skips = Vec::with_capacity(depth);
        let mut x = bev;
        for (i, block) in self.enc.iter().enumerate() {
            x = block.forward(x); // [B, w_i, H/2^i, W/2^i]
            if i < depth {
                skips.push(x.clone());
                x = self.pool.forward(x);
            }
        }
        let [b, c, h, w] = x.dims(); // bottleneck [B, wD, H/2^D, W/2^D]
        let bev_vec = x.clone().mean_dim(3).mean_dim(2).reshape([b, c]); // [B, wD]

        let mut y = context;
        for (k, block) in self.ctx.iter().enumerate() {
            if k > 0 {
                y = self.pool.forward(y);
            }
            y = block.forward(y); // [B, c_k, 2h/2^k, w/2^k]
        }
        let [_, cc, hc, _] = y.dims();
        let ctx_vec = match self.ctx_pool {
            CtxPool::Global => y.mean_dim(3).mean_dim(2).reshape([b, cc]), // [B, c_{K-1}]
            CtxPool::Halves => {
                let half = |start| y.clone().narrow(2, start, hc / 2).mean_dim(3).mean_dim(2);
                Tensor::cat(vec![half(0), half(hc / 2)], 1).reshape([b, 2 * cc])
                // [B, 2c_{K-1}]
            }
        };

        let z = relu(self.fc1.forward(Tensor::cat(vec![bev_vec, ctx_vec], 1))); // [B, fc_dim]
        let zv = relu(self.fc2.forward(z)); // [B, wD]
        let z = zv.clone().reshape([b, c, 1, 1]).expand([b, c, h, w]); // [B, wD, H/2^D, W/2^D]
        x = match self.fusion {
            Fusion::Concat => Tensor::cat(vec![x, z], 1), // [B, 2wD, ..]
            Fusion::Add => x + z,
        };

        for (j, ((up, block), skip)) in self
            .up
            .iter()
            .zip(&self.dec)
            .zip(skips.into_iter().rev())
            .enumerate()
        {
            x = up.forward(x); // [B, w_i, H/2^i, W/2^i]
            x = block.forward(Tensor::cat(vec![x, skip], 1)); // [B, w_i, ..]
            if let Some(film) = self.film.get(j) {
                let [_, ci, _, _] = x.dims();
                let gb = film.forward(zv.clone()); // [B, 2 w_i]
                let gamma = gb.clone().narrow(1, 0, ci).reshape([b, ci, 1, 1]);
                let beta = gb.narrow(1, ci, ci).reshape([b, ci, 1, 1]);
                x = x * (gamma + 1.0) + beta;
            }
        }
        self.head.forward(x) * mask // [B, 1, H, W]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> UnetConfig {
        UnetConfig {
            base_width: 4,
            depth: 2,
            ctx_width: 4,
            ctx_depth: 2,
            fc_dim: 8,
            n_pairs: 2,
            fusion: Fusion::Concat,
            ctx_pool: CtxPool::Global,
            film: false,
        }
    }

    #[test]
    fn analytic_param_count_matches_built_network() {
        let dev = Device::flex();
        for cfg in [
            small(),
            UnetConfig {
                fusion: Fusion::Add,
                ..small()
            },
            UnetConfig::default(),
            UnetConfig {
                depth: 5,
                ctx_depth: 3,
                n_pairs: 5,
                ..UnetConfig::default()
            },
            UnetConfig::reads_context(),
            UnetConfig {
                fusion: Fusion::Add,
                ctx_pool: CtxPool::Halves,
                film: true,
                ..small()
            },
        ] {
            let net = cfg.init(&dev).unwrap();
            assert_eq!(
                net.num_params(),
                cfg.param_count() + cfg.running_stat_count(),
                "{cfg:?}"
            );
        }
    }

    #[test]
    fn paper_config_is_constructible_with_about_550m_params() {
        // Parameters are lazy: building the release-width network allocates nothing until a
        // forward pass, so counting its 2.2 GB of weights here is cheap.
        let cfg = UnetConfig::paper();
        let net = cfg.init(&Device::flex()).unwrap();
        assert_eq!(
            net.num_params(),
            cfg.param_count() + cfg.running_stat_count()
        );
        let p = cfg.param_count();
        assert!((540_000_000..580_000_000).contains(&p), "{p}");
    }

    #[test]
    fn zero_widths_are_rejected() {
        for cfg in [
            UnetConfig {
                depth: 0,
                ..small()
            },
            UnetConfig {
                n_pairs: 0,
                ..small()
            },
        ] {
            assert!(matches!(cfg.validate(), Err(ModelError::Config(_))));
        }
    }
}
