//! Weight files: safetensors weights with the [`ModelConfig`] as `config.json` beside them.
//!
//! The config is the recipe for the architecture and the safetensors file holds only tensors,
//! so loading builds the network from `config.json` first, then fills in the weights (a weight
//! file missing a tensor, or holding one the network lacks, is refused).
//!
//! Layout: `save_model(dir)` writes `dir/model.safetensors` and `dir/config.json`;
//! `save_model(dir/name.safetensors)` writes that file and `dir/config.json`, so several
//! checkpoints of one run can share a directory and its config. Each file is written through a
//! temp file and a rename, so a crash leaves the old file or the new one, never a torn one.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};

use crate::error::{ModelError, Result};
use crate::model::{ModelConfig, PacerModel};

/// File name of the weights when a directory is given.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// File name of the config, beside the weights.
pub const CONFIG_FILE: &str = "config.json";

/// `(weights, config)` paths for a directory or a `.safetensors` path.
pub fn model_paths(path: &Path) -> (PathBuf, PathBuf) {
    let is_file = path.extension().is_some_and(|e| e == "safetensors");
    if is_file {
        let dir = path.parent().unwrap_or_else(|| Path::new(""));
        (path.to_path_buf(), dir.join(CONFIG_FILE))
    } else {
        (path.join(WEIGHTS_FILE), path.join(CONFIG_FILE))
    }
}

/// Saves `model`'s weights and `config` (see the module docs for the paths); returns the path
/// of the weight file.
///
/// `config` must be the one the model was built from; the kinds are checked.
pub fn save_model(path: &Path, model: &PacerModel, config: &ModelConfig) -> Result<PathBuf> {
    if model.kind() != config.kind() {
        return Err(ModelError::Config(format!(
            "saving a {} model with a {} config",
            model.kind(),
            config.kind()
        )));
    }
    let (weights, config_path) = model_paths(path);
    let mut store = SafetensorsStore::from_bytes(None);
    model
        .save_into(&mut store)
        .map_err(|e| ModelError::Weights {
            path: weights.clone(),
            problem: e.to_string(),
        })?;
    let bytes = store.get_bytes().map_err(|e| ModelError::Weights {
        path: weights.clone(),
        problem: e.to_string(),
    })?;
    pacer_core::atomic_write(&weights, &bytes)?;
    let json = serde_json::to_string_pretty(config).map_err(|e| ModelError::ConfigFile {
        path: config_path.clone(),
        source: e,
    })?;
    pacer_core::atomic_write(&config_path, json.as_bytes())?;
    Ok(weights)
}

/// Reads the [`ModelConfig`] beside the weights at `path` (a directory or a `.safetensors`
/// file).
pub fn load_config(path: &Path) -> Result<ModelConfig> {
    let (_, config_path) = model_paths(path);
    let text = std::fs::read_to_string(&config_path).map_err(|e| ModelError::Io {
        path: config_path.clone(),
        source: e,
    })?;
    let cfg: ModelConfig = serde_json::from_str(&text).map_err(|e| ModelError::ConfigFile {
        path: config_path.clone(),
        source: e,
    })?;
    cfg.validate()?;
    Ok(cfg)
}

/// Loads `weights` into `model` (built from a matching config); every tensor of the network
/// must be in the file and every tensor of the file must belong to the network.
pub fn load_weights(model: &mut PacerModel, weights: &Path) -> Result<()> {
    if !weights.is_file() {
        return Err(ModelError::Io {
            path: weights.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such weight file"),
        });
    }
    let mut store = SafetensorsStore::from_file(weights);
    let applied = model
        .load_from(&mut store)
        .map_err(|e| ModelError::Weights {
            path: weights.to_path_buf(),
            problem: e.to_string(),
        })?;
    if !applied.unused.is_empty() {
        return Err(ModelError::Weights {
            path: weights.to_path_buf(),
            problem: format!(
                "tensors not in the configured network: {}",
                applied.unused.join(", ")
            ),
        });
    }
    Ok(())
}

