//! `--texture`: the photo projected onto the fitted mesh, in the model's UV layout.

use image::RgbImage;

use crate::pipeline_export::ExportContext;

/// Texture side, pixels.
pub const TEXTURE_SIZE: u32 = 1024;

/// The base-colour texture of a reconstruction: each fitted vertex's photo pixel
/// (through the crop) and depth go to densebody-export's baker, which handles
/// occlusion and fills the unseen back from the mirrored side.
pub fn texture(ctx: &ExportContext) -> anyhow::Result<RgbImage> {
    let vertex_image: Vec<[f32; 3]> = ctx
        .fit
        .vertices_input
        .iter()
        .map(|v| {
            let (x, y) = ctx.crop.norm_to_image(f64::from(v[0]), f64::from(v[1]));
            [x as f32, y as f32, v[2]]
        })
        .collect();
    let src = densebody_export::TextureSource {
        photo: &ctx.photo.rgb,
        vertex_image: &vertex_image,
    };
    densebody_export::bake_texture(ctx.model, &src, TEXTURE_SIZE)
        .map_err(|e| anyhow::anyhow!("--texture for {}: {e}", ctx.photo.path.display()))
}
