//! `pacer data ...`: the terrain data engine. Each subcommand lives in its own module.

use super::{data_examples, data_world};

/// Subcommands of `pacer data`.
#[derive(Debug, clap::Subcommand)]
pub enum DataCommand {
    /// Print the versioned split of the terrain textures (seen / synthetic-train / unseen-test).
    Splits(data_world::SplitsArgs),
    /// Render an aerial world (world.png, labels.png, legend.json).
    World(data_world::WorldArgs),
    /// Draw rows of (context pairs | BEV | target costmap) for a dataset, like the paper's Fig. 3.
    Preview(data_examples::PreviewArgs),
    /// Import your own labelled BEV frames as patch banks and an example stream.
    Import(data_examples::ImportArgs),
    /// Write a commented terrains.yaml template for a terrain folder, listing its classes.
    InitTerrain(data_world::InitTerrainArgs),
}

/// Runs a `pacer data` subcommand.
pub fn run(cmd: DataCommand) -> anyhow::Result<()> {
    match cmd {
        DataCommand::Splits(a) => data_world::run_splits(a),
        DataCommand::World(a) => data_world::run_world(a),
        DataCommand::Preview(a) => data_examples::run_preview(a),
        DataCommand::Import(a) => data_examples::run_import(a),
        DataCommand::InitTerrain(a) => data_world::run_init_terrain(a),
    }
}
