//! The one error type of `pacer-model`.

use std::path::PathBuf;

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, ModelError>;

/// Everything that can go wrong configuring a network, building its input or storing its weights.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A configuration value is out of range or inconsistent with another.
    #[error("invalid model config: {0}")]
    Config(String),
    /// Input buffers or tensors whose sizes or values do not fit the model or each other.
    #[error("invalid model input: {0}")]
    Input(String),
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// `config.json` could not be written or parsed.
    #[error("{path}: model config: {source}")]
    ConfigFile {
        /// The config file.
        path: PathBuf,
        /// Underlying error.
        source: serde_json::Error,
    },
    /// `config.json` parsed but describes no valid network (a value out of range, or
    /// inconsistent with another).
    #[error("{path}: invalid model config: {problem}")]
    ConfigInvalid {
        /// The config file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// The weight file does not match the checksum file beside it
    /// (`model.safetensors.sha256`).
    #[error("{weights} does not match {checksum}: the file is damaged or was replaced; {detail}")]
    Checksum {
        /// The safetensors file.
        weights: PathBuf,
        /// Its checksum file.
        checksum: PathBuf,
        /// The two digests and what to do.
        detail: String,
    },
    /// The weight file could not be written, read, or does not fit the configured network.
    #[error("{path}: weights: {problem}")]
    Weights {
        /// The safetensors file.
        path: PathBuf,
        /// What went wrong.
        problem: String,
    },
    /// An error from `pacer-core` (atomic writes).
    #[error(transparent)]
    Core(#[from] pacer_core::CoreError),
}
