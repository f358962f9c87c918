//! The semantic classifier baseline: a patch classifier over the campus classes, trained on
//! the patch banks (`pacer train-baseline classifier`), whose costmap gives each pixel the
//! cost its predicted class has in the user's label ordering.
//!
//! This is the semantics-based baseline of the paper's section VI (the paper used the same
//! classifier that labelled its training data). Its preference is an [`Ordering`] over class
//! names, and it can only express preferences over the classes it was trained on:
//!
//! - each window's class is the arg-max of the classifier's scores **over the trained classes
//!   that the ordering names** (the user has said which terrains matter; a class the ordering
//!   does not mention is never predicted);
//! - a window costs [`Ordering::cost`] of that class in the full ordering (names the
//!   classifier does not know still take their place in the tiers, so costs do not move when
//!   an ordering also lists unseen terrains);
//! - an ordering that names none of the trained classes is [`BaselineError::Unsupported`]:
//!   unseen terrains cannot be expressed (the paper's "n/a" rows).
//!
//! Costmaps are made by sliding 32 x 32 windows over the BEV (see [`crate::windows`]): hard
//! per-window classes, their costs interpolated bilinearly between window centres.

use std::path::Path;

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use image::RgbImage;
use pacer_core::Costmap;
use pacer_data::Ordering;
use serde::{Deserialize, Serialize};

use crate::error::{BaselineError, Result};
use crate::net::{PatchTrunk, TrunkConfig};
use crate::patches::{fit_square, push_planar};
use crate::store::{load_weights, read_json, save_module, CONFIG_FILE};
use crate::windows::WindowGrid;

/// `kind` of a classifier's `config.json`.
pub const CLASSIFIER_KIND: &str = "classifier";

/// Windows per forward pass at inference (bounds memory for large images).
const INFER_CHUNK: usize = 256;

/// Architecture and inference settings of a classifier (its `config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassifierConfig {
    /// Always [`CLASSIFIER_KIND`].
    pub kind: String,
    /// Class names, in output order.
    pub classes: Vec<String>,
    /// Side of the square patches it classifies.
    pub patch_size: usize,
    /// The CNN.
    pub trunk: TrunkConfig,
    /// Distance between sliding-window centres in costmaps (pixels).
    pub stride: u32,
    /// Windows seeing less than this share of valid pixels are not classified.
    pub min_seen: f32,
}

impl ClassifierConfig {
    /// The default architecture for `classes`: 32 px patches, stem 16 (stride 2), residual
    /// blocks of 24 and 48 channels (about 2 MFLOP per patch), windows every 16 px.
    pub fn new(classes: Vec<String>) -> Self {
        ClassifierConfig {
            kind: CLASSIFIER_KIND.into(),
            classes,
            patch_size: 32,
            trunk: TrunkConfig {
                stem_width: 16,
                stem_stride: 2,
                widths: vec![24, 48],
            },
            stride: 16,
            min_seen: 0.25,
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.kind != CLASSIFIER_KIND {
            return Err(BaselineError::Config(format!(
                "kind `{}` is not `{CLASSIFIER_KIND}`",
                self.kind
            )));
        }
        if self.classes.len() < 2 {
            return Err(BaselineError::Config(
                "a classifier needs at least two classes".into(),
            ));
        }
        let mut sorted = self.classes.clone();
        sorted.sort();
        sorted.dedup();
        if sorted.len() != self.classes.len() {
            return Err(BaselineError::Config("duplicate class name".into()));
        }
        if self.stride == 0 || !(0.0..=1.0).contains(&self.min_seen) {
            return Err(BaselineError::Config(format!(
                "stride {} / min_seen {}",
                self.stride, self.min_seen
            )));
        }
        self.trunk.validate(self.patch_size)
    }

    /// Builds the network with fresh weights on `dev`.
    pub fn init(&self, dev: &Device) -> Result<ClassifierNet> {
        self.validate()?;
        Ok(ClassifierNet {
            trunk: self.trunk.init(dev),
            head: LinearConfig::new(self.trunk.out_dim(), self.classes.len()).init(dev),
        })
    }
}

/// Trunk + linear head: class logits of a batch of patches.
#[derive(Module, Debug)]
pub struct ClassifierNet {
    trunk: PatchTrunk,
    head: Linear,
}

impl ClassifierNet {
    /// # Shapes
    /// - `x`: `[B, 3, s, s]`, RGB in `[0, 1]`
    /// - output: `[B, classes]` logits
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        self.head.forward(self.trunk.forward(x))
    }
}

/// A trained classifier ready for inference.
#[derive(Debug, Clone)]
pub struct Classifier {
    net: ClassifierNet,
    config: ClassifierConfig,
    device: Device,
}

