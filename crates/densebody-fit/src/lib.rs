//! Fitting the body model to dense vertices (DenseBody section 3.4) and to meshes.
//!
//! [`fit_vertices`] takes one target per model vertex (e.g. re-sampled from a UV
//! position map, crop frame) and estimates a similarity (s, R, t), the fitting
//! rig's pose theta and the shape beta minimising
//! `sum_k w_k rho(||s R V_k(theta, beta) + t - V~_k||)`:
//! closed-form initialisation (similarity on the rest template, then Procrustes per
//! joint down the tree), then Levenberg-Marquardt with analytic LBS Jacobians on a
//! well-spread vertex subset, robust IRLS weights (Geman-McClure, scale from the
//! median residual), a shape prior, a weak pose prior and soft joint limits.
//!
//! [`fit_mesh`] fits to an arbitrary triangle mesh (no shared topology) by ICP
//! (two-sided closest points) around the same solver; a mesh in the model's own
//! topology is fitted vertex to vertex.
//!
//! [`fit_guided`] adds the pose model's keypoints: 2D landmarks through a learned
//! [`LandmarkRegressor`] (virtual vertices, two point-to-plane residuals each), weak
//! world landmarks, a Gaussian-mixture [`PosePrior`] learned from motion clips, with
//! or without the dense targets (see the `guided` module docs for the weights).
//!
//! Frames: the model frame is the body crate's canonical frame (metres). The input
//! frame is anything a proper similarity maps the model frame to (the crop frame
//! x right, y down, z away from the camera is one); a mirrored input is rejected.

mod guided;
mod guided_init;
mod guided_io;
mod init;
mod keypoints;
mod landmark_learn;
#[cfg(any(test, feature = "test-support"))]
pub mod landmark_testing;
mod landmarks;
mod linalg;
pub mod mesh;
mod normal_equations;
mod pose_prior;
mod pose_prior_em;
mod posing;
mod prepared;
mod result;
pub mod result_file;
mod solve;
mod surface;
pub mod synthetic;
mod tensor_file;
pub mod testing;
mod virtual_slots;

pub use guided::{fit_guided, GuidedFit, GuidedOptions, Keypoints};
pub use landmark_learn::{LandmarkSample, LandmarkStats, LearnLoss, LearnOptions};
pub use landmarks::{LandmarkRegressor, LANDMARK_MIRROR, LANDMARK_NAMES, NUM_LANDMARKS};
pub use mesh::{fit_mesh, validate_mesh, MeshFitOptions};
pub use pose_prior::{mirror_joints, mirror_pose, GmmOptions, PosePrior};
pub use prepared::{FitModel, DEFAULT_COARSE_SUBSAMPLE, DEFAULT_SUBSAMPLE};
pub use result::FitResult;
pub use result_file::{fit_json, fit_npz};

use nalgebra::{Matrix3, Vector3};
use posing::VertexSet;
use solve::{Corr, SolveOptions};

/// Fitting errors.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// The body model cannot be fitted (bad fitting rig, sizes...).
    #[error("body model not fittable: {0}")]
    Model(String),
    /// The targets or options are invalid.
    #[error("invalid fitting input: {0}")]
    Input(String),
    /// An error from the body crate while posing the result.
    #[error(transparent)]
    Body(#[from] densebody_body::BodyError),
    /// A landmark-regressor or pose-prior file cannot be read, written or used.
    #[error("{path}: {msg}")]
    File { path: String, msg: String },
}

/// Robust loss on the per-vertex residual distance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Robust {
    /// Plain least squares (the paper's objective).
    None,
    /// Cauchy / Lorentzian.
    Cauchy,
    /// Geman-McClure (rejects gross outliers almost entirely).
    GemanMcClure,
}

