//! PACER training (paper section V-C): three phases on D_real, D_real + D_shuffled and all
//! three datasets, each starting from the previous phase's weights.
//!
//! - [`config`]: [`TrainConfig`] (TOML), presets (`default`, `consistent`, `finetune`, `unet`,
//!   `smoke`), CLI overrides;
//! - [`batcher`]: [`Example`](pacer_data::Example)s to [`ModelInput`](pacer_model::ModelInput)
//!   tensors (the only place that knows both);
//! - [`validate`]: validation BCE and margin ranking error on a fixed held-out set;
//! - [`checkpoint`]: safetensors weights + JSON metadata + optimizer state, written atomically,
//!   and exact resume;
//! - [`log`]: the CSV metrics log and the PNG of the curves;
//! - [`trainer`]: the loop.
//!
//! The data stream is a pure function of `(seed, example index)`, so the trainer's only
//! "RNG state" is its step counter: resuming seeks the stream to `step * batch_size`.

mod batcher;
pub mod checkpoint;
mod config;
pub mod data_setup;
pub mod error;
mod log;
mod trainer;
pub mod validate;

pub use config::{OptimConfig, PhaseConfig, Preset, TrainConfig};
pub use error::{Result, TrainError};
pub use trainer::{train, RunOptions, TrainSummary};

#[cfg(test)]
mod testutil;
