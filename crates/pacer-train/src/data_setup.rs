//! Builds what training reads: campus training worlds, their example engine (with the
//! synthetic-train novel kinds for D_synthetic) and a fixed validation set from held-out
//! worlds (other seeds, so other layouts) that training never draws from.

use std::path::Path;
use std::sync::Arc;

use pacer_core::{TerrainGroup, TerrainLibrary};
use pacer_data::bank::BankConfig;
use pacer_data::dataset::{held_out_set, ExampleConfig, ExampleEngine};
use pacer_data::splits::{TerrainSplits, SPLIT_VERSION};
use pacer_data::world_source::{world_engine, WorldSource};
use pacer_data::{BevCamera, Example, Ordering};

use crate::config::TrainConfig;
use crate::error::Result;

/// Seeds of validation worlds start here; training worlds use `seed .. seed + worlds`.
const VALIDATION_WORLD_SEED: u64 = 1_000_000;

/// Training engine and validation set.
pub struct TrainingData {
    /// Streams training examples.
    pub engine: Arc<ExampleEngine>,
    /// Fixed held-out examples, `val_examples` of each dataset.
    pub validation: Vec<Example>,
    /// Texture split version.
    pub split_version: String,
}

fn engine(
    lib: &TerrainLibrary,
    splits: &TerrainSplits,
    cfg: &TrainConfig,
    worlds: usize,
    world_seed: u64,
    augment: bool,
) -> Result<Arc<ExampleEngine>> {
    let cam = BevCamera::default();
    let size = cfg.data.world_size as usize;
    let source = WorldSource::generate(lib, splits, worlds, size, world_seed, &cam)?;
    let config = ExampleConfig {
        pairs: cfg.pairs,
        uniform_context_share: cfg.data.uniform_context_share,
        target_rule: cfg.data.target,
        // Validation measures the network on examples as rendered.
        augment: if augment { cfg.data.augment } else { None },
        realistic: Ordering::realistic_of(&lib.meta, TerrainGroup::Campus)?,
        ..ExampleConfig::default()
    };
    let bank = BankConfig {
        per_terrain: cfg.data.bank_per_terrain,
        ..BankConfig::default()
    };
    Ok(Arc::new(world_engine(
        lib, splits, source, config, &bank, world_seed,
    )?))
}

impl TrainingData {
    /// Renders the worlds and banks for `cfg` from the textures in `terrain`.
    pub fn build(cfg: &TrainConfig, terrain: &Path) -> Result<Self> {
        let lib = TerrainLibrary::load(terrain)?;
        let splits = TerrainSplits::new(&lib);
        let train = engine(&lib, &splits, cfg, cfg.data.worlds, cfg.seed, true)?;
        let val_worlds = (cfg.data.worlds / 3).max(1);
        let val_engine = engine(
            &lib,
            &splits,
            cfg,
            val_worlds,
            VALIDATION_WORLD_SEED + cfg.seed,
            false,
        )?;
        let validation = held_out_set(&val_engine, cfg.data.val_examples, cfg.seed)?;
        Ok(TrainingData {
            engine: train,
            validation,
            split_version: SPLIT_VERSION.to_owned(),
        })
    }
}
