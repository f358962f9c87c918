//! [`ModelConfig`] (which network, with which widths) and [`PacerModel`] (the built network).
//!
//! The config is what `config.json` beside the weights holds, tagged by `kind`:
//!
//! ```json
//! {"kind": "unet", "base_width": 4, "depth": 6, "ctx_width": 8, "ctx_depth": 4,
//!  "fc_dim": 128, "n_pairs": 3, "fusion": "concat"}
//! {"kind": "match", "enc_width": 16, "embed_dim": 32, "heads": 4, "token_layers": 1,
//!  "dec_width": 16}
//! ```
//!
//! Omitted fields take their defaults, so `{"kind": "match"}` is a complete config.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};
use crate::input::ModelInput;
use crate::matchnet::{MatchConfig, PrefMatchNet};
use crate::unet::{CtxPool, PacerUnet, UnetConfig};

/// Which network to build, and its hyper-parameters.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum ModelConfig {
    /// The paper's U-Net ([`PacerUnet`]).
    Unet(UnetConfig),
    /// The context-matching network ([`PrefMatchNet`]).
    Match(MatchConfig),
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig::Unet(UnetConfig::default())
    }
}

impl ModelConfig {
    /// Whether a context of `n` pairs of `side x side` patches fits this network (the checks
    /// of [`PacerModel::check_input`] that concern the context alone), so a front end can
    /// blame the context file rather than the BEV.
    pub fn check_context(&self, n: usize, side_w: usize, side_h: usize) -> Result<()> {
        let (mult, cth) = match self {
            ModelConfig::Unet(u) => {
                if n > u.n_pairs {
                    return Err(ModelError::Input(format!(
                        "{n} pairs, but this unet takes at most n = {}",
                        u.n_pairs
                    )));
                }
                let mult = 1usize << u.ctx_depth.saturating_sub(1);
                match u.ctx_pool {
                    CtxPool::Global => (mult, 2 * side_h),
                    // Each patch must pool to whole rows of its own, so the halves split
                    // between the preferred and the other patch.
                    CtxPool::Halves => (mult, side_h),
                }
            }
            ModelConfig::Match(_) => (8, side_h),
        };
        if !cth.is_multiple_of(mult) || !side_w.is_multiple_of(mult) {
            return Err(ModelError::Input(format!(
                "patches of {side_w} x {side_h} (width x height): the {} network needs patch \
                 sides that are multiples of {}{} (32 is the paper's size)",
                self.kind(),
                mult,
                if cth == side_h {
                    ""
                } else {
                    " (twice the height, for unet)"
                }
            )));
        }
        Ok(())
    }

    /// The `kind` tag: `"unet"` or `"match"`.
    pub fn kind(&self) -> &'static str {
        match self {
            ModelConfig::Unet(_) => "unet",
            ModelConfig::Match(_) => "match",
        }
    }

    /// Checks every hyper-parameter.
    pub fn validate(&self) -> Result<()> {
        match self {
            ModelConfig::Unet(c) => c.validate(),
            ModelConfig::Match(c) => c.validate(),
        }
    }

    /// Number of trainable parameters, from the formulas (no network is built).
    pub fn param_count(&self) -> usize {
        match self {
            ModelConfig::Unet(c) => c.param_count(),
            ModelConfig::Match(c) => c.param_count(),
        }
    }

    /// Whether weights saved for `saved` can start this network ([`crate::load_weights_from`]):
    /// the same config, or a match network that only adds the zero-initialised modulation of
    /// its prior (`context_prior`) to it.
    pub fn can_start_from(&self, saved: &ModelConfig) -> bool {
        self == saved || self.added_tensors(saved).is_some()
    }

    /// Path fragment of the tensors this network has and a `saved` one it extends lacks, if it
    /// extends it.
    pub(crate) fn added_tensors(&self, saved: &ModelConfig) -> Option<&'static str> {
        match (self, saved) {
            (ModelConfig::Match(a), ModelConfig::Match(s)) => {
                let without = MatchConfig {
                    context_prior: false,
                    ..a.clone()
                };
                (a.context_prior && !s.context_prior && without == *s)
                    .then_some(crate::matchnet::CONTEXT_PRIOR_TENSORS)
            }
            _ => None,
        }
    }

    /// Builds the network on `device` with freshly initialised weights (seed the device first
    /// for reproducible weights: `device.seed(s)`).
    pub fn init(&self, device: &Device) -> Result<PacerModel> {
        Ok(match self {
            ModelConfig::Unet(c) => PacerModel::Unet(c.init(device)?),
            ModelConfig::Match(c) => PacerModel::Match(c.init(device)?),
        })
    }

    /// The config as pretty JSON.
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string_pretty(self)
            .map_err(|e| ModelError::Config(format!("cannot serialise: {e}")))
    }

    /// Parses a config from JSON.
    pub fn from_json(text: &str) -> Result<Self> {
        let cfg: ModelConfig =
            serde_json::from_str(text).map_err(|e| ModelError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }
}

/// A built network of either kind.
///
/// It is a burn [`Module`]: train it on an autodiff device, call `valid()` for inference (batch
/// norm then uses its running statistics), save and load it with [`crate::save_model`] /
/// [`crate::load_model`].
// One model lives per process and moves rarely; boxing the larger variant would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum PacerModel {
    /// The paper's U-Net.
    Unet(PacerUnet),
    /// The context-matching network.
    Match(PrefMatchNet),
}

