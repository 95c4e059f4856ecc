//! Errors of the UV-map crate.

use thiserror::Error;

/// Everything that can go wrong building or using UV-map tables.
#[derive(Debug, Error)]
pub enum UvMapError {
    /// The body model has no UV layout.
    #[error("body model '{0}' has no UV layout")]
    NoUvLayout(String),
    /// The body model has no left/right mirror table (needed for flipping).
    #[error("body model '{0}' has no mirror table")]
    NoMirror(String),
    /// The layout and the model disagree (sizes or index ranges).
    #[error("UV layout '{layout}' does not fit model '{model}': {problem}")]
    LayoutMismatch {
        layout: String,
        model: String,
        problem: String,
    },
    /// A map or per-vertex array has the wrong size.
    #[error("{what}: expected {expected} values, got {got}")]
    Size {
        what: String,
        expected: usize,
        got: usize,
    },
    /// A bad parameter (resolution, crop box, option).
    #[error("invalid parameter: {0}")]
    Param(String),
    /// Data that cannot be encoded into a file format.
    #[error("cannot encode {0}")]
    Encode(String),
    /// An error from the body-model crate (e.g. while posing).
    #[error(transparent)]
    Body(#[from] densebody_body::BodyError),
}

/// Shorthand result type.
pub type Result<T> = std::result::Result<T, UvMapError>;
