//! Layers shared by both networks: the U-Net's double conv block, a per-pixel channel norm and
//! a conv + norm + ReLU unit for [`crate::matchnet`].

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;

/// Epsilon of every normalisation layer here (PyTorch's and burn's default).
pub(crate) const NORM_EPS: f64 = 1e-5;

/// A 3x3 convolution with padding 1 and the given stride.
pub(crate) fn conv3x3(
    c_in: usize,
    c_out: usize,
    stride: usize,
    bias: bool,
    dev: &Device,
) -> Conv2d {
    Conv2dConfig::new([c_in, c_out], [3, 3])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .with_bias(bias)
        .init(dev)
}

/// A 1x1 convolution with bias.
pub(crate) fn conv1x1(c_in: usize, c_out: usize, dev: &Device) -> Conv2d {
    Conv2dConfig::new([c_in, c_out], [1, 1]).init(dev)
}

/// A 2x2, stride-2 transposed convolution with bias: doubles height and width.
pub(crate) fn up2x2(c_in: usize, c_out: usize, dev: &Device) -> ConvTranspose2d {
    ConvTranspose2dConfig::new([c_in, c_out], [2, 2])
        .with_stride([2, 2])
        .init(dev)
}

/// Parameters of [`up2x2`]: weight `[c_in, c_out, 2, 2]` + bias.
pub(crate) fn up2x2_params(c_in: usize, c_out: usize) -> usize {
    4 * c_in * c_out + c_out
}

/// `(Conv3x3 -> BatchNorm -> ReLU) x 2`, the U-Net's unit.
///
/// The convolutions carry no bias: the batch norm right after each would cancel it.
#[derive(Module, Debug)]
pub struct ConvBlock {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
}

impl ConvBlock {
    /// A block from `c_in` to `c_out` channels.
    pub fn new(c_in: usize, c_out: usize, dev: &Device) -> Self {
        ConvBlock {
            conv1: conv3x3(c_in, c_out, 1, false, dev),
            bn1: BatchNormConfig::new(c_out).with_epsilon(NORM_EPS).init(dev),
            conv2: conv3x3(c_out, c_out, 1, false, dev),
            bn2: BatchNormConfig::new(c_out).with_epsilon(NORM_EPS).init(dev),
        }
    }

    /// Trainable parameters of a block from `c_in` to `c_out` channels.
    pub fn params(c_in: usize, c_out: usize) -> usize {
        9 * c_in * c_out + 9 * c_out * c_out + 4 * c_out
    }

    /// # Shapes
    /// - `x`: `[B, c_in, H, W]`
    /// - output: `[B, c_out, H, W]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = relu(self.bn1.forward(self.conv1.forward(x)));
        relu(self.bn2.forward(self.conv2.forward(x)))
    }
}

/// Layer norm over the channels of each pixel separately, with a per-channel affine.
///
/// Unlike batch norm it uses no batch statistics, so one sample's output never depends on the
/// other samples or on padding patches in the batch; unlike group norm it uses no spatial
/// statistics, so a pixel of a homogeneous 32x32 patch and the same terrain's pixel inside a
/// mixed BEV image are normalised the same way (which the matching network relies on).
#[derive(Module, Debug)]
pub struct ChannelNorm {
    pub(crate) gamma: Param<Tensor<1>>,
    pub(crate) beta: Param<Tensor<1>>,
}

impl ChannelNorm {
    /// A norm over `c` channels, initialised to the identity affine.
    pub fn new(c: usize, dev: &Device) -> Self {
        ChannelNorm {
            gamma: Param::from_tensor(Tensor::ones([c], dev)),
            beta: Param::from_tensor(Tensor::zeros([c], dev)),
        }
    }

    /// # Shapes
    /// - `x`: `[B, C, H, W]`
    /// - output: `[B, C, H, W]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [c] = self.gamma.dims();
        let mean = x.clone().mean_dim(1);
        let centred = x - mean;
        let var = centred.clone().square().mean_dim(1);
        let normed = centred / var.add_scalar(NORM_EPS).sqrt();
        normed * self.gamma.val().reshape([1, c, 1, 1]) + self.beta.val().reshape([1, c, 1, 1])
    }
}

/// `Conv3x3 (stride s, bias) -> ChannelNorm -> ReLU`, or the same with a 1x1 convolution.
#[derive(Module, Debug)]
pub struct ConvNormAct {
    pub(crate) conv: Conv2d,
    pub(crate) norm: ChannelNorm,
}

impl ConvNormAct {
    /// A unit from `c_in` to `c_out` channels with the given stride.
    pub fn new(c_in: usize, c_out: usize, stride: usize, dev: &Device) -> Self {
        ConvNormAct {
            conv: conv3x3(c_in, c_out, stride, true, dev),
            norm: ChannelNorm::new(c_out, dev),
        }
    }

    /// A unit with a 1x1 convolution (per-pixel; the cheap choice at full resolution).
    pub fn pointwise(c_in: usize, c_out: usize, dev: &Device) -> Self {
        ConvNormAct {
            conv: conv1x1(c_in, c_out, dev),
            norm: ChannelNorm::new(c_out, dev),
        }
    }

    /// Trainable parameters of a 3x3 unit from `c_in` to `c_out` channels.
    pub fn params(c_in: usize, c_out: usize) -> usize {
        9 * c_in * c_out + 3 * c_out
    }

    /// Trainable parameters of a [`Self::pointwise`] unit.
    pub fn pointwise_params(c_in: usize, c_out: usize) -> usize {
        c_in * c_out + 3 * c_out
    }

    /// # Shapes
    /// - `x`: `[B, c_in, H, W]`
    /// - output: `[B, c_out, ceil(H / s), ceil(W / s)]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu(self.norm.forward(self.conv.forward(x)))
    }
}
