//! One module per subcommand.

pub mod bench;
pub mod costmap;
pub mod data;
pub mod data_examples;
pub mod data_world;
pub mod demo;
pub mod eval;
pub mod plan;
pub mod train;
pub mod train_baseline;
