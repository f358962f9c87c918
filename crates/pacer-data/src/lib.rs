//! The terrain data engine: texture splits, aerial worlds, BEV views, patch banks and the
//! PACER training examples (D_real, D_shuffled, D_synthetic), as in section V of the paper.
//!
//! Flow: [`TerrainLibrary`](pacer_core::TerrainLibrary) -> [`splits`] -> [`world`] (an aerial
//! map with exact per-pixel labels) -> [`bev`] (what a robot at a [`Pose`] sees ahead of it) ->
//! patch banks + orderings -> training examples.
//!
//! This crate knows nothing about neural networks or planning.

pub mod augment;
pub mod bank;
pub mod bev;
pub mod dataset;
pub mod error;
pub mod import;
pub mod layout;
pub(crate) mod noise;
pub mod ordering;
pub mod preview;
pub mod samples;
pub mod source;
pub mod splits;
pub mod texture;
pub mod world;
pub mod world_source;

pub use bank::{BankConfig, PatchBank};
pub use bev::{render_bev, render_bev_with, BevCamera, BevRenderer, BevView, Pose};
pub use dataset::{
    DatasetKind, Example, ExampleConfig, ExampleEngine, ExampleSet, ExampleStream, Phase,
};
pub use error::{DataError, Result};
pub use layout::{Layout, WorldStyle};
pub use ordering::Ordering;
pub use source::{FrameSource, ViewSource};
pub use splits::{Split, SplitRole, TerrainSplits, SPLIT_VERSION};
pub use texture::{PreparedTexture, TexParams};
pub use world::{Legend, LegendEntry, World, WorldConfig, WorldInfo};
