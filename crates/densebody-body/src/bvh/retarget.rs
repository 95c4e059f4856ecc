//! Retargeting a BVH motion onto another skeleton by SMPL-24 joint correspondence,
//! with rest-pose compensation.
//!
//! For a mapped joint pair the target's world rotation (relative to its rest) is
//! `D = Q_bvh(t) * C`, where `Q_bvh(t)` is the BVH joint's world rotation (BVH rest
//! frames are world-aligned) and `C` turns the target's rest bone direction onto the
//! BVH's rest bone direction. So each target segment points where the BVH segment
//! points, whatever the two rest poses (T, A, ...). Unmapped target joints follow
//! their parent rigidly.

use super::names::smpl_index;
use super::Bvh;
use crate::error::BodyError;
use crate::lbs::Pose;
use crate::model::{BodyModel, SMPL24_NAMES};
use crate::rotation::matrix_to_axis_angle;
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

/// A skeleton to retarget onto, in its rest (bind) pose, world positions.
#[derive(Debug, Clone)]
pub struct TargetSkeleton {
    pub names: Vec<String>,
    /// Parents precede children; one root (index 0).
    pub parents: Vec<Option<usize>>,
    /// Rest bone heads (joint positions).
    pub heads: Vec<Vector3<f64>>,
    /// Rest bone tails (leaf ends count for the floor height).
    pub tails: Vec<Vector3<f64>>,
}

/// A motion retargeted onto a [`TargetSkeleton`].
#[derive(Debug, Clone)]
pub struct Retargeted {
    pub fps: f64,
    /// Per target joint, the BVH joint driving it.
    pub mapping: Vec<Option<usize>>,
    /// Per frame, per target joint: world rotation relative to the target's rest.
    pub world_deltas: Vec<Vec<Matrix3<f64>>>,
    /// Per frame, the target root's world position.
    pub root_positions: Vec<Vector3<f64>>,
    /// Target length per BVH length unit.
    pub scale: f64,
}

/// A motion as poses of one of our rigs.
#[derive(Debug, Clone)]
pub struct Motion {
    pub fps: f64,
    /// One pose per BVH frame (our convention, the rig's joint order).
    pub poses: Vec<Pose>,
    /// Per rig joint, the BVH joint driving it.
    pub mapping: Vec<Option<usize>>,
}

/// Preferred segment ends per SMPL joint (the next joints down the chain, in order).
const SEGMENT_ENDS: [&[usize]; 24] = [
    &[3, 6, 9, 12, 15],
    &[4, 7, 10],
    &[5, 8, 11],
    &[6, 9, 12, 15],
    &[7, 10],
    &[8, 11],
    &[9, 12, 15],
    &[10],
    &[11],
    &[12, 15],
    &[],
    &[],
    &[15],
    &[16, 18, 20],
    &[17, 19, 21],
    &[],
    &[18, 20],
    &[19, 21],
    &[20, 22],
    &[21, 23],
    &[22],
    &[23],
    &[],
    &[],
];

/// Rotation taking unit direction `a` onto unit direction `b` (shortest arc).
pub(crate) fn rotation_between(a: &Vector3<f64>, b: &Vector3<f64>) -> Matrix3<f64> {
    if let Some(r) = Rotation3::rotation_between(a, b) {
        return *r.matrix();
    }
    // Antiparallel: half a turn about any axis perpendicular to `a`.
    let helper = if a.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let axis = Unit::new_normalize(a.cross(&helper));
    *Rotation3::from_axis_angle(&axis, std::f64::consts::PI).matrix()
}

fn unit(v: Vector3<f64>, min_len: f64) -> Option<Vector3<f64>> {
    let n = v.norm();
    (n > min_len).then(|| v / n)
}

/// Rest points of a BVH: joint heads and end sites (for the floor and fallbacks).
fn bvh_points(bvh: &Bvh, world: &[super::Rigid]) -> Vec<Vector3<f64>> {
    let mut pts: Vec<Vector3<f64>> = world.iter().map(|w| w.1).collect();
    for (j, jt) in bvh.joints.iter().enumerate() {
        if let Some(e) = jt.end_site {
            pts.push(world[j].1 + world[j].0 * Vector3::from(e));
        }
    }
    pts
}

