//! Pose sources: a procedural sampler within joint limits, and motion-clip frames.

use crate::config::Split;
use crate::error::SynthError;
use crate::roles::{axes_for, bone_direction, classify_in, Axes, Role, Side};
use densebody_body::rotation::matrix_to_axis_angle;
use densebody_body::{BodyModel, Pose};
use nalgebra::{Rotation3, Unit};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Joint limits in radians: (min, max) of flexion, abduction (outward positive) and
/// twist, for the left side (the right side mirrors abduction and twist).
fn limits(role: Role) -> [(f32, f32); 3] {
    match role {
        Role::Hip => [(-0.5, 1.9), (-0.3, 0.8), (-0.5, 0.5)],
        Role::Knee => [(-2.3, 0.0), (0.0, 0.0), (-0.1, 0.1)],
        Role::Ankle => [(-0.5, 0.7), (-0.3, 0.3), (0.0, 0.0)],
        Role::Shoulder => [(-0.8, 2.6), (-0.6, 1.8), (-0.9, 0.9)],
        Role::Elbow => [(0.0, 2.4), (0.0, 0.0), (-0.8, 0.8)],
        Role::Wrist => [(-0.9, 0.9), (-0.3, 0.4), (0.0, 0.0)],
        Role::Clavicle => [(-0.15, 0.25), (-0.1, 0.3), (0.0, 0.0)],
        // Totals over the chain; shared among the chain's joints.
        Role::Spine => [(-0.35, 0.9), (-0.4, 0.4), (-0.6, 0.6)],
        Role::Neck => [(-0.5, 0.6), (-0.4, 0.4), (-0.8, 0.8)],
        Role::Head => [(-0.3, 0.3), (-0.2, 0.2), (-0.3, 0.3)],
        Role::Root => [(-0.15, 0.15), (-0.12, 0.12), (0.0, 0.0)],
        Role::Other => [(0.0, 0.0); 3],
    }
}

/// Where angles centre when drawn from the "natural" (normal) component.
fn centre(role: Role) -> [f32; 3] {
    match role {
        Role::Knee => [-0.3, 0.0, 0.0],
        Role::Elbow => [0.4, 0.0, 0.0],
        Role::Hip => [0.2, 0.05, 0.0],
        Role::Shoulder => [0.2, 0.1, 0.0],
        _ => [0.0; 3],
    }
}

#[derive(Debug, Clone)]
struct JointInfo {
    role: Role,
    side: Side,
    axes: Axes,
    /// Share of the chain total (spine and neck bones split their range).
    share: f32,
}

/// Samples poses of one rig within anatomical joint limits.
#[derive(Debug, Clone)]
pub struct ProceduralPoses {
    rig: usize,
    joints: Vec<JointInfo>,
    /// Index of each joint's left/right counterpart, for symmetric poses.
    mirror: Vec<Option<usize>>,
}

impl ProceduralPoses {
    /// Prepares the sampler for rig `rig` of `model` (rest skeleton at beta = 0).
    pub fn new(model: &BodyModel, rig: usize) -> Result<Self, SynthError> {
        let r = model.rigs.get(rig).ok_or_else(|| SynthError::Model {
            model: model.name.clone(),
            problem: format!("rig index {rig} out of range"),
        })?;
        let rest = model.rest_joints(rig, &[])?;
        let tails = model.rest_tails(rig, &[])?;
        let smpl_naming = r
            .joint_names
            .iter()
            .any(|n| n.to_ascii_lowercase().contains("collar"));
        let mut joints: Vec<JointInfo> = r
            .joint_names
            .iter()
            .enumerate()
            .map(|(j, name)| {
                let (role, side) = classify_in(name, smpl_naming);
                let d = bone_direction(r, &rest, &tails, j);
                JointInfo {
                    role,
                    side,
                    axes: axes_for(role, d),
                    share: 1.0,
                }
            })
            .collect();
        for chain in [Role::Spine, Role::Neck] {
            let n = joints.iter().filter(|j| j.role == chain).count();
            for j in joints.iter_mut().filter(|j| j.role == chain) {
                j.share = 1.0 / n as f32;
            }
        }
        let limbs = [
            Role::Hip,
            Role::Knee,
            Role::Ankle,
            Role::Shoulder,
            Role::Elbow,
            Role::Wrist,
        ];
        let found = limbs
            .iter()
            .filter(|role| joints.iter().any(|j| j.role == **role))
            .count();
        if found < 4 {
            return Err(SynthError::Model {
                model: model.name.clone(),
                problem: format!(
                    "rig '{}': joint names not recognised (need hips, knees, shoulders, elbows)",
                    r.name
                ),
            });
        }
        let key = |n: &str| {
            let lower = n.to_ascii_lowercase();
            lower
                .replace(".l", ".?")
                .replace(".r", ".?")
                .replace("left", "?")
                .replace("right", "?")
        };
        let mirror = r
            .joint_names
            .iter()
            .enumerate()
            .map(|(j, n)| {
                if joints[j].side == Side::Centre {
                    return None;
                }
                r.joint_names.iter().enumerate().position(|(k, m)| {
                    k != j
                        && joints[k].side != joints[j].side
                        && joints[k].side != Side::Centre
                        && key(m) == key(n)
                })
            })
            .collect();
        Ok(ProceduralPoses {
            rig,
            joints,
            mirror,
        })
    }

