//! Inference: a loaded network that turns a BEV image, its validity mask and a
//! [`PreferenceContext`] into a [`Costmap`]. This is what `pacer costmap`, `pacer demo` and
//! the benchmark call.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use image::RgbImage;
use pacer_core::{Costmap, PreferenceContext};

use crate::error::{ModelError, Result};
use crate::input::{bev_dims, ModelInput, RawInput, Sample};
use crate::model::{ModelConfig, PacerModel};
use crate::store::load_model;

/// Directory of the weights shipped in this repository (`models/default`), resolved at compile
/// time from this crate's location so `cargo run` from a clone finds them.
pub fn bundled_model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default")
}

/// A loaded network that turns one BEV and several contexts into costmaps. Implemented by the
/// burn forward ([`CostmapGenerator`]) and the deployment path ([`crate::fast::FastGenerator`]),
/// which are tested to agree, so callers such as `pacer demo` pick one at run time.
pub trait CostmapModel {
    /// One costmap per context for the same BEV; `valid` is the BEV's row-major validity mask
    /// and masked pixels come back masked.
    fn costmaps(
        &self,
        bev: &RgbImage,
        valid: &[bool],
        contexts: &[&PreferenceContext],
    ) -> Result<Vec<Costmap>>;

    /// The network's config.
    fn model_config(&self) -> &ModelConfig;

    /// Whether `ctx` fits the network (pair count, patch size), before any BEV is read.
    fn check_context(&self, ctx: &PreferenceContext) -> Result<()> {
        let (w, h) = ctx.patch_size();
        self.model_config()
            .check_context(ctx.len(), w as usize, h as usize)
    }

    /// The costmap of one BEV under one context.
    fn costmap(&self, bev: &RgbImage, valid: &[bool], ctx: &PreferenceContext) -> Result<Costmap> {
        let mut v = self.costmaps(bev, valid, &[ctx])?;
        v.pop()
            .ok_or_else(|| ModelError::Input("no costmap produced".into()))
    }
}

/// Which implementation of the network makes the costmaps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Inference {
    /// [`crate::fast::FastGenerator`]: the same network rebuilt for CPU inference (folded
    /// norms, GEMM convolutions, the context encoded once per deployment); tested against
    /// burn to 1e-4 on the logits.
    #[default]
    #[cfg_attr(
        feature = "clap",
        value(help = "Folded, GEMM-based CPU path (same costmaps to 1e-4)")
    )]
    Fast,
    /// [`CostmapGenerator`]: the burn network itself on the flex CPU backend (the reference).
    #[cfg_attr(feature = "clap", value(help = "The burn network (the reference)"))]
    Burn,
}

/// Loads the model at `path` (directory or `.safetensors`) with `inference`; `device` is where
/// [`Inference::Burn`] runs (the fast path is CPU code of its own and ignores it). The caller
/// chooses the device, so a GPU backend is a change at the binary's edge only.
pub fn load_costmap_model(
    path: &Path,
    inference: Inference,
    device: &Device,
) -> Result<Box<dyn CostmapModel>> {
    Ok(match inference {
        Inference::Fast => Box::new(crate::fast::FastGenerator::load(path)?),
        Inference::Burn => Box::new(CostmapGenerator::load(path, device)?),
    })
}

impl CostmapModel for CostmapGenerator {
    fn costmaps(
        &self,
        bev: &RgbImage,
        valid: &[bool],
        contexts: &[&PreferenceContext],
    ) -> Result<Vec<Costmap>> {
        CostmapGenerator::costmaps(self, bev, valid, contexts)
    }

    fn model_config(&self) -> &ModelConfig {
        self.config()
    }
}

impl CostmapModel for crate::fast::FastGenerator {
    fn costmaps(
        &self,
        bev: &RgbImage,
        valid: &[bool],
        contexts: &[&PreferenceContext],
    ) -> Result<Vec<Costmap>> {
        crate::fast::FastGenerator::costmaps(self, bev, valid, contexts)
    }

    fn model_config(&self) -> &ModelConfig {
        self.config()
    }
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
        let (h, w) = bev_dims(bev, valid)?;
        let samples: Vec<Sample<'_>> = contexts
            .iter()
            .map(|ctx| Sample {
                bev,
                valid,
                context: ctx,
                keep: ctx.len(),
            })
            .collect();
        let b = samples.len();
        let plane = h * w;
        let input = ModelInput::from_raw(RawInput::from_samples(&samples)?, &self.device)?;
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