/// Fitting options. Prior weights are in metres^2 per unit^2 of the mean squared
/// residual (metres), so they do not depend on the input frame's units.
#[derive(Debug, Clone)]
pub struct FitOptions {
    pub robust: Robust,
    /// Maximum Levenberg-Marquardt iterations of the fine pass (the coarse pass adds
    /// at most 3, and no more than this).
    pub iterations: usize,
    /// Vertices used by the iterations (0 = all); the final residual uses all.
    pub subsample: usize,
    /// Vertices of a coarse first pass (0 = none; skipped unless `subsample` is at
    /// least twice as many). The fine pass on `subsample` decides the result.
    pub coarse_subsample: usize,
    /// Shape directions fitted (None = all of the model's).
    pub num_shapes: Option<usize>,
    /// Do not fit the shape (beta stays 0).
    pub fix_shape: bool,
    /// Known scale s (input units per metre); None = estimate.
    pub scale: Option<f32>,
    /// Known similarity rotation R (model frame -> input frame, row-major). With it
    /// the whole body orientation goes into the root joint's rotation; without it R
    /// comes from the closed-form initialisation and stays fixed, and the root joint
    /// takes up the rest.
    pub rotation: Option<[[f32; 3]; 3]>,
    pub beta_prior: f32,
    pub pose_prior: f32,
    /// Weight of the soft joint limits.
    pub limit_weight: f32,
    /// Per fitting-rig joint, per axis-angle component [lo, hi] in radians (None:
    /// +-(pi - 0.3) on every non-root joint; the root is never limited).
    pub joint_limits: Option<Vec<[[f32; 2]; 3]>>,
    /// Relative cost decrease below which the iterations stop.
    pub tolerance: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            robust: Robust::GemanMcClure,
            iterations: 30,
            subsample: DEFAULT_SUBSAMPLE,
            coarse_subsample: DEFAULT_COARSE_SUBSAMPLE,
            num_shapes: None,
            fix_shape: false,
            scale: None,
            rotation: None,
            beta_prior: 1e-8,
            pose_prior: 1e-8,
            limit_weight: 1e-2,
            joint_limits: None,
            tolerance: 1e-6,
        }
    }
}

impl FitOptions {
    pub(crate) fn solve_options(&self, nj: usize, s_ref: f64) -> Result<SolveOptions, FitError> {
        let limits = match &self.joint_limits {
            Some(l) if l.len() != nj => {
                return Err(FitError::Input(format!(
                    "{} joint limits given, the fitting rig has {nj} joints",
                    l.len()
                )))
            }
            Some(l) => l.clone(),
            None => {
                let m = std::f32::consts::PI - 0.3;
                vec![[[-m, m]; 3]; nj]
            }
        };
        for (name, v) in [
            ("beta_prior", self.beta_prior),
            ("pose_prior", self.pose_prior),
            ("limit_weight", self.limit_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(FitError::Input(format!(
                    "{name} must be finite and >= 0, got {v}"
                )));
            }
        }
        Ok(SolveOptions {
            robust: self.robust,
            iterations: self.iterations,
            beta_prior: self.beta_prior as f64,
            pose_prior: self.pose_prior as f64,
            limit_weight: self.limit_weight as f64,
            limits,
            fix_scale: self.scale.is_some(),
            fix_shape: self.fix_shape,
            s_ref,
            c_min: 5e-3,
            tolerance: self.tolerance,
            start_scale: None,
            gmm: None,
            step_tolerance: STEP_TOLERANCE_M,
        })
    }

    pub(crate) fn rotation_f64(&self) -> Result<Option<Matrix3<f64>>, FitError> {
        let Some(r) = self.rotation else {
            return Ok(None);
        };
        let m = Matrix3::from_fn(|i, j| r[i][j] as f64);
        let err = (m.transpose() * m - Matrix3::identity()).norm();
        if !err.is_finite() || err > 1e-3 || m.determinant() < 0.0 {
            return Err(FitError::Input(
                "rotation is not a proper rotation matrix".into(),
            ));
        }
        Ok(Some(m))
    }

    pub(crate) fn scale_f64(&self) -> Result<Option<f64>, FitError> {
        match self.scale {
            Some(s) if !(s.is_finite() && s > 0.0) => {
                Err(FitError::Input(format!("scale must be > 0, got {s}")))
            }
            s => Ok(s.map(|s| s as f64)),
        }
    }

    pub(crate) fn shapes(&self, model_k: usize) -> usize {
        if self.fix_shape {
            0
        } else {
            self.num_shapes.unwrap_or(model_k).min(model_k)
        }
    }
}

/// Fits `model` to one target per model vertex (input frame), with optional
/// per-vertex confidences (>= 0; a target with weight 0 may be NaN).
pub fn fit_vertices(
    model: &densebody_body::BodyModel,
    targets: &[[f32; 3]],
    weights: Option<&[f32]>,
    opts: &FitOptions,
) -> Result<FitResult, FitError> {
    let fm = FitModel::new(model)?;
    fit_vertices_prepared(&fm, targets, weights, opts)
}

