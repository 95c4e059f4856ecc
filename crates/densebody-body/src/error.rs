//! Errors of the body-model crate.

use thiserror::Error;

/// Everything that can go wrong loading or evaluating a body model.
#[derive(Debug, Error)]
pub enum BodyError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its content is invalid (names the file and the problem).
    #[error("{path}: {problem}")]
    Invalid { path: String, problem: String },
    /// Bad parameters passed to a model function.
    #[error("invalid parameters: {0}")]
    Param(String),
}

impl BodyError {
    /// Shorthand for an invalid-content error.
    pub fn invalid(path: impl Into<String>, problem: impl Into<String>) -> Self {
        BodyError::Invalid {
            path: path.into(),
            problem: problem.into(),
        }
    }
}
