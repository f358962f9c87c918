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
//!
//! [`level_rank_hinge`] is an optional second term (`[loss] rank_weight` in `train.toml`). BCE
//! against soft targets is minimised by the *expected* cost, so a network unsure of a terrain's
//! place predicts the middle of the range, and the trained costmaps came out flat (the five
//! campus terrains of the shipped-model test span 0.10 of cost where the targets span 0.67),
//! which lets the planner cut across costlier ground. The hinge asks each pair of cost levels
//! in a view to be at least as far apart in mean predicted cost as in target cost, so it
//! rewards getting the order of what is in view right with contrast, and is 0 for a network
//! that predicts the targets exactly.
//!
//! [`attention_match_loss`] is another (`[loss] attention_weight`): it asks the match
//! network's cross-attention to put each BEV cell's mass on the context patches of the cell's
//! own terrain (the null token where the context names none), which is what the pairs readout
//! ([`crate::readout`]) needs of it, and what the costmap loss alone does not teach.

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

/// Mean cross-entropy of the heads' mean attention against a target distribution over the
/// tokens, over the cells where `cell_mask` is 1: `-sum_j target_j ln(mean_h a_hj + 1e-6)`.
///
/// A batch without any such cell gives 0.
///
/// # Shapes
/// - `attention`: `[B, heads, N, T]` (each row a distribution over the `T` tokens)
/// - `target`: `[B, N, T]`, each masked-in row summing to 1
/// - `cell_mask`: `[B, N]`
/// - output: `[1]`
pub fn attention_match_loss(
    attention: Tensor<4>,
    target: Tensor<3>,
    cell_mask: Tensor<2>,
) -> Tensor<1> {
    let [b, _, n, t] = attention.dims();
    let mean = attention.mean_dim(1).reshape([b, n, t]);
    let per_cell = (target * (mean + 1e-6).log())
        .sum_dim(2)
        .reshape([b, n])
        .neg();
    let cells = cell_mask.clone().sum().clamp_min(1.0);
    (per_cell * cell_mask).sum() / cells
}

/// Mean over the ordered level pairs of every sample of `max(0, (t_i - t_j) - (p_i - p_j))`,
/// for the pairs with `t_i > t_j`, where `p_l` is the mean of `sigmoid(logits)` over the
/// pixels of level `l` and `t_l` its target cost.
///
/// A batch without any such pair gives 0.
///
/// # Shapes
/// - `logits`: `[B, 1, H, W]`
/// - `levels`: `[B, L, H, W]`, 1 where a valid pixel belongs to level `l` (padding levels are
///   all 0)
/// - `level_cost`: `[B, L]`, the target cost of each level (any value for padding levels)
/// - output: `[1]`
pub fn level_rank_hinge(logits: Tensor<4>, levels: Tensor<4>, level_cost: Tensor<2>) -> Tensor<1> {
    let [b, l, _, _] = levels.dims();
    let p = burn::tensor::activation::sigmoid(logits);
    let count: Tensor<2> = levels.clone().sum_dims(&[2, 3]).reshape([b, l]);
    let sum: Tensor<2> = (p * levels).sum_dims(&[2, 3]).reshape([b, l]);
    let present = count.clone().greater_elem(0.0).float();
    let mean = sum / count.clamp_min(1.0);
    let dp = mean.clone().reshape([b, l, 1]) - mean.reshape([b, 1, l]);
    let dt = level_cost.clone().reshape([b, l, 1]) - level_cost.reshape([b, 1, l]);
    let both = present.clone().reshape([b, l, 1]) * present.reshape([b, 1, l]);
    let pairs = dt.clone().greater_elem(0.0).float() * both;
    let hinge = (dt - dp).clamp_min(0.0) * pairs.clone();
    hinge.sum() / pairs.sum().clamp_min(1.0)
}

