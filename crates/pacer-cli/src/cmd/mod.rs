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

/// `--inference`: which implementation of the network makes the costmaps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum InferenceArg {
    /// Folded, GEMM-based CPU path (same costmaps to 1e-4).
    Fast,
    /// The burn network.
    Burn,
}

impl From<InferenceArg> for pacer_model::Inference {
    fn from(a: InferenceArg) -> Self {
        match a {
            InferenceArg::Fast => pacer_model::Inference::Fast,
            InferenceArg::Burn => pacer_model::Inference::Burn,
        }
    }
}
