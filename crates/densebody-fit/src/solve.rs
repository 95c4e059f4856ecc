//! Levenberg-Marquardt on iteratively re-weighted least squares (robust rho), with a
//! shape prior, a weak pose prior and soft joint limits.

use crate::linalg;
use crate::normal_equations::Layout;
use crate::pose_prior::PosePrior;
use crate::posing::{num_params, pose_input, At, Frame, State, VertexSet};
use crate::prepared::FitModel;
use crate::Robust;
use nalgebra::{DVector, Matrix3, Rotation3, Vector3};
use rayon::prelude::*;
use std::sync::Arc;

/// One residual: slot `slot` of the vertex set should land on `target` (input frame),
/// or, with a non-zero unit `normal`, on the plane through `target` normal to it
/// (point-to-plane: one scalar residual, free to slide along the surface).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Corr {
    pub slot: u32,
    pub target: [f32; 3],
    pub weight: f32,
    pub normal: [f32; 3],
}

impl Corr {
    pub fn is_plane(&self) -> bool {
        self.normal != [0.0; 3]
    }
}

/// Solver settings (priors are in metres^2 per unit, see `FitOptions`).
#[derive(Debug, Clone)]
pub(crate) struct SolveOptions {
    pub robust: Robust,
    pub iterations: usize,
    pub beta_prior: f64,
    pub pose_prior: f64,
    pub limit_weight: f64,
    /// Per joint, per axis-angle component, [lo, hi] (radians).
    pub limits: Vec<[[f32; 2]; 3]>,
    pub fix_scale: bool,
    pub fix_shape: bool,
    /// Input units per metre at the start (fixes the data term's units).
    pub s_ref: f64,
    /// Smallest robust scale, metres.
    pub c_min: f64,
    pub tolerance: f64,
    /// Converged when no vertex moved by more than this in a step (metres).
    pub step_tolerance: f64,
    /// Robust scale to start from (input units), e.g. an earlier pass's final one;
    /// None: from the first residuals.
    pub start_scale: Option<f64>,
    /// A Gaussian-mixture pose prior (on top of `pose_prior`).
    pub gmm: Option<GmmTerm>,
}

/// A mixture pose prior bound to the fitting rig: `weight` times the energy of the
/// best component at the current pose.
#[derive(Debug, Clone)]
pub(crate) struct GmmTerm {
    pub prior: Arc<PosePrior>,
    /// Fitting-rig joint of each of the prior's joints.
    pub joints: Vec<usize>,
    pub weight: f64,
}

/// The pose vector a mixture over `joints` sees (axis-angle per joint).
pub(crate) fn prior_theta(st: &State, joints: &[usize]) -> DVector<f64> {
    let mut th = DVector::zeros(3 * joints.len());
    for (b, &j) in joints.iter().enumerate() {
        let v = log_rot(&st.rots[j]);
        th.fixed_rows_mut::<3>(3 * b).copy_from(&v);
    }
    th
}

/// Mixture energy (weighted) and, with `hg`, its Gauss-Newton terms: the best
/// component's Mahalanobis residual, linearised through d theta / d delta = Jr^-1.
fn gmm_prior(t: &GmmTerm, st: &State, n: usize, hg: Option<(&mut [f64], &mut [f64])>) -> f64 {
    let th = prior_theta(st, &t.joints);
    let (k, e) = t.prior.best(&th);
    if let Some((h, g)) = hg {
        let lam = t.prior.precision(k);
        let y = lam * (&th - t.prior.mean(k));
        let jr: Vec<Matrix3<f64>> = (0..t.joints.len())
            .map(|b| jr_inv(&th.fixed_rows::<3>(3 * b).into_owned()))
            .collect();
        for (b, &jb) in t.joints.iter().enumerate() {
            let yb = y.fixed_rows::<3>(3 * b).into_owned();
            let gb = jr[b].transpose() * yb * t.weight;
            for i in 0..3 {
                g[4 + 3 * jb + i] += gb[i];
            }
            for (d, &jd) in t.joints.iter().enumerate() {
                let blk =
                    jr[b].transpose() * lam.fixed_view::<3, 3>(3 * b, 3 * d) * jr[d] * t.weight;
                for i in 0..3 {
                    for j in 0..3 {
                        h[(4 + 3 * jb + i) * n + 4 + 3 * jd + j] += blk[(i, j)];
                    }
                }
            }
        }
    }
    t.weight * e
}

