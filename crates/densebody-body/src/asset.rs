//! Loading and saving the densebody body-model asset (safetensors; docs/formats.md).

use crate::error::BodyError;
use crate::model::BodyModel;

/// Parses a body-model asset from bytes; `origin` names the source in errors.
pub fn load_bytes(bytes: &[u8], origin: &str) -> Result<BodyModel, BodyError> {
    let _ = bytes;
    Err(BodyError::invalid(origin, "body-model asset loader not implemented yet"))
}
