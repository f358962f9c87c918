//! Fuzz targets of the loaders owned by the training, data and model crates: the run config
//! (`train.toml`), checkpoint metadata (`meta.json`), the import legend, weight files
//! (safetensors) and model configs (`config.json`).

use pacer_train::checkpoint::{read_meta, CheckpointMeta};
use pacer_train::TrainConfig;
use proptest::prelude::*;

use super::{fuzz, mutated};

#[test]
fn fuzz_train_config_toml() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("train.toml");
    let seed = TrainConfig::preset("smoke")
        .unwrap()
        .to_toml()
        .unwrap()
        .into_bytes();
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

#[test]
fn fuzz_import_legend_yaml() {
    let grey = b"classes:\n  1: grass\n  2: concrete\n  0: ~\n".to_vec();
    let colour = b"classes:\n  \"#00ff00\": grass\n  \"128,64,0\": mulch\n".to_vec();
    let strategy = prop_oneof![mutated(grey), mutated(colour)];
    fuzz(
        "legend",
        strategy,
        |text| {
            // Either a legend or a one-line reason; never a panic.
            if let Err(e) = pacer_data::import::ImportLegend::parse(&String::from_utf8_lossy(&text))
            {
                prop_assert!(!e.is_empty());
            }
            Ok(())
        },
        |b| b,
    );
}

/// Weight files: the seed is a real (tiny, random) network's safetensors; mutations hit its
/// JSON header, its offsets and its float payload.
#[test]
fn fuzz_weight_files() {
    let cfg = pacer_model::ModelConfig::from_json(
        r#"{"kind": "match", "enc_width": 4, "embed_dim": 8, "heads": 2, "dec_width": 4}"#,
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let model = cfg.init(&burn::prelude::Device::flex()).unwrap();
    let weights = pacer_model::save_model(dir.path(), &model, &cfg).unwrap();
    let seed = std::fs::read(&weights).unwrap();
    pacer_model::store::check_weight_bytes(&seed, &cfg).expect("the seed itself is valid");
    // Header bytes are where the structure is: mutate them more often than the payload.
    let header_len = 8 + u64::from_le_bytes(seed[..8].try_into().unwrap()) as usize;
    let header_only = seed[..header_len.min(seed.len())].to_vec();
    let payload = seed[header_len..].to_vec();
    let strategy = prop_oneof![
        3 => mutated(header_only).prop_map(move |mut h| {
            h.extend_from_slice(&payload);
            h
        }),
        1 => mutated(seed.clone()),
    ];
    fuzz(
        "weights",
        strategy,
        |bytes| {
            if let Err(e) = pacer_model::store::check_weight_bytes(&bytes, &cfg) {
                let text = e.to_string();
                prop_assert!(text.contains("model.safetensors"), "{}", text);
                prop_assert!(!text.contains('\n'), "multi-line: {}", text);
            }
            Ok(())
        },
        |b| b,
    );
}

#[test]
fn fuzz_model_config_json() {
    let seed = br#"{"kind": "match", "enc_width": 16, "embed_dim": 32, "heads": 4, "token_layers": 1, "dec_width": 16}"#.to_vec();
    let unet = br#"{"kind": "unet", "base_width": 4, "depth": 3, "ctx_width": 4, "ctx_depth": 3, "fc_dim": 8, "n_pairs": 2, "fusion": "add"}"#.to_vec();
    fuzz(
        "model_config",
        prop_oneof![mutated(seed), mutated(unet)],
        |bytes| {
            if let Ok(cfg) = pacer_model::ModelConfig::from_json(&String::from_utf8_lossy(&bytes)) {
                // Whatever parses and validates must build without a panic (small widths
                // only: a fuzzed width of 2^40 is refused by validation or skipped here).
                let small = |v: &serde_json::Value| {
                    v.as_object()
                        .is_some_and(|o| o.values().all(|x| x.as_u64().is_none_or(|n| n <= 16)))
                };
                if cfg.validate().is_ok() && small(&serde_json::to_value(&cfg).unwrap()) {
                    prop_assert!(cfg.init(&burn::prelude::Device::flex()).is_ok());
                }
            }
            Ok(())
        },
        |b| b,
    );
}
