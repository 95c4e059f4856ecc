//! Several avatars in one file, each at its place in one world frame (the
//! photo's group: `densebody reconstruct --people all --scene`). Each avatar keeps
//! its own skinned mesh and skeleton; a placement (rotation + translation, metres)
//! puts it in the world. Frames as in the single-avatar files: glTF +Y up,
//! metres; USD `upAxis = "Y"`, `metersPerUnit = 1` (docs/export.md, "Scenes").
//!
//! glTF: per avatar a node `<name>` carrying the placement, parent of the
//! avatar's root joint; the skinned mesh node `<name>_body` stays at the scene
//! root (glTF ignores a skinned mesh node's own transform, and the validator
//! warns when it has a parent), so the joints alone place the skin. USD: an
//! `Xform` (the default prim) holding one `SkelRoot` per avatar whose
//! `xformOp:transform` is the placement, and the camera.

use crate::error::{ExportError, Result};
use crate::gltf_write::{self, extras, quat_f32, DocBuilder};
use crate::{usd, write_atomic, Avatar, ExportOptions};
use gltf_json as json;
use nalgebra::{Matrix3, Matrix4, Rotation3, UnitQuaternion, Vector3};
use std::fmt::Write as _;
use std::path::Path;

/// Where an object stands in the world: `world = rotation * local + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Row-major rotation (orthonormal, determinant +1).
    pub rotation: [[f64; 3]; 3],
    /// Metres.
    pub translation: [f64; 3],
}

impl Placement {
    /// Refuses a non-finite placement or a rotation that is not one (1e-4).
    fn checked(&self, what: &str) -> Result<(UnitQuaternion<f64>, Vector3<f64>)> {
        let m = Matrix3::from_fn(|i, j| self.rotation[i][j]);
        let t = Vector3::from(self.translation);
        let orthonormal = (m.transpose() * m - Matrix3::identity()).abs().max() < 1e-4;
        if !m.iter().chain(t.iter()).all(|v| v.is_finite()) || !orthonormal || m.determinant() < 0.0
        {
            return Err(ExportError::Param(format!(
                "scene: the placement of {what} is not a finite rigid motion"
            )));
        }
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        Ok((q, t))
    }

    /// The 4 x 4 (column-vector) matrix.
    fn matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        for i in 0..3 {
            for j in 0..3 {
                m[(i, j)] = self.rotation[i][j];
            }
            m[(i, 3)] = self.translation[i];
        }
        m
    }
}

/// One avatar of a scene.
pub struct SceneAvatar<'a> {
    pub avatar: Avatar<'a>,
    /// `opts.name` names the avatar's node / prim (`person0`); it must be a USD
    /// identifier and unique in the scene.
    pub opts: ExportOptions,
    pub placement: Placement,
}

/// The photo's camera in the scene: placed with glTF's camera axes (local x
/// right, y up, looking along -z), a pinhole of `yfov` (radians) over an image of
/// `aspect` (width / height).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneCamera {
    pub placement: Placement,
    pub yfov: f64,
    pub aspect: f64,
}

/// Avatars (at least one) and the camera, in one world frame.
pub struct Scene<'a> {
    /// The scene's name (glTF scene, USD default prim).
    pub name: String,
    pub avatars: Vec<SceneAvatar<'a>>,
    pub camera: Option<SceneCamera>,
    /// Recorded as the glTF scene's `extras.densebody` and the USD prim's
    /// `customData` (placement method, floor, ...).
    pub info: serde_json::Value,
}

impl Scene<'_> {
    fn check(&self) -> Result<()> {
        if self.avatars.is_empty() {
            return Err(ExportError::Param("scene: no avatar to write".into()));
        }
        let mut names = std::collections::HashSet::new();
        for a in &self.avatars {
            if usd::usd_identifier(&a.opts.name) != a.opts.name || !names.insert(&a.opts.name) {
                return Err(ExportError::Param(format!(
                    "scene: avatar name {:?} is not a unique identifier",
                    a.opts.name
                )));
            }
            a.placement.checked(&a.opts.name)?;
        }
        if let Some(c) = &self.camera {
            c.placement.checked("the camera")?;
            if !(c.yfov > 0.0 && c.yfov < std::f64::consts::PI && c.aspect > 0.0) {
                return Err(ExportError::Param(format!(
                    "scene: camera field of view {} rad, aspect {} out of range",
                    c.yfov, c.aspect
                )));
            }
        }
        Ok(())
    }
}