    /// The rig these poses are for.
    pub fn rig(&self) -> usize {
        self.rig
    }

    /// Draws one pose (root translation zero).
    pub fn sample(&self, rng: &mut impl Rng) -> Pose {
        let natural = Normal::new(0.0f32, 1.0).expect("valid normal");
        let symmetric = rng.random::<f32>() < 0.25;
        let mut angles = vec![[0.0f32; 3]; self.joints.len()];
        for (j, info) in self.joints.iter().enumerate() {
            if info.role == Role::Other {
                continue;
            }
            let lim = limits(info.role);
            let c = centre(info.role);
            for a in 0..3 {
                let (lo, hi) = lim[a];
                if hi <= lo {
                    continue;
                }
                // Mostly near a relaxed pose, sometimes anywhere inside the limits.
                let v = if rng.random::<f32>() < 0.7 {
                    c[a] + natural.sample(rng) * 0.3 * (hi - lo)
                } else {
                    rng.random_range(lo..hi)
                };
                angles[j][a] = v.clamp(lo, hi);
            }
        }
        if symmetric {
            for j in 0..self.joints.len() {
                if let (Side::Left, Some(m)) = (self.joints[j].side, self.mirror[j]) {
                    angles[m] = angles[j];
                }
            }
        }
        let rotations = self
            .joints
            .iter()
            .zip(&angles)
            .map(|(info, ang)| {
                if info.role == Role::Other {
                    return [0.0; 3];
                }
                let s = if info.side == Side::Right { -1.0 } else { 1.0 };
                let r = Rotation3::from_axis_angle(
                    &Unit::new_normalize(info.axes.flex),
                    ang[0] * info.share,
                ) * Rotation3::from_axis_angle(
                    &Unit::new_normalize(info.axes.abduct),
                    s * ang[1] * info.share,
                ) * Rotation3::from_axis_angle(
                    &Unit::new_normalize(info.axes.twist),
                    s * ang[2] * info.share,
                );
                matrix_to_axis_angle(r.matrix())
            })
            .collect();
        Pose {
            rotations,
            translation: [0.0; 3],
        }
    }
}

/// A motion clip retargeted to one rig of the model.
#[derive(Debug, Clone)]
pub struct MotionClip {
    /// Clip name (file stem), recorded in each sample's metadata.
    pub name: String,
    /// Rig the frames are for (index into `BodyModel::rigs`).
    pub rig: usize,
    /// Frames (already subsampled to distinct poses).
    pub frames: Vec<Pose>,
    /// The split this clip belongs to (train and test never share a clip).
    pub split: Split,
}

/// A sampled pose and where it came from.
#[derive(Debug, Clone)]
pub struct SampledPose {
    pub rig: usize,
    pub pose: Pose,
    /// "procedural" or "clip:NAME#FRAME".
    pub source: String,
}

/// All pose sources of a dataset.
#[derive(Debug, Clone)]
pub struct PoseSources {
    pub procedural: ProceduralPoses,
    pub clips: Vec<MotionClip>,
}

impl PoseSources {
    /// Procedural poses on the model's 24-joint (fitting) rig, no clips.
    pub fn procedural_only(model: &BodyModel) -> Result<Self, SynthError> {
        Ok(PoseSources {
            procedural: ProceduralPoses::new(model, model.smpl24.rig)?,
            clips: Vec::new(),
        })
    }

    /// Draws a pose for `split`: a clip frame with probability `clip_probability`
    /// when the split has clips, otherwise a procedural pose.
    pub fn sample(&self, split: Split, clip_probability: f32, rng: &mut impl Rng) -> SampledPose {
        // A clip uniformly (motion variety), then a frame of it.
        let clips: Vec<&MotionClip> = self
            .clips
            .iter()
            .filter(|c| c.split == split && !c.frames.is_empty())
            .collect();
        if !clips.is_empty() && rng.random::<f32>() < clip_probability {
            let c = clips[rng.random_range(0..clips.len())];
            let k = rng.random_range(0..c.frames.len());
            let mut pose = c.frames[k].clone();
            pose.translation = [0.0; 3];
            return SampledPose {
                rig: c.rig,
                pose,
                source: format!("clip:{}#{k}", c.name),
            };
        }
        SampledPose {
            rig: self.procedural.rig(),
            pose: self.procedural.sample(rng),
            source: "procedural".into(),
        }
    }
}
