//! Elementwise `exp` and the logistic function over slices, in a form the compiler vectorises.
//!
//! Why our own: `f32::exp` is a libm call per value, which no loop around it can vectorise, and
//! a frame takes about 90 000 of them (the attention's softmax over every 1/4-resolution pixel,
//! the costmap's logistic over every pixel): about a tenth of a frame. No well-kept crate offers
//! a slice `exp` on stable Rust. This is the Cephes single-precision `expf` (range reduction by
//! `ln 2` in two parts, a degree-5 polynomial), written branch-free so that a loop over a slice
//! becomes SIMD, and accurate to about 2 ulp (tested against f64).

use multiversion::multiversion;

/// `x` clamped to where `exp` is a finite, normal f32.
const MAX_X: f32 = 88.37;
const MIN_X: f32 = -87.33;
const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
/// Adding and subtracting `1.5 * 2^23` rounds to the nearest integer (ties to even) in plain
/// f32 arithmetic, which SSE2 vectorises (`f32::round` does not).
const ROUND: f32 = 12_582_912.0;

/// `exp(x)` for one value: what the slice functions compute per lane.
#[inline(always)]
pub(crate) fn exp(x: f32) -> f32 {
    let x = x.clamp(MIN_X, MAX_X);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.987_569_1e-4;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    // 2^n by building the exponent field; n is in [-126, 127] after the clamp.
    e * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// `x = exp(x)` for every value.
#[inline(always)]
pub(crate) fn exp_in_place(xs: &mut [f32]) {
    xs.iter_mut().for_each(|x| *x = exp(*x));
}

/// `y = 1 / (1 + exp(-x))`, the costmap's logistic, for every value.
#[multiversion(targets("x86_64+avx2+fma"))]
pub(crate) fn sigmoid_into(x: &[f32], y: &mut [f32]) {
    y.iter_mut()
        .zip(x)
        .for_each(|(y, &x)| *y = 1.0 / (1.0 + exp(-x)));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against f64 `exp` over the whole finite range, densely near 0 (where the softmax's
    /// shifted scores live), and at the clamps.
    #[test]
    fn exp_is_within_a_few_ulp_of_f64() {
        let mut worst = 0.0f64;
        let mut xs: Vec<f32> = (0..200_001)
            .map(|i| MIN_X + (MAX_X - MIN_X) * i as f32 / 200_000.0)
            .collect();
        xs.extend((0..20_001).map(|i| -10.0 + 20.0 * i as f32 / 20_000.0));
        xs.extend([0.0, -0.0, 1e-30, -1e-30, MIN_X, MAX_X]);
        let mut got = xs.clone();
        exp_in_place(&mut got);
        for (&x, &g) in xs.iter().zip(&got) {
            let want = f64::from(x.clamp(MIN_X, MAX_X)).exp();
            let rel = (f64::from(g) - want).abs() / want;
            worst = worst.max(rel);
            assert!(
                rel <= 3.0 * f64::from(f32::EPSILON),
                "exp({x}) = {g}, want {want}"
            );
        }
        assert!(worst > 0.0, "suspiciously exact: is exp f64's?");
        // Beyond the clamps: finite and monotone, as the logistic and softmax need.
        assert!(exp(-1000.0) > 0.0 && exp(-1000.0) <= exp(MIN_X));
        assert!(exp(1000.0).is_finite() && exp(1000.0) >= exp(MAX_X));
    }

    #[test]
    fn sigmoid_matches_f64_and_saturates() {
        let xs: Vec<f32> = (0..40_001).map(|i| -100.0 + i as f32 / 200.0).collect();
        let mut y = vec![0.0; xs.len()];
        sigmoid_into(&xs, &mut y);
        for (&x, &g) in xs.iter().zip(&y) {
            let want = 1.0 / (1.0 + (-f64::from(x)).exp());
            assert!(
                (f64::from(g) - want).abs() <= 1e-7,
                "sigmoid({x}) = {g}, want {want}"
            );
            assert!((0.0..=1.0).contains(&g));
        }
    }
}
