//! Baseline weight folders: `model.safetensors` (burn's safetensors store) and its checksum
//! `model.safetensors.sha256` beside a `config.json` that is the recipe for the network, plus
//! `train.json`, the record of the run that made them. Every file goes through
//! [`pacer_core::atomic_write`], so a crash leaves the old file or the new one.
//!
//! Loading builds the network from `config.json` (checked: errors name the file), then fills
//! in the weights with `pacer-model`'s checks ([`pacer_model::store::read_weight_file`]): the
//! file's layout against its size, F32 finite values, the checksum where there is one, and
//! every tensor of the network present with its shape, no other.

use std::path::{Path, PathBuf};

use burn::module::Module;
use pacer_model::ModelError;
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

/// A config stored in a weights folder, checked as it is read so that an invalid value is
/// reported against the file.
pub trait StoredConfig: DeserializeOwned {
    /// The config's own validation.
    fn check(&self) -> Result<()>;
}

impl StoredConfig for crate::classifier::ClassifierConfig {
    fn check(&self) -> Result<()> {
        self.validate()
    }
}

impl StoredConfig for crate::sterling::SterlingConfig {
    fn check(&self) -> Result<()> {
        self.validate()
    }
}

/// Reads a config from the JSON file `path` and validates it; a missing file, bad JSON and
/// invalid values are errors naming the file.
pub fn read_json<T: StoredConfig>(path: &Path) -> Result<T> {
    let text = std::fs::read(path).map_err(|e| BaselineError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let value: T = serde_json::from_slice(&text).map_err(|e| BaselineError::ConfigFile {
        path: path.to_path_buf(),
        source: e,
    })?;
    value.check().map_err(|e| BaselineError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()),
    })?;
    Ok(value)
}

/// `pacer-model`'s weight-file errors as this crate's, for the weight file `weights`.
fn weights_error(weights: &Path, e: ModelError) -> BaselineError {
    match e {
        ModelError::Io { path, source } => BaselineError::Io { path, source },
        ModelError::Weights { path, problem } => BaselineError::Weights { path, problem },
        ModelError::Core(c) => BaselineError::Core(c),
        ModelError::Checksum {
            weights,
            checksum,
            detail,
        } => BaselineError::Weights {
            path: weights,
            problem: format!(
                "does not match {}: the file is damaged or was replaced; {detail}",
                checksum.display()
            ),
        },
        other => BaselineError::Weights {
            path: weights.to_path_buf(),
            problem: other.to_string(),
        },
    }
}

/// Saves `module` (already through `valid()`) to `dir/model.safetensors` with its checksum
/// file and `config` to `dir/config.json`.
pub fn save_module<M: Module, C: Serialize>(dir: &Path, module: &M, config: &C) -> Result<()> {
    let weights = dir.join(WEIGHTS_FILE);
    pacer_model::store::save_module_weights(&weights, module)
        .map_err(|e| weights_error(&weights, e))?;
    write_json(&dir.join(CONFIG_FILE), config)
}

