//! `--texture`: the photo projected onto the fitted mesh, in the model's UV layout.

use image::RgbImage;

use crate::pipeline_export::ExportContext;

/// The base-colour texture of a reconstruction.
pub fn texture(ctx: &ExportContext) -> anyhow::Result<RgbImage> {
    anyhow::bail!(
        "--texture for {}: texture baking is not available in this build yet (densebody-export bake_texture)",
        ctx.photo.path.display()
    )
}
