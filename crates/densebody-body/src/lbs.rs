//! Shape blending, forward kinematics and linear blend skinning.

use crate::error::BodyError;
use crate::model::{BodyModel, Rig};
use crate::rotation::axis_angle_to_matrix;
use nalgebra::{Matrix3, Matrix4, Vector3};

/// Pose parameters for one rig.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// Per-joint axis-angle rotation in the parent frame (rest frames are world-aligned).
    pub rotations: Vec<[f32; 3]>,
    /// Root translation, metres.
    pub translation: [f32; 3],
}

impl Pose {
    /// The rest pose (all rotations zero) for a rig with `num_joints` joints.
    pub fn rest(num_joints: usize) -> Self {
        Pose {
            rotations: vec![[0.0; 3]; num_joints],
            translation: [0.0; 3],
        }
    }
}

/// The result of posing a body.
#[derive(Debug, Clone)]
pub struct Posed {
    /// Posed vertices, metres.
    pub vertices: Vec<[f32; 3]>,
    /// Posed joint positions (bone heads), metres.
    pub joints: Vec<[f32; 3]>,
    /// World transform per joint: rotation = joint frame orientation, translation = joint position.
    pub world: Vec<Matrix4<f32>>,
    /// Skinning transform per joint: `world * [I | -rest_joint]`.
    pub skinning: Vec<Matrix4<f32>>,
}

fn check_beta(model: &BodyModel, beta: &[f32]) -> Result<(), BodyError> {
    if beta.len() > model.num_shapes {
        return Err(BodyError::Param(format!(
            "{} shape coefficients given, the model has {}",
            beta.len(),
            model.num_shapes
        )));
    }
    if beta.iter().any(|b| !b.is_finite()) {
        return Err(BodyError::Param(
            "shape coefficients contain NaN or inf".into(),
        ));
    }
    Ok(())
}

/// Adds `sum_k beta_k dirs[k]` to `base` (dirs is K x N x 3, direction-major).
fn blend(base: &[[f32; 3]], dirs: &[f32], beta: &[f32]) -> Vec<[f32; 3]> {
    let n = base.len();
    let mut out = base.to_vec();
    for (k, &b) in beta.iter().enumerate() {
        if b == 0.0 {
            continue;
        }
        let d = &dirs[k * n * 3..(k + 1) * n * 3];
        for (o, dv) in out.iter_mut().zip(d.chunks_exact(3)) {
            o[0] += b * dv[0];
            o[1] += b * dv[1];
            o[2] += b * dv[2];
        }
    }
    out
}

impl BodyModel {
    /// Rest-pose vertices for shape `beta` (fewer than K coefficients: the rest are 0).
    pub fn shaped_vertices(&self, beta: &[f32]) -> Result<Vec<[f32; 3]>, BodyError> {
        check_beta(self, beta)?;
        Ok(blend(&self.template, &self.shape_dirs, beta))
    }

    /// Rest-pose joints J(beta) of rig `rig`.
    pub fn rest_joints(&self, rig: usize, beta: &[f32]) -> Result<Vec<[f32; 3]>, BodyError> {
        check_beta(self, beta)?;
        let r = self.rig_checked(rig)?;
        Ok(blend(&r.joint_template, &r.joint_shape_dirs, beta))
    }

    /// Rest-pose bone tails of rig `rig` for shape `beta`.
    pub fn rest_tails(&self, rig: usize, beta: &[f32]) -> Result<Vec<[f32; 3]>, BodyError> {
        check_beta(self, beta)?;
        let r = self.rig_checked(rig)?;
        Ok(blend(&r.tail_template, &r.tail_shape_dirs, beta))
    }

    pub(crate) fn rig_checked(&self, rig: usize) -> Result<&Rig, BodyError> {
        self.rigs.get(rig).ok_or_else(|| {
            BodyError::Param(format!(
                "rig index {rig} out of range ({} rigs)",
                self.rigs.len()
            ))
        })
    }

