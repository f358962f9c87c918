//! The one error type of `pacer-core`.

use std::path::PathBuf;

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, CoreError>;

/// Everything that can go wrong reading, writing or validating core types.
///
/// Each variant names the file (where there is one) and the problem, so the CLI can print it on
/// one line.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CoreError {
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// A file exists but its content is not what the format requires.
    #[error("{path}: {problem}")]
    Format {
        /// File with bad content.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// An image could not be decoded or encoded.
    #[error("{path}: image error: {}", image_error_words(.source))]
    Image {
        /// Image file.
        path: PathBuf,
        /// Underlying error.
        source: image::ImageError,
    },
    /// A preference context is invalid (empty, cyclic, wrong patch size...).
    #[error("{path}: invalid preference context: {problem}")]
    Context {
        /// The context file (or `<memory>`).
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// Arguments that do not fit together (shape mismatch, value out of range...).
    #[error("invalid argument: {0}")]
    Invalid(String),
}

impl CoreError {
    /// Wraps an `std::io::Error` with the path it happened on.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        CoreError::Io {
            path: path.into(),
            source,
        }
    }

    /// A format problem in a named file.
    pub fn format(path: impl Into<PathBuf>, problem: impl Into<String>) -> Self {
        CoreError::Format {
            path: path.into(),
            problem: problem.into(),
        }
    }
}

/// `e` as one readable sentence: the `image` crate's message, with the PNG decoder's Rust
/// `Debug` dump of a chunk type (`ChunkType { type: IHDR, critical: true, ... }`) cut to the
/// chunk's name, and a damaged file said to be one.
pub fn image_error_words(e: &image::ImageError) -> String {
    let mut text = e.to_string();
    const DUMP: &str = "ChunkType { type: ";
    while let Some(at) = text.find(DUMP) {
        let rest = &text[at + DUMP.len()..];
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric())
            .collect();
        let Some(close) = rest.find('}') else { break };
        let end = at + DUMP.len() + close + 1;
        text.replace_range(at..end, &name);
    }
    if text.contains("CRC error") {
        text.push_str(" (the file is damaged: a checksum of its PNG chunks does not match)");
    }
    text
}
