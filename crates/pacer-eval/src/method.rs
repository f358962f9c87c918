//! The interface between the benchmark and a costmap method ([`CostmapMethod`]), what a method
//! is told about the preference ([`PreferenceSpec`]), and PACER's implementation
//! ([`PacerMethod`]).
//!
//! A method turns one BEV (image + validity mask) into a local [`Costmap`] after being told the
//! preference once per deployment with [`CostmapMethod::prepare`]. The simulator
//! ([`crate::sim`]) calls nothing else, so a baseline is an `impl CostmapMethod for ...` away:
//!
//! ```
//! use image::RgbImage;
//! use pacer_core::Costmap;
//! use pacer_eval::method::{CostmapMethod, PreferenceSpec};
//! use pacer_eval::scenario::Env;
//!
//! /// Costs every pixel by its brightness: dark is cheap, whatever the preference.
//! struct Brightness;
//!
//! impl CostmapMethod for Brightness {
//!     fn name(&self) -> String {
//!         "brightness".into()
//!     }
//!     fn uses_context(&self) -> bool {
//!         false
//!     }
//!     fn prepare(&mut self, _pref: &PreferenceSpec<'_>) -> pacer_eval::Result<()> {
//!         Ok(())
//!     }
//!     fn costmap(&self, bev: &RgbImage, valid: &[bool]) -> pacer_eval::Result<Costmap> {
//!         let cost = bev.pixels().map(|p| f32::from(p[1]) / 255.0).collect();
//!         Ok(Costmap::new(bev.height() as usize, bev.width() as usize, cost, valid.to_vec())?)
//!     }
//! }
//! # let _ = Env::Seen;
//! ```

use std::path::{Path, PathBuf};

use burn::prelude::Device;
use image::RgbImage;
use pacer_core::{Costmap, PreferenceContext};
use pacer_data::bank::PatchBank;
use pacer_data::Ordering;
use pacer_model::fast::{EncodedContext, FastGenerator};
use pacer_model::{CostmapGenerator, ModelConfig, PacerModel};

use crate::error::{EvalError, Result};
use crate::scenario::{ContextKind, Env, PreferenceKind};

/// The preference of one deployment, in every form a method may read. A method reads the
/// forms its paradigm allows: PACER the context; a semantic classifier the ordering over its
/// classes; a representation learner (STERLING) the ordering and labelled patches to rank its
/// clusters with.
#[derive(Debug, Clone, Copy)]
pub struct PreferenceSpec<'a> {
    /// Environment of the world.
    pub env: Env,
    /// Realistic or inverted.
    pub preference: PreferenceKind,
    /// Informative or uninformative context.
    pub context_kind: ContextKind,
    /// The hidden total ordering (with ties) over the world's terrains, most preferred first.
    /// Tiers and ground-truth costs are computed from it.
    pub ordering: &'a Ordering,
    /// The preference context (`n` patch pairs, preferred first) consistent with the ordering.
    pub context: &'a PreferenceContext,
    /// Terrain names of the context's pairs `(preferred, other)`, for logs and reports.
    pub context_pairs: &'a [(String, String)],
    /// Labelled 32 x 32 patches of the world's terrains (cut from BEV views of the world,
    /// keyed by terrain name), for methods that re-fit to each preference.
    pub patches: &'a PatchBank,
}

/// A way of making local costmaps from BEV images: PACER, a baseline, an ablation.
///
/// `Send + Sync`: the suite asks one prepared method for the costmaps of several runs at once,
/// from one thread per core, so [`CostmapMethod::costmap`] takes `&self`.
pub trait CostmapMethod: Send + Sync {
    /// Row name in tables and JSON (`pacer:default`, `classifier`, `sterling`).
    fn name(&self) -> String;

    /// Whether the method can express preferences in `env` (the semantic classifier cannot
    /// over unseen terrains: its rows say n/a, as in the paper).
    fn supports(&self, env: Env) -> bool {
        let _ = env;
        true
    }

    /// Whether the method reads [`PreferenceSpec::context`]. Methods that do not are run once
    /// per (environment, preference) and reported under the informative context: they always
    /// get the true ordering, so an uninformative-context row would not mean anything for
    /// them.
    fn uses_context(&self) -> bool {
        true
    }

