//! Per-model data precomputed once and reused by every fit: the fitting rig's
//! kinematic chains, compact skin weights, per-vertex dominant joints.

use crate::posing::VertexSet;
use crate::FitError;
use densebody_body::{BodyModel, SparseSkin};

/// The default number of vertices the iterations use (`FitOptions::subsample`).
pub const DEFAULT_SUBSAMPLE: usize = 1200;

/// Vertices of the coarse first pass (`FitOptions::coarse_subsample`): far from the
/// solution the iterations need only a rough fit, which a third of the rows gives.
pub const DEFAULT_COARSE_SUBSAMPLE: usize = 400;

/// A body model prepared for fitting. Build once per model ([`FitModel::new`]) and
/// reuse it across fits (preparation is O(V), the same order as one fit).
#[derive(Debug, Clone)]
pub struct FitModel<'a> {
    pub(crate) model: &'a BodyModel,
    /// Index of the fitting rig in `model.rigs`.
    pub(crate) rig: usize,
    pub(crate) parents: Vec<Option<usize>>,
    /// Per joint, the chain `[joint, parent, ..., root]`.
    pub(crate) chains: Vec<Vec<u16>>,
    /// Per vertex, its non-zero influences.
    pub(crate) skin: SparseSkin,
    /// Per vertex, the joint with the largest weight and that weight.
    pub(crate) dominant: Vec<(u16, f32)>,
    /// `subsample(all usable, DEFAULT_SUBSAMPLE)` (its `verts`) with all shape
    /// directions, cached: the common case, and the gather from the V-strided shape
    /// basis costs a few percent of a fit.
    pub(crate) default_set: VertexSet,
    /// The same for `DEFAULT_COARSE_SUBSAMPLE`.
    pub(crate) coarse_set: VertexSet,
    /// Pose-corrective features (9 (J-1)) or 0 without correctives.
    pub(crate) num_pose_features: usize,
}