    /// Poses the body: shape, pose correctives (if any), forward kinematics, LBS.
    pub fn pose(&self, rig: usize, beta: &[f32], pose: &Pose) -> Result<Posed, BodyError> {
        let r = self.rig_checked(rig)?;
        let nj = r.joint_names.len();
        if pose.rotations.len() != nj {
            return Err(BodyError::Param(format!(
                "pose has {} joint rotations, rig '{}' has {nj} joints",
                pose.rotations.len(),
                r.name
            )));
        }
        if pose
            .rotations
            .iter()
            .flatten()
            .chain(pose.translation.iter())
            .any(|x| !x.is_finite())
        {
            return Err(BodyError::Param("pose contains NaN or inf".into()));
        }
        let mut shaped = self.shaped_vertices(beta)?;
        let rest_j = self.rest_joints(rig, beta)?;
        let rots: Vec<Matrix3<f32>> = pose
            .rotations
            .iter()
            .map(|&a| axis_angle_to_matrix(a))
            .collect();
        if let Some(pd) = &self.pose_dirs {
            apply_pose_dirs(&mut shaped, pd, &rots)?;
        }
        let world = forward_kinematics(r, &rest_j, &rots, pose.translation);
        let skinning: Vec<Matrix4<f32>> = world
            .iter()
            .zip(&rest_j)
            .map(|(g, j)| g * Matrix4::new_translation(&Vector3::new(-j[0], -j[1], -j[2])))
            .collect();
        let vertices = skin_vertices(&shaped, &r.skin, &skinning);
        let joints = world
            .iter()
            .map(|g| [g[(0, 3)], g[(1, 3)], g[(2, 3)]])
            .collect();
        Ok(Posed {
            vertices,
            joints,
            world,
            skinning,
        })
    }

    /// The 24 SMPL-named joints from the posed joints of rig `self.smpl24.rig`.
    pub fn smpl24_joints(&self, posed_joints: &[[f32; 3]]) -> Vec<[f32; 3]> {
        self.smpl24
            .terms
            .iter()
            .map(|terms| {
                let mut p = [0.0f32; 3];
                for &(j, w) in terms {
                    for a in 0..3 {
                        p[a] += w * posed_joints[j][a];
                    }
                }
                p
            })
            .collect()
    }
}

/// World transforms from rest joints and local rotations (parents precede children).
pub fn forward_kinematics(
    rig: &Rig,
    rest_joints: &[[f32; 3]],
    rots: &[Matrix3<f32>],
    translation: [f32; 3],
) -> Vec<Matrix4<f32>> {
    let mut world: Vec<Matrix4<f32>> = Vec::with_capacity(rest_joints.len());
    for (c, j) in rest_joints.iter().enumerate() {
        let mut local = rots[c].to_homogeneous();
        match rig.parents[c] {
            Some(p) => {
                let pj = rest_joints[p];
                local[(0, 3)] = j[0] - pj[0];
                local[(1, 3)] = j[1] - pj[1];
                local[(2, 3)] = j[2] - pj[2];
                let g = world[p] * local;
                world.push(g);
            }
            None => {
                local[(0, 3)] = j[0] + translation[0];
                local[(1, 3)] = j[1] + translation[1];
                local[(2, 3)] = j[2] + translation[2];
                world.push(local);
            }
        }
    }
    world
}

/// Linear blend skinning of `verts` with per-joint skinning transforms.
pub fn skin_vertices(
    verts: &[[f32; 3]],
    skin: &crate::model::SkinWeights,
    skinning: &[Matrix4<f32>],
) -> Vec<[f32; 3]> {
    let m = skin.influences;
    verts
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let mut acc = Matrix4::<f32>::zeros();
            for s in 0..m {
                let w = skin.weights[i * m + s];
                if w != 0.0 {
                    acc += skinning[skin.joints[i * m + s] as usize] * w;
                }
            }
            let p = acc * nalgebra::Vector4::new(v[0], v[1], v[2], 1.0);
            [p.x, p.y, p.z]
        })
        .collect()
}

fn apply_pose_dirs(
    shaped: &mut [[f32; 3]],
    pd: &crate::model::PoseDirs,
    rots: &[Matrix3<f32>],
) -> Result<(), BodyError> {
    let nf = 9 * rots.len().saturating_sub(1);
    if pd.num_features != nf {
        return Err(BodyError::Param(format!(
            "pose correctives expect {} features, the pose gives {nf}",
            pd.num_features
        )));
    }
    let n = shaped.len();
    let eye = Matrix3::<f32>::identity();
    for (j, r) in rots.iter().enumerate().skip(1) {
        let d = r - eye;
        for a in 0..3 {
            for b in 0..3 {
                // SMPL flattens (R - I) row-major.
                let f = d[(a, b)];
                if f == 0.0 {
                    continue;
                }
                let k = (j - 1) * 9 + a * 3 + b;
                let dir = &pd.dirs[k * n * 3..(k + 1) * n * 3];
                for (o, dv) in shaped.iter_mut().zip(dir.chunks_exact(3)) {
                    o[0] += f * dv[0];
                    o[1] += f * dv[1];
                    o[2] += f * dv[2];
                }
            }
        }
    }
    Ok(())
}
