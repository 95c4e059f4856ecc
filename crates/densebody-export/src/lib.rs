//! Rigged avatar export: glTF 2.0 (.glb/.gltf), USD (.usda; .usdc/.usdz via usd-core),
//! OBJ, BVH and the reconstruction JSON; BVH animation of exported avatars.
//!
//! An [`Avatar`] is a body model, one of its rigs, a shape `beta` and a pose on that
//! rig (our convention: `densebody_body::lbs`). Exported skeletons have every joint's
//! local +Y toward its child in the bind pose (Blender's bone convention); the bind
//! ("rest") pose is the A-pose, a T-pose or the fitted pose ([`RestPose`]), and the
//! avatar's pose is written as node rotations on top of it. docs/export.md has details.

#![forbid(unsafe_code)]

pub mod animate;
pub mod error;
pub mod glb;
pub mod gltf_write;
pub mod json;
pub mod obj;
pub mod pose_map;
pub mod scene;
pub mod skeleton;
pub mod texture;
pub mod usd;

pub use animate::{animate_glb, AnimateReport};
pub use densebody_body::poses::t_pose;
pub use error::{ExportError, Result};
pub use json::{FitParams, NamedPoints, Reconstruction};
pub use pose_map::map_pose;
pub use scene::{Placement, Scene, SceneAvatar, SceneCamera};
pub use skeleton::Prepared;
pub use texture::{bake_texture, bake_texture_stats, BakeStats, TextureSource};

use densebody_body::{BodyModel, Pose};
use std::path::Path;

/// Which pose the exported skin is bound in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RestPose {
    /// The fitted pose itself is the bind pose (node rotations are the identity).
    Fitted,
    /// The model's rest A-pose (default).
    #[default]
    A,
    /// Arms horizontal, forearms straight in line with them
    /// ([`densebody_body::poses::t_pose`], also `densebody model export --pose t`).
    T,
}

impl std::str::FromStr for RestPose {
    type Err = ExportError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "fitted" => Ok(RestPose::Fitted),
            "a" => Ok(RestPose::A),
            "t" => Ok(RestPose::T),
            _ => Err(ExportError::Param(format!(
                "unknown rest pose '{s}' (expected fitted, a or t)"
            ))),
        }
    }
}

/// Named rig presets of the CLI (`--rig`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RigPreset {
    /// Mixamo bone names (`mixamorig:Hips`, ...).
    Mixamo,
    /// Unreal-mannequin-like names (`pelvis`, `thigh_l`, ...).
    GameEngine,
    /// CMU BVH names (`Hips`, `LHipJoint`, ...).
    Cmu,
    /// The model's full default rig (fingers, toes, eyes).
    #[default]
    Full,
}

impl std::str::FromStr for RigPreset {
    type Err = ExportError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().replace('_', "-").as_str() {
            "mixamo" => Ok(RigPreset::Mixamo),
            "game-engine" => Ok(RigPreset::GameEngine),
            "cmu" => Ok(RigPreset::Cmu),
            "full" => Ok(RigPreset::Full),
            _ => Err(ExportError::Param(format!(
                "unknown rig '{s}' (expected mixamo, game-engine, cmu or full)"
            ))),
        }
    }
}

impl RigPreset {
    /// The rig name in the body model for this preset.
    pub fn rig_name(self) -> &'static str {
        match self {
            RigPreset::Mixamo => "mixamo",
            RigPreset::GameEngine => "game_engine",
            RigPreset::Cmu => "cmu_mb",
            RigPreset::Full => "default",
        }
    }

    /// The rig index in `model` (the full preset falls back to the fitting rig).
    pub fn resolve(self, model: &BodyModel) -> Result<usize> {
        if let Some(i) = model.rig_index(self.rig_name()) {
            return Ok(i);
        }
        if self == RigPreset::Full {
            return Ok(model.fit_rig);
        }
        Err(ExportError::Param(format!(
            "body model '{}' has no '{}' rig (rigs: {})",
            model.name,
            self.rig_name(),
            model
                .rigs
                .iter()
                .map(|r| r.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )))
    }
}

/// An avatar to export: shape baked into the mesh, pose on the export rig.
#[derive(Debug, Clone)]
pub struct Avatar<'a> {
    pub model: &'a BodyModel,
    /// Index into `model.rigs` of the exported skeleton.
    pub rig: usize,
    /// Shape coefficients (fewer than K: the rest are 0).
    pub beta: Vec<f32>,
    /// Pose on `rig` (our convention; zero rotations = the rest A-pose).
    pub pose: Pose,
}

