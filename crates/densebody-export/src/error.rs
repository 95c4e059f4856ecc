//! Errors of the export crate.

use thiserror::Error;

/// Everything that can go wrong exporting or animating an avatar.
#[derive(Debug, Error)]
pub enum ExportError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// An input file is invalid (names the file and the problem).
    #[error("{path}: {problem}")]
    Invalid { path: String, problem: String },
    /// Bad parameters (rig, pose, options).
    #[error("{0}")]
    Param(String),
    /// An optional external tool is missing (says how to install it).
    #[error("{0}")]
    MissingTool(String),
    /// Errors from the body model.
    #[error(transparent)]
    Body(#[from] densebody_body::BodyError),
}

impl ExportError {
    pub(crate) fn invalid(path: impl Into<String>, problem: impl Into<String>) -> Self {
        ExportError::Invalid {
            path: path.into(),
            problem: problem.into(),
        }
    }

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        ExportError::Io {
            path: path.display().to_string(),
            source,
        }
    }
}

/// Result alias.
pub type Result<T, E = ExportError> = std::result::Result<T, E>;
