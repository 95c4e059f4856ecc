//! A fit's parameters as files (`densebody fit -o`, docs/fitting.md): JSON
//! (parameters, SMPL-24 joints, residual) and SMPL-style `.npz` arrays.

use crate::{FitError, FitResult};
use densebody_body::BodyModel;
use nalgebra::{Matrix3, Vector3};
use std::io::Write;

/// The fit as JSON: `params` (model, rig, similarity, `beta`, `theta` by joint
/// name), `joints_3d` (SMPL-24 names, input frame) and `fit_residual_mm`.
pub fn fit_json(model: &BodyModel, fit: &FitResult) -> serde_json::Value {
    let rig = &model.rigs[fit.rig];
    let theta: serde_json::Map<String, serde_json::Value> = rig
        .joint_names
        .iter()
        .zip(&fit.theta)
        .map(|(n, t)| (n.clone(), serde_json::json!(t)))
        .collect();
    let joints: serde_json::Map<String, serde_json::Value> = model
        .smpl24
        .names
        .iter()
        .zip(&fit.smpl24_input)
        .map(|(n, p)| (n.clone(), serde_json::json!(p)))
        .collect();
    serde_json::json!({
        "params": {"model": model.name, "rig": rig.name, "scale": fit.scale, "rotation": fit.rotation,
                   "translation": fit.translation, "beta": fit.beta, "theta": theta},
        "joints_3d": joints,
        "fit_residual_mm": fit.residual_mm,
    })
}

/// One .npy member: little-endian `dtype` data of `shape`.
fn npy<T: npyz::Serialize + ?Sized>(
    dtype: npyz::DType,
    shape: &[u64],
    items: &[&T],
) -> std::io::Result<Vec<u8>> {
    use npyz::WriterBuilder;
    let mut buf = Vec::new();
    let mut w = npyz::WriteOptions::<T>::new()
        .dtype(dtype)
        .shape(shape)
        .writer(&mut buf)
        .begin_nd()?;
    for x in items {
        w.push(x)?;
    }
    w.finish()?;
    Ok(buf)
}

fn npy_f32(shape: &[u64], data: &[f32]) -> std::io::Result<Vec<u8>> {
    use npyz::AutoSerialize;
    npy::<f32>(
        f32::default_dtype(),
        shape,
        &data.iter().collect::<Vec<_>>(),
    )
}

fn npy_str(names: &[&str]) -> std::io::Result<Vec<u8>> {
    let width = names
        .iter()
        .map(|n| n.chars().count())
        .max()
        .unwrap_or(0)
        .max(1);
    let ts: npyz::TypeStr = format!("<U{width}")
        .parse()
        .map_err(std::io::Error::other)?;
    npy::<str>(npyz::DType::Plain(ts), &[names.len() as u64], names)
}

/// The fit as SMPL-style parameter arrays in an `.npz` (all float32 unless noted).
/// With the fitted pose on the model's fitting rig and the root translation zero:
/// `mesh = scale * pose(betas, [global_orient, body_pose]) + transl` in the mesh's
/// frame. `body_pose` lists the fitting rig's non-root joints in `rig_joint_names`
/// order: 23 * 3 values (SMPL's layout) for a 24-joint SMPL-layout rig; other rigs
/// (the embedded model's 40-joint body rig) keep their own joints, not converted.
/// `origin` names the file in errors.
pub fn fit_npz(model: &BodyModel, fit: &FitResult, origin: &str) -> Result<Vec<u8>, FitError> {
    npz_members(model, fit).map_err(|e| FitError::File {
        path: origin.to_string(),
        msg: format!("cannot encode the fit as .npz: {e}"),
    })
}

fn npz_members(model: &BodyModel, fit: &FitResult) -> std::io::Result<Vec<u8>> {
    let rig = &model.rigs[fit.rig];
    // Input = s R (R_root u + j0) + t = s (R R_root u + j0) + transl with
    // transl = t + s (R j0 - j0): the similarity rotation folds into global_orient.
    let r = Matrix3::from_fn(|i, j| fit.rotation[i][j]);
    let j0 = Vector3::from(fit.joints_model[0]);
    let transl = Vector3::from(fit.translation) + (r * j0 - j0) * fit.scale;
    let body_pose: Vec<f32> = fit.theta[1..].iter().flatten().copied().collect();
    let flat = |v: &[[f32; 3]]| v.iter().flatten().copied().collect::<Vec<f32>>();
    let names: Vec<&str> = model.smpl24.names.iter().map(|s| s.as_str()).collect();
    let rig_names: Vec<&str> = rig.joint_names.iter().map(|s| s.as_str()).collect();
    let nv = fit.vertices_input.len() as u64;
    let members: Vec<(&str, Vec<u8>)> = vec![
        ("betas", npy_f32(&[fit.beta.len() as u64], &fit.beta)?),
        ("global_orient", npy_f32(&[3], &fit.global_orient_input())?),
        ("body_pose", npy_f32(&[body_pose.len() as u64], &body_pose)?),
        ("transl", npy_f32(&[3], &[transl.x, transl.y, transl.z])?),
        ("scale", npy_f32(&[1], &[fit.scale])?),
        ("residual_mm", npy_f32(&[1], &[fit.residual_mm])?),
        (
            "joints",
            npy_f32(
                &[fit.smpl24_input.len() as u64, 3],
                &flat(&fit.smpl24_input),
            )?,
        ),
        ("joint_names", npy_str(&names)?),
        ("rig_joint_names", npy_str(&rig_names)?),
        ("rig", npy_str(&[rig.name.as_str()])?),
        ("vertices", npy_f32(&[nv, 3], &flat(&fit.vertices_input))?),
    ];
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for (name, bytes) in members {
        zip.start_file(format!("{name}.npy"), opts)
            .map_err(std::io::Error::other)?;
        zip.write_all(&bytes)?;
    }
    Ok(zip.finish().map_err(std::io::Error::other)?.into_inner())
}
