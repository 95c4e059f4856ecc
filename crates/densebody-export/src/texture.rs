//! Photo texture.
/// Texture inputs.
pub struct TextureSource;
/// Bakes.
pub fn bake_texture() {}