/// The cost levels of one sample: each distinct target over its valid pixels (ascending), and
/// each pixel's level index (`None` for invalid pixels).
pub fn cost_levels(target: &[f32], valid: &[bool]) -> (Vec<f32>, Vec<Option<usize>>) {
    let mut costs: Vec<f32> = target
        .iter()
        .zip(valid)
        .filter(|(_, &v)| v)
        .map(|(&t, _)| t)
        .collect();
    costs.sort_by(f32::total_cmp);
    costs.dedup();
    let index = target
        .iter()
        .zip(valid)
        .map(|(t, &v)| v.then(|| costs.partition_point(|c| c.total_cmp(t).is_lt())))
        .collect();
    (costs, index)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attention_match_loss_is_a_hand_computed_cross_entropy() {
        let dev = Device::flex();
        // One sample, 2 heads, 2 cells, 3 tokens. Heads' means: cell 0 (0.5, 0.3, 0.2),
        // cell 1 (0.1, 0.1, 0.8).
        let a = [
            0.6f32, 0.2, 0.2, 0.0, 0.2, 0.8, // head 0: cells 0, 1
            0.4, 0.4, 0.2, 0.2, 0.0, 0.8, // head 1
        ];
        let attention = Tensor::<4>::from_data(TensorData::new(a.to_vec(), [1, 2, 2, 3]), &dev);
        // Cell 0 is the terrain of tokens 0 and 1 (half each); cell 1 of none (the null, 2).
        let target = Tensor::<3>::from_data(
            TensorData::new(vec![0.5f32, 0.5, 0.0, 0.0, 0.0, 1.0], [1, 2, 3]),
            &dev,
        );
        let both = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 1.0], [1, 2]), &dev);
        let got = attention_match_loss(attention.clone(), target.clone(), both);
        let ln = |x: f64| (x + 1e-6).ln();
        let cell0 = -(0.5 * ln(0.5) + 0.5 * ln(0.3));
        let cell1 = -ln(0.8);
        let want = (cell0 + cell1) / 2.0;
        assert!((f64::from(got.into_scalar::<f32>()) - want).abs() < 1e-5);
        // Masked cells do not count; no cell at all gives 0.
        let first = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 0.0], [1, 2]), &dev);
        let got = attention_match_loss(attention.clone(), target.clone(), first);
        assert!((f64::from(got.into_scalar::<f32>()) - cell0).abs() < 1e-5);
        let none = Tensor::<2>::zeros([1, 2], &dev);
        let got = attention_match_loss(attention, target, none);
        assert_eq!(got.into_scalar::<f32>(), 0.0);
    }

    #[test]
    fn rank_hinge_matches_a_direct_loop() {
        let dev = Device::flex();
        // Two samples of 2 x 3 pixels, up to 3 levels.
        let logits = [
            0.3f32, -1.0, 2.0, 0.0, 0.5, -0.2, 1.0, 1.0, -3.0, 0.7, 0.1, 0.0,
        ];
        let target = [
            0.0f32, 0.5, 1.0, 0.0, 0.5, 1.0, 0.2, 0.2, 0.9, 0.9, 0.2, 0.9,
        ];
        let valid = [
            true, true, true, true, false, true, true, true, true, true, true, false,
        ];
        let (b, l, hw) = (2usize, 3usize, 6usize);
        let mut levels = vec![0.0f32; b * l * hw];
        let mut level_cost = vec![0.0f32; b * l];
        for s in 0..b {
            let (costs, idx) = cost_levels(&target[s * hw..][..hw], &valid[s * hw..][..hw]);
            for (k, c) in costs.iter().enumerate() {
                level_cost[s * l + k] = *c;
            }
            for (px, i) in idx.iter().enumerate() {
                if let Some(i) = i {
                    levels[(s * l + i) * hw + px] = 1.0;
                }
            }
        }
        // Direct: per sample, mean sigmoid per distinct target, hinge over pairs.
        let sig = |x: f32| 1.0 / (1.0 + (-(x as f64)).exp());
        let (mut total, mut n) = (0.0f64, 0.0f64);
        for s in 0..b {
            let mut groups: Vec<(f64, f64, f64)> = Vec::new(); // (cost, sum, count)
            for px in 0..hw {
                let k = s * hw + px;
                if !valid[k] {
                    continue;
                }
                let t = target[k] as f64;
                match groups.iter_mut().find(|g| g.0 == t) {
                    Some(g) => {
                        g.1 += sig(logits[k]);
                        g.2 += 1.0;
                    }
                    None => groups.push((t, sig(logits[k]), 1.0)),
                }
            }
            for a in &groups {
                for c in &groups {
                    if a.0 > c.0 {
                        total += ((a.0 - c.0) - (a.1 / a.2 - c.1 / c.2)).max(0.0);
                        n += 1.0;
                    }
                }
            }
        }
        let want = total / n;
        let t4 =
            |v: Vec<f32>, c: usize| Tensor::<4>::from_data(TensorData::new(v, [b, c, 2, 3]), &dev);
        let cost = Tensor::<2>::from_data(TensorData::new(level_cost, [b, l]), &dev);
        let got: f32 =
            level_rank_hinge(t4(logits.to_vec(), 1), t4(levels.clone(), l), cost.clone())
                .into_scalar();
        assert!((got as f64 - want).abs() < 1e-6, "{got} vs {want}");
        assert!(want > 0.0);
        // No pair of levels (all pixels in one level): 0.
        let one_level = t4(
            (0..b * l * hw)
                .map(|i| if (i / hw) % l == 0 { 1.0 } else { 0.0 })
                .collect(),
            l,
        );
        let zero: f32 = level_rank_hinge(t4(logits.to_vec(), 1), one_level, cost).into_scalar();
        assert_eq!(zero, 0.0);
    }

    #[test]
    fn cost_levels_by_hand() {
        let (c, i) = cost_levels(
            &[0.5, 0.0, 0.5, 1.0, 0.25],
            &[true, true, true, true, false],
        );
        assert_eq!(c, vec![0.0, 0.5, 1.0]);
        assert_eq!(i, vec![Some(1), Some(0), Some(1), Some(2), None]);
    }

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
