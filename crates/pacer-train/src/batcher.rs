//! Turns [`Example`]s into model tensors: the only place that knows both the data engine's
//! types and the model's input layout. Normalisation (u8 -> [0, 1]) happens here only.

use burn::prelude::*;
use pacer_data::Example;
use pacer_model::input::RawInput;
use pacer_model::ModelInput;

use crate::error::{Result, TrainError};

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
    let first = examples.first().ok_or_else(|| TrainError::Config {
        path: "<batch>".into(),
        problem: "empty batch".into(),
    })?;
    let (w, h) = first.dimensions();
    let (w, h) = (w as usize, h as usize);
    let (pw, ph) = first.context.patch_size();
    let (pw, ph) = (pw as usize, ph as usize);
    let n_pairs = examples.iter().map(|e| e.context.len()).max().unwrap_or(1);
    let b = examples.len();
    let mut bev = vec![0.0f32; b * 3 * h * w];
    let mut mask = vec![0.0f32; b * h * w];
    let mut target = vec![0.0f32; b * h * w];
    let patch_len = 3 * ph * pw;
    let mut context = vec![0.0f32; b * n_pairs * 2 * patch_len];
    let mut pair_mask = vec![0.0f32; b * n_pairs];
    for (i, ex) in examples.iter().enumerate() {
        if ex.dimensions() != first.dimensions()
            || ex.context.patch_size() != first.context.patch_size()
        {
            return Err(TrainError::Config {
                path: "<batch>".into(),
                problem: format!(
                    "example {} has another size than the batch's first",
                    ex.index
                ),
            });
        }
        let plane = h * w;
        for (p, px) in ex.bev.pixels().enumerate() {
            for c in 0..3 {
                bev[(i * 3 + c) * plane + p] = f32::from(px[c]) / 255.0;
            }
        }
        for p in 0..plane {
            if ex.valid[p] {
                mask[i * plane + p] = 1.0;
                target[i * plane + p] = ex.target[p];
            }
        }
        let real = keep.map_or(ex.context.len(), |k| k[i].clamp(1, ex.context.len()));
        for (k, pair) in ex.context.pairs().iter().enumerate().take(real) {
            pair_mask[i * n_pairs + k] = 1.0;
            for (side, patch) in [&pair.preferred, &pair.other].into_iter().enumerate() {
                let base = ((i * n_pairs + k) * 2 + side) * patch_len;
                for (q, px) in patch.image.pixels().enumerate() {
                    for c in 0..3 {
                        context[base + c * ph * pw + q] = f32::from(px[c]) / 255.0;
                    }
                }
            }
        }
    }
    Ok(RawBatch {
        input: RawInput {
            batch: b,
            n_pairs,
            bev_size: [h, w],
            patch_size: [ph, pw],
            bev,
            mask,
            context,
            pair_mask: Some(pair_mask),
        },
        target,
    })
}

impl RawBatch {
    /// Moves the buffers to `device`.
    pub fn to_device(self, device: &Device) -> Result<Batch> {
        let [h, w] = self.input.bev_size;
        let b = self.input.batch;
        let target = Tensor::from_data(TensorData::new(self.target, [b, 1, h, w]), device);
        let input = ModelInput::from_raw(self.input, device)?;
        Ok(Batch { input, target })
    }
}