/// What one solve did.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SolveStats {
    pub iterations: usize,
    pub converged: bool,
    /// The robust scale in force at the end (input units).
    pub robust_scale: f64,
}

/// Input-frame position of every correspondence's vertex, and its residual norm.
fn residual_norms(
    fm: &FitModel,
    set: &VertexSet,
    fr: &Frame,
    corr: &[Corr],
) -> (Vec<Vector3<f32>>, Vec<f32>) {
    corr.par_iter()
        .map(|c| {
            let p = pose_input(fm, set, fr, c.slot as usize);
            let d = p - Vector3::from(c.target);
            let n = if c.is_plane() {
                d.dot(&Vector3::from(c.normal)).abs()
            } else {
                d.norm()
            };
            (p, n)
        })
        .unzip()
}

/// Quantile `q` of the residual norms (zero weights ignored).
fn quantile(norms: &[f32], corr: &[Corr], q: f64) -> f64 {
    let mut v: Vec<f32> = norms
        .iter()
        .zip(corr)
        .filter(|(_, c)| c.weight > 0.0)
        .map(|(n, _)| *n)
        .collect();
    if v.is_empty() {
        return 0.0;
    }
    let mid = ((v.len() - 1) as f64 * q) as usize;
    let (_, m, _) = v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    *m as f64
}

/// Robust rho(r) / c^2-free form, scaled so rho(r) ~ r^2 / 2 for small r, and the IRLS weight.
fn rho(robust: Robust, r2: f64, c2: f64) -> (f64, f64) {
    match robust {
        Robust::None => (0.5 * r2, 1.0),
        Robust::Cauchy => (0.5 * c2 * (r2 / c2).ln_1p(), 1.0 / (1.0 + r2 / c2)),
        Robust::GemanMcClure => {
            let d = 1.0 + r2 / c2;
            (0.5 * r2 / d, 1.0 / (d * d))
        }
    }
}

/// Inverse right Jacobian of SO(3) at theta: d log(R exp(delta)) / d delta.
fn jr_inv(th: &Vector3<f64>) -> Matrix3<f64> {
    let a = th.norm();
    let k = th.cross_matrix();
    if a < 1e-6 {
        return Matrix3::identity() + k * 0.5;
    }
    let a = a.min(3.1);
    let coef = 1.0 / (a * a) - (1.0 + a.cos()) / (2.0 * a * a.sin());
    Matrix3::identity() + k * 0.5 + k * k * coef
}

fn log_rot(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix_unchecked(*r).scaled_axis()
}

/// Prior energy of the pose and shape (and, with `h`/`g`, its Gauss-Newton terms).
fn prior(
    fm: &FitModel,
    st: &State,
    o: &SolveOptions,
    mut hg: Option<(&mut [f64], &mut [f64])>,
) -> f64 {
    let nj = fm.num_joints();
    let n = num_params(nj, st.beta.len());
    let mut e = 0.0;
    if let Some(t) = &o.gmm {
        e += gmm_prior(t, st, n, hg.as_mut().map(|(h, g)| (&mut **h, &mut **g)));
    }
    if !o.fix_shape {
        for (kk, &b) in st.beta.iter().enumerate() {
            e += 0.5 * o.beta_prior * b * b;
            if let Some((h, g)) = hg.as_mut() {
                let col = 4 + 3 * nj + kk;
                h[col * n + col] += o.beta_prior;
                g[col] += o.beta_prior * b;
            }
        }
    }
    for c in 1..nj {
        let th = log_rot(&st.rots[c]);
        // Residual vector: sqrt(pose_prior) theta and sqrt(limit) * excess over the box.
        let mut res = [0.0f64; 6];
        let mut wts = [o.pose_prior, o.pose_prior, o.pose_prior, 0.0, 0.0, 0.0];
        for a in 0..3 {
            res[a] = th[a];
            let [lo, hi] = o.limits[c][a];
            let (lo, hi) = (lo as f64, hi as f64);
            if th[a] > hi {
                res[3 + a] = th[a] - hi;
                wts[3 + a] = o.limit_weight;
            } else if th[a] < lo {
                res[3 + a] = th[a] - lo;
                wts[3 + a] = o.limit_weight;
            }
        }
        for a in 0..6 {
            e += 0.5 * wts[a] * res[a] * res[a];
        }
        if let Some((h, g)) = hg.as_mut() {
            let jr = jr_inv(&th);
            let base = 4 + 3 * c;
            for a in 0..6 {
                if wts[a] == 0.0 {
                    continue;
                }
                let row = jr.row(a % 3);
                for i in 0..3 {
                    g[base + i] += wts[a] * res[a] * row[i];
                    for j in 0..3 {
                        h[(base + i) * n + base + j] += wts[a] * row[i] * row[j];
                    }
                }
            }
        }
    }
    e
}