impl PacerModel {
    /// The `kind` tag of its config: `"unet"` or `"match"`.
    pub fn kind(&self) -> &'static str {
        match self {
            PacerModel::Unet(_) => "unet",
            PacerModel::Match(_) => "match",
        }
    }

    /// Checks that `input`'s sizes fit this network: BEV sides multiples of `2^depth` (unet) or
    /// 8 (match); patch sides that survive the context encoder's pools (unet) or multiples of 8
    /// (match); at most `n_pairs` pair slots (unet).
    pub fn check_input(&self, input: &ModelInput) -> Result<()> {
        let [h, w] = input.bev_size();
        let [ph, pw] = input.patch_size();
        let (bev_mult, ctx_mult) = match self {
            PacerModel::Unet(u) => {
                if input.n_pairs() > u.n_pairs() {
                    return Err(ModelError::Input(format!(
                        "{} pair slots, this unet takes n = {}",
                        input.n_pairs(),
                        u.n_pairs()
                    )));
                }
                (1 << u.depth(), [1 << (u.ctx_depth() - 1); 2])
            }
            PacerModel::Match(_) => (8, [8, 8]),
        };
        let (cth, ctw) = match self {
            PacerModel::Unet(_) => (2 * ph, pw),
            PacerModel::Match(_) => (ph, pw),
        };
        if h % bev_mult != 0 || w % bev_mult != 0 {
            return Err(ModelError::Input(format!(
                "BEV {w} x {h} (width x height): {} needs sides that are multiples of {bev_mult}",
                self.kind()
            )));
        }
        if cth % ctx_mult[0] != 0 || ctw % ctx_mult[1] != 0 {
            return Err(ModelError::Input(format!(
                "patches {pw} x {ph} (width x height): {} needs a context of sides multiple of {} ({ctw} x {cth} here)",
                self.kind(),
                ctx_mult[0]
            )));
        }
        Ok(())
    }

    /// Cost logits; the costmap is their sigmoid. Zero (cost 0.5) where the mask is zero.
    ///
    /// # Shapes
    /// - `input`: see [`ModelInput`]
    /// - output: `[B, 1, H, W]`
    ///
    /// # Panics
    /// If [`Self::check_input`] fails for `input`.
    pub fn forward(&self, input: &ModelInput) -> Tensor<4> {
        match self {
            PacerModel::Unet(u) => {
                let packed = input.pack_pairs(u.n_pairs());
                u.forward(input.bev.clone(), input.mask.clone(), packed)
            }
            PacerModel::Match(m) => m.forward(
                input.bev.clone(),
                input.mask.clone(),
                input.context.clone(),
                input.pair_mask.clone(),
            ),
        }
    }

    /// Costmaps in `[0, 1]`: the sigmoid of [`Self::forward`].
    ///
    /// # Shapes
    /// - output: `[B, 1, H, W]`
    pub fn costmap(&self, input: &ModelInput) -> Tensor<4> {
        burn::tensor::activation::sigmoid(self.forward(input))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::unet::Fusion;

    #[test]
    fn config_json_is_tagged_by_kind_and_round_trips() {
        for cfg in [
            ModelConfig::Unet(UnetConfig::default()),
            ModelConfig::Unet(UnetConfig {
                fusion: Fusion::Add,
                ..UnetConfig::paper()
            }),
            ModelConfig::Match(MatchConfig::default()),
        ] {
            let text = cfg.to_json().unwrap();
            assert!(
                text.contains(&format!("\"kind\": \"{}\"", cfg.kind())),
                "{text}"
            );
            assert_eq!(ModelConfig::from_json(&text).unwrap(), cfg);
        }
        assert_eq!(
            ModelConfig::from_json(r#"{"kind": "match"}"#).unwrap(),
            ModelConfig::Match(MatchConfig::default())
        );
        let unet: ModelConfig =
            ModelConfig::from_json(r#"{"kind": "unet", "depth": 5, "fusion": "add"}"#).unwrap();
        assert_eq!(
            unet,
            ModelConfig::Unet(UnetConfig {
                depth: 5,
                fusion: Fusion::Add,
                ..UnetConfig::default()
            })
        );
    }

    #[test]
    fn bad_config_json_is_rejected() {
        for text in [
            r#"{"kind": "resnet"}"#,
            r#"{"kind": "unet", "depht": 3}"#,
            r#"{"kind": "match", "heads": 5}"#,
            r#"{"depth": 3}"#,
        ] {
            assert!(
                matches!(ModelConfig::from_json(text), Err(ModelError::Config(_))),
                "{text}"
            );
        }
    }

    #[test]
    fn per_patch_pooling_needs_each_patch_to_pool_to_whole_rows() {
        // ctx_depth 4: three 2x2 pools, so sides must be multiples of 8. An 8 x 4 patch packs
        // into an 8 x 8 map (fine for the global pool) but its own 4 rows do not pool apart.
        let global = ModelConfig::Unet(UnetConfig::default());
        let halves = ModelConfig::Unet(UnetConfig::reads_context());
        assert!(global.check_context(1, 8, 4).is_ok());
        let e = halves.check_context(1, 8, 4).unwrap_err().to_string();
        assert!(e.contains("8 x 4") && e.contains("multiples of 8"), "{e}");
        assert!(halves.check_context(3, 32, 32).is_ok());
        // Old configs without the new keys read as the plain topology.
        let old = ModelConfig::from_json(r#"{"kind": "unet", "n_pairs": 3}"#).unwrap();
        assert_eq!(old, global);
    }
}
