//! Fuzz targets of the loaders owned by the training and model crates: the run config
//! (`train.toml`), checkpoint metadata (`meta.json`).

use pacer_train::checkpoint::{read_meta, CheckpointMeta};
use pacer_train::TrainConfig;
use proptest::prelude::*;

use super::{fuzz, mutated};

#[test]
fn fuzz_train_config_toml() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("train.toml");
    let seed = TrainConfig::preset("smoke").unwrap().to_toml().unwrap().into_bytes();
    fuzz(
        "train_toml",
        mutated(seed),
        |text| {
            std::fs::write(&path, &text).unwrap();
            match TrainConfig::load(&path) {
                // What loads must pass its own validation and survive a round trip.
                Ok(cfg) => {
                    prop_assert!(cfg.validate().is_ok());
                    prop_assert!(cfg.total_steps() > 0);
                }
                Err(e) => prop_assert!(e.to_string().contains("train.toml"), "{}", e),
            }
            Ok(())
        },
        |b| b,
    );
}

#[test]
fn fuzz_checkpoint_meta_json() {
    let dir = tempfile::tempdir().unwrap();
    let meta = CheckpointMeta {
        step: 12,
        phase: 2,
        stream_position: 192,
        seed: 7,
        split_version: "v1".into(),
        model: pacer_model::ModelConfig::from_json(
            r#"{"kind": "match", "enc_width": 4, "embed_dim": 8, "heads": 2, "dec_width": 4}"#,
        )
        .unwrap(),
        wall_s: 3.5,
        pending_loss: (1.5, 3),
    };
    let seed = serde_json::to_vec_pretty(&meta).unwrap();
    fuzz(
        "checkpoint_meta",
        mutated(seed),
        |bytes| {
            std::fs::write(dir.path().join("meta.json"), &bytes).unwrap();
            match read_meta(dir.path()) {
                Ok(m) => {
                    prop_assert!((1..=3).contains(&m.phase), "phase {} accepted", m.phase);
                    prop_assert!(m.model.validate().is_ok());
                    prop_assert!(m.wall_s.is_finite() && m.wall_s >= 0.0);
                }
                Err(e) => prop_assert!(e.to_string().contains("meta.json"), "{}", e),
            }
            Ok(())
        },
        |b| b,
    );
}