impl Classifier {
    /// Wraps a network (use a non-autodiff device, so batch norm uses its running statistics).
    pub fn new(net: ClassifierNet, config: ClassifierConfig, device: Device) -> Result<Self> {
        config.validate()?;
        Ok(Classifier {
            net,
            config,
            device,
        })
    }

    /// Loads `dir/config.json` and `dir/model.safetensors` onto `device`.
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let config: ClassifierConfig = read_json(&dir.join(CONFIG_FILE))?;
        let mut net = config.init(device)?;
        load_weights(dir, &mut net)?;
        Classifier::new(net, config, device.clone())
    }

    /// Writes `dir/config.json` and `dir/model.safetensors`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        save_module(dir, &self.net, &self.config)
    }

    /// The config.
    pub fn config(&self) -> &ClassifierConfig {
        &self.config
    }

    /// Class names, in output order.
    pub fn classes(&self) -> &[String] {
        &self.config.classes
    }

    /// Sets the sliding-window stride of costmaps (pixels).
    pub fn with_stride(mut self, stride: u32) -> Result<Self> {
        self.config.stride = stride;
        self.config.validate()?;
        Ok(self)
    }

    fn logits(&self, pixels: Vec<f32>, n: usize) -> Result<Vec<f32>> {
        let s = self.config.patch_size;
        let k = self.config.classes.len();
        let mut out = Vec::with_capacity(n * k);
        let per = 3 * s * s;
        for start in (0..n).step_by(INFER_CHUNK) {
            let m = INFER_CHUNK.min(n - start);
            let chunk = pixels[start * per..(start + m) * per].to_vec();
            let x = Tensor::<4>::from_data(TensorData::new(chunk, [m, 3, s, s]), &self.device);
            let v: Vec<f32> = self
                .net
                .forward(x)
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| BaselineError::Input(format!("reading logits back: {e:?}")))?;
            out.extend(v);
        }
        Ok(out)
    }

    /// Class logits of each patch (`[n][classes]`); patches of another size are centre-
    /// cropped or mirror-tiled to the trained side (never resampled).
    pub fn logits_of(&self, patches: &[RgbImage]) -> Result<Vec<Vec<f32>>> {
        let s = self.config.patch_size as u32;
        let mut pixels = Vec::with_capacity(patches.len() * 3 * (s * s) as usize);
        for p in patches {
            push_planar(&fit_square(p, s), &mut pixels);
        }
        let k = self.config.classes.len();
        let flat = self.logits(pixels, patches.len())?;
        Ok(flat.chunks(k).map(<[f32]>::to_vec).collect())
    }

    /// The predicted class index of each patch (arg-max over all classes).
    pub fn predict(&self, patches: &[RgbImage]) -> Result<Vec<usize>> {
        Ok(self
            .logits_of(patches)?
            .iter()
            .map(|l| argmax(l, |_| true).unwrap_or(0))
            .collect())
    }

    /// The costmap of a BEV under a label ordering (see the module docs for what happens to
    /// classes the ordering leaves out). `valid` is the BEV's row-major validity mask; masked
    /// pixels come back masked. Costs are in `[0, 1]`.
    pub fn costmap(&self, bev: &RgbImage, valid: &[bool], ordering: &Ordering) -> Result<Costmap> {
        let classes = &self.config.classes;
        let costs: Vec<Option<f32>> = classes.iter().map(|c| ordering.cost(c)).collect();
        if costs.iter().all(Option::is_none) {
            return Err(BaselineError::Unsupported(format!(
                "the ordering names none of the classifier's classes ({})",
                classes.join(", ")
            )));
        }
        let (w, h) = bev.dimensions();
        let grid = WindowGrid::new((w, h), self.config.patch_size as u32, self.config.stride)?;
        let batch = grid.extract(bev, valid, self.config.min_seen)?;
        let n = batch.kept.len();
        let k = classes.len();
        let scores: Vec<f32> = if n == 0 {
            Vec::new()
        } else {
            let logits = self.logits(batch.pixels, n)?;
            logits
                .chunks(k)
                .map(|l| {
                    let c = argmax(l, |i| costs[i].is_some()).unwrap_or(0);
                    costs[c].unwrap_or(0.0)
                })
                .collect()
        };
        let cost = grid
            .upsample(&batch.kept, &scores)
            .unwrap_or_else(|| vec![0.0; (w * h) as usize]);
        Ok(Costmap::new(h as usize, w as usize, cost, valid.to_vec())?)
    }
}

/// Index of the largest value among those `allowed` (ties: the lowest index).
fn argmax(v: &[f32], allowed: impl Fn(usize) -> bool) -> Option<usize> {
    let mut best: Option<(usize, f32)> = None;
    for (i, &x) in v.iter().enumerate() {
        if allowed(i) && best.is_none_or(|(_, b)| x > b) {
            best = Some((i, x));
        }
    }
    best.map(|(i, _)| i)
}