/// [`fit_vertices`] with a prepared model (reuse it across fits).
pub fn fit_vertices_prepared(
    fm: &FitModel,
    targets: &[[f32; 3]],
    weights: Option<&[f32]>,
    opts: &FitOptions,
) -> Result<FitResult, FitError> {
    let t0 = std::time::Instant::now();
    let model = fm.model;
    let nv = model.num_vertices();
    if targets.len() != nv {
        return Err(FitError::Input(format!(
            "{} targets given, the model has {nv} vertices",
            targets.len()
        )));
    }
    if let Some(w) = weights {
        if w.len() != nv {
            return Err(FitError::Input(format!(
                "{} weights given, the model has {nv} vertices",
                w.len()
            )));
        }
        if let Some(i) = w.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
            return Err(FitError::Input(format!(
                "weight {i} is {} (must be finite and >= 0)",
                w[i]
            )));
        }
    }
    let w: Vec<f64> = (0..nv)
        .map(|i| weights.map_or(1.0, |w| w[i] as f64))
        .collect();
    if let Some(i) = (0..nv).find(|&i| w[i] > 0.0 && targets[i].iter().any(|x| !x.is_finite())) {
        return Err(FitError::Input(format!(
            "target {i} is not finite and has a non-zero weight"
        )));
    }
    let usable: Vec<bool> = w.iter().map(|&x| x > 0.0).collect();
    if usable.iter().filter(|&&u| u).count() < 4 {
        return Err(FitError::Input(
            "fewer than 4 targets have a non-zero weight".into(),
        ));
    }
    let k = opts.shapes(model.num_shapes);
    let tv: Vec<Vector3<f64>> = targets
        .iter()
        .zip(&usable)
        .map(|(p, &u)| {
            if u {
                Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
            } else {
                Vector3::zeros()
            }
        })
        .collect();
    let verts = fm.subsample(&usable, opts.subsample);
    let mut st = init::initial_state(
        fm,
        &tv,
        &w,
        &verts,
        k,
        opts.rotation_f64()?,
        opts.scale_f64()?,
    )?;
    let so = opts.solve_options(fm.num_joints(), st.log_s.exp())?;
    let mut built = None;
    let set = cached_or_new(fm, &fm.default_set, verts, k, &mut built);
    let corr = correspondences(set, targets, &w);
    let t_init = t0.elapsed();
    // Coarse pass first (a third of the rows), when the fine set is clearly larger:
    // the far-from-solution iterations need no more; the fine pass then converges in
    // a few iterations and decides the result alone.
    let mut coarse_stats = None;
    let coarse_n = opts.coarse_subsample;
    if coarse_n > 0 && set.verts.len() >= 2 * coarse_n {
        let cverts = fm.subsample(&usable, coarse_n);
        let mut cbuilt = None;
        let cset = cached_or_new(fm, &fm.coarse_set, cverts, k, &mut cbuilt);
        let ccorr = correspondences(cset, targets, &w);
        let mut cso = so.clone();
        cso.tolerance = cso.tolerance.max(COARSE_TOLERANCE);
        cso.iterations = COARSE_ITERATIONS.min(so.iterations);
        coarse_stats = Some(solve::solve(fm, cset, &ccorr, &mut st, &cso));
    }
    let t_coarse = t0.elapsed();
    // The fine pass keeps the coarse pass's robust scale rather than shrinking it anew.
    let mut so = so;
    so.start_scale = coarse_stats
        .map(|c| c.robust_scale)
        .filter(|c| c.is_finite());
    let mut stats = solve::solve(fm, set, &corr, &mut st, &so);
    if let Some(c) = coarse_stats {
        stats.iterations += c.iterations;
    }
    let t_solve = t0.elapsed();
    tracing::debug!(
        iterations = stats.iterations,
        converged = stats.converged,
        vertices = set.verts.len(),
        "fit_vertices"
    );
    let mut res = result::finish(fm, &st, stats)?;
    res.set_residual(targets, &w);
    tracing::debug!(?t_init, ?t_coarse, ?t_solve, total = ?t0.elapsed(), "fit_vertices timing");
    Ok(res)
}

/// Relative-decrease tolerance and iteration cap of the coarse pass (the fine pass
/// uses the caller's). Three iterations bring the fit close enough for the fine pass
/// to converge in one or two (noise-free); measured in docs/fitting.md.
const COARSE_TOLERANCE: f64 = 1e-4;
const COARSE_ITERATIONS: usize = 3;

/// A step that moves no vertex by more than this (metres) at a nearly stationary cost
/// ends the solve: robust (IRLS) fits converge linearly, so the relative cost test
/// alone runs several more iterations that change nothing that matters.
const STEP_TOLERANCE_M: f64 = 2e-4;

/// The cached vertex set when `verts` and `k` match it, else a new one kept in `slot`.
fn cached_or_new<'s>(
    fm: &FitModel,
    cached: &'s VertexSet,
    verts: Vec<u32>,
    k: usize,
    slot: &'s mut Option<VertexSet>,
) -> &'s VertexSet {
    if k == cached.k && verts == cached.verts {
        cached
    } else {
        slot.insert(VertexSet::new(fm, verts, k))
    }
}

/// One point-to-point correspondence per vertex of `set`.
fn correspondences(set: &VertexSet, targets: &[[f32; 3]], w: &[f64]) -> Vec<Corr> {
    set.verts
        .iter()
        .enumerate()
        .map(|(i, &v)| Corr {
            slot: i as u32,
            target: targets[v as usize],
            weight: w[v as usize] as f32,
            normal: [0.0; 3],
        })
        .collect()
}