    /// Takes in the preference of the next deployment (re-fitting if the method needs to).
    fn prepare(&mut self, pref: &PreferenceSpec<'_>) -> Result<()>;

    /// The local costmap of one BEV (`valid` is its row-major mask); cells outside the mask
    /// come back invalid.
    fn costmap(&self, bev: &RgbImage, valid: &[bool]) -> Result<Costmap>;
}

pub use pacer_model::Inference;

/// PACER: a trained network and the context of the current deployment.
///
/// The burn network is always loaded (the ranking errors run through training's validation
/// code on it); costmaps come from the fast path unless [`Inference::Burn`] is asked for.
pub struct PacerMethod {
    name: String,
    path: PathBuf,
    model: PacerModel,
    generator: CostmapGenerator,
    fast: Option<FastGenerator>,
    context: Option<PreferenceContext>,
    encoded: Option<EncodedContext>,
}

impl std::fmt::Debug for PacerMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PacerMethod")
            .field("name", &self.name)
            .field("path", &self.path)
            .field("fast", &self.fast.is_some())
            .finish()
    }
}

impl PacerMethod {
    /// Loads the model in `path` (a directory with `config.json` and `model.safetensors`, or
    /// the weights file in one), named `pacer:<directory name>`.
    pub fn load(path: &Path, device: &Device, inference: Inference) -> Result<Self> {
        if !path.exists() {
            return Err(EvalError::Scenario(format!(
                "model {} does not exist (train one with `pacer train`, or pass a checkpoint \
                 directory such as runs/NAME/checkpoints/step-XXXXXXXX)",
                path.display()
            )));
        }
        let (model, config) = pacer_model::load_model(path, device)?;
        // A directory names the model; a weights file is named by its folder.
        let named = if path.is_dir() {
            Some(path)
        } else {
            path.parent()
        };
        let name = named
            .and_then(Path::file_name)
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "model".into());
        let mut method = Self::new(
            format!("pacer:{name}"),
            path.to_owned(),
            model,
            config,
            device,
        );
        if inference == Inference::Fast {
            method.fast = Some(FastGenerator::load(path)?);
        }
        Ok(method)
    }

    /// Wraps a model already in memory (burn inference).
    pub fn new(
        name: String,
        path: PathBuf,
        model: PacerModel,
        config: ModelConfig,
        device: &Device,
    ) -> Self {
        let generator = CostmapGenerator::new(model.clone(), config, device.clone());
        PacerMethod {
            name,
            path,
            model,
            generator,
            fast: None,
            context: None,
            encoded: None,
        }
    }

    /// The same model read out with `readout` ([`pacer_model::readout`]), its name suffixed
    /// (`pacer:default+pairs`). The pairs readout runs on the fast path only.
    pub fn with_readout(mut self, readout: pacer_model::Readout) -> Result<Self> {
        if readout == pacer_model::Readout::Network {
            return Ok(self);
        }
        let fast = self.fast.take().ok_or_else(|| {
            EvalError::Scenario(format!(
                "{}: the {readout:?} readout runs on the fast inference path only",
                self.name
            ))
        })?;
        self.fast = Some(fast.with_readout(readout)?);
        self.name += readout.suffix();
        Ok(self)
    }

    /// How its costs are read out of the network.
    pub fn readout(&self) -> pacer_model::Readout {
        self.fast
            .as_ref()
            .map_or(pacer_model::Readout::Network, FastGenerator::readout)
    }

    /// The network (for the margin ranking error).
    pub fn model(&self) -> &PacerModel {
        &self.model
    }

    /// Where it was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl CostmapMethod for PacerMethod {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn prepare(&mut self, pref: &PreferenceSpec<'_>) -> Result<()> {
        self.encoded = match &self.fast {
            Some(f) => Some(f.encode_context(pref.context)?),
            None => None,
        };
        self.context = Some(pref.context.clone());
        Ok(())
    }

    fn costmap(&self, bev: &RgbImage, valid: &[bool]) -> Result<Costmap> {
        let not_ready =
            || EvalError::Scenario(format!("{}: costmap asked before prepare", self.name));
        if let Some(f) = &self.fast {
            let enc = self.encoded.as_ref().ok_or_else(not_ready)?;
            return Ok(f.costmap(bev, valid, enc)?);
        }
        let ctx = self.context.as_ref().ok_or_else(not_ready)?;
        Ok(self.generator.costmap(bev, valid, ctx)?)
    }
}
