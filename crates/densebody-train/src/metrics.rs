//! Evaluation metrics (docs/evaluation.md): map -> metric vertices, a vertex-to-joint
//! regressor for the 24 SMPL-named joints, surface error, MPJPE and PA-MPJPE.

use densebody_body::{BodyModel, Pose};
use densebody_synth::{sample_crop_frame, Sample};
use densebody_uvmap::UvMapper;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use crate::TrainError;

/// A point list (metres unless stated).
pub type Points = Vec<[f32; 3]>;

/// Mean Euclidean distance between corresponding points (0 for empty input).
pub fn mean_distance(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    let n = a.len().min(b.len());
    if n == 0 {
        return 0.0;
    }
    let s: f64 = a
        .iter()
        .zip(b)
        .map(|(p, q)| {
            (0..3)
                .map(|k| ((p[k] - q[k]) as f64).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum();
    s / n as f64
}

/// `points + (to - from)`: moves a point set so that `from` lands on `to`.
pub fn translate(points: &[[f32; 3]], from: [f32; 3], to: [f32; 3]) -> Vec<[f32; 3]> {
    points
        .iter()
        .map(|p| [0, 1, 2].map(|k| p[k] - from[k] + to[k]))
        .collect()
}

/// Vertices of a predicted map in the sample's camera frame (metres): re-sampled,
/// then taken out of the crop frame with the sample's camera and root depth.
pub fn map_vertices(
    mapper: &UvMapper,
    map: &[f32],
    sample: &Sample,
) -> Result<Vec<[f32; 3]>, TrainError> {
    let frame = sample_crop_frame(&sample.meta.camera, sample.meta.root_depth)?;
    Ok(frame.points_from_map(&mapper.resample(map)?))
}

/// Mean distance (mm) between the vertices re-sampled from `pred` and from the
/// sample's ground-truth map, both through the sample's crop frame. No alignment:
/// a cheap monitor of the map error during training.
pub fn map_error_mm(mapper: &UvMapper, pred: &[f32], sample: &Sample) -> Result<f64, TrainError> {
    let p = map_vertices(mapper, pred, sample)?;
    let g = map_vertices(mapper, &sample.map, sample)?;
    Ok(mean_distance(&p, &g) * 1000.0)
}

/// Ground-truth posed vertices and 24 joints of a sample, camera frame (metres),
/// re-posed from its metadata (beta, theta, rig, camera). The pose's root
/// translation is not stored, so the result may be offset by a constant vector;
/// every metric here is root-aligned, which removes it.
pub fn ground_truth(model: &BodyModel, sample: &Sample) -> Result<(Points, Points), TrainError> {
    let m = &sample.meta;
    let rig = model.rig_index(&m.rig).ok_or_else(|| TrainError::Sample {
        index: m.index,
        problem: format!("rig {} is not in body model {}", m.rig, model.name),
    })?;
    let pose = Pose {
        rotations: m.theta.clone(),
        translation: [0.0; 3],
    };
    let posed = model
        .pose(rig, &m.beta, &pose)
        .map_err(|e| TrainError::Sample {
            index: m.index,
            problem: format!("cannot pose the ground truth: {e}"),
        })?;
    let verts = posed
        .vertices
        .iter()
        .map(|&v| m.camera.to_camera(v))
        .collect();
    let joints = model
        .smpl24_joints(&posed.joints)
        .into_iter()
        .map(|j| m.camera.to_camera(j))
        .collect();
    Ok((verts, joints))
}

/// Sparse linear map from posed vertices to the 24 SMPL-named joints; each row's
/// weights sum to 1, so it commutes with rotations and translations.
#[derive(Debug, Clone)]
pub struct JointRegressor {
    /// Per joint: (vertex, weight).
    pub rows: Vec<Vec<(u32, f32)>>,
}

impl JointRegressor {
    /// Applies the regressor.
    pub fn apply(&self, verts: &[[f32; 3]]) -> Vec<[f32; 3]> {
        self.rows
            .iter()
            .map(|row| {
                let mut p = [0.0f32; 3];
                for &(v, w) in row {
                    for k in 0..3 {
                        p[k] += w * verts[v as usize][k];
                    }
                }
                p
            })
            .collect()
    }

    /// Least-squares regressor learned from `bodies` random shaped and posed bodies
    /// of `model` (beta ~ N(0, 1), joint rotations ~ N(0, 0.35) rad): each joint is
    /// a weighted sum of the `support` rest-pose vertices nearest to it, weights
    /// summing to 1 (hard constraint via a heavily weighted row), lightly ridge-
    /// regularised towards uniform weights.
    pub fn fit(
        model: &BodyModel,
        bodies: usize,
        support: usize,
        seed: u64,
    ) -> Result<Self, TrainError> {
        let rig = model.smpl24.rig;
        let nj = model
            .rigs
            .get(rig)
            .map(|r| r.joint_names.len())
            .ok_or_else(|| TrainError::Regressor("the 24-joint rig is missing".into()))?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let unit = Normal::new(0.0f32, 1.0).map_err(|e| TrainError::Regressor(e.to_string()))?;
        let rest = model.pose(rig, &[], &Pose::rest(nj))?;
        let rest_j = model.smpl24_joints(&rest.joints);
        let mut samples = Vec::with_capacity(bodies);
        for _ in 0..bodies {
            let beta: Vec<f32> = (0..model.num_shapes)
                .map(|_| unit.sample(&mut rng).clamp(-2.5, 2.5))
                .collect();
            let mut pose = Pose::rest(nj);
            for r in pose.rotations.iter_mut().skip(1) {
                *r = [0, 1, 2].map(|_| unit.sample(&mut rng) * 0.35);
            }
            let p = model.pose(rig, &beta, &pose)?;
            let j = model.smpl24_joints(&p.joints);
            samples.push((p.vertices, j));
        }
        let k = support.min(model.num_vertices()).max(1);
        let mut rows = Vec::with_capacity(rest_j.len());
        for (ji, jr) in rest_j.iter().enumerate() {
            let mut idx: Vec<(f32, u32)> = rest
                .vertices
                .iter()
                .enumerate()
                .map(|(v, p)| {
                    (
                        (0..3).map(|a| (p[a] - jr[a]).powi(2)).sum::<f32>(),
                        v as u32,
                    )
                })
                .collect();
            idx.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
            let sup: Vec<u32> = idx[..k].iter().map(|x| x.1).collect();
            // Rows: 3 per body + the sum-to-one row.
            let nr = 3 * bodies + 1;
            let mut a = DMatrix::<f64>::zeros(nr, k);
            let mut b = DVector::<f64>::zeros(nr);
            for (s, (verts, joints)) in samples.iter().enumerate() {
                for ax in 0..3 {
                    for (c, &v) in sup.iter().enumerate() {
                        a[(3 * s + ax, c)] = verts[v as usize][ax] as f64;
                    }
                    b[3 * s + ax] = joints[ji][ax] as f64;
                }
            }
            let big = 1e3;
            for c in 0..k {
                a[(nr - 1, c)] = big;
            }
            b[nr - 1] = big;
            let mut ata = a.transpose() * &a;
            let mut atb = a.transpose() * &b;
            let ridge = 1e-4 * ata.trace() / k as f64 / big.powi(2).max(1.0);
            for c in 0..k {
                ata[(c, c)] += ridge;
                atb[c] += ridge / k as f64;
            }
            let w = ata
                .cholesky()
                .ok_or_else(|| TrainError::Regressor("singular normal equations".into()))?
                .solve(&atb);
            rows.push(
                sup.iter()
                    .zip(w.iter())
                    .map(|(&v, &w)| (v, w as f32))
                    .collect(),
            );
        }
        Ok(JointRegressor { rows })
    }
}

/// The similarity (s, R, t) minimising sum ||s R a_i + t - b_i||^2 (Umeyama), as
/// the transformed `a`.
pub fn procrustes_align(a: &[[f32; 3]], b: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let n = a.len().min(b.len());
    if n == 0 {
        return vec![];
    }
    let va: Vec<Vector3<f64>> = a[..n]
        .iter()
        .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect();
    let vb: Vec<Vector3<f64>> = b[..n]
        .iter()
        .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect();
    let ma = va.iter().sum::<Vector3<f64>>() / n as f64;
    let mb = vb.iter().sum::<Vector3<f64>>() / n as f64;
    let mut cov = Matrix3::<f64>::zeros();
    let mut var_a = 0.0;
    for (p, q) in va.iter().zip(&vb) {
        let (pa, qb) = (p - ma, q - mb);
        cov += qb * pa.transpose();
        var_a += pa.norm_squared();
    }
    let svd = cov.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return a[..n].to_vec();
    };
    let mut d = Matrix3::<f64>::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let s = if var_a > 0.0 {
        (svd.singular_values.component_mul(&d.diagonal())).sum() / var_a
    } else {
        1.0
    };
    let t = mb - s * r * ma;
    va.iter()
        .map(|p| {
            let q = s * r * p + t;
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}

/// Per-sample metrics, millimetres.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// Mean vertex distance after moving the predicted root (pelvis) onto the true one.
    pub surface_error_mm: f64,
    /// Mean joint distance, pelvis-aligned.
    pub mpjpe_mm: f64,
    /// Mean joint distance after a similarity Procrustes alignment.
    pub pa_mpjpe_mm: f64,
}

/// SMPL-24 indices of the left/right hips and shoulders.
const HIPS: (usize, usize) = (1, 2);
const SHOULDERS: (usize, usize) = (16, 17);

/// Angle (degrees) between the predicted and true body "left" directions: the sum of
/// the right-to-left hip and shoulder vectors of the SMPL-24 joints. Over 90 degrees
/// the prediction faces the other way (front and back confused). None when either
/// direction is degenerate or fewer than 18 joints are given.
pub fn facing_error_deg(pred_j: &[[f32; 3]], gt_j: &[[f32; 3]]) -> Option<f64> {
    let left = |j: &[[f32; 3]]| -> Option<[f64; 3]> {
        if j.len() <= SHOULDERS.1 {
            return None;
        }
        let d = [0, 1, 2].map(|q| {
            f64::from(j[HIPS.0][q] - j[HIPS.1][q])
                + f64::from(j[SHOULDERS.0][q] - j[SHOULDERS.1][q])
        });
        let n = d.iter().map(|x| x * x).sum::<f64>().sqrt();
        (n > 1e-9 && n.is_finite()).then(|| d.map(|x| x / n))
    };
    let (a, b) = (left(pred_j)?, left(gt_j)?);
    let cos = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0);
    Some(cos.acos().to_degrees())
}

/// Mean absolute pelvis-relative joint error per axis, mm (joint 0 is the pelvis).
pub fn axis_errors_mm(pred_j: &[[f32; 3]], gt_j: &[[f32; 3]]) -> [f64; 3] {
    let (Some(p0), Some(g0)) = (pred_j.first(), gt_j.first()) else {
        return [0.0; 3];
    };
    let n = pred_j.len().min(gt_j.len()) as f64;
    [0, 1, 2].map(|q| {
        pred_j
            .iter()
            .zip(gt_j)
            .map(|(p, g)| f64::from((p[q] - p0[q]) - (g[q] - g0[q])).abs())
            .sum::<f64>()
            * 1000.0
            / n
    })
}

/// Metrics of predicted vertices and joints against the ground truth (all camera
/// frame, metres; joint 0 is the pelvis).
pub fn metrics(
    pred_v: &[[f32; 3]],
    pred_j: &[[f32; 3]],
    gt_v: &[[f32; 3]],
    gt_j: &[[f32; 3]],
) -> Metrics {
    let (pr, gr) = (pred_j[0], gt_j[0]);
    let surface = mean_distance(&translate(pred_v, pr, gr), gt_v);
    let mpjpe = mean_distance(&translate(pred_j, pr, gr), gt_j);
    let pa = mean_distance(&procrustes_align(pred_j, gt_j), gt_j);
    Metrics {
        surface_error_mm: surface * 1000.0,
        mpjpe_mm: mpjpe * 1000.0,
        pa_mpjpe_mm: pa * 1000.0,
    }
}

/// Running mean of [`Metrics`].
#[derive(Debug, Clone, Copy, Default)]
pub struct MeanMetrics {
    sum: Metrics,
    pub n: usize,
}

impl MeanMetrics {
    pub fn add(&mut self, m: Metrics) {
        self.sum.surface_error_mm += m.surface_error_mm;
        self.sum.mpjpe_mm += m.mpjpe_mm;
        self.sum.pa_mpjpe_mm += m.pa_mpjpe_mm;
        self.n += 1;
    }

    pub fn mean(&self) -> Metrics {
        let n = self.n.max(1) as f64;
        Metrics {
            surface_error_mm: self.sum.surface_error_mm / n,
            mpjpe_mm: self.sum.mpjpe_mm / n,
            pa_mpjpe_mm: self.sum.pa_mpjpe_mm / n,
        }
    }
}

#[cfg(test)]
mod tests;
