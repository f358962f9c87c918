//! PACER's networks: preference-conditioned terrain costmaps from a BEV image and a context of
//! preference pairs (Mao et al., RA-L 2025, section IV).
//!
//! - [`ModelConfig`] picks and sizes a network (`{"kind": "unet", ...}` or
//!   `{"kind": "match", ...}`); [`ModelConfig::init`] builds a [`PacerModel`] on any burn
//!   [`Device`](burn::prelude::Device).
//! - [`unet`]: [`PacerUnet`], the paper's U-Net with a context encoder (release topology;
//!   [`UnetConfig::paper`] has the release's widths, [`UnetConfig::default`] a narrow CPU one).
//! - [`matchnet`]: [`PrefMatchNet`], ours: a shared appearance encoder for BEV pixels and
//!   context patches, cross-attention from pixels to side-tagged patch tokens, a null token
//!   falling back to a learned prior; takes any number of pairs, in any order.
//! - [`ModelInput`]: a batch as tensors, from plain `Vec<f32>` buffers ([`ModelInput::new`],
//!   [`ModelInput::from_raw`]); contexts are `[B, P, 2, 3, h, w]` plus a `[B, P]` pair mask.
//! - [`soft_bce_with_logits`]: the training loss (soft targets, valid pixels only), and
//!   [`level_rank_hinge`], an optional contrast term between the cost levels of a view.
//! - [`save_model`] / [`load_model`]: safetensors weights with `config.json` beside them.
//! - [`fit_bev`]: the one rule for BEV sizes (native `256 x 128`, same-shape sizes resized,
//!   others refused) that every front end applies before the network.
//!
//! [`PacerModel::forward`] gives logits `[B, 1, H, W]`, already multiplied by the mask; the
//! costmap is their sigmoid ([`PacerModel::costmap`]).
//!
//! ```
//! use burn::prelude::*;
//! use pacer_model::{ModelConfig, ModelInput, RawInput, soft_bce_with_logits};
//!
//! let device = Device::flex();
//! let cfg = ModelConfig::from_json(r#"{"kind": "match", "enc_width": 4, "embed_dim": 8,
//!     "heads": 2, "dec_width": 4}"#)?;
//! let model = cfg.init(&device)?;
//! let (b, p, h, w, ph) = (1, 2, 16, 32, 8);
//! let input = ModelInput::from_raw(RawInput {
//!     batch: b, n_pairs: p, bev_size: [h, w], patch_size: [ph, ph],
//!     bev: vec![0.5; b * 3 * h * w], mask: vec![1.0; b * h * w],
//!     context: vec![0.2; b * p * 2 * 3 * ph * ph], pair_mask: None,
//! }, &device)?;
//! model.check_input(&input)?;
//! let logits = model.forward(&input);
//! assert_eq!(logits.dims(), [1, 1, 16, 32]);
//! let target = Tensor::<4>::full([1, 1, 16, 32], 0.5, &device);
//! let loss: f32 = soft_bce_with_logits(logits, target, input.mask.clone()).into_scalar();
//! assert!(loss.is_finite());
//! # Ok::<(), pacer_model::ModelError>(())
//! ```

mod blocks;
pub mod error;
pub mod fast;
pub mod fastgrad;
pub mod fit;
mod infer;
pub mod input;
mod loss;
mod matchnet;
mod model;
pub mod readout;
pub mod schedule;
pub mod store;
mod unet;

pub use error::{ModelError, Result};
pub use fit::{fit_bev, FittedBev};
pub use infer::{bundled_model_dir, load_costmap_model, CostmapGenerator, CostmapModel, Inference};
pub use input::{
    context_pairs, pairs_from_packed, ModelInput, RawInput, BEV_HEIGHT, BEV_WIDTH, PATCH_SIZE,
};
pub use loss::{attention_match_loss, cost_levels, level_rank_hinge, soft_bce_with_logits};
pub use matchnet::{MatchConfig, MatchOutput, PrefMatchNet};
pub use model::{ModelConfig, PacerModel};
pub use readout::Readout;
pub use store::{
    load_config, load_model, load_weights, load_weights_from, model_paths, save_model,
};
pub use unet::{CtxPool, Fusion, PacerUnet, UnetConfig};
