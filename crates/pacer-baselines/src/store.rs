//! Baseline weight folders: `model.safetensors` (burn's safetensors store) beside a
//! `config.json` that is the recipe for the network, plus `train.json`, the record of the run
//! that made them. Every file goes through [`pacer_core::atomic_write`], so a crash leaves
//! the old file or the new one.
//!
//! Loading builds the network from `config.json`, then fills in the weights; a file missing
//! a tensor, or holding one the network lacks, is refused.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::{BaselineError, Result};

/// Weights file name inside a baseline folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// Config file name inside a baseline folder.
pub const CONFIG_FILE: &str = "config.json";
/// Training record file name inside a baseline folder.
pub const TRAIN_FILE: &str = "train.json";

/// Writes `value` as pretty JSON to `path`, atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut text = serde_json::to_vec_pretty(value).map_err(|e| BaselineError::ConfigFile {
        path: path.to_path_buf(),
        source: e,
    })?;
    text.push(b'\n');
    pacer_core::atomic_write(path, &text)?;
    Ok(())
}

/// Reads JSON from `path`.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read(path).map_err(|e| BaselineError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    serde_json::from_slice(&text).map_err(|e| BaselineError::ConfigFile {
        path: path.to_path_buf(),
        source: e,
    })
}

/// Saves `module` (already through `valid()`) to `dir/model.safetensors` and `config` to
/// `dir/config.json`.
pub fn save_module<M: Module, C: Serialize>(dir: &Path, module: &M, config: &C) -> Result<()> {
    let weights = dir.join(WEIGHTS_FILE);
    let werr = |e: String| BaselineError::Weights {
        path: weights.clone(),
        problem: e,
    };
    let mut store = SafetensorsStore::from_bytes(None);
    module
        .save_into(&mut store)
        .map_err(|e| werr(e.to_string()))?;
    let bytes = store.get_bytes().map_err(|e| werr(e.to_string()))?;
    pacer_core::atomic_write(&weights, &bytes)?;
    write_json(&dir.join(CONFIG_FILE), config)
}

/// Loads `dir/model.safetensors` into `module` (built from the folder's config).
pub fn load_weights<M: Module>(dir: &Path, module: &mut M) -> Result<()> {
    let weights: PathBuf = dir.join(WEIGHTS_FILE);
    if !weights.is_file() {
        return Err(BaselineError::Io {
            path: weights,
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such weight file"),
        });
    }
    let mut store = SafetensorsStore::from_file(&weights);
    let applied = module
        .load_from(&mut store)
        .map_err(|e| BaselineError::Weights {
            path: weights.clone(),
            problem: e.to_string(),
        })?;
    if !applied.unused.is_empty() || !applied.missing.is_empty() || !applied.errors.is_empty() {
        return Err(BaselineError::Weights {
            path: weights,
            problem: format!(
                "does not fit the configured network (missing: {:?}, unexpected: {:?}, errors: {:?})",
                applied.missing, applied.unused, applied.errors
            ),
        });
    }
    Ok(())
}
