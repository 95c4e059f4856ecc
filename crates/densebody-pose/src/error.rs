//! Errors of the pose crate: every one names the file or the tensor at fault.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    #[error("pose model {path}: file not found")]
    ModelMissing { path: PathBuf },
    #[error("pose model {path}: cannot read it: {source}")]
    ModelUnreadable {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file exists but does not decode as an ONNX model (truncated, not ONNX,
    /// inconsistent tensors).
    #[error("pose model {path}: not a usable ONNX model: {message}")]
    ModelInvalid { path: PathBuf, message: String },
    #[error("pose model {path}: {problem}")]
    ModelInterface { path: PathBuf, problem: String },
    #[error("pose model {path}: inference failed: {message}")]
    Inference { path: PathBuf, message: String },
    /// A tensor (from a model or handed to a decoder) has the wrong size.
    #[error("pose tensor {tensor}: expected {expected} values, got {got}")]
    BadOutputShape {
        tensor: String,
        expected: usize,
        got: usize,
    },
    #[error("photo of {width}x{height} pixels: {problem}")]
    BadPhoto {
        width: u32,
        height: u32,
        problem: String,
    },
}