/// Builds the network described by the `config.json` beside `path` on `device` and loads the
/// weights at `path` (a directory or a `.safetensors` file) into it.
pub fn load_model(path: &Path, device: &Device) -> Result<(PacerModel, ModelConfig)> {
    let cfg = load_config(path)?;
    let (weights, _) = model_paths(path);
    let mut model = cfg.init(device)?;
    load_weights(&mut model, &weights)?;
    Ok((model, cfg))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::{ModelInput, RawInput};
    use crate::matchnet::MatchConfig;
    use crate::unet::UnetConfig;

    fn input(dev: &Device) -> ModelInput {
        let (b, p, h, w, ph, pw) = (2, 3, 32, 64, 16, 16);
        let f = |n: usize, k: usize| (0..n).map(|i| ((i * k) % 97) as f32 / 97.0).collect();
        ModelInput::from_raw(
            RawInput {
                batch: b,
                n_pairs: p,
                bev_size: [h, w],
                patch_size: [ph, pw],
                bev: f(b * 3 * h * w, 7),
                mask: (0..b * h * w).map(|i| (i % 5 != 0) as u8 as f32).collect(),
                context: f(b * p * 2 * 3 * ph * pw, 13),
                pair_mask: None,
            },
            dev,
        )
        .unwrap()
    }

    fn small_configs() -> Vec<ModelConfig> {
        vec![
            ModelConfig::Unet(UnetConfig {
                base_width: 4,
                depth: 3,
                ctx_width: 4,
                ctx_depth: 3,
                fc_dim: 16,
                n_pairs: 3,
                ..UnetConfig::default()
            }),
            ModelConfig::Match(MatchConfig {
                enc_width: 4,
                embed_dim: 8,
                heads: 2,
                token_layers: 1,
                dec_width: 4,
            }),
        ]
    }

    #[test]
    fn round_trip_gives_bit_identical_outputs() {
        let dev = Device::flex();
        let x = input(&dev);
        for cfg in small_configs() {
            dev.seed(7);
            // One training-mode forward moves the batch-norm running statistics away from their
            // initial values, so the round trip must carry them too.
            let train_dev = Device::flex().autodiff();
            let model = cfg.init(&train_dev).unwrap();
            let _ = model.forward(&x.to_device(&train_dev));
            let model = model.valid();
            let before: Vec<f32> = model.forward(&x).into_data().try_to_vec::<f32>().unwrap();

            let dir = tempfile::tempdir().unwrap();
            let written = save_model(dir.path(), &model, &cfg).unwrap();
            assert_eq!(written, dir.path().join(WEIGHTS_FILE));
            let (loaded, cfg2) = load_model(dir.path(), &dev).unwrap();
            assert_eq!(cfg2, cfg);
            let after: Vec<f32> = loaded
                .valid()
                .forward(&x)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            assert_eq!(before.len(), after.len());
            assert!(before
                .iter()
                .zip(&after)
                .all(|(a, b)| a.to_bits() == b.to_bits()));

            // A fresh network differs, so the comparison above is not vacuous.
            let fresh: Vec<f32> = cfg
                .init(&dev)
                .unwrap()
                .valid()
                .forward(&x)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            assert!(before.iter().zip(&fresh).any(|(a, b)| a != b));

            // Named checkpoint files share the directory's config.
            let named = dir.path().join("epoch_3.safetensors");
            save_model(&named, &model, &cfg).unwrap();
            let (again, _) = load_model(&named, &dev).unwrap();
            let again: Vec<f32> = again
                .valid()
                .forward(&x)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            assert_eq!(again, after);
            let names: Vec<String> = std::fs::read_dir(dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            assert_eq!(names.len(), 3, "no temp files left: {names:?}");
        }
    }

    #[test]
    fn mismatched_weights_and_missing_files_are_errors() {
        let dev = Device::flex();
        let cfgs = small_configs();
        let dir = tempfile::tempdir().unwrap();
        let unet = cfgs[0].init(&dev).unwrap();
        assert!(matches!(
            save_model(dir.path(), &unet, &cfgs[1]),
            Err(ModelError::Config(_))
        ));
        assert!(matches!(
            load_model(dir.path(), &dev),
            Err(ModelError::Io { .. })
        ));
        save_model(dir.path(), &unet, &cfgs[0]).unwrap();
        // The match net's config with the unet's weights.
        std::fs::write(dir.path().join(CONFIG_FILE), cfgs[1].to_json().unwrap()).unwrap();
        assert!(matches!(
            load_model(dir.path(), &dev),
            Err(ModelError::Weights { .. })
        ));
        // A wider unet: same names, other shapes.
        let wider = match &cfgs[0] {
            ModelConfig::Unet(u) => ModelConfig::Unet(UnetConfig {
                base_width: 8,
                ..u.clone()
            }),
            other => other.clone(),
        };
        std::fs::write(dir.path().join(CONFIG_FILE), wider.to_json().unwrap()).unwrap();
        assert!(load_model(dir.path(), &dev).is_err());
        std::fs::write(dir.path().join(CONFIG_FILE), "{\"kind\": ").unwrap();
        assert!(matches!(
            load_model(dir.path(), &dev),
            Err(ModelError::ConfigFile { .. })
        ));
    }
}
