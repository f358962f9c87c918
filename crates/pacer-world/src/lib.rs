//! Synthetic aerial worlds and the camera that views them (section V of the paper: the
//! simulated deployments of training and the benchmark).
//!
//! Flow: [`TerrainLibrary`](pacer_core::TerrainLibrary) -> [`splits`] (which textures a world
//! may draw) -> [`layout`] (where each terrain goes, driven by the library's `terrains.yaml`)
//! -> [`texture`] (real photographs tiled over the layout, shading) -> [`world`] (an aerial map
//! with exact per-pixel labels, saved as `world.png` + `labels.png` + `legend.json`) ->
//! [`bev`] (what a robot at a [`Pose`] sees ahead of it, on the one BEV [`footprint`]) and
//! [`samples`] (views written for a person to look at), and [`fusion`], how views seen from
//! poses fill one map (the benchmark's simulator and the ROS node share it). [`camera`] is the
//! other way in: a calibrated robot camera, its perspective frames of a world, and the
//! ground-plane warp of a frame into the same footprint.
//!
//! This crate knows nothing about training examples, networks or planning: `pacer-data`
//! builds its patch banks and examples on top of it.

pub mod bev;
pub mod camera;
pub mod error;
pub mod footprint;
pub mod fusion;
pub mod layout;
pub(crate) mod noise;
pub mod samples;
pub mod splits;
pub mod texture;
pub mod world;

pub use bev::{render_bev, render_bev_with, BevCamera, BevRenderer, BevView, Pose};
pub use camera::{Camera, CameraError, GroundWarp};
pub use error::{Result, WorldError};
pub use footprint::Footprint;
pub use fusion::{FusedMap, Fusion, RobotRect};
pub use layout::{Layout, WorldStyle};
pub use splits::{Split, SplitRole, TerrainSplits, SPLIT_VERSION};
pub use texture::{PreparedTexture, TexParams};
pub use world::{Legend, LegendEntry, World, WorldConfig, WorldInfo};
