//! One module per subcommand.

pub mod data;
pub mod data_examples;
pub mod data_world;
pub mod plan;