/// The objective (robust data cost at robust scale `c`, input units, plus priors) at
/// `st`: what [`solve`] minimises, at a scale the caller fixes (to compare fits).
pub(crate) fn objective(
    fm: &FitModel,
    set: &VertexSet,
    corr: &[Corr],
    st: &State,
    o: &SolveOptions,
    c: f64,
) -> f64 {
    let wsum: f64 = corr.iter().map(|c| c.weight as f64).sum::<f64>().max(1e-12);
    let (_, norms) = residual_norms(fm, set, &Frame::new(fm, st), corr);
    data_cost(&norms, corr, o.robust, o.s_ref, c * c, wsum) + prior(fm, st, o, None)
}

fn data_cost(norms: &[f32], corr: &[Corr], robust: Robust, s_ref: f64, c2: f64, wsum: f64) -> f64 {
    let inv = 1.0 / (s_ref * s_ref * wsum);
    norms
        .iter()
        .zip(corr)
        .map(|(&n, c)| c.weight as f64 * rho(robust, (n as f64).powi(2), c2).0)
        .sum::<f64>()
        * inv
}

fn apply(st: &State, d: &[f64], nj: usize) -> State {
    let mut s = st.clone();
    s.log_s += d[0];
    s.t += Vector3::new(d[1], d[2], d[3]);
    for c in 0..nj {
        let dv = Vector3::new(d[4 + 3 * c], d[5 + 3 * c], d[6 + 3 * c]);
        s.rots[c] *= Rotation3::new(dv).into_inner();
    }
    for (kk, b) in s.beta.iter_mut().enumerate() {
        *b += d[4 + 3 * nj + kk];
    }
    s
}

