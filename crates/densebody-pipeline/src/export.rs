//! The export step: one fitted body to each requested file. The writers live in
//! densebody-export; this module builds their inputs from a fit, once per
//! reconstruction (the avatar and the texture are shared by every output).
//!
//! Frames: the fit's input frame is the map frame (normalised crop units, x right,
//! y down, z away from the camera, origin at the crop centre at the root's depth).
//! The JSON's "camera frame" is that frame scaled to metres (divided by the fitted
//! scale), so `V_cam = R V_model + t / s` and `params.s` is 1.

use std::path::Path;

use densebody_body::BodyModel;
use densebody_export::json::{
    write_json, FitParams, LandmarkPoint, NamedPoints, PersonEvidence, Reconstruction,
};
use densebody_export::{Avatar, ExportOptions, Format};
use densebody_fit::FitResult;
use densebody_photo::{CropBox, Photo};
use image::RgbImage;

use crate::error::{PipelineError, Result};
use crate::options::{OutputFile, ReconstructOptions};

/// Texture side, pixels.
pub const TEXTURE_SIZE: u32 = 1024;

/// Everything an exporter needs about one reconstruction.
pub struct ExportContext<'a> {
    pub model: &'a BodyModel,
    pub fit: &'a FitResult,
    /// Crop of the final network pass (maps the fit's x, y to photo pixels).
    pub crop: CropBox,
    pub photo: &'a Photo,
    pub opts: &'a ReconstructOptions,
    /// Network weights identifier (file name).
    pub weights: Option<String>,
    /// The person as the pose model saw them.
    pub person: Option<&'a crate::PersonInfo>,
}

/// The reconstruction JSON of a fit (schema in docs/export.md).
pub fn reconstruction(ctx: &ExportContext) -> Result<Reconstruction> {
    let fit = ctx.fit;
    let s = fit.scale;
    let t = fit.translation.map(|v| v / s);
    let joints_3d: Vec<[f32; 3]> = fit.smpl24_input.iter().map(|p| p.map(|v| v / s)).collect();
    let joints_2d: Vec<[f32; 2]> = fit
        .smpl24_input
        .iter()
        .map(|p| {
            let (x, y) = ctx.crop.norm_to_image(f64::from(p[0]), f64::from(p[1]));
            [x as f32, y as f32]
        })
        .collect();
    let rig_name = ctx
        .model
        .rigs
        .get(fit.rig)
        .map(|r| r.name.clone())
        .unwrap_or_default();
    let joints = |e: densebody_export::ExportError| PipelineError::failed("joint names", e);
    Ok(Reconstruction {
        body_model: ctx.model.name.clone(),
        weights: ctx.weights.clone(),
        params: FitParams {
            beta: fit.beta.clone(),
            theta: fit.theta.clone(),
            theta_rig: rig_name,
            s: 1.0,
            R: fit.rotation,
            t,
        },
        joints_3d: NamedPoints::smpl24(joints_3d).map_err(joints)?,
        joints_2d: NamedPoints::smpl24(joints_2d).map_err(joints)?,
        crop_box: ctx.crop.to_f32(),
        fit_residual_mm: fit.residual_mm,
        source: Some(ctx.photo.path.display().to_string()),
        person: ctx.person.map(evidence),
    })
}

/// The JSON's record of what the pose model saw.
fn evidence(p: &crate::PersonInfo) -> PersonEvidence {
    let landmarks = densebody_pose::LANDMARK_NAMES
        .iter()
        .zip(&p.landmarks)
        .zip(p.seen)
        .map(|((n, l), seen)| {
            let point = LandmarkPoint {
                x: l.x,
                y: l.y,
                visibility: l.visibility,
                seen,
            };
            (n.to_string(), point)
        })
        .collect();
    let joints = crate::people::joints_seen(&p.seen);
    PersonEvidence {
        index: p.index,
        count: p.count,
        person_box: p.body_box.to_array().map(|v| v as f32),
        detector_score: p.score,
        landmarks: NamedPoints(landmarks),
        joints_seen: NamedPoints(
            densebody_body::SMPL24_NAMES
                .iter()
                .zip(joints)
                .map(|(n, s)| (n.to_string(), s))
                .collect(),
        ),
    }
}

/// The avatar name: the photo's file stem (the Blender add-on names the armature
/// after it).
pub fn avatar_name(photo: &Path) -> String {
    photo
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "densebody".into())
}

/// The base-colour texture of a reconstruction: each fitted vertex's photo pixel
/// (through the crop) and depth go to densebody-export's baker, which handles
/// occlusion and fills the unseen back from the mirrored side.
pub fn texture(ctx: &ExportContext) -> Result<RgbImage> {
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
    densebody_export::bake_texture(ctx.model, &src, TEXTURE_SIZE).map_err(|e| {
        PipelineError::failed(format!("--texture for {}", ctx.photo.path.display()), e)
    })
}

/// The avatar of a reconstruction and its export options (rig, rest pose, shape
/// keys, influences, texture as asked), named `name`.
pub fn avatar<'a>(ctx: &ExportContext<'a>, name: String) -> Result<(Avatar<'a>, ExportOptions)> {
    let bad = |e: densebody_export::ExportError| PipelineError::failed("the avatar", e);
    let rig = ctx.opts.rig.resolve(ctx.model).map_err(bad)?;
    let avatar = Avatar::from_fit(ctx.model, rig, &ctx.fit.beta, &ctx.fit.pose()).map_err(bad)?;
    let opts = ExportOptions {
        rest: ctx.opts.rest_pose,
        shape_keys: ctx.opts.shape_keys,
        influences: ctx.opts.influences.count(),
        texture: if ctx.opts.texture {
            Some(texture(ctx)?)
        } else {
            None
        },
        name,
    };
    Ok((avatar, opts))
}

/// Writes every output of one reconstruction. The avatar (skeleton, skin, pose)
/// and the texture are built once, only if some output needs them.
pub fn write_all(ctx: &ExportContext, outputs: &[OutputFile]) -> Result<()> {
    let fail = |o: &OutputFile, e: &dyn std::fmt::Display| {
        PipelineError::failed(format!("cannot write {}", o.name.display()), e)
    };
    let mut mesh: Option<(Avatar, ExportOptions)> = None;
    for o in outputs {
        if o.format == Format::Json {
            write_json(&reconstruction(ctx)?, &o.write_to).map_err(|e| fail(o, &e))?;
            continue;
        }
        if mesh.is_none() {
            mesh = Some(avatar(ctx, avatar_name(&ctx.photo.path)).map_err(|e| fail(o, &e))?);
        }
        if let Some((avatar, opts)) = &mesh {
            densebody_export::export_as(avatar, opts, o.format, &o.write_to)
                .map_err(|e| fail(o, &e))?;
        }
    }
    Ok(())
}
