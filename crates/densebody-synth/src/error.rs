//! Errors of the synthetic-data crate.

use thiserror::Error;

/// Everything that can go wrong generating, writing or reading synthetic samples.
#[derive(Debug, Error)]
pub enum SynthError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its content is invalid (names the file and the problem).
    #[error("{path}: {problem}")]
    Invalid { path: String, problem: String },
    /// The body model cannot be used for synthesis (no UVs, no rig, ...).
    #[error("body model '{model}': {problem}")]
    Model { model: String, problem: String },
    /// Bad configuration values.
    #[error("invalid synthesis configuration: {0}")]
    Config(String),
    /// The body crate refused a pose or shape.
    #[error(transparent)]
    Body(#[from] densebody_body::BodyError),
}

impl SynthError {
    pub(crate) fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        SynthError::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }
    pub(crate) fn invalid(path: impl AsRef<std::path::Path>, problem: impl Into<String>) -> Self {
        SynthError::Invalid {
            path: path.as_ref().display().to_string(),
            problem: problem.into(),
        }
    }
}
