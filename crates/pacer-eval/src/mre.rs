//! Margin ranking error and NC1 equivalence error per model and held-out dataset (paper
//! section VI-C, Table V).
//!
//! The held-out examples are D_real, D_shuffled and D_synthetic examples drawn, as in
//! training, from campus worlds with seeds no training, validation, demo or scenario world
//! uses ([`MRE_WORLD_SEED`]), their own patch banks, and the synthetic-train novel textures.
//! The scoring is training's validation code ([`pacer_train::validate`]): `points` valid pixels
//! per example, every pair of them, errors merged over the examples of a dataset.

use std::collections::BTreeMap;

use burn::prelude::Device;
use pacer_core::metrics::RankingErrors;
use pacer_core::TerrainLibrary;
use pacer_data::bank::BankConfig;
use pacer_data::dataset::ExampleConfig;
use pacer_data::world_source::{world_engine, WorldSource};
use pacer_data::{BevCamera, DatasetKind, Example, TerrainSplits};
use pacer_model::PacerModel;
use serde::{Deserialize, Serialize};

use crate::error::Result;

/// World seeds of the held-out example worlds: `MRE_WORLD_SEED + 10 000 seed + i`.
pub const MRE_WORLD_SEED: u64 = 3_500_000;

/// How the held-out sets are made and scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MreConfig {
    /// Examples per dataset.
    pub per_dataset: usize,
    /// Valid points sampled per example (the paper: 500).
    pub points: usize,
    /// Worlds the examples come from.
    pub worlds: usize,
    /// Their side, pixels.
    pub world_size: usize,
    /// Patches per terrain (and per synthetic texture) of their banks.
    pub bank_per_terrain: usize,
    /// Context pairs per example.
    pub pairs: usize,
    /// Inference batch size.
    pub batch: usize,
}

/// The held-out examples: `per_dataset` of each dataset (D_synthetic only when the library
/// has synthetic-train kinds).
pub fn held_out_examples(lib: &TerrainLibrary, cfg: &MreConfig, seed: u64) -> Result<Vec<Example>> {
    let splits = TerrainSplits::new(lib);
    let world_seed = MRE_WORLD_SEED + 10_000 * seed;
    let source = WorldSource::generate(
        lib,
        &splits,
        cfg.worlds.max(1),
        cfg.world_size,
        world_seed,
        &BevCamera::default(),
    )?;
    let bank = BankConfig {
        per_terrain: cfg.bank_per_terrain,
        max_views: 400,
        ..BankConfig::default()
    };
    let config = ExampleConfig {
        pairs: cfg.pairs,
        realistic: pacer_data::Ordering::realistic_of(&lib.meta, pacer_core::TerrainGroup::Campus)?,
        ..ExampleConfig::default()
    };
    let engine = std::sync::Arc::new(world_engine(
        lib, &splits, source, config, &bank, world_seed,
    )?);
    Ok(pacer_data::dataset::held_out_set(
        &engine,
        cfg.per_dataset,
        world_seed,
    )?)
}

/// Ranking errors of `model` on `examples`, per dataset.
pub fn ranking_errors(
    model: &PacerModel,
    examples: &[Example],
    cfg: &MreConfig,
    device: &Device,
) -> Result<BTreeMap<DatasetKind, RankingErrors>> {
    let logits = pacer_train::validate::logits(model, examples, cfg.batch, device)?;
    let report = pacer_train::validate::score(examples, &logits, cfg.points);
    Ok(report
        .per_dataset
        .into_iter()
        .map(|(k, v)| (k, v.ranking))
        .collect())
}