/// Minimises the robust data term plus priors over the correspondences, in place.
pub(crate) fn solve(
    fm: &FitModel,
    set: &VertexSet,
    corr: &[Corr],
    st: &mut State,
    o: &SolveOptions,
) -> SolveStats {
    let nj = fm.num_joints();
    let k = st.beta.len();
    let n = num_params(nj, k);
    let wsum: f64 = corr.iter().map(|c| c.weight as f64).sum::<f64>().max(1e-12);
    let layout = Layout::new(fm, set, corr);
    let mut ws = layout.workspaces(nj);
    let mut h = vec![0.0f64; n * n];
    let mut g = vec![0.0f64; n];
    let mut diag = vec![0.0f64; n];
    let mut chol = Vec::new();
    let mut sw = vec![0.0f32; corr.len()];
    let mut lambda = 1e-4;
    let mut stats = SolveStats {
        iterations: 0,
        converged: false,
        robust_scale: f64::INFINITY,
    };
    let mut fr = Frame::new(fm, st);
    let (mut pos, mut norms) = residual_norms(fm, set, &fr, corr);
    let mut c = o.start_scale.unwrap_or(f64::INFINITY);
    for it in 0..o.iterations {
        stats.iterations = it + 1;
        // Robust scale: from the median, but never below the 80 % quantile's scale (a
        // misfit part larger than the outlier share keeps its pull) nor c_min (a bounded
        // loss with a tiny scale lets whole limbs go "outlier" for free); it only
        // shrinks, by clear steps, so late iterations minimise one fixed objective.
        let c_new = (3.0 * quantile(&norms, corr, 0.5))
            .max(1.5 * quantile(&norms, corr, 0.8))
            .max(o.c_min * o.s_ref);
        if c_new < 0.8 * c {
            c = c_new;
        }
        stats.robust_scale = c;
        let robust = o.robust;
        let c2 = c * c;
        let scale = 1.0 / (o.s_ref * o.s_ref * wsum);
        let tt = std::time::Instant::now();
        for ((w, cr), &nrm) in sw.iter_mut().zip(corr).zip(&norms) {
            *w = (cr.weight as f64 * rho(robust, (nrm as f64).powi(2), c2).1 * scale).sqrt() as f32;
        }
        let at = At { fm, set, fr: &fr };
        layout.assemble(&mut ws, at, corr, &sw, &mut h, &mut g);
        let mut evals = 0;
        let cost0 = data_cost(&norms, corr, robust, o.s_ref, c2, wsum)
            + prior(fm, st, o, Some((&mut h, &mut g)));
        let mut fixed: Vec<usize> = Vec::new();
        if o.fix_scale {
            fixed.push(0);
        }
        if o.fix_shape {
            fixed.extend(4 + 3 * nj..n);
        }
        for &f in &fixed {
            h[f * n..(f + 1) * n].fill(0.0);
            for i in 0..n {
                h[i * n + f] = 0.0;
            }
            h[f * n + f] = 1.0;
            g[f] = 0.0;
        }
        let mut accepted = false;
        while lambda < 1e10 {
            for (i, x) in diag.iter_mut().enumerate() {
                *x = lambda * h[i * n + i] + 1e-12;
            }
            let Some(mut d) = linalg::cholesky_solve(&h, &diag, &g, &mut chol) else {
                lambda *= 10.0;
                continue;
            };
            d.iter_mut().for_each(|x| *x = -*x);
            // Trust region on joint rotations: no joint turns by more than 0.5 rad a step.
            for c in 0..nj {
                let dj = &mut d[4 + 3 * c..7 + 3 * c];
                let nrm = dj.iter().map(|x| x * x).sum::<f64>().sqrt();
                if nrm > 0.5 {
                    dj.iter_mut().for_each(|x| *x *= 0.5 / nrm);
                }
            }
            let cand = apply(st, &d, nj);
            let fr2 = Frame::new(fm, &cand);
            let (pos2, norms2) = residual_norms(fm, set, &fr2, corr);
            evals += 1;
            let cost1 =
                data_cost(&norms2, corr, robust, o.s_ref, c2, wsum) + prior(fm, &cand, o, None);
            if cost1.is_finite() && cost1 <= cost0 {
                let rel = (cost0 - cost1) / cost0.max(1e-300);
                let moved = pos
                    .iter()
                    .zip(&pos2)
                    .map(|(a, b)| (a - b).norm_squared())
                    .fold(0.0f32, f32::max)
                    .sqrt() as f64;
                *st = cand;
                fr = fr2;
                norms = norms2;
                pos = pos2;
                // Nearly stationary cost and no vertex moving: converged (IRLS ends
                // linearly, and the relative test alone waits for ~1e-6).
                if rel < 1e-3 && moved < o.step_tolerance * o.s_ref {
                    stats.converged = true;
                }
                lambda = (lambda / 4.0).max(1e-9);
                accepted = true;
                // Relative or absolute (~0.05 mm rms-equivalent) stalls end it.
                if rel < o.tolerance || cost0 - cost1 < 1e-9 {
                    stats.converged = true;
                }
                break;
            }
            lambda *= 8.0;
        }
        tracing::trace!(
            it,
            ms = tt.elapsed().as_secs_f64() * 1e3,
            evals,
            cost0,
            lambda,
            "lm iteration"
        );
        if !accepted {
            // No step decreases the cost: at a minimum to numerical precision.
            stats.converged = true;
        }
        if stats.converged {
            break;
        }
    }
    stats
}
