//! VICReg against a direct f64 formula and against tools/reference/vicreg_numpy.py.

use burn::prelude::*;
use pacer_baselines::vicreg::{vicreg, VicRegWeights};

const N: usize = 5;
const D: usize = 4;

fn batch() -> (Vec<f64>, Vec<f64>) {
    let mut a = Vec::new();
    let mut b = Vec::new();
    for n in 0..N {
        for d in 0..D {
            let (n, d) = (n as f64, d as f64);
            a.push((1.3 * n + 0.7 * d).sin() + 0.1 * d);
            b.push((0.9 * n - 0.4 * d).cos() * 0.8);
        }
    }
    (a, b)
}

/// The loss written out loop by loop in f64: (invariance, variance, covariance, loss).
fn direct(a: &[f64], b: &[f64]) -> (f64, f64, f64, f64) {
    let inv = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / (N * D) as f64;
    let stats = |z: &[f64]| {
        let mean: Vec<f64> = (0..D)
            .map(|d| (0..N).map(|n| z[n * D + d]).sum::<f64>() / N as f64)
            .collect();
        let cov = |d: usize, e: usize| {
            (0..N)
                .map(|n| (z[n * D + d] - mean[d]) * (z[n * D + e] - mean[e]))
                .sum::<f64>()
                / (N - 1) as f64
        };
        let var = (0..D)
            .map(|d| (1.0 - (cov(d, d) + 1e-4).sqrt()).max(0.0))
            .sum::<f64>()
            / D as f64;
        let mut off = 0.0;
        for d in 0..D {
            for e in 0..D {
                if d != e {
                    off += cov(d, e).powi(2);
                }
            }
        }
        (var, off / D as f64)
    };
    let (va, ca) = stats(a);
    let (vb, cb) = stats(b);
    let var = va / 2.0 + vb / 2.0;
    let cov = ca + cb;
    (inv, var, cov, 25.0 * inv + 25.0 * var + cov)
}

#[test]
fn vicreg_matches_the_direct_formula_and_numpy() {
    let (a, b) = batch();
    let dev = Device::flex();
    let t = |v: &[f64]| {
        let f: Vec<f32> = v.iter().map(|&x| x as f32).collect();
        Tensor::<2>::from_data(TensorData::new(f, [N, D]), &dev)
    };
    let terms = vicreg(t(&a), t(&b), &VicRegWeights::default());
    let s = |x: Tensor<1>| f64::from(x.into_scalar::<f32>());
    let got = (
        s(terms.invariance),
        s(terms.variance),
        s(terms.covariance),
        s(terms.loss),
    );
    // tools/reference/vicreg_numpy.py on the same batch.
    let numpy = (
        0.560633693723,
        0.282964500886,
        0.804226762353,
        21.894181627596,
    );
    let want = direct(&a, &b);
    for (name, g, w, np) in [
        ("invariance", got.0, want.0, numpy.0),
        ("variance", got.1, want.1, numpy.1),
        ("covariance", got.2, want.2, numpy.2),
        ("loss", got.3, want.3, numpy.3),
    ] {
        assert!((w - np).abs() < 1e-9, "{name}: direct {w} vs numpy {np}");
        assert!(
            (g - np).abs() < 2e-5 * np.abs().max(1.0),
            "{name}: burn {g} vs numpy {np}"
        );
    }
}

#[test]
fn identical_spread_views_cost_only_covariance() {
    // Two equal views with every dimension's std above 1 and uncorrelated dimensions:
    // invariance and variance terms vanish, covariance is 0 too.
    let dev = Device::flex();
    let v: Vec<f32> = vec![2.0, 0.0, -2.0, 0.0, 0.0, 2.0, 0.0, -2.0];
    let z = Tensor::<2>::from_data(TensorData::new(v, [4, 2]), &dev);
    let terms = vicreg(z.clone(), z, &VicRegWeights::default());
    let loss: f32 = terms.loss.into_scalar();
    assert!(loss.abs() < 1e-6, "{loss}");
}