impl<'a> Avatar<'a> {
    /// An avatar whose pose is already on the export rig.
    pub fn new(model: &'a BodyModel, rig: usize, beta: &[f32], pose: Pose) -> Result<Self> {
        let r = model.rigs.get(rig).ok_or_else(|| {
            ExportError::Param(format!(
                "rig index {rig} out of range ({} rigs)",
                model.rigs.len()
            ))
        })?;
        if pose.rotations.len() != r.joint_names.len() {
            return Err(ExportError::Param(format!(
                "pose has {} rotations, rig '{}' has {} joints",
                pose.rotations.len(),
                r.name,
                r.joint_names.len()
            )));
        }
        model.shaped_vertices(beta)?;
        Ok(Avatar {
            model,
            rig,
            beta: beta.to_vec(),
            pose,
        })
    }

    /// An avatar from a pose on the model's fitting rig, transferred to rig `rig`.
    pub fn from_fit(
        model: &'a BodyModel,
        rig: usize,
        beta: &[f32],
        fit_pose: &Pose,
    ) -> Result<Self> {
        let pose = map_pose(model, model.fit_rig, fit_pose, rig)?;
        Avatar::new(model, rig, beta, pose)
    }

    /// The avatar in its rest A-pose on `rig` of `model`.
    pub fn rest(model: &'a BodyModel, rig: usize, beta: &[f32]) -> Result<Self> {
        let n = model.rigs.get(rig).map_or(0, |r| r.joint_names.len());
        Avatar::new(model, rig, beta, Pose::rest(n))
    }
}

/// Export options shared by the formats.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    pub rest: RestPose,
    /// Add the K shape directions as named morph targets / blend shapes.
    pub shape_keys: bool,
    /// Skin influences per vertex: 4 (default) or 8 (glTF: JOINTS_1/WEIGHTS_1).
    pub influences: usize,
    /// Base-colour texture in the model's UV layout (see [`bake_texture`]).
    pub texture: Option<image::RgbImage>,
    /// Name of the scene / root prim.
    pub name: String,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            rest: RestPose::A,
            shape_keys: false,
            influences: 4,
            texture: None,
            name: "densebody".into(),
        }
    }
}

/// Output formats, chosen by file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Glb,
    Gltf,
    Usda,
    Usdc,
    Usdz,
    Obj,
    Bvh,
    Json,
}

impl Format {
    /// The format of `path` from its extension.
    pub fn from_path(path: &Path) -> Result<Format> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        Ok(match ext.as_deref() {
            Some("glb") => Format::Glb,
            Some("gltf") => Format::Gltf,
            Some("usda") => Format::Usda,
            Some("usdc") | Some("usd") => Format::Usdc,
            Some("usdz") => Format::Usdz,
            Some("obj") => Format::Obj,
            Some("bvh") => Format::Bvh,
            Some("json") => Format::Json,
            _ => {
                return Err(ExportError::Param(format!(
                    "{}: unknown output type (expected .glb, .gltf, .usda, .usdc, .usdz, .obj, .bvh or .json)",
                    path.display()
                )))
            }
        })
    }
}

/// Writes `avatar` to `path` in the format its extension names (not .json: the
/// reconstruction JSON needs fit results, see [`json::write_json`]).
pub fn export(avatar: &Avatar<'_>, opts: &ExportOptions, path: &Path) -> Result<()> {
    export_as(avatar, opts, Format::from_path(path)?, path)
}

/// Writes `avatar` to `path` as `format` (already parsed, whatever the extension).
pub fn export_as(
    avatar: &Avatar<'_>,
    opts: &ExportOptions,
    format: Format,
    path: &Path,
) -> Result<()> {
    match format {
        Format::Glb => gltf_write::write_glb(avatar, opts, path),
        Format::Gltf => gltf_write::write_gltf(avatar, opts, path),
        Format::Usda => usd::write_usda(avatar, opts, path),
        Format::Usdc | Format::Usdz => usd::write_usd_binary(avatar, opts, path),
        Format::Obj => obj::write_obj(avatar, opts, path),
        Format::Bvh => write_bvh(avatar, path),
        Format::Json => Err(ExportError::Param(format!(
            "{}: JSON output needs a reconstruction (use json::write_json)",
            path.display()
        ))),
    }
}

/// Writes the skeleton with the avatar's pose as a one-frame BVH (metres, Y up).
pub fn write_bvh(avatar: &Avatar<'_>, path: &Path) -> Result<()> {
    let b = densebody_body::bvh::Bvh::from_rig(
        avatar.model,
        avatar.rig,
        &avatar.beta,
        std::slice::from_ref(&avatar.pose),
        30.0,
    )?;
    write_atomic(path, b.to_text().as_bytes())
}

/// Temp file + rename in the target folder (`densebody_body::fsutil::write_atomic`).
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    densebody_body::fsutil::write_atomic(path, bytes).map_err(|e| ExportError::io(path, e))
}
