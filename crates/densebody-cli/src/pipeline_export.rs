//! The export step of the pipeline: one fitted body to each requested file. The
//! writers live in densebody-export; this module builds their inputs from a fit.
//!
//! Frames: the fit's input frame is the map frame (normalised crop units, x right,
//! y down, z away from the camera, origin at the crop centre at the root's depth).
//! The JSON's "camera frame" is that frame scaled to metres (divided by the fitted
//! scale), so `V_cam = R V_model + t / s` and `params.s` is 1.

use std::path::Path;

use densebody_body::BodyModel;
use densebody_export::json::{write_json, FitParams, NamedPoints, Reconstruction};
use densebody_export::{Avatar, ExportOptions, Format, RestPose, RigPreset};
use densebody_fit::FitResult;

use crate::photo::{CropBox, Photo};
use crate::pipeline::ReconstructOptions;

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
}

/// The reconstruction JSON of a fit (DESIGN.md "Reconstruction JSON").
pub fn reconstruction(ctx: &ExportContext) -> anyhow::Result<Reconstruction> {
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
    let c = ctx.crop;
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
        joints_3d: NamedPoints::smpl24(joints_3d)?,
        joints_2d: NamedPoints::smpl24(joints_2d)?,
        crop_box: [c.x as f32, c.y as f32, c.w as f32, c.h as f32],
        fit_residual_mm: fit.residual_mm,
        source: Some(ctx.photo.path.display().to_string()),
    })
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

/// Writes the file `path` (format from its extension; the caller owns temp naming).
pub fn write(ctx: &ExportContext, path: &Path) -> anyhow::Result<()> {
    let format = Format::from_path(path)?;
    if format == Format::Json {
        write_json(&reconstruction(ctx)?, path)?;
        return Ok(());
    }
    let preset: RigPreset = ctx.opts.rig.parse()?;
    let rest: RestPose = ctx.opts.rest_pose.parse()?;
    let rig = preset.resolve(ctx.model)?;
    let avatar = Avatar::from_fit(ctx.model, rig, &ctx.fit.beta, &ctx.fit.pose())?;
    let texture = if ctx.opts.texture {
        Some(crate::pipeline_texture::texture(ctx)?)
    } else {
        None
    };
    let opts = ExportOptions {
        rest,
        shape_keys: ctx.opts.shape_keys,
        texture,
        name: avatar_name(&ctx.photo.path),
        ..ExportOptions::default()
    };
    densebody_export::export(&avatar, &opts, path)?;
    Ok(())
}