/// Retargets `bvh` onto `target`. Fails if the names do not give at least the pelvis
/// and ten joints in common.
pub fn retarget_to_skeleton(
    bvh: &Bvh,
    target: &TargetSkeleton,
    origin: &str,
) -> Result<Retargeted, BodyError> {
    let nt = target.names.len();
    if nt == 0 || target.parents.len() != nt || target.heads.len() != nt || target.tails.len() != nt
    {
        return Err(BodyError::Param(
            "target skeleton arrays disagree in length".into(),
        ));
    }
    if bvh.num_frames() == 0 {
        return Err(BodyError::invalid(origin, "BVH has no frames"));
    }
    let bvh_names: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
    let bvh_smpl = smpl_index(&bvh_names);
    let tgt_smpl = smpl_index(&target.names);
    let mut smpl_bvh = [None; 24];
    let mut smpl_tgt = [None; 24];
    for (j, s) in bvh_smpl.iter().enumerate() {
        if let Some(s) = *s {
            smpl_bvh[s] = Some(j);
        }
    }
    for (j, s) in tgt_smpl.iter().enumerate() {
        if let Some(s) = *s {
            smpl_tgt[s] = Some(j);
        }
    }
    let common: Vec<usize> = (0..24)
        .filter(|&s| smpl_bvh[s].is_some() && smpl_tgt[s].is_some())
        .collect();
    if smpl_bvh[0].is_none() || smpl_tgt[0].is_none() || common.len() < 10 {
        let missing: Vec<&str> = (0..24)
            .filter(|s| !common.contains(s))
            .map(|s| SMPL24_NAMES[s])
            .collect();
        return Err(BodyError::invalid(
            origin,
            format!(
                "only {} of the 24 body joints found in both the BVH and the target rig (the pelvis and at least 10 are needed); missing: {}",
                common.len(),
                missing.join(", ")
            ),
        ));
    }
    let mapping: Vec<Option<usize>> = tgt_smpl
        .iter()
        .map(|s| s.and_then(|s| smpl_bvh[s]))
        .collect();

    let rest = bvh.world(None);
    let bvh_pts = bvh_points(bvh, &rest);
    let bvh_pelvis = smpl_bvh[0].unwrap_or(0);
    let tgt_pelvis = smpl_tgt[0].unwrap_or(0);
    let bvh_rest_floor = bvh_pts.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    let tgt_floor = target
        .heads
        .iter()
        .chain(&target.tails)
        .map(|p| p.y)
        .fold(f64::INFINITY, f64::min);
    let bvh_h = rest[bvh_pelvis].1.y - bvh_rest_floor;
    let tgt_h = target.heads[tgt_pelvis].y - tgt_floor;
    if bvh_h <= 0.0 || tgt_h <= 0.0 {
        return Err(BodyError::invalid(
            origin,
            "the BVH rest skeleton has its hips at or below its feet (expected Y up)",
        ));
    }
    let scale = tgt_h / bvh_h;

    // Rest-pose compensation per target joint. A driven joint without a usable
    // segment (head, hands, toes: no mapped joint below) takes the compensation of
    // its nearest driven ancestor: such end bones sit like the bone they hang from.
    let mut comp: Vec<Matrix3<f64>> = Vec::with_capacity(nt);
    for j in 0..nt {
        let inherited = target.parents[j].map_or_else(Matrix3::identity, |p| comp[p]);
        let c = match (tgt_smpl[j], mapping[j]) {
            (Some(s), Some(b)) => SEGMENT_ENDS[s]
                .iter()
                .find_map(|&k| {
                    let (kb, kt) = (smpl_bvh[k]?, smpl_tgt[k]?);
                    let db = unit(rest[kb].1 - rest[b].1, 0.01 * bvh_h)?;
                    let dt = unit(target.heads[kt] - target.heads[j], 0.01 * tgt_h)?;
                    Some(rotation_between(&dt, &db))
                })
                .unwrap_or(inherited),
            _ => inherited,
        };
        comp.push(c);
    }

    let nf = bvh.num_frames();
    let stride = nf.div_ceil(500).max(1);
    let floor = (0..nf)
        .step_by(stride)
        .map(|f| {
            bvh_points(bvh, &bvh.world(Some(f)))
                .iter()
                .map(|p| p.y)
                .fold(f64::INFINITY, f64::min)
        })
        .fold(f64::INFINITY, f64::min);
    let start = bvh.world(Some(0))[bvh_pelvis].1;
    let mut world_deltas = Vec::with_capacity(nf);
    let mut root_positions = Vec::with_capacity(nf);
    for f in 0..nf {
        let w = bvh.world(Some(f));
        let mut d: Vec<Matrix3<f64>> = Vec::with_capacity(nt);
        let mut pos: Vec<Vector3<f64>> = Vec::with_capacity(nt);
        for j in 0..nt {
            let dj = match (mapping[j], target.parents[j]) {
                (Some(b), _) => w[b].0 * comp[j],
                (None, Some(p)) => d[p],
                (None, None) => Matrix3::identity(),
            };
            let pj = match target.parents[j] {
                Some(p) => pos[p] + d[p] * (target.heads[j] - target.heads[p]),
                None => target.heads[j],
            };
            d.push(dj);
            pos.push(pj);
        }
        let hp = w[bvh_pelvis].1;
        let rest_pel = target.heads[tgt_pelvis];
        let want = Vector3::new(
            rest_pel.x + scale * (hp.x - start.x),
            tgt_floor + scale * (hp.y - floor),
            rest_pel.z + scale * (hp.z - start.z),
        );
        root_positions.push(target.heads[0] + (want - pos[tgt_pelvis]));
        world_deltas.push(d);
    }
    Ok(Retargeted {
        fps: bvh.fps(),
        mapping,
        world_deltas,
        root_positions,
        scale,
    })
}

/// Retargets `bvh` onto rig `rig` of `model` with shape `beta`: one [`Pose`] per frame.
pub fn retarget(
    bvh: &Bvh,
    model: &BodyModel,
    rig: usize,
    beta: &[f32],
    origin: &str,
) -> Result<Motion, BodyError> {
    let r = model.rig_checked(rig)?;
    let v3 = |p: &[f32; 3]| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let heads: Vec<Vector3<f64>> = model.rest_joints(rig, beta)?.iter().map(v3).collect();
    let target = TargetSkeleton {
        names: r.joint_names.clone(),
        parents: r.parents.clone(),
        tails: model.rest_tails(rig, beta)?.iter().map(v3).collect(),
        heads,
    };
    let rt = retarget_to_skeleton(bvh, &target, origin)?;
    let poses = rt
        .world_deltas
        .iter()
        .zip(&rt.root_positions)
        .map(|(d, root)| {
            let rotations = (0..d.len())
                .map(|j| {
                    let local = match target.parents[j] {
                        Some(p) => d[p].transpose() * d[j],
                        None => d[j],
                    };
                    matrix_to_axis_angle(&local.cast::<f32>())
                })
                .collect();
            let t = root - target.heads[0];
            Pose {
                rotations,
                translation: [t.x as f32, t.y as f32, t.z as f32],
            }
        })
        .collect();
    Ok(Motion {
        fps: rt.fps,
        poses,
        mapping: rt.mapping,
    })
}
