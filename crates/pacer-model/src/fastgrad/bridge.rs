//! Between burn's modules and the kernels' layouts: reading a module's weights, and handing
//! gradients back as tensors under the parameters' ids.

use burn::module::Param;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::Linear;
use burn::optim::GradientsParams;
use burn::prelude::*;

use super::ops::{Conv, ConvGrad, UpConv};
use crate::error::{ModelError, Result};

pub(super) fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::Input(format!("tensor read-back: {e:?}")))
}

pub(super) fn param_values<const D: usize>(p: &Param<Tensor<D>>) -> Result<Vec<f32>> {
    values(p.val())
}

/// A module's bias, or `n` zeros without one.
pub(super) fn bias_of(b: &Option<Param<Tensor<1>>>, n: usize) -> Result<Vec<f32>> {
    match b {
        Some(b) => param_values(b),
        None => Ok(vec![0.0; n]),
    }
}

/// A convolution's weights from its burn module.
pub(super) fn conv_of(c: &Conv2d) -> Result<Conv> {
    let shape = c.weight.val().dims();
    let bias = bias_of(&c.bias, shape[0])?;
    Ok(Conv::from_burn(
        &param_values(&c.weight)?,
        &shape,
        Some(&bias),
        c.stride[0],
    ))
}

pub(super) fn convt_of(c: &ConvTranspose2d) -> Result<UpConv> {
    let shape = c.weight.val().dims();
    let bias = bias_of(&c.bias, shape[1])?;
    Ok(UpConv::from_burn(&param_values(&c.weight)?, &shape, &bias))
}

/// Registers a gradient in this layout under the parameter's id, as a tensor of its shape.
pub(super) fn register<const D: usize>(
    grads: &mut GradientsParams,
    p: &Param<Tensor<D>>,
    g: Vec<f32>,
    dev: &Device,
) {
    grads.register(p.id, tensor_like(p, g, dev));
}

/// `g` as a tensor of `p`'s shape on `dev`.
fn tensor_like<const D: usize>(p: &Param<Tensor<D>>, g: Vec<f32>, dev: &Device) -> Tensor<D> {
    Tensor::<D>::from_data(TensorData::new(g, p.val().dims()), dev)
}

/// Registers a bias gradient when the module has a bias.
pub(super) fn register_bias(
    grads: &mut GradientsParams,
    b: &Option<Param<Tensor<1>>>,
    g: &[f32],
    dev: &Device,
) {
    if let Some(b) = b {
        register(grads, b, g.to_vec(), dev);
    }
}

pub(super) fn register_conv(
    grads: &mut GradientsParams,
    c: &Conv2d,
    w: &Conv,
    g: &ConvGrad,
    dev: &Device,
) {
    register(grads, &c.weight, w.weight_to_burn(&g.w), dev);
    register_bias(grads, &c.bias, &g.b, dev);
}

/// A linear layer as a 1x1 convolution: burn's `[d_in, d_out]` weight is already the GEMM's.
pub(super) fn linear_of(l: &Linear) -> Result<Conv> {
    let [ci, co] = l.weight.val().dims();
    Ok(Conv {
        k: 1,
        stride: 1,
        ci,
        co,
        w: param_values(&l.weight)?,
        b: bias_of(&l.bias, co)?,
        wino: None,
    })
}

/// Adds `g` to the gradient `grads` already holds for `p` (or registers it).
pub(super) fn add_grad<const D: usize>(
    grads: &mut GradientsParams,
    p: &Param<Tensor<D>>,
    g: Vec<f32>,
    dev: &Device,
) {
    let mut t = tensor_like(p, g, dev);
    if let Some(have) = grads.remove::<D>(p.id) {
        t = t + have;
    }
    grads.register(p.id, t);
}
