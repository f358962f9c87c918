//! The one error type of `pacer-train`.

use std::path::PathBuf;

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, TrainError>;

/// Training errors.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    /// From the data engine.
    #[error(transparent)]
    Data(#[from] pacer_data::DataError),
    /// From the model crate.
    #[error(transparent)]
    Model(#[from] pacer_model::ModelError),
    /// From core types and I/O.
    #[error(transparent)]
    Core(#[from] pacer_core::CoreError),
    /// A config file or override that does not parse or does not fit.
    #[error("{path}: {problem}")]
    Config {
        /// Config file (or `<override>`).
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A checkpoint that cannot be written or read back.
    #[error("checkpoint {path}: {problem}")]
    Checkpoint {
        /// Checkpoint path.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// `--resume` on a directory that holds no run.
    #[error("no run to resume: {} has no train.toml (start the run without --resume)", run.display())]
    NothingToResume {
        /// The run directory.
        run: PathBuf,
    },
    /// The loss became NaN or infinite.
    #[error("training diverged at step {step}: loss {loss}")]
    Diverged {
        /// Global step.
        step: u64,
        /// The loss value.
        loss: f64,
    },
}
