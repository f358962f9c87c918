//! The terrain data engine: patch banks, orderings and the PACER training examples (D_real,
//! D_shuffled, D_synthetic), as in section V of the paper, over the worlds and BEV views of
//! `pacer-world` (re-exported here as [`splits`], [`layout`], [`texture`], [`world`], [`bev`]
//! and [`samples`], so `pacer_data::World` and `pacer_data::bev::BevCamera` keep working).
//!
//! Flow: worlds and views ([`world_source`], or your own frames: [`source`], [`import`]) ->
//! [`bank`] (patches per terrain) + [`ordering`] -> [`dataset`] (examples, their targets and
//! the seeded stream) -> [`preview`] pictures.
//!
//! This crate knows nothing about neural networks or planning.

pub mod augment;
pub mod bank;
pub mod dataset;
pub mod demo;
pub mod error;
pub mod import;
mod ordering;
pub mod posterior;
pub mod preview;
pub mod source;
pub mod world_source;

pub use pacer_world::{bev, camera, footprint, fusion, layout, samples, splits, texture, world};

pub use bank::{BankConfig, PatchBank};
pub use bev::{render_bev, render_bev_with, BevCamera, BevRenderer, BevView, Pose};
pub use dataset::{
    DatasetKind, Example, ExampleConfig, ExampleEngine, ExampleSet, ExampleStream, Phase,
};
pub use error::{DataError, Result};
pub use fusion::{FusedMap, Fusion, RobotRect};
pub use layout::{Layout, WorldStyle};
pub use ordering::Ordering;
pub use source::{FrameSource, ViewSource};
pub use splits::{Split, SplitRole, TerrainSplits, SPLIT_VERSION};
pub use texture::{PreparedTexture, TexParams};
pub use world::{Legend, LegendEntry, World, WorldConfig, WorldInfo};