/// The scene as a glTF document.
pub fn build_gltf(scene: &Scene<'_>) -> Result<DocBuilder> {
    scene.check()?;
    let mut d = DocBuilder::for_model(scene.avatars[0].avatar.model);
    let mut roots = Vec::new();
    for a in &scene.avatars {
        let (nodes, _) = gltf_write::append_avatar(&mut d, &a.avatar, &a.opts)?;
        let (q, t) = a.placement.checked(&a.opts.name)?;
        let person = d.root.push(json::Node {
            name: Some(a.opts.name.clone()),
            translation: Some(gltf_write::vec_f32(&t)),
            rotation: Some(json::scene::UnitQuaternion(quat_f32(&q))),
            children: Some(vec![nodes.root_joint]),
            extras: extras(serde_json::json!({
                "densebody": {
                    "rig": a.avatar.model.rigs[a.avatar.rig].name,
                    "rest_pose": format!("{:?}", a.opts.rest).to_lowercase(),
                    "beta": a.avatar.beta,
                }
            })),
            ..Default::default()
        });
        roots.push(person);
        roots.push(nodes.mesh_node);
    }
    if let Some(c) = &scene.camera {
        let (q, t) = c.placement.checked("the camera")?;
        let cam = d.root.push(json::Camera {
            name: Some("photo_camera".into()),
            type_: json::validation::Checked::Valid(json::camera::Type::Perspective),
            orthographic: None,
            perspective: Some(json::camera::Perspective {
                aspect_ratio: Some(c.aspect as f32),
                yfov: c.yfov as f32,
                zfar: None,
                znear: 0.05,
                extensions: None,
                extras: None,
            }),
            extensions: None,
            extras: None,
        });
        roots.push(d.root.push(json::Node {
            name: Some("camera".into()),
            camera: Some(cam),
            translation: Some(gltf_write::vec_f32(&t)),
            rotation: Some(json::scene::UnitQuaternion(quat_f32(&q))),
            ..Default::default()
        }));
    }
    let s = d.root.push(json::Scene {
        extensions: None,
        extras: extras(serde_json::json!({
            "densebody": {
                "body_model": scene.avatars[0].avatar.model.name,
                "people": scene.avatars.iter().map(|a| &a.opts.name).collect::<Vec<_>>(),
                "scene": scene.info,
            }
        })),
        name: Some(scene.name.clone()),
        nodes: roots,
    });
    d.root.scene = Some(s);
    Ok(d)
}

/// Writes the scene as one binary glTF (.glb).
pub fn write_scene_glb(scene: &Scene<'_>, path: &Path) -> Result<()> {
    write_atomic(path, &build_gltf(scene)?.glb()?)
}

/// The scene as .usda text; `textures[i]` is avatar i's PNG relative to the file.
pub fn usda_text(scene: &Scene<'_>, textures: &[Option<String>]) -> Result<String> {
    scene.check()?;
    let root = usd::usd_identifier(&scene.name);
    let model = scene.avatars[0].avatar.model;
    let mut s = usd::stage_header(model, &root, "densebody scene");
    let info = serde_json::to_string(&scene.info)
        .map_err(|e| ExportError::Param(format!("scene info: {e}")))?;
    let _ = writeln!(
        s,
        "def Xform \"{root}\" (\n    customData = {{\n        string densebody = \"{}\"\n    }}\n)\n{{",
        info.replace('\\', "\\\\").replace('"', "\\\"")
    );
    for (i, a) in scene.avatars.iter().enumerate() {
        let prim = format!("/{root}/{}", a.opts.name);
        let tex = textures.get(i).and_then(|t| t.as_deref());
        usd::write_skel_root(
            &mut s,
            &a.avatar,
            &a.opts,
            &prim,
            Some(&a.placement.matrix()),
            tex,
        )?;
        s.push('\n');
    }
    if let Some(c) = &scene.camera {
        // USD cameras look along -z with +y up, as glTF's; apertures in tenths of
        // a scene unit by convention (mm with metres), focal length likewise.
        let vertical_mm = 24.0;
        let focal_mm = vertical_mm / 2.0 / (c.yfov / 2.0).tan();
        let _ = writeln!(
            s,
            "def Camera \"camera\"\n{{\n    float focalLength = {}\n    float horizontalAperture = {}\n    float verticalAperture = {vertical_mm}\n    float2 clippingRange = (0.05, 1000)\n    matrix4d xformOp:transform = {}\n    uniform token[] xformOpOrder = [\"xformOp:transform\"]\n}}",
            focal_mm as f32,
            (vertical_mm * c.aspect) as f32,
            usd::fmt_matrix(&c.placement.matrix())
        );
    }
    s.push_str("}\n");
    Ok(s)
}

/// Writes the scene as .usda, each textured avatar's PNG beside it
/// (`<stem>_<name>_texture.png`).
pub fn write_scene_usda(scene: &Scene<'_>, path: &Path) -> Result<()> {
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .ok_or_else(|| ExportError::Param(format!("{}: bad file name", path.display())))?;
    let mut textures = Vec::new();
    for a in &scene.avatars {
        textures.push(match &a.opts.texture {
            Some(img) => {
                let name = format!("{stem}_{}_texture.png", a.opts.name);
                usd::write_texture_png(img, &path.with_file_name(&name))?;
                Some(name)
            }
            None => None,
        });
    }
    let text = usda_text(scene, &textures)?;
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests;
