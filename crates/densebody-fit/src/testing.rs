//! Synthetic fitting cases (random shape, pose and similarity, optional noise and
//! outliers), error metrics and the fitting benchmark. Used by the tests, by
//! `densebody fit --bench` and by anyone checking a model's fit quality.

use crate::{fit_vertices_prepared, FitError, FitModel, FitOptions, FitResult};
use densebody_body::{BodyModel, Pose};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::time::Instant;

/// How to draw a synthetic case.
#[derive(Debug, Clone)]
pub struct CaseSpec {
    /// Standard deviation of each non-root axis-angle component, radians.
    pub pose_sigma: f32,
    /// Standard deviation of beta.
    pub beta_sigma: f32,
    /// Gaussian noise per axis on every target, metres.
    pub noise_m: f32,
    /// Fraction of targets moved far away.
    pub outlier_fraction: f32,
    /// Outlier displacement range, metres.
    pub outlier_range_m: (f32, f32),
}

impl Default for CaseSpec {
    fn default() -> Self {
        CaseSpec {
            pose_sigma: 0.2,
            beta_sigma: 1.0,
            noise_m: 0.0,
            outlier_fraction: 0.0,
            outlier_range_m: (0.1, 0.3),
        }
    }
}

/// A synthetic case: ground truth and the targets handed to the fitter.
#[derive(Debug, Clone)]
pub struct Case {
    pub beta: Vec<f32>,
    pub pose: Pose,
    /// Ground-truth similarity: input = s R model + t.
    pub scale: f32,
    pub rotation: Matrix3<f32>,
    pub translation: Vector3<f32>,
    /// Noise-free posed vertices, input frame.
    pub clean: Vec<[f32; 3]>,
    /// SMPL-24 joints, input frame.
    pub smpl24: Vec<[f32; 3]>,
    /// Targets (with noise and outliers), input frame.
    pub targets: Vec<[f32; 3]>,
}

/// Draws a random case from `spec` (deterministic in `seed`). The similarity looks
/// like the crop frame: y and z flipped (camera), a random yaw, scale 0.8-1.2.
pub fn make_case(model: &BodyModel, spec: &CaseSpec, seed: u64) -> Result<Case, FitError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let rig = model.fit_rig;
    let nj = model
        .rigs
        .get(rig)
        .map(|r| r.joint_names.len())
        .unwrap_or(0);
    let gauss =
        |s: f32| Normal::new(0.0f32, s.max(0.0)).map_err(|e| FitError::Input(e.to_string()));
    let (gb, gp) = (gauss(spec.beta_sigma)?, gauss(spec.pose_sigma)?);
    let beta: Vec<f32> = (0..model.num_shapes).map(|_| gb.sample(&mut rng)).collect();
    let mut rotations = vec![[0.0f32; 3]; nj];
    let yaw = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
    let tilt = Rotation3::from_euler_angles(
        rng.random_range(-0.3..0.3),
        yaw,
        rng.random_range(-0.3..0.3),
    );
    let v = tilt.scaled_axis();
    rotations[0] = [v.x, v.y, v.z];
    for r in rotations.iter_mut().skip(1) {
        *r = [0, 1, 2].map(|_| gp.sample(&mut rng).clamp(-1.2, 1.2));
    }
    let pose = Pose {
        rotations,
        translation: [0.0; 3],
    };
    let posed = model.pose(rig, &beta, &pose)?;
    let scale = rng.random_range(0.8..1.2);
    let rotation = *(Rotation3::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI)
        * Rotation3::from_euler_angles(
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
            0.0,
        ))
    .matrix();
    let translation = Vector3::new(
        rng.random_range(-0.2..0.2),
        rng.random_range(-0.2..0.2),
        rng.random_range(-0.2..0.2),
    );
    let map = |p: &[f32; 3]| {
        let q = rotation * Vector3::from(*p) * scale + translation;
        [q.x, q.y, q.z]
    };
    let clean: Vec<[f32; 3]> = posed.vertices.iter().map(map).collect();
    let smpl24 = model.smpl24_joints(&posed.joints).iter().map(map).collect();
    let gn = gauss(spec.noise_m)?;
    let targets = clean
        .iter()
        .map(|p| {
            let mut q = *p;
            for x in q.iter_mut() {
                *x += gn.sample(&mut rng) * scale;
            }
            if rng.random::<f32>() < spec.outlier_fraction {
                let d = Vector3::new(
                    rng.random_range(-1.0f32..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                ) + Vector3::new(1e-3, 0.0, 0.0);
                let d = d.normalize()
                    * rng.random_range(spec.outlier_range_m.0..spec.outlier_range_m.1)
                    * scale;
                for a in 0..3 {
                    q[a] += d[a];
                }
            }
            q
        })
        .collect();
    Ok(Case {
        beta,
        pose,
        scale,
        rotation,
        translation,
        clean,
        smpl24,
        targets,
    })
}

