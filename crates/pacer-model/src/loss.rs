//! The training loss: binary cross-entropy with soft targets, on logits, over valid pixels.
//!
//! PACER's targets are costs in `[0, 1]` (`(l - 1) / (L - 1)` for terrain rank `l`), not labels,
//! and burn's `BinaryCrossEntropyLoss` takes integer targets; so the loss is written here in
//! the overflow-free form
//!
//! ```text
//! l(x, y) = max(x, 0) - x y + log(1 + exp(-|x|))  =  -(y log σ(x) + (1 - y) log(1 - σ(x)))
//! ```
//!
//! which never exponentiates a positive number, and is averaged over the pixels the mask marks
//! valid.

use burn::prelude::*;

/// Mean soft-target BCE of `logits` against `target` over the pixels where `mask` is 1.
///
/// A batch without any valid pixel gives 0 (the denominator is clamped to 1), not NaN.
///
/// # Shapes
/// - `logits`, `target`, `mask`: `[B, 1, H, W]` (any equal shapes work)
/// - output: `[1]`
pub fn soft_bce_with_logits<const D: usize>(
    logits: Tensor<D>,
    target: Tensor<D>,
    mask: Tensor<D>,
) -> Tensor<1> {
    let per_pixel =
        logits.clone().clamp_min(0.0) - logits.clone() * target + logits.abs().neg().exp().log1p();
    let valid = mask.clone().sum().clamp_min(1.0);
    (per_pixel * mask).sum() / valid
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The textbook formula, in f64, with `log σ(x) = -log(1 + e^-x)` taken where it is exact.
    fn direct(x: f64, y: f64) -> f64 {
        let log_sig = |z: f64| {
            if z >= 0.0 {
                -(-z).exp().ln_1p()
            } else {
                z - z.exp().ln_1p()
            }
        };
        -(y * log_sig(x) + (1.0 - y) * log_sig(-x))
    }

    #[test]
    fn matches_the_direct_formula_including_large_logits() {
        let dev = Device::flex();
        let xs = [
            -150.0, -40.0, -17.5, -3.0, -0.5, 0.0, 1e-4, 0.7, 4.0, 20.0, 88.0, 300.0,
        ];
        let ys = [0.0, 0.25, 0.5, 1.0, 0.9];
        let mut x = Vec::new();
        let mut y = Vec::new();
        let mut m = Vec::new();
        for (i, &xi) in xs.iter().enumerate() {
            for (j, &yj) in ys.iter().enumerate() {
                x.push(xi as f32);
                y.push(yj as f32);
                m.push(if (i + j) % 4 == 3 { 0.0f32 } else { 1.0 });
            }
        }
        let n = x.len();
        let want_sum: f64 = (0..n)
            .filter(|&k| m[k] == 1.0)
            .map(|k| direct(x[k] as f64, y[k] as f64))
            .sum();
        let count = m.iter().filter(|&&v| v == 1.0).count() as f64;
        let want = want_sum / count;
        let t = |v: Vec<f32>| Tensor::<4>::from_data(TensorData::new(v, [1, 1, 1, n]), &dev);
        let got: f32 = soft_bce_with_logits(t(x.clone()), t(y.clone()), t(m.clone())).into_scalar();
        assert!(got.is_finite());
        assert!(
            ((got as f64) - want).abs() <= 1e-5 * want.max(1.0),
            "{got} vs {want}"
        );

        // Pixel by pixel, too: one valid pixel at a time.
        for k in 0..n {
            let mut only = vec![0.0f32; n];
            only[k] = 1.0;
            let got: f32 = soft_bce_with_logits(t(x.clone()), t(y.clone()), t(only)).into_scalar();
            let want = direct(x[k] as f64, y[k] as f64);
            assert!(
                // f32 rounding of x*y grows with |x| (the terms cancel): allow for it.
                ((got as f64) - want).abs() <= 1e-6 + 1e-6 * (want + (x[k] as f64).abs()),
                "x={} y={}: {got} vs {want}",
                x[k],
                y[k]
            );
        }
    }

    #[test]
    fn empty_mask_gives_zero_and_gradient_is_sigmoid_minus_target() {
        let dev = Device::flex().autodiff();
        let x = Tensor::<4>::from_data(TensorData::new(vec![2.0f32, -1.0], [1, 1, 1, 2]), &dev)
            .require_grad();
        let y = Tensor::<4>::from_data(TensorData::new(vec![0.25f32, 1.0], [1, 1, 1, 2]), &dev);
        let none = Tensor::<4>::zeros([1, 1, 1, 2], &dev);
        let zero: f32 = soft_bce_with_logits(x.clone(), y.clone(), none).into_scalar();
        assert_eq!(zero, 0.0);
        let loss = soft_bce_with_logits(x.clone(), y, Tensor::ones([1, 1, 1, 2], &dev));
        let grads = loss.backward();
        let g: Vec<f32> = x
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
        let want = [(sig(2.0) - 0.25) / 2.0, (sig(-1.0) - 1.0) / 2.0];
        for (a, b) in g.iter().zip(want) {
            assert!((*a as f64 - b).abs() < 1e-6, "{g:?} vs {want:?}");
        }
    }
}
