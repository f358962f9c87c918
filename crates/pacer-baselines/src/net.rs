//! The small residual CNN both baselines are built on: a strided stem, then residual blocks
//! that each halve the resolution, then a global average pool to one vector per patch.
//!
//! Batch norm follows every convolution (the convolutions carry no bias, which the norm would
//! cancel). As in `pacer-model`, a trained module must be saved through `valid()` so that the
//! running statistics of the last step are synced into what is written.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

use crate::error::{BaselineError, Result};

/// Sizes of a [`PatchTrunk`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrunkConfig {
    /// Channels of the 3x3 stem convolution.
    pub stem_width: usize,
    /// Stride of the stem (1 or 2).
    pub stem_stride: usize,
    /// Output channels of each residual block; every block has stride 2.
    pub widths: Vec<usize>,
}

impl TrunkConfig {
    /// Checks the sizes against the patch side the trunk will see.
    pub fn validate(&self, patch: usize) -> Result<()> {
        if self.stem_width == 0 || self.widths.contains(&0) {
            return Err(BaselineError::Config("zero channel width".into()));
        }
        if !(1..=2).contains(&self.stem_stride) {
            return Err(BaselineError::Config(format!(
                "stem stride {} is not 1 or 2",
                self.stem_stride
            )));
        }
        let down = self.stem_stride << self.widths.len();
        if patch < down || !patch.is_multiple_of(down) {
            return Err(BaselineError::Config(format!(
                "a {patch} px patch does not survive {} halvings (needs a multiple of {down})",
                self.widths.len() + usize::from(self.stem_stride == 2)
            )));
        }
        Ok(())
    }

    /// Channels of the pooled output vector.
    pub fn out_dim(&self) -> usize {
        self.widths.last().copied().unwrap_or(self.stem_width)
    }

    /// Builds the trunk with fresh weights on `dev` (seed the device first for reproducible
    /// weights).
    pub fn init(&self, dev: &Device) -> PatchTrunk {
        let mut blocks = Vec::with_capacity(self.widths.len());
        let mut c = self.stem_width;
        for &w in &self.widths {
            blocks.push(ResBlock::new(c, w, dev));
            c = w;
        }
        PatchTrunk {
            stem: conv(3, self.stem_width, 3, self.stem_stride, dev),
            stem_bn: bn(self.stem_width, dev),
            blocks,
        }
    }
}

fn conv(c_in: usize, c_out: usize, k: usize, stride: usize, dev: &Device) -> Conv2d {
    let p = k / 2;
    Conv2dConfig::new([c_in, c_out], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(false)
        .init(dev)
}

fn bn(c: usize, dev: &Device) -> BatchNorm {
    BatchNormConfig::new(c).with_epsilon(1e-5).init(dev)
}

/// `relu(BN(conv3x3 s2) -> relu -> BN(conv3x3)) + BN(conv1x1 s2)(x))`: a ResNet basic block
/// that halves height and width, with a projection shortcut.
#[derive(Module, Debug)]
pub struct ResBlock {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
    skip: Conv2d,
    skip_bn: BatchNorm,
}

impl ResBlock {
    /// A block from `c_in` to `c_out` channels.
    pub fn new(c_in: usize, c_out: usize, dev: &Device) -> Self {
        ResBlock {
            conv1: conv(c_in, c_out, 3, 2, dev),
            bn1: bn(c_out, dev),
            conv2: conv(c_out, c_out, 3, 1, dev),
            bn2: bn(c_out, dev),
            skip: conv(c_in, c_out, 1, 2, dev),
            skip_bn: bn(c_out, dev),
        }
    }

    /// # Shapes
    /// - `x`: `[B, c_in, H, W]`
    /// - output: `[B, c_out, H/2, W/2]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = relu(self.bn1.forward(self.conv1.forward(x.clone())));
        let y = self.bn2.forward(self.conv2.forward(y));
        relu(y + self.skip_bn.forward(self.skip.forward(x)))
    }
}

/// Stem + residual blocks + global average pool.
#[derive(Module, Debug)]
pub struct PatchTrunk {
    stem: Conv2d,
    stem_bn: BatchNorm,
    blocks: Vec<ResBlock>,
}

impl PatchTrunk {
    /// # Shapes
    /// - `x`: `[B, 3, s, s]`, RGB in `[0, 1]`
    /// - output: `[B, C]`, `C` = [`TrunkConfig::out_dim`]
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        // Centre the input so the stem starts near zero mean whatever the terrain brightness.
        let mut x = relu(self.stem_bn.forward(self.stem.forward(x.sub_scalar(0.5))));
        for b in &self.blocks {
            x = b.forward(x);
        }
        let [b, c, _, _] = x.dims();
        x.mean_dim(3).mean_dim(2).reshape([b, c])
    }
}