/// Errors of a fit against a case's ground truth, millimetres (model units).
#[derive(Debug, Clone, Copy, Default)]
pub struct CaseErrors {
    pub vertex_mean_mm: f32,
    pub vertex_max_mm: f32,
    pub joint_mean_mm: f32,
    pub joint_max_mm: f32,
}

fn dists_mm(a: &[[f32; 3]], b: &[[f32; 3]], scale: f32) -> (f32, f32) {
    let d: Vec<f32> = a
        .iter()
        .zip(b)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt() / scale
                * 1000.0
        })
        .collect();
    let mean = d.iter().sum::<f32>() / d.len().max(1) as f32;
    (mean, d.iter().fold(0.0f32, |m, &x| m.max(x)))
}

/// Vertex and SMPL-24 joint errors of `fit` against `case` (in the input frame, divided by the true scale).
pub fn case_errors(case: &Case, fit: &FitResult) -> CaseErrors {
    let (vm, vx) = dists_mm(&fit.vertices_input, &case.clean, case.scale);
    let (jm, jx) = dists_mm(&fit.smpl24_input, &case.smpl24, case.scale);
    CaseErrors {
        vertex_mean_mm: vm,
        vertex_max_mm: vx,
        joint_mean_mm: jm,
        joint_max_mm: jx,
    }
}

/// Benchmark summary.
#[derive(Debug, Clone)]
pub struct BenchReport {
    pub fits: usize,
    pub vertices: usize,
    pub prepare_ms: f64,
    pub median_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
    /// Medians over the fits.
    pub vertex_mean_mm: f32,
    pub joint_mean_mm: f32,
    /// Worst over the fits.
    pub vertex_mean_mm_worst: f32,
    pub vertex_max_mm_worst: f32,
    pub joint_max_mm_worst: f32,
    pub residual_mm_median: f32,
    pub iterations_median: usize,
}

fn median_f32(v: &mut [f32]) -> f32 {
    v.sort_by(|a, b| a.total_cmp(b));
    v.get(v.len() / 2).copied().unwrap_or(f32::NAN)
}

/// Runs `fits` random fits (seeds 0..fits) and times each (model preparation once).
/// `progress` is called after each fit.
pub fn bench_fit(
    model: &BodyModel,
    fits: usize,
    spec: &CaseSpec,
    opts: &FitOptions,
    mut progress: impl FnMut(usize),
) -> Result<BenchReport, FitError> {
    let t0 = Instant::now();
    let fm = FitModel::new(model)?;
    let prepare_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut times = Vec::new();
    let mut errs = Vec::new();
    let mut res = Vec::new();
    let mut its = Vec::new();
    for seed in 0..fits as u64 {
        let case = make_case(model, spec, seed)?;
        let t = Instant::now();
        let fit = fit_vertices_prepared(&fm, &case.targets, None, opts)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        errs.push(case_errors(&case, &fit));
        res.push(fit.residual_median_mm);
        its.push(fit.iterations);
        progress(seed as usize + 1);
    }
    times.sort_by(|a, b| a.total_cmp(b));
    its.sort_unstable();
    let worst = |f: fn(&CaseErrors) -> f32| errs.iter().map(f).fold(0.0f32, f32::max);
    Ok(BenchReport {
        fits,
        vertices: model.num_vertices(),
        prepare_ms,
        median_ms: times.get(times.len() / 2).copied().unwrap_or(f64::NAN),
        min_ms: times.first().copied().unwrap_or(f64::NAN),
        max_ms: times.last().copied().unwrap_or(f64::NAN),
        vertex_mean_mm: median_f32(&mut errs.iter().map(|e| e.vertex_mean_mm).collect::<Vec<_>>()),
        joint_mean_mm: median_f32(&mut errs.iter().map(|e| e.joint_mean_mm).collect::<Vec<_>>()),
        vertex_mean_mm_worst: worst(|e| e.vertex_mean_mm),
        vertex_max_mm_worst: worst(|e| e.vertex_max_mm),
        joint_max_mm_worst: worst(|e| e.joint_max_mm),
        residual_mm_median: median_f32(&mut res),
        iterations_median: its.get(its.len() / 2).copied().unwrap_or(0),
    })
}
