//! STERLING's utility head: a 64 -> 32 -> 1 MLP (ReLU, sigmoid output) on the frozen
//! encoder's representations, regressed to the cost of each representation's cluster.
//!
//! It is refitted for every preference, the method's limitation the paper points out (PACER
//! needs no retraining). Because it is tiny and fitted per preference at evaluation time, it
//! is written here in plain Rust (full-batch Adam on the mean squared error, weights drawn
//! from a seeded ChaCha stream) rather than through burn: fitting is then bit-for-bit
//! reproducible for a seed and never touches burn's process-wide device seed, so it can run
//! beside other models.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{BaselineError, Result};

/// Hidden width of the head (the paper's 64 -> 32 -> 1).
pub const HIDDEN: usize = 32;

/// How a head is fitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UtilityFit {
    /// Full-batch Adam steps.
    pub steps: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// L2 penalty on the weights (keeps the head smooth between clusters).
    pub weight_decay: f64,
}

impl Default for UtilityFit {
    fn default() -> Self {
        UtilityFit {
            steps: 400,
            lr: 1e-2,
            weight_decay: 1e-4,
        }
    }
}

/// A fitted head: `cost(z) = sigmoid(w2 . relu(W1 z + b1) + b2)`, in `[0, 1]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UtilityHead {
    dim: usize,
    /// `[HIDDEN, dim]`, row-major.
    w1: Vec<f32>,
    b1: Vec<f32>,
    w2: Vec<f32>,
    b2: f32,
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl UtilityHead {
    /// A head on `dim`-d inputs with He-uniform first-layer weights and Xavier-uniform
    /// second-layer weights drawn from `rng`.
    pub fn init<R: Rng + ?Sized>(dim: usize, rng: &mut R) -> Self {
        let a1 = (6.0 / dim as f32).sqrt();
        let a2 = (6.0 / (HIDDEN + 1) as f32).sqrt();
        UtilityHead {
            dim,
            w1: (0..HIDDEN * dim)
                .map(|_| rng.random_range(-a1..a1))
                .collect(),
            b1: vec![0.0; HIDDEN],
            w2: (0..HIDDEN).map(|_| rng.random_range(-a2..a2)).collect(),
            b2: 0.0,
        }
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    fn hidden(&self, z: &[f32], h: &mut [f64; HIDDEN]) {
        for (j, hj) in h.iter_mut().enumerate() {
            let row = &self.w1[j * self.dim..(j + 1) * self.dim];
            let s: f64 = row
                .iter()
                .zip(z)
                .map(|(w, x)| f64::from(*w) * f64::from(*x))
                .sum::<f64>()
                + f64::from(self.b1[j]);
            *hj = s.max(0.0);
        }
    }

    /// The cost of one representation, in `[0, 1]`.
    pub fn cost(&self, z: &[f32]) -> f32 {
        let mut h = [0.0f64; HIDDEN];
        self.hidden(z, &mut h);
        let o: f64 = h
            .iter()
            .zip(&self.w2)
            .map(|(a, w)| a * f64::from(*w))
            .sum::<f64>()
            + f64::from(self.b2);
        sigmoid(o) as f32
    }

    /// Fits a head to `targets` in `[0, 1]` (one per input) by full-batch Adam on the mean
    /// squared error of the sigmoid output. Returns the head and its final training MSE.
    pub fn fit<R: Rng + ?Sized>(
        inputs: &[Vec<f32>],
        targets: &[f32],
        fit: &UtilityFit,
        rng: &mut R,
    ) -> Result<(UtilityHead, f64)> {
        let n = inputs.len();
        let dim = inputs.first().map_or(0, Vec::len);
        if n == 0 || targets.len() != n || dim == 0 || inputs.iter().any(|z| z.len() != dim) {
            return Err(BaselineError::Input(format!(
                "utility fit on {n} inputs and {} targets",
                targets.len()
            )));
        }
        if targets.iter().any(|t| !(0.0..=1.0).contains(t)) {
            return Err(BaselineError::Input(
                "utility targets must be in [0, 1]".into(),
            ));
        }
        let mut head = UtilityHead::init(dim, rng);
        let np = HIDDEN * dim + HIDDEN + HIDDEN + 1;
        let (mut m, mut v) = (vec![0.0f64; np], vec![0.0f64; np]);
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        let mut grad = vec![0.0f64; np];
        let mut mse = 0.0;
        for step in 1..=fit.steps.max(1) {
            grad.iter_mut().for_each(|g| *g = 0.0);
            mse = 0.0;
            let mut h = [0.0f64; HIDDEN];
            for (z, &t) in inputs.iter().zip(targets) {
                head.hidden(z, &mut h);
                let o: f64 = h
                    .iter()
                    .zip(&head.w2)
                    .map(|(a, w)| a * f64::from(*w))
                    .sum::<f64>()
                    + f64::from(head.b2);
                let y = sigmoid(o);
                let e = y - f64::from(t);
                mse += e * e;
                // d(mean e^2)/do = 2 e y (1 - y) / n
                let go = 2.0 * e * y * (1.0 - y) / n as f64;
                let (gw1, rest) = grad.split_at_mut(HIDDEN * dim);
                let (gb1, rest) = rest.split_at_mut(HIDDEN);
                let (gw2, gb2) = rest.split_at_mut(HIDDEN);
                gb2[0] += go;
                for j in 0..HIDDEN {
                    gw2[j] += go * h[j];
                    if h[j] > 0.0 {
                        let gh = go * f64::from(head.w2[j]);
                        gb1[j] += gh;
                        for (g, x) in gw1[j * dim..(j + 1) * dim].iter_mut().zip(z) {
                            *g += gh * f64::from(*x);
                        }
                    }
                }
            }
            mse /= n as f64;
            let lr = fit.lr * (1.0 - b2.powi(step as i32)).sqrt() / (1.0 - b1.powi(step as i32));
            let params = head
                .w1
                .iter_mut()
                .chain(head.b1.iter_mut())
                .chain(head.w2.iter_mut())
                .chain(std::iter::once(&mut head.b2));
            for (k, p) in params.enumerate() {
                // Decay only the weights, not the biases.
                let decays = k < HIDDEN * dim || (HIDDEN * dim + HIDDEN..np - 1).contains(&k);
                let g = grad[k]
                    + if decays {
                        fit.weight_decay * f64::from(*p)
                    } else {
                        0.0
                    };
                m[k] = b1 * m[k] + (1.0 - b1) * g;
                v[k] = b2 * v[k] + (1.0 - b2) * g * g;
                *p -= (lr * m[k] / (v[k].sqrt() + eps)) as f32;
            }
        }
        Ok((head, mse))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn fits_two_separable_points() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let inputs = vec![vec![0.3f32, -0.2, 0.9], vec![-0.5, 0.4, 0.1]];
        let targets = vec![0.9f32, 0.1];
        let fit = UtilityFit {
            steps: 300,
            lr: 1e-2,
            weight_decay: 0.0,
        };
        let (head, mse) = UtilityHead::fit(&inputs, &targets, &fit, &mut rng).unwrap();
        assert!(mse < 1e-3, "{mse}");
        assert!(head.cost(&inputs[0]) > 0.8 && head.cost(&inputs[1]) < 0.2);
    }
}
