//! A pose prior learned from motion clips: a Gaussian mixture over the fitting rig's
//! non-root joint rotations (axis-angle, local), as in SMPLify. The fit uses the
//! energy of the best component, `min_k 1/2 ||L_k^T (theta - mu_k)||^2 + c_k`
//! (`c_k = -ln w_k + 1/2 ln det Sigma_k`, shifted so the smallest is 0).

use crate::prepared::FitModel;
use crate::tensor_file::{self, Out, Reader};
use crate::FitError;
use nalgebra::{DMatrix, DVector};
use std::collections::HashMap;
use std::path::Path;

const FORMAT: &str = "densebody-pose-prior-v1";

/// A Gaussian mixture pose prior (see the module docs).
#[derive(Debug, Clone)]
pub struct PosePrior {
    model_name: String,
    rig_name: String,
    /// Joints covered (3 dimensions each, in this order).
    joint_names: Vec<String>,
    weights: Vec<f64>,
    means: Vec<DVector<f64>>,
    /// Lower-triangular L_k with Sigma_k^-1 = L_k L_k^T.
    prec_chol: Vec<DMatrix<f64>>,
    /// Derived: L_k L_k^T and the shifted constants c_k.
    precision: Vec<DMatrix<f64>>,
    consts: Vec<f64>,
    /// What was subtracted from the constants (to recover densities).
    shift: f64,
    source: String,
}

/// Options of [`PosePrior::learn`].
#[derive(Debug, Clone)]
pub struct GmmOptions {
    pub components: usize,
    /// EM iterations at most.
    pub iterations: usize,
    /// Added to every variance (radians^2 = floor^2): joints the clips never move and
    /// small clusters stay proper Gaussians.
    pub floor: f64,
    pub seed: u64,
}

impl Default for GmmOptions {
    fn default() -> Self {
        GmmOptions {
            // On the 1.4k DeepMimic training frames, 1-2 components gave the best
            // held-out (test clip) likelihood; 4 and 8 overfit.
            components: 2,
            iterations: 100,
            floor: 0.1,
            seed: 0,
        }
    }
}

/// Per joint, the joint whose name is its left/right mirror (`.L`/`.R`, `left`/
/// `right`, `_l`/`_r`, `L_`/`R_`), itself for centre joints; None when some side
/// joint has no partner.
pub fn mirror_joints(names: &[String]) -> Option<Vec<usize>> {
    let flip = |n: &str| -> String {
        for (a, b) in [(".L", ".R"), ("_l", "_r"), ("_L", "_R"), (".l", ".r")] {
            if let Some(s) = n.strip_suffix(a) {
                return format!("{s}{b}");
            }
            if let Some(s) = n.strip_suffix(b) {
                return format!("{s}{a}");
            }
        }
        for (a, b) in [("L_", "R_"), ("l_", "r_")] {
            if let Some(s) = n.strip_prefix(a) {
                return format!("{b}{s}");
            }
            if let Some(s) = n.strip_prefix(b) {
                return format!("{a}{s}");
            }
        }
        for (a, b) in [("left", "right"), ("Left", "Right"), ("LEFT", "RIGHT")] {
            if n.contains(a) {
                return n.replacen(a, b, 1);
            }
            if n.contains(b) {
                return n.replacen(b, a, 1);
            }
        }
        n.to_string()
    };
    names
        .iter()
        .map(|n| names.iter().position(|m| *m == flip(n)))
        .collect()
}

/// The mirror image (through the x = 0 plane) of a pose vector over `joints` (3 per
/// joint, local axis-angle in world-aligned rest frames): partner joint, (x, -y, -z).
pub fn mirror_pose(pose: &[f32], partner: &[usize]) -> Vec<f32> {
    let mut out = vec![0.0f32; pose.len()];
    for (j, &p) in partner.iter().enumerate() {
        if 3 * p + 2 < out.len() && 3 * j + 2 < pose.len() {
            out[3 * p] = pose[3 * j];
            out[3 * p + 1] = -pose[3 * j + 1];
            out[3 * p + 2] = -pose[3 * j + 2];
        }
    }
    out
}

