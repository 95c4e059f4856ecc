//! The parametric body model: types, loaders and linear blend skinning.
//!
//! Canonical frame (glTF): metres, right-handed, +Y up, the body faces +Z, the
//! subject's left is +X. Every loader converts into this frame.
//!
//! Pose convention (SMPL style): each joint carries an axis-angle rotation in its
//! parent's frame; in the rest pose (all zero) every joint frame is axis-aligned
//! with the world. World transform of joint `c` is
//! `G_c = G_parent(c) * [R_c | j_c - j_parent(c)]`, root `G_0 = [R_0 | j_0 + t]`.
//! A vertex is skinned by `sum_c w_c * G_c * [I | -j_c] * v_shaped`.

#![forbid(unsafe_code)]

pub mod asset;
pub mod bvh;
pub mod cpu;
pub mod error;
pub mod fsutil;
pub mod landmarks;
pub mod lbs;
pub mod model;
pub mod obj_mesh;
pub mod pickle;
pub mod poses;
pub mod rotation;
pub mod skin;
pub mod smpl;
pub mod smpl_uv;
pub mod validate;

pub use error::BodyError;
pub use lbs::{Pose, Posed};
pub use model::{
    BodyModel, JointSet, PoseDirs, Rig, SkinWeights, UvLayout, SMPL24_NAMES, SMPL24_PARENTS,
};
pub use skin::SparseSkin;

/// The embedded default body model asset (converted from Anny 0.6.2, CC0 + Apache-2.0).
/// A `static`, so the binary holds one copy: a `const` slice was copied into
/// every crate that used it (9.3 MB each).
pub static DEFAULT_ASSET: &[u8] = include_bytes!("../../../assets/body/anny_body.safetensors");

/// Loads the embedded default body model.
pub fn default_model() -> Result<BodyModel, BodyError> {
    asset::load_bytes(DEFAULT_ASSET, "<embedded default body model>")
}
