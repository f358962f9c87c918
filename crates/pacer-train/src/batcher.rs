//! Turns [`Example`]s into model tensors: the only place that knows both the data engine's
//! types and the model's input layout. Normalisation (u8 -> [0, 1]) happens here only.

use burn::prelude::*;
use pacer_data::Example;
use pacer_model::input::{RawInput, Sample};
use pacer_model::{cost_levels, ModelInput};

use crate::error::Result;

/// A batch ready for the model: inputs and the targets the loss compares against.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Model inputs.
    pub input: ModelInput,
    /// `[B, 1, H, W]` target costs in `[0, 1]`.
    pub target: Tensor<4>,
}

/// Plain buffers of a batch before they become tensors.
#[derive(Debug, Clone, PartialEq)]
pub struct RawBatch {
    /// Model input buffers.
    pub input: RawInput,
    /// `[B, 1, H, W]` targets.
    pub target: Vec<f32>,
}

/// Packs examples into buffers. `keep[b]` (if given) is how many of sample `b`'s pairs are
/// real; the rest are marked padding in the pair mask (variable-length training).
pub fn raw_batch(examples: &[Example], keep: Option<&[usize]>) -> Result<RawBatch> {
    let samples: Vec<Sample<'_>> = examples
        .iter()
        .enumerate()
        .map(|(i, ex)| Sample {
            bev: &ex.bev,
            valid: &ex.valid,
            context: &ex.context,
            keep: keep.map_or(ex.context.len(), |k| k[i]),
        })
        .collect();
    let input = RawInput::from_samples(&samples)?;
    let target = examples
        .iter()
        .flat_map(|ex| {
            ex.target
                .iter()
                .zip(&ex.valid)
                .map(|(&t, &v)| if v { t } else { 0.0 })
        })
        .collect();
    Ok(RawBatch { input, target })
}

impl RawBatch {
    /// Moves the buffers to `device`.
    pub fn into_device(self, device: &Device) -> Result<Batch> {
        let [h, w] = self.input.bev_size;
        let b = self.input.batch;
        let target = Tensor::from_data(TensorData::new(self.target, [b, 1, h, w]), device);
        let input = ModelInput::from_raw(self.input, device)?;
        Ok(Batch { input, target })
    }
}

/// The cost levels of each example for [`pacer_model::level_rank_hinge`]: `[B, L, H, W]` level
/// masks and `[B, L]` level costs, `L` the most levels of any example (at least 1).
pub fn level_tensors(examples: &[Example], device: &Device) -> Result<(Tensor<4>, Tensor<2>)> {
    let per: Vec<_> = examples
        .iter()
        .map(|ex| cost_levels(&ex.target, &ex.valid))
        .collect();
    let l = per.iter().map(|(c, _)| c.len()).max().unwrap_or(0).max(1);
    let b = examples.len();
    let [h, w] = examples.first().map_or([0, 0], |ex| {
        [ex.bev.height() as usize, ex.bev.width() as usize]
    });
    let hw = h * w;
    if let Some(ex) = examples.iter().find(|ex| ex.target.len() != hw) {
        return Err(pacer_data::DataError::Invalid(format!(
            "example {}: {} target pixels in a batch of {h} x {w} views",
            ex.index,
            ex.target.len()
        ))
        .into());
    }
    let mut masks = vec![0.0f32; b * l * hw];
    let mut costs = vec![0.0f32; b * l];
    for (s, (levels, index)) in per.iter().enumerate() {
        costs[s * l..][..levels.len()].copy_from_slice(levels);
        for (px, i) in index.iter().enumerate() {
            if let Some(i) = i {
                masks[(s * l + i) * hw + px] = 1.0;
            }
        }
    }
    Ok((
        Tensor::from_data(TensorData::new(masks, [b, l, h, w]), device),
        Tensor::from_data(TensorData::new(costs, [b, l]), device),
    ))
}

/// Targets of [`pacer_model::attention_match_loss`]: for each BEV cell of the attention's grid
/// (`bev / 4`, the cell's centre pixel), an equal share on every real context token (`2P`
/// tokens in (pair, side) order, then the null token) of the pixel's own terrain, or all on
/// the null token where the context names none. Cells whose centre is invalid or unlabelled
/// are masked out. `pairs` is the batch's padded pair count, `keep[b]` (if given) sample
/// `b`'s real pairs. Returns `[B, N, 2P + 1]` targets and the `[B, N]` cell mask.
pub fn attention_targets(
    examples: &[Example],
    keep: Option<&[usize]>,
    pairs: usize,
    device: &Device,
) -> Result<(Tensor<3>, Tensor<2>)> {
    let b = examples.len();
    let [h, w] = examples.first().map_or([0, 0], |ex| {
        [ex.bev.height() as usize, ex.bev.width() as usize]
    });
    let (h4, w4) = (h / 4, w / 4);
    let (n, t) = (h4 * w4, 2 * pairs + 1);
    let mut target = vec![0.0f32; b * n * t];
    let mut mask = vec![0.0f32; b * n];
    for (s, ex) in examples.iter().enumerate() {
        let real = keep.map_or(ex.pairs.len(), |k| k[s]).min(ex.pairs.len());
        if real > pairs || ex.labels.len() != h * w {
            return Err(pacer_data::DataError::Invalid(format!(
                "example {}: {real} pairs or {} labels do not fit a batch of {pairs} pairs and {h} x {w} views",
                ex.index,
                ex.labels.len()
            ))
            .into());
        }
        let names: Vec<&str> = ex.pairs[..real]
            .iter()
            .flat_map(|(a, b)| [a.as_str(), b.as_str()])
            .collect();
        for (cell, row) in target[s * n * t..(s + 1) * n * t]
            .chunks_exact_mut(t)
            .enumerate()
        {
            let px = (cell / w4 * 4 + 2) * w + cell % w4 * 4 + 2;
            let Some(terrain) = ex
                .terrains
                .get(ex.labels[px] as usize)
                .filter(|_| ex.valid[px])
            else {
                continue;
            };
            mask[s * n + cell] = 1.0;
            let matches = names.iter().filter(|&&name| name == terrain).count();
            if matches == 0 {
                row[t - 1] = 1.0;
            } else {
                for (slot, name) in row.iter_mut().zip(&names) {
                    if name == terrain {
                        *slot = 1.0 / matches as f32;
                    }
                }
            }
        }
    }
    Ok((
        Tensor::from_data(TensorData::new(target, [b, n, t]), device),
        Tensor::from_data(TensorData::new(mask, [b, n]), device),
    ))
}
