//! The VICReg loss (Bardes, Ponce and LeCun, ICLR 2022) that STERLING trains its encoder
//! with, between the projections `za`, `zb` (`[N, D]`) of two views of the same patches:
//!
//! ```text
//! inv = mean over n, d of (za - zb)^2
//! var = mean_d relu(1 - sqrt(Var_n(za[:, d]) + 1e-4)) / 2 + (the same for zb) / 2
//! cov = sum_{d != e} C(za)[d, e]^2 / D + (the same for zb),  C = centred z^T z / (N - 1)
//! loss = 25 inv + 25 var + 1 cov
//! ```
//!
//! with the unbiased variance, exactly as the authors' reference implementation
//! (`facebookresearch/vicreg`, `main_vicreg.py`). The weights are STERLING's (and VICReg's)
//! defaults.

use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

/// Weights of the three VICReg terms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VicRegWeights {
    /// Invariance (MSE between the two views).
    pub invariance: f64,
    /// Variance hinge.
    pub variance: f64,
    /// Covariance penalty.
    pub covariance: f64,
}

impl Default for VicRegWeights {
    /// 25 / 25 / 1.
    fn default() -> Self {
        VicRegWeights {
            invariance: 25.0,
            variance: 25.0,
            covariance: 1.0,
        }
    }
}

/// The loss and its three unweighted terms.
#[derive(Debug, Clone)]
pub struct VicRegTerms {
    /// Weighted total, `[1]`.
    pub loss: Tensor<1>,
    /// Invariance term, `[1]`.
    pub invariance: Tensor<1>,
    /// Variance term, `[1]`.
    pub variance: Tensor<1>,
    /// Covariance term, `[1]`.
    pub covariance: Tensor<1>,
}

fn std_hinge(z: Tensor<2>) -> Tensor<1> {
    let [n, _] = z.dims();
    let centred = z.clone() - z.mean_dim(0);
    let var = centred
        .square()
        .sum_dim(0)
        .div_scalar((n.max(2) - 1) as f64);
    relu(var.add_scalar(1e-4).sqrt().neg().add_scalar(1.0))
        .mean()
        .reshape([1])
}

fn off_diagonal_cov(z: Tensor<2>) -> Tensor<1> {
    let [n, d] = z.dims();
    let centred = z.clone() - z.mean_dim(0);
    let cov = centred
        .clone()
        .transpose()
        .matmul(centred)
        .div_scalar((n.max(2) - 1) as f64);
    let eye = Tensor::<2>::eye(d, &cov.device());
    let off = cov * eye.neg().add_scalar(1.0);
    off.square().sum().div_scalar(d as f64).reshape([1])
}

/// VICReg between two batches of projections `[N, D]` (N >= 2).
pub fn vicreg(za: Tensor<2>, zb: Tensor<2>, w: &VicRegWeights) -> VicRegTerms {
    let invariance = (za.clone() - zb.clone()).square().mean().reshape([1]);
    let variance = (std_hinge(za.clone()) + std_hinge(zb.clone())).div_scalar(2.0);
    let covariance = off_diagonal_cov(za) + off_diagonal_cov(zb);
    let loss = invariance.clone().mul_scalar(w.invariance)
        + variance.clone().mul_scalar(w.variance)
        + covariance.clone().mul_scalar(w.covariance);
    VicRegTerms {
        loss,
        invariance,
        variance,
        covariance,
    }
}