impl PosePrior {
    /// Builds a prior from weights, means and covariances (each D x D, D = 3 x
    /// joints), checking sizes, finiteness and positive definiteness.
    pub fn from_components(
        model_name: &str,
        rig_name: &str,
        joint_names: Vec<String>,
        weights: Vec<f64>,
        means: Vec<DVector<f64>>,
        covariances: Vec<DMatrix<f64>>,
        source: &str,
    ) -> Result<Self, FitError> {
        let d = 3 * joint_names.len();
        if covariances.len() != weights.len() {
            return Err(FitError::Input(
                "one covariance per component needed".into(),
            ));
        }
        let prec_chol = covariances
            .iter()
            .enumerate()
            .map(|(k, c)| {
                if c.shape() != (d, d) || c.iter().any(|x| !x.is_finite()) {
                    return Err(FitError::Input(format!(
                        "covariance {k}: bad shape or values"
                    )));
                }
                let inv = c.clone().cholesky().map(|ch| ch.inverse()).ok_or_else(|| {
                    FitError::Input(format!("covariance {k} is not positive definite"))
                })?;
                let sym = (&inv + inv.transpose()) * 0.5;
                sym.cholesky()
                    .map(|ch| ch.l())
                    .ok_or_else(|| FitError::Input(format!("covariance {k} is ill-conditioned")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Self::from_precision_chol(
            model_name,
            rig_name,
            joint_names,
            weights,
            means,
            prec_chol,
            source,
        )
    }

    fn from_precision_chol(
        model_name: &str,
        rig_name: &str,
        joint_names: Vec<String>,
        weights: Vec<f64>,
        means: Vec<DVector<f64>>,
        prec_chol: Vec<DMatrix<f64>>,
        source: &str,
    ) -> Result<Self, FitError> {
        let d = 3 * joint_names.len();
        let k = weights.len();
        if k == 0 || d == 0 || means.len() != k || prec_chol.len() != k {
            return Err(FitError::Input(format!(
                "pose prior: {k} weights, {} means, {} precision factors, {} joints",
                means.len(),
                prec_chol.len(),
                joint_names.len()
            )));
        }
        let mut seen = std::collections::HashSet::new();
        if let Some(n) = joint_names.iter().find(|n| !seen.insert(n.as_str())) {
            return Err(FitError::Input(format!("pose prior: joint '{n}' twice")));
        }
        let wsum: f64 = weights.iter().sum();
        if weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) || (wsum - 1.0).abs() > 1e-3 {
            return Err(FitError::Input(format!(
                "pose prior: weights must be > 0 and sum to 1 (sum {wsum})"
            )));
        }
        for c in 0..k {
            let l = &prec_chol[c];
            if means[c].len() != d || l.shape() != (d, d) {
                return Err(FitError::Input(format!(
                    "pose prior component {c}: bad sizes"
                )));
            }
            if means[c].iter().chain(l.iter()).any(|x| !x.is_finite())
                || (0..d).any(|i| l[(i, i)] <= 0.0)
                || (0..d).any(|i| (i + 1..d).any(|j| l[(i, j)] != 0.0))
            {
                return Err(FitError::Input(format!(
                    "pose prior component {c}: not a lower-triangular factor with a positive diagonal"
                )));
            }
        }
        let precision: Vec<DMatrix<f64>> = prec_chol.iter().map(|l| l * l.transpose()).collect();
        let raw: Vec<f64> = (0..k)
            .map(|c| {
                -(weights[c] / wsum).ln() - (0..d).map(|i| prec_chol[c][(i, i)].ln()).sum::<f64>()
            })
            .collect();
        let lo = raw.iter().copied().fold(f64::INFINITY, f64::min);
        Ok(PosePrior {
            model_name: model_name.to_string(),
            rig_name: rig_name.to_string(),
            joint_names,
            weights: weights.iter().map(|w| w / wsum).collect(),
            means,
            prec_chol,
            precision,
            consts: raw.iter().map(|c| c - lo).collect(),
            shift: lo,
            source: source.to_string(),
        })
    }

    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    pub fn num_components(&self) -> usize {
        self.weights.len()
    }

    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Mean of component `k` (3 per joint).
    pub fn mean(&self, k: usize) -> &DVector<f64> {
        &self.means[k]
    }

    pub fn source(&self) -> &str {
        &self.source
    }

    pub fn model_name(&self) -> &str {
        &self.model_name
    }

    /// Component with the lowest energy at `theta` (3 per joint) and that energy
    /// (infinite for a vector of the wrong length).
    pub fn best(&self, theta: &DVector<f64>) -> (usize, f64) {
        let mut best = (0, f64::INFINITY);
        if theta.len() != 3 * self.joint_names.len() {
            return best;
        }
        for c in 0..self.weights.len() {
            let d = theta - &self.means[c];
            // ||L^T d||^2 = d^T Lambda d.
            let r = self.prec_chol[c].tr_mul(&d);
            let e = 0.5 * r.norm_squared() + self.consts[c];
            if e < best.1 {
                best = (c, e);
            }
        }
        best
    }

    /// -ln of the best component's weighted density at `theta` (a bound on the
    /// mixture's -ln density; comparable across priors, unlike [`best`](Self::best)).
    pub fn neg_log_density(&self, theta: &DVector<f64>) -> f64 {
        let d = theta.len() as f64;
        self.best(theta).1 + self.shift + 0.5 * d * std::f64::consts::TAU.ln()
    }

    /// Precision matrix of component `k`.
    pub fn precision(&self, k: usize) -> &DMatrix<f64> {
        &self.precision[k]
    }

    /// The fitting-rig joint of each covered joint (by name; never the root).
    pub(crate) fn bind(&self, fm: &FitModel) -> Result<Vec<usize>, FitError> {
        let rig = &fm.model.rigs[fm.rig];
        self.joint_names
            .iter()
            .map(|n| match rig.joint_names.iter().position(|m| m == n) {
                Some(0) => Err(FitError::Model(format!(
                    "pose prior covers the root joint '{n}'"
                ))),
                Some(j) => Ok(j),
                None => Err(FitError::Model(format!(
                    "pose prior joint '{n}' is not in the fitting rig '{}' (prior made for \
                     '{}' rig '{}')",
                    rig.name, self.model_name, self.rig_name
                ))),
            })
            .collect()
    }

    /// Saves as safetensors: `weights` `[K]`, `means` `[K, D]`, `precision_chol`
    /// `[K, D, D]` (lower-triangular L, Sigma^-1 = L L^T), with metadata (format, body
    /// model, rig, joint names, source).
    pub fn save(&self, path: &Path) -> Result<(), FitError> {
        let (k, d) = (self.weights.len(), 3 * self.joint_names.len());
        let w: Vec<f32> = self.weights.iter().map(|&x| x as f32).collect();
        let m: Vec<f32> = self
            .means
            .iter()
            .flat_map(|v| v.iter().map(|&x| x as f32))
            .collect();
        let mut l = Vec::with_capacity(k * d * d);
        for c in &self.prec_chol {
            for i in 0..d {
                l.extend((0..d).map(|j| c[(i, j)] as f32));
            }
        }
        let meta: HashMap<String, String> = [
            ("format", FORMAT.to_string()),
            ("body_model", self.model_name.clone()),
            ("rig", self.rig_name.clone()),
            ("joint_names", self.joint_names.join(",")),
            ("source", self.source.clone()),
        ]
        .into_iter()
        .map(|(a, b)| (a.to_string(), b))
        .collect();
        tensor_file::write(
            path,
            &[
                Out::f32("weights", vec![k], &w),
                Out::f32("means", vec![k, d], &m),
                Out::f32("precision_chol", vec![k, d, d], &l),
            ],
            meta,
        )
    }

    /// Loads a prior saved by [`save`](Self::save); checks its joints against the
    /// model's fitting rig. Every error names the file.
    pub fn load(path: &Path, fm: &FitModel) -> Result<Self, FitError> {
        let bytes = tensor_file::read(path)?;
        let r = Reader::new(&bytes, path)?;
        if r.meta("format")? != FORMAT {
            return Err(r.error(format!(
                "format '{}', expected '{FORMAT}'",
                r.meta("format")?
            )));
        }
        let names: Vec<String> = r
            .meta("joint_names")?
            .split(',')
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .collect();
        let d = 3 * names.len();
        let k = r.shape("weights", 1)?[0];
        if k == 0 || k > 1024 || d == 0 {
            return Err(r.error(format!("{k} components over {} joints", names.len())));
        }
        let w = r.f32("weights", &[k])?;
        let m = r.f32("means", &[k, d])?;
        let l = r.f32("precision_chol", &[k, d, d])?;
        let means = (0..k)
            .map(|c| DVector::from_iterator(d, m[c * d..(c + 1) * d].iter().map(|&x| x as f64)))
            .collect();
        let chol = (0..k)
            .map(|c| {
                DMatrix::from_row_iterator(
                    d,
                    d,
                    l[c * d * d..(c + 1) * d * d].iter().map(|&x| x as f64),
                )
            })
            .collect();
        let p = Self::from_precision_chol(
            r.meta("body_model")?,
            r.meta("rig")?,
            names,
            w.iter().map(|&x| x as f64).collect(),
            means,
            chol,
            r.meta("source")?,
        )
        .map_err(|e| r.error(e))?;
        p.bind(fm).map_err(|e| r.error(e))?;
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirror_names() {
        let names: Vec<String> = ["root", "upperarm.L", "upperarm.R", "left_hip", "right_hip"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(mirror_joints(&names), Some(vec![0, 2, 1, 4, 3]));
        let lonely: Vec<String> = vec!["a.L".into()];
        assert_eq!(mirror_joints(&lonely), None);
    }
}
