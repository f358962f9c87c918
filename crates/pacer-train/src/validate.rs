//! Validation on a fixed held-out example set: soft-target BCE and the ranking errors of
//! [`pacer_core::metrics`] (margin ranking error, NC1), per dataset and overall.

use std::collections::BTreeMap;

use burn::prelude::*;
use pacer_core::metrics::{ranking_errors, RankingErrors};
use pacer_data::{DatasetKind, Example};
use pacer_model::PacerModel;
use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::batcher::raw_batch;
use crate::error::{Result, TrainError};

/// Validation figures of one dataset (or of all).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ValScores {
    /// Mean per-example BCE over valid pixels.
    pub bce: f64,
    /// Ranking errors over sampled points.
    pub ranking: RankingErrors,
    /// Examples scored.
    pub examples: usize,
}

/// Scores per dataset, and all together.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ValReport {
    /// Per dataset.
    pub per_dataset: BTreeMap<DatasetKind, ValScores>,
    /// Over every example.
    pub overall: ValScores,
}

/// Stable soft-target BCE of one logit, in f64.
fn bce(x: f64, y: f64) -> f64 {
    x.max(0.0) - x * y + (-x.abs()).exp().ln_1p()
}

/// The model's logits for each example, row-major `H x W` (batched by `batch`).
pub fn logits(
    model: &PacerModel,
    examples: &[Example],
    batch: usize,
    device: &Device,
) -> Result<Vec<Vec<f32>>> {
    let mut out = Vec::with_capacity(examples.len());
    for chunk in examples.chunks(batch.max(1)) {
        let b = raw_batch(chunk, None)?.into_device(device)?;
        let logits = model.forward(&b.input);
        let [n, _, h, w] = logits.dims();
        let v: Vec<f32> =
            logits
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| TrainError::Config {
                    path: "<validation>".into(),
                    problem: format!("{e:?}"),
                })?;
        for i in 0..n {
            out.push(v[i * h * w..(i + 1) * h * w].to_vec());
        }
    }
    Ok(out)
}

/// Scores logits against the examples' targets. `points` valid pixels per example are drawn
/// (seeded by the example's index) for the ranking errors, as in the paper's VI-C.
pub fn score(examples: &[Example], logits: &[Vec<f32>], points: usize) -> ValReport {
    let mut per: BTreeMap<DatasetKind, (f64, RankingErrors, usize)> = BTreeMap::new();
    for (ex, lg) in examples.iter().zip(logits) {
        let valid: Vec<usize> = (0..ex.valid.len()).filter(|&i| ex.valid[i]).collect();
        if valid.is_empty() {
            continue;
        }
        let ex_bce = valid
            .iter()
            .map(|&i| bce(f64::from(lg[i]), f64::from(ex.target[i])))
            .sum::<f64>()
            / valid.len() as f64;
        let mut rng = ChaCha8Rng::seed_from_u64(ex.index ^ 0x005e_ed0f_7a1d);
        let k = points.min(valid.len());
        let picked: Vec<usize> = sample(&mut rng, valid.len(), k)
            .into_iter()
            .map(|j| valid[j])
            .collect();
        let pred: Vec<f32> = picked
            .iter()
            .map(|&i| 1.0 / (1.0 + (-lg[i]).exp()))
            .collect();
        let tgt: Vec<f32> = picked.iter().map(|&i| ex.target[i]).collect();
        let r = ranking_errors(&pred, &tgt);
        let e = per.entry(ex.dataset).or_default();
        e.0 += ex_bce;
        e.1 = e.1.merge(r);
        e.2 += 1;
    }
    let mut report = ValReport::default();
    let (mut all_bce, mut all_rank, mut all_n) = (0.0, RankingErrors::default(), 0usize);
    for (k, (b, r, n)) in per {
        report.per_dataset.insert(
            k,
            ValScores {
                bce: b / n as f64,
                ranking: r,
                examples: n,
            },
        );
        all_bce += b;
        all_rank = all_rank.merge(r);
        all_n += n;
    }
    report.overall = ValScores {
        bce: if all_n > 0 {
            all_bce / all_n as f64
        } else {
            0.0
        },
        ranking: all_rank,
        examples: all_n,
    };
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bce_matches_direct_formula() {
        for &(x, y) in &[(0.3f64, 0.2f64), (-2.0, 1.0), (5.0, 0.0), (0.0, 0.5)] {
            let s = 1.0 / (1.0 + (-x).exp());
            let direct = -(y * s.ln() + (1.0 - y) * (1.0 - s).ln());
            assert!((bce(x, y) - direct).abs() < 1e-12);
        }
    }
}
