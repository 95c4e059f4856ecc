//! Standard poses (T-pose, A-pose) computed from a model's joint positions, so they
//! work for any rig of any model: the upper arms are found through the SMPL-named
//! joints (`left_shoulder` -> `left_elbow`), not hard-coded per model.

use crate::error::BodyError;
use crate::lbs::Pose;
use crate::model::BodyModel;
use crate::rotation::matrix_to_axis_angle;
use nalgebra::{Rotation3, Vector3};

/// A-pose arm angle: degrees below horizontal.
pub const A_POSE_DEG: f32 = 45.0;
/// A rest pose whose upper arms are within this many degrees of [`A_POSE_DEG`]
/// already counts as an A-pose (Anny's rest is ~48 degrees).
pub const A_POSE_SLACK_DEG: f32 = 15.0;

/// For each of the 24 SMPL-named joints, the joint of rig `rig` nearest to it in the
/// rest pose of shape `beta` (how the named joints are found on any rig).
pub fn smpl24_rig_joints(
    model: &BodyModel,
    rig: usize,
    beta: &[f32],
) -> Result<Vec<usize>, BodyError> {
    let named = model.smpl24_joints(&model.rest_joints(model.smpl24.rig, beta)?);
    let joints = model.rest_joints(rig, beta)?;
    Ok(named
        .iter()
        .map(|&p| {
            (0..joints.len())
                .min_by(|&a, &b| dist2(joints[a], p).total_cmp(&dist2(joints[b], p)))
                .unwrap_or(0)
        })
        .collect())
}

/// One upper arm of a rig: (shoulder joint, elbow joint, side sign: +1 left, -1 right).
fn upper_arms(
    model: &BodyModel,
    rig: usize,
    beta: &[f32],
) -> Result<Vec<(usize, usize, f32)>, BodyError> {
    let r = model.rig_checked(rig)?;
    let near = smpl24_rig_joints(model, rig, beta)?;
    let mut out = Vec::new();
    // SMPL indices: 16/17 shoulders, 18/19 elbows.
    for (s, e, side) in [(16, 18, 1.0), (17, 19, -1.0)] {
        let (js, je) = (near[s], near[e]);
        let mut a = Some(je);
        while let Some(x) = a {
            if x == js {
                break;
            }
            a = r.parents[x];
        }
        if js == je || a.is_none() {
            return Err(BodyError::Param(format!(
                "rig '{}' has no upper-arm bone between the shoulder and elbow joints",
                r.name
            )));
        }
        out.push((js, je, side));
    }
    Ok(out)
}

fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum()
}

/// How far below horizontal (degrees) each upper arm points in the rest pose, left then right.
pub fn rest_arm_angles(model: &BodyModel, rig: usize, beta: &[f32]) -> Result<Vec<f32>, BodyError> {
    let joints = model.rest_joints(rig, beta)?;
    Ok(upper_arms(model, rig, beta)?
        .into_iter()
        .map(|(js, je, _)| {
            let d = Vector3::from(joints[je]) - Vector3::from(joints[js]);
            (-d.y).atan2((d.x * d.x + d.z * d.z).sqrt()).to_degrees()
        })
        .collect())
}

/// The pose that turns each upper arm to point sideways (subject's left +X), `deg`
/// below horizontal, leaving every other joint at rest.
pub fn arm_pose(model: &BodyModel, rig: usize, beta: &[f32], deg: f32) -> Result<Pose, BodyError> {
    let joints = model.rest_joints(rig, beta)?;
    let mut pose = Pose::rest(joints.len());
    let (s, c) = deg.to_radians().sin_cos();
    for (js, je, side) in upper_arms(model, rig, beta)? {
        let d = Vector3::from(joints[je]) - Vector3::from(joints[js]);
        let target = Vector3::new(side * c, -s, 0.0);
        // Rest frames are world-aligned and the arm's ancestors stay at rest, so the
        // world rotation is the joint's local rotation.
        let rot = Rotation3::rotation_between(&d, &target).unwrap_or_else(Rotation3::identity);
        pose.rotations[js] = matrix_to_axis_angle(rot.matrix());
    }
    Ok(pose)
}

/// T-pose: upper arms horizontal.
pub fn t_pose(model: &BodyModel, rig: usize, beta: &[f32]) -> Result<Pose, BodyError> {
    arm_pose(model, rig, beta, 0.0)
}

/// A-pose: the rest pose when it already is one (upper arms within
/// [`A_POSE_SLACK_DEG`] of [`A_POSE_DEG`] below horizontal), else arms turned to it.
pub fn a_pose(model: &BodyModel, rig: usize, beta: &[f32]) -> Result<Pose, BodyError> {
    let angles = rest_arm_angles(model, rig, beta)?;
    if angles
        .iter()
        .all(|a| (a - A_POSE_DEG).abs() <= A_POSE_SLACK_DEG)
    {
        return Ok(Pose::rest(model.rig_checked(rig)?.joint_names.len()));
    }
    arm_pose(model, rig, beta, A_POSE_DEG)
}
