//! The one error type of `pacer-baselines`.

use std::path::PathBuf;

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, BaselineError>;

/// Everything that can go wrong training, storing or running a baseline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BaselineError {
    /// A configuration value is out of range or inconsistent with another.
    #[error("invalid baseline config: {0}")]
    Config(String),
    /// Input images, masks or patches whose sizes or contents do not fit.
    #[error("invalid baseline input: {0}")]
    Input(String),
    /// The preference cannot be stated in the baseline's terms (for example an ordering that
    /// names none of the classifier's classes).
    #[error("preference not expressible by this baseline: {0}")]
    Unsupported(String),
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// `config.json` (or the training record) could not be written or parsed.
    #[error("{path}: baseline config: {source}")]
    ConfigFile {
        /// The config file.
        path: PathBuf,
        /// Underlying error.
        source: serde_json::Error,
    },
    /// The weight file could not be written, read, or does not fit the configured network.
    #[error("{path}: weights: {problem}")]
    Weights {
        /// The safetensors file.
        path: PathBuf,
        /// What went wrong.
        problem: String,
    },
    /// A training loss became NaN or infinite.
    #[error("training diverged at step {step}: loss {loss}")]
    Diverged {
        /// Step at which it happened.
        step: u64,
        /// The loss value.
        loss: f64,
    },
    /// An error from `pacer-core` (costmaps, atomic writes, terrain library).
    #[error(transparent)]
    Core(#[from] pacer_core::CoreError),
    /// An error from `pacer-data` (worlds, views, banks, orderings).
    #[error(transparent)]
    Data(#[from] pacer_data::DataError),
}