impl<'a> FitModel<'a> {
    /// Validates the model's fitting rig and precomputes the chains and weights.
    pub fn new(model: &'a BodyModel) -> Result<Self, FitError> {
        let rig_idx = model.fit_rig;
        let rig = model.rigs.get(rig_idx).ok_or_else(|| {
            FitError::Model(format!(
                "fit_rig {rig_idx} out of range ({} rigs)",
                model.rigs.len()
            ))
        })?;
        let nj = rig.joint_names.len();
        let nv = model.num_vertices();
        if nj == 0 || nj > u16::MAX as usize {
            return Err(FitError::Model(format!(
                "fitting rig '{}' has {nj} joints",
                rig.name
            )));
        }
        if rig.parents.len() != nj || rig.joint_template.len() != nj {
            return Err(FitError::Model(format!(
                "fitting rig '{}': parents/joints length mismatch",
                rig.name
            )));
        }
        for (c, p) in rig.parents.iter().enumerate() {
            match (c, p) {
                (0, None) => {}
                (0, Some(_)) => {
                    return Err(FitError::Model(
                        "joint 0 of the fitting rig is not the root".into(),
                    ))
                }
                (_, Some(p)) if *p < c => {}
                _ => {
                    return Err(FitError::Model(format!(
                        "fitting rig '{}': joint {c} has no parent before it",
                        rig.name
                    )))
                }
            }
        }
        if model.shape_dirs.len() != model.num_shapes * nv * 3
            || rig.joint_shape_dirs.len() != model.num_shapes * nj * 3
        {
            return Err(FitError::Model(
                "shape basis sizes do not match the model".into(),
            ));
        }
        let m = rig.skin.influences;
        if rig.skin.joints.len() != nv * m || rig.skin.weights.len() != nv * m {
            return Err(FitError::Model(format!(
                "fitting rig '{}': skin weight table has the wrong size",
                rig.name
            )));
        }
        if model.smpl24.rig != rig_idx {
            // The 24 named joints are combinations of the fitting rig's joints; any other
            // rig would need its own pose, which the fit does not produce.
            return Err(FitError::Model(format!(
                "smpl24 joints are defined on rig {}, the fitting rig is {rig_idx}",
                model.smpl24.rig
            )));
        }
        if model.smpl24.terms.iter().flatten().any(|&(j, _)| j >= nj) {
            return Err(FitError::Model(
                "smpl24 terms reference joints outside the fitting rig".into(),
            ));
        }
        let chains = (0..nj)
            .map(|c| {
                let mut ch = vec![c as u16];
                let mut j = c;
                while let Some(p) = rig.parents[j] {
                    ch.push(p as u16);
                    j = p;
                }
                ch
            })
            .collect();
        let skin = SparseSkin::new(&rig.skin, nv)
            .map_err(|e| FitError::Model(format!("fitting rig '{}': {e}", rig.name)))?;
        let mut dominant = Vec::with_capacity(nv);
        for v in 0..nv {
            for s in 0..m {
                let w = rig.skin.weights[v * m + s];
                let j = rig.skin.joints[v * m + s];
                if (j as usize) >= nj || !w.is_finite() || w < 0.0 {
                    return Err(FitError::Model(format!(
                        "vertex {v}: bad skin influence ({j}, {w})"
                    )));
                }
            }
            // Weights are non-negative here, so the sparse entries are the positive ones.
            let mut best = (0u16, -1.0f32);
            for &(j, w) in skin.influences(v) {
                if w > best.1 {
                    best = (j, w);
                }
            }
            if best.1 <= 0.0 {
                return Err(FitError::Model(format!("vertex {v} has no skin influence")));
            }
            dominant.push(best);
        }
        let num_pose_features = match &model.pose_dirs {
            Some(pd) => {
                if pd.num_features != 9 * (nj - 1) || pd.dirs.len() != pd.num_features * nv * 3 {
                    return Err(FitError::Model(format!(
                        "pose correctives have {} features, the fitting rig needs {}",
                        pd.num_features,
                        9 * (nj - 1)
                    )));
                }
                pd.num_features
            }
            None => 0,
        };
        let mut fm = FitModel {
            model,
            rig: rig_idx,
            parents: rig.parents.clone(),
            chains,
            skin,
            dominant,
            num_pose_features,
            default_set: VertexSet::empty(),
            coarse_set: VertexSet::empty(),
        };
        let all = vec![true; nv];
        let fine = fm.subsample_uncached(&all, DEFAULT_SUBSAMPLE);
        fm.default_set = VertexSet::new(&fm, fine, model.num_shapes);
        let coarse = fm.subsample_uncached(&all, DEFAULT_COARSE_SUBSAMPLE);
        fm.coarse_set = VertexSet::new(&fm, coarse, model.num_shapes);
        Ok(fm)
    }

    /// The body model.
    pub fn model(&self) -> &BodyModel {
        self.model
    }

    /// Number of joints of the fitting rig.
    pub fn num_joints(&self) -> usize {
        self.parents.len()
    }

    /// Per vertex, whether it moves with one of the SMPL-24 joints `smpl24` (given
    /// by index, `SMPL24_NAMES` order) or a joint below it: its dominant skinning
    /// joint is that joint or one of its descendants. `vertices_below(&[1])` is the
    /// left leg from the hip down. A joint that is a blend of rig joints counts as
    /// its largest term.
    pub fn vertices_below(&self, smpl24: &[usize]) -> Result<Vec<bool>, FitError> {
        let terms = &self.model.smpl24.terms;
        let roots = smpl24
            .iter()
            .map(|&j| {
                terms
                    .get(j)
                    .and_then(|t| t.iter().max_by(|a, b| a.1.total_cmp(&b.1)))
                    .map(|&(r, _)| r as u16)
                    .ok_or_else(|| {
                        FitError::Input(format!(
                            "SMPL-24 joint {j} is not defined on this model ({} are)",
                            terms.len()
                        ))
                    })
            })
            .collect::<Result<Vec<u16>, FitError>>()?;
        Ok(self
            .dominant
            .iter()
            .map(|&(d, _)| self.chains[d as usize].iter().any(|j| roots.contains(j)))
            .collect())
    }

    pub(crate) fn influences(&self, v: usize) -> &[(u16, f32)] {
        self.skin.influences(v)
    }