/// Loads `dir/model.safetensors` into `module` (built from the folder's config), with the
/// checks of [`pacer_model::store::load_module_weights`].
pub fn load_weights<M: Module>(dir: &Path, module: &mut M) -> Result<()> {
    let weights: PathBuf = dir.join(WEIGHTS_FILE);
    pacer_model::store::load_module_weights(module, &weights)
        .map_err(|e| weights_error(&weights, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classifier::{Classifier, ClassifierConfig};
    use crate::net::TrunkConfig;
    use burn::prelude::Device;

    /// A small classifier saved in a temp dir.
    fn saved() -> (tempfile::TempDir, Classifier) {
        let mut cfg = ClassifierConfig::new(vec!["grass".into(), "concrete".into()]);
        cfg.patch_size = 16;
        cfg.trunk = TrunkConfig {
            stem_width: 4,
            stem_stride: 2,
            widths: vec![4],
        };
        let dev = Device::flex();
        let net = cfg.init(&dev).unwrap();
        let c = Classifier::new(net, cfg, dev).unwrap();
        let dir = tempfile::tempdir().unwrap();
        c.save(dir.path()).unwrap();
        (dir, c)
    }

    fn load_err(dir: &Path) -> String {
        Classifier::load(dir, &Device::flex())
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn baseline_save_writes_a_checksum_that_load_checks() {
        let (dir, _) = saved();
        let weights = dir.path().join(WEIGHTS_FILE);
        let good = std::fs::read(&weights).unwrap();
        let line = std::fs::read_to_string(dir.path().join("model.safetensors.sha256")).unwrap();
        assert_eq!(line, pacer_model::store::checksum_line(&weights, &good));
        Classifier::load(dir.path(), &Device::flex()).unwrap();
        let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
        let mut flipped = good.clone();
        flipped[8 + n + 40] ^= 0x02;
        std::fs::write(&weights, &flipped).unwrap();
        let msg = load_err(dir.path());
        assert!(
            msg.contains("model.safetensors")
                && msg.contains("does not match")
                && msg.contains("model.safetensors.sha256")
                && msg.contains("damaged or was replaced"),
            "{msg}"
        );
    }

    #[test]
    fn damaged_or_non_finite_baseline_weights_are_refused_in_words() {
        let (dir, _) = saved();
        let weights = dir.path().join(WEIGHTS_FILE);
        let good = std::fs::read(&weights).unwrap();
        std::fs::remove_file(pacer_model::store::checksum_path(&weights)).unwrap();
        let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
        let mut nan = good.clone();
        for c in nan[8 + n..].chunks_exact_mut(4) {
            c.copy_from_slice(&f32::NAN.to_le_bytes());
        }
        let cases = [
            (good[..5].to_vec(), "header too small (file is 5 bytes"),
            (
                b"garbage garbage garbage".to_vec(),
                "not a safetensors file",
            ),
            (good[..good.len() - 10].to_vec(), "truncated: tensor"),
            (nan, "non-finite values (first at index 0: NaN)"),
        ];
        for (bytes, needle) in cases {
            std::fs::write(&weights, &bytes).unwrap();
            let msg = load_err(dir.path());
            assert!(
                msg.contains("model.safetensors: weights: ") && msg.contains(needle),
                "{needle}: {msg}"
            );
        }
        std::fs::remove_file(&weights).unwrap();
        let msg = load_err(dir.path());
        assert!(
            msg.contains("model.safetensors: no such weight file"),
            "{msg}"
        );
    }

    #[test]
    fn baseline_config_problems_name_the_config_file() {
        let (dir, c) = saved();
        let config = dir.path().join(CONFIG_FILE);
        std::fs::write(&config, "{\"kind\": ").unwrap();
        let msg = load_err(dir.path());
        assert!(msg.contains("config.json: baseline config"), "{msg}");
        let mut bad = c.config().clone();
        bad.classes = vec!["grass".into()];
        write_json(&config, &bad).unwrap();
        let msg = load_err(dir.path());
        assert!(
            msg.contains("config.json: invalid baseline config: a classifier needs at least two"),
            "{msg}"
        );
        std::fs::remove_file(&config).unwrap();
        assert!(load_err(dir.path()).contains("config.json"));
    }

    #[test]
    fn shipped_baselines_load_with_their_checksums() {
        let dev = Device::flex();
        for name in ["classifier", "sterling"] {
            let dir = crate::bundled_dir(name);
            let w = dir.join(WEIGHTS_FILE);
            assert!(pacer_model::store::checksum_path(&w).is_file(), "{name}");
        }
        Classifier::load(&crate::bundled_dir("classifier"), &dev).unwrap();
        crate::Sterling::load(&crate::bundled_dir("sterling"), &dev).unwrap();
    }
}
