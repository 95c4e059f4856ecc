//! The export step of the pipeline: one fitted body to each requested file format.
//! The writers live in densebody-export; this module only chooses and calls them.

use std::path::Path;

use densebody_body::BodyModel;
use densebody_fit::FitResult;

use crate::photo::{CropBox, Photo};
use crate::pipeline::{Format, ReconstructOptions};

/// Everything an exporter needs about one reconstruction.
pub struct ExportContext<'a> {
    pub model: &'a BodyModel,
    pub fit: &'a FitResult,
    /// Crop of the final network pass (maps the fit's x, y to photo pixels).
    pub crop: CropBox,
    pub photo: &'a Photo,
    pub opts: &'a ReconstructOptions,
}

/// Writes `format` to `path` (directly: the caller owns temp naming).
pub fn write(ctx: &ExportContext, path: &Path, format: Format) -> anyhow::Result<()> {
    let _ = ctx;
    anyhow::bail!(
        "cannot write {}: the {} writer is not part of this build yet (densebody-export)",
        path.display(),
        format.extension()
    )
}