    /// A well-spread subset of about `target` vertices among those with `usable[v]`:
    /// one vertex per occupied voxel of a grid sized for the target, plus enough
    /// vertices of every joint that dominates any, so small parts keep a say.
    pub(crate) fn subsample(&self, usable: &[bool], target: usize) -> Vec<u32> {
        if usable.iter().all(|&u| u) {
            if target == DEFAULT_SUBSAMPLE {
                return self.default_set.verts.clone();
            }
            if target == DEFAULT_COARSE_SUBSAMPLE {
                return self.coarse_set.verts.clone();
            }
        }
        self.subsample_uncached(usable, target)
    }

    fn subsample_uncached(&self, usable: &[bool], target: usize) -> Vec<u32> {
        let tmpl = &self.model.template;
        let cand: Vec<u32> = (0..tmpl.len() as u32)
            .filter(|&v| usable[v as usize])
            .collect();
        if target == 0 || cand.len() <= target {
            return cand;
        }
        let mut lo = [f32::MAX; 3];
        let mut hi = [f32::MIN; 3];
        for &v in &cand {
            for a in 0..3 {
                lo[a] = lo[a].min(tmpl[v as usize][a]);
                hi[a] = hi[a].max(tmpl[v as usize][a]);
            }
        }
        // Surfaces fill a voxel grid roughly quadratically: start from an area estimate.
        let ext: Vec<f32> = (0..3).map(|a| (hi[a] - lo[a]).max(1e-6)).collect();
        let area = ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2];
        let mut cell = (area / target as f32).sqrt();
        let mut chosen = Vec::new();
        for _ in 0..6 {
            chosen = voxel_pick(tmpl, &cand, lo, cell);
            let ratio = chosen.len() as f32 / target as f32;
            if (0.85..1.15).contains(&ratio) {
                break;
            }
            cell *= ratio.sqrt();
        }
        // Per-joint minimum coverage.
        let nj = self.num_joints();
        let min_per_joint = 12usize;
        let mut count = vec![0usize; nj];
        let mut taken = vec![false; tmpl.len()];
        for &v in &chosen {
            count[self.dominant[v as usize].0 as usize] += 1;
            taken[v as usize] = true;
        }
        let mut per_joint: Vec<Vec<u32>> = vec![Vec::new(); nj];
        for &v in &cand {
            per_joint[self.dominant[v as usize].0 as usize].push(v);
        }
        for j in 0..nj {
            let need = min_per_joint.saturating_sub(count[j]);
            let pool: Vec<u32> = per_joint[j]
                .iter()
                .copied()
                .filter(|&v| !taken[v as usize])
                .collect();
            if need == 0 || pool.is_empty() {
                continue;
            }
            let step = (pool.len() as f32 / need as f32).max(1.0);
            let mut x = 0.0f32;
            while (x as usize) < pool.len() && count[j] < min_per_joint {
                chosen.push(pool[x as usize]);
                count[j] += 1;
                x += step;
            }
        }
        chosen.sort_unstable();
        chosen.dedup();
        chosen
    }
}

/// One vertex per occupied voxel: the one nearest the voxel centre (deterministic).
fn voxel_pick(tmpl: &[[f32; 3]], cand: &[u32], lo: [f32; 3], cell: f32) -> Vec<u32> {
    let mut best: std::collections::HashMap<(i32, i32, i32), (f32, u32)> =
        std::collections::HashMap::new();
    for &v in cand {
        let p = tmpl[v as usize];
        let f = [
            (p[0] - lo[0]) / cell,
            (p[1] - lo[1]) / cell,
            (p[2] - lo[2]) / cell,
        ];
        let key = (f[0] as i32, f[1] as i32, f[2] as i32);
        let d: f32 = (0..3).map(|a| (f[a].fract() - 0.5).powi(2)).sum();
        let e = best.entry(key).or_insert((f32::MAX, v));
        if d < e.0 || (d == e.0 && v < e.1) {
            *e = (d, v);
        }
    }
    let mut out: Vec<u32> = best.values().map(|&(_, v)| v).collect();
    out.sort_unstable();
    out
}
