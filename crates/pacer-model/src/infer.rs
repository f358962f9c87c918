//! Inference: a loaded network that turns a BEV image, its validity mask and a
//! [`PreferenceContext`] into a [`Costmap`]. This is what `pacer costmap`, `pacer demo` and
//! the benchmark call.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use image::RgbImage;
use pacer_core::{Costmap, PreferenceContext};

use crate::error::{ModelError, Result};
use crate::input::{ModelInput, RawInput};
use crate::model::{ModelConfig, PacerModel};
use crate::store::load_model;

/// Directory of the weights shipped in this repository (`models/default`), resolved at compile
/// time from this crate's location so `cargo run` from a clone finds them.
pub fn bundled_model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default")
}

/// A loaded network ready to produce costmaps.
#[derive(Debug, Clone)]
pub struct CostmapGenerator {
    model: PacerModel,
    config: ModelConfig,
    device: Device,
}

impl CostmapGenerator {
    /// Loads `config.json` + weights from a directory or a `.safetensors` path.
    pub fn load(path: &Path, device: &Device) -> Result<Self> {
        let (model, config) = load_model(path, device)?;
        Ok(CostmapGenerator {
            model,
            config,
            device: device.clone(),
        })
    }

    /// Wraps an already built model (inference mode is taken from the device: use a plain one).
    pub fn new(model: PacerModel, config: ModelConfig, device: Device) -> Self {
        CostmapGenerator {
            model,
            config,
            device,
        }
    }

    /// The model's config.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// One costmap per context for the same BEV (one batched forward pass).
    ///
    /// `valid` is the BEV's row-major validity mask; masked pixels come back masked.
    pub fn costmaps(
        &self,
        bev: &RgbImage,
        valid: &[bool],
        contexts: &[&PreferenceContext],
    ) -> Result<Vec<Costmap>> {
        let (w, h) = bev.dimensions();
        let (w, h) = (w as usize, h as usize);
        if valid.len() != w * h {
            return Err(ModelError::Input(format!(
                "mask has {} entries for a {w}x{h} BEV",
                valid.len()
            )));
        }
        let first = contexts
            .first()
            .ok_or_else(|| ModelError::Input("no context given".into()))?;
        let (pw, ph) = first.patch_size();
        let (pw, ph) = (pw as usize, ph as usize);
        let b = contexts.len();
        let p = contexts.iter().map(|c| c.len()).max().unwrap_or(1);
        let plane = h * w;
        let mut bev_buf = vec![0.0f32; b * 3 * plane];
        for (i, px) in bev.pixels().enumerate() {
            for c in 0..3 {
                bev_buf[c * plane + i] = f32::from(px[c]) / 255.0;
            }
        }
        for k in 1..b {
            bev_buf.copy_within(0..3 * plane, k * 3 * plane);
        }
        let mask1: Vec<f32> = valid.iter().map(|&v| f32::from(u8::from(v))).collect();
        let mask: Vec<f32> = (0..b).flat_map(|_| mask1.iter().copied()).collect();
        let patch_len = 3 * ph * pw;
        let mut context = vec![0.0f32; b * p * 2 * patch_len];
        let mut pair_mask = vec![0.0f32; b * p];
        for (i, ctx) in contexts.iter().enumerate() {
            if ctx.patch_size() != first.patch_size() {
                return Err(ModelError::Input(
                    "all contexts must have one patch size".into(),
                ));
            }
            for (k, pair) in ctx.pairs().iter().enumerate() {
                pair_mask[i * p + k] = 1.0;
                for (side, patch) in [&pair.preferred, &pair.other].into_iter().enumerate() {
                    let base = ((i * p + k) * 2 + side) * patch_len;
                    for (q, px) in patch.image.pixels().enumerate() {
                        for c in 0..3 {
                            context[base + c * ph * pw + q] = f32::from(px[c]) / 255.0;
                        }
                    }
                }
            }
        }
        let input = ModelInput::from_raw(
            RawInput {
                batch: b,
                n_pairs: p,
                bev_size: [h, w],
                patch_size: [ph, pw],
                bev: bev_buf,
                mask,
                context,
                pair_mask: Some(pair_mask),
            },
            &self.device,
        )?;
        self.model.check_input(&input)?;
        let out: Vec<f32> = self
            .model
            .costmap(&input)
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| ModelError::Input(format!("reading the costmap back: {e:?}")))?;
        (0..b)
            .map(|i| {
                Ok(Costmap::new(
                    h,
                    w,
                    out[i * plane..(i + 1) * plane].to_vec(),
                    valid.to_vec(),
                )?)
            })
            .collect()
    }

    /// The costmap of one BEV under one context.
    pub fn costmap(
        &self,
        bev: &RgbImage,
        valid: &[bool],
        ctx: &PreferenceContext,
    ) -> Result<Costmap> {
        let mut v = self.costmaps(bev, valid, &[ctx])?;
        v.pop()
            .ok_or_else(|| ModelError::Input("no costmap produced".into()))
    }
}
