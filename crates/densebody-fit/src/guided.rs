//! The keypoint-guided fit: dense vertices (optional), the pose model's 2D landmarks
//! (through a learned [`LandmarkRegressor`]), its weak "world" 3D landmarks, a
//! Gaussian-mixture pose prior and the shape prior, in one Levenberg-Marquardt.
//!
//! The regressed landmarks are virtual vertices (exact convex combinations, see
//! `virtual_slots`), so the LBS Jacobians apply unchanged. The input frame is the map
//! frame (docs/crop-frame.md): `s R V + t` is a weak-perspective camera, so a 2D
//! landmark constrains x and y only: two point-to-plane residuals, normals x and y.
//!
//! Weights (all in [`GuidedOptions`]): the dense vertices together weigh
//! `dense_weight`; each landmark weighs `landmark_weight * confidence / 33` on its
//! squared 2D error and `world_weight * confidence * gain / 33` on its squared 3D
//! error (`Keypoints::world_gain`, 1 unless the caller says otherwise).
//! The data cost is the weighted mean of the robust per-residual cost (in metres^2 of
//! the model), so only the ratios between these three matter; the priors act
//! against that mean (`fit.beta_prior`, `prior_weight` per unit of the mixture's
//! energy, `fit.limit_weight`).
//!
//! Mirrored labelling: a front/back confusion of the pose model swaps all left/right
//! labels while the 2D geometry stays. The swapped hypothesis relabels the 2D and the
//! world landmarks (positions unchanged) and is fitted as well; the lower final cost
//! wins. Under weak perspective a body and its depth mirror image project alike, so
//! without dense vertices only the world landmarks (and the priors) can tell the two
//! apart; with dense vertices the choice is made on the landmark cost at the dense
//! initialisation and after the coarse pass (one fit, not two).

use crate::guided_init;
pub use crate::guided_io::{GuidedFit, GuidedOptions, Keypoints};
use crate::keypoints::{limb_parent, Obs};
use crate::landmarks::NUM_LANDMARKS;
use crate::posing::{pose_input, Frame, State, VertexSet};
use crate::prepared::FitModel;
use crate::solve::{self, Corr, SolveOptions, SolveStats};
use crate::virtual_slots::VirtualSlots;
use crate::FitError;
use nalgebra::Vector3;

// The fit itself, in steps (set-up, one of two starts, the result); a child module
// so that it uses this module's private solve context.
mod steps;
pub use steps::fit_guided;

/// Validated dense targets.
struct Dense {
    targets: Vec<[f32; 3]>,
    tv: Vec<Vector3<f64>>,
    w: Vec<f64>,
    usable: Vec<bool>,
}

fn dense_input(fm: &FitModel, t: &[[f32; 3]], w: Option<&[f32]>) -> Result<Dense, FitError> {
    let nv = fm.model.num_vertices();
    if t.len() != nv {
        return Err(FitError::Input(format!(
            "{} dense targets given, the model has {nv} vertices",
            t.len()
        )));
    }
    if let Some(w) = w {
        if w.len() != nv {
            return Err(FitError::Input(format!(
                "{} dense weights, {nv} vertices",
                w.len()
            )));
        }
        if let Some(i) = w.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
            return Err(FitError::Input(format!("dense weight {i} is {}", w[i])));
        }
    }
    let w: Vec<f64> = (0..nv).map(|i| w.map_or(1.0, |w| w[i] as f64)).collect();
    if let Some(i) = (0..nv).find(|&i| w[i] > 0.0 && t[i].iter().any(|x| !x.is_finite())) {
        return Err(FitError::Input(format!(
            "dense target {i} is not finite and has a non-zero weight"
        )));
    }
    let usable: Vec<bool> = w.iter().map(|&x| x > 0.0).collect();
    if usable.iter().filter(|&&u| u).count() < 4 {
        return Err(FitError::Input(
            "fewer than 4 dense targets have a weight".into(),
        ));
    }
    let tv = t
        .iter()
        .zip(&usable)
        .map(|(p, &u)| {
            if u {
                Vector3::from(*p).cast::<f64>()
            } else {
                Vector3::zeros()
            }
        })
        .collect();
    Ok(Dense {
        targets: t.to_vec(),
        tv,
        w,
        usable,
    })
}

/// Everything one solve needs besides the state: the slot set (dense subset, then the
/// 33 landmark slots) and the dense correspondences.
struct Stage {
    set: VertexSet,
    dense: Vec<Corr>,
}

impl Stage {
    fn base(&self) -> usize {
        self.set.verts.len()
    }
}

/// The fit context shared by the hypotheses.
struct Ctx<'a> {
    fm: &'a FitModel<'a>,
    opts: &'a GuidedOptions,
    so: SolveOptions,
}

impl Ctx<'_> {
    /// Landmark correspondences of labelling `obs` at state `st` (world targets are
    /// relative to the fitted landmarks' centroid, scaled by the fitted world scale).
    fn landmark_corr(&self, stage: &Stage, obs: &Obs, st: &State) -> (Vec<Corr>, Option<f64>) {
        let base = stage.base() as u32;
        let lw = self.opts.landmark_weight / NUM_LANDMARKS as f32;
        let mut out = Vec::with_capacity(3 * NUM_LANDMARKS);
        for l in 0..NUM_LANDMARKS {
            let c = obs.conf[l];
            if c <= 0.0 || lw <= 0.0 {
                continue;
            }
            let p = obs.p2[l];
            for (a, n) in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]].into_iter().enumerate() {
                let mut target = [0.0; 3];
                target[a] = p[a];
                out.push(Corr {
                    slot: base + l as u32,
                    target,
                    weight: lw * c,
                    normal: n,
                });
            }
        }
        let mut sigma = None;
        if let (Some(w), true) = (&obs.world, self.opts.world_weight > 0.0) {
            let fr = Frame::new(self.fm, st);
            let x: Vec<Vector3<f32>> = (0..NUM_LANDMARKS)
                .map(|l| pose_input(self.fm, &stage.set, &fr, stage.base() + l))
                .collect();
            if let Some((anchor, wc, s)) =
                guided_init::world_alignment(&x, w, &obs.conf, st.log_s.exp())
            {
                sigma = Some(s);
                let ww = self.opts.world_weight / NUM_LANDMARKS as f32;
                // Targets of the world-led landmarks (gain above 1), parents first:
                // each segment's direction from the world landmarks, its length from
                // the body model, chained down the limb from the first landmark that
                // is not world-led. The strong term then turns the limb without
                // reshaping the body (the world landmarks' proportions are not the
                // model's).
                let mut led: [Option<Vector3<f64>>; NUM_LANDMARKS] = [None; NUM_LANDMARKS];
                for l in 0..NUM_LANDMARKS {
                    let Some(p) = limb_parent(l) else { continue };
                    if obs.world_gain[l] <= 1.0 || obs.conf[l] <= 0.0 || obs.conf[p] <= 0.0 {
                        continue;
                    }
                    let dir = (w[l] - w[p]).cast::<f64>();
                    if dir.norm() > 1e-9 {
                        let from = led[p].unwrap_or_else(|| x[p].cast::<f64>());
                        let len = (x[l] - x[p]).cast::<f64>().norm();
                        led[l] = Some(from + dir.normalize() * len);
                    }
                }
                for (l, (&c, wl)) in obs.conf.iter().zip(w.iter()).enumerate() {
                    let g = obs.world_gain[l];
                    if c > 0.0 && g > 0.0 {
                        let t = led[l].unwrap_or_else(|| anchor + (wl.cast::<f64>() - wc) * s);
                        out.push(Corr {
                            slot: base + l as u32,
                            target: [t.x as f32, t.y as f32, t.z as f32],
                            weight: ww * c * g,
                            normal: [0.0; 3],
                        });
                    }
                }
            }
        }
        (out, sigma)
    }

    fn corr(&self, stage: &Stage, obs: &Obs, st: &State) -> (Vec<Corr>, Option<f64>) {
        let (lm, s) = self.landmark_corr(stage, obs, st);
        let mut c = stage.dense.clone();
        c.extend(lm);
        (c, s)
    }

    /// The cost that compares hypotheses: the objective at a fixed robust scale.
    fn compare_cost(&self, stage: &Stage, obs: &Obs, st: &State) -> f64 {
        let (mut corr, _) = self.corr(stage, obs, st);
        // The two labellings differ where the world landmarks' depth disagrees with
        // the fitted body; their 2D fits are alike up to local minima. So the world
        // term counts for more here than in the fit.
        if self.opts.world_weight > 0.0 {
            let f = self.opts.compare_world_weight / self.opts.world_weight;
            let base = stage.base() as u32;
            for c in corr.iter_mut().filter(|c| c.slot >= base && !c.is_plane()) {
                c.weight *= f;
            }
        }
        let c = self.opts.compare_scale_m as f64 * st.log_s.exp();
        solve::objective(self.fm, &stage.set, &corr, st, &self.so, c)
    }

    /// Solves with the world targets refreshed between rounds.
    fn run(
        &self,
        stage: &Stage,
        obs: &Obs,
        st: &mut State,
        so: &SolveOptions,
        rounds: usize,
    ) -> SolveStats {
        let mut total: Option<SolveStats> = None;
        let rounds = if obs.world.is_some() {
            rounds.max(1)
        } else {
            1
        };
        for round in 0..rounds {
            let (corr, _) = self.corr(stage, obs, st);
            let s = solve::solve(self.fm, &stage.set, &corr, st, so);
            let done = round > 0 && s.iterations <= 1;
            total = Some(match total {
                Some(t) => SolveStats {
                    iterations: t.iterations + s.iterations,
                    ..s
                },
                None => s,
            });
            if done {
                break;
            }
        }
        total.unwrap_or(SolveStats {
            iterations: 0,
            converged: true,
            robust_scale: f64::INFINITY,
        })
    }
}

fn stage(
    fm: &FitModel,
    cached: &VertexSet,
    verts: Vec<u32>,
    k: usize,
    virt: &VirtualSlots,
    dense: Option<(&Dense, f32)>,
) -> Stage {
    let mut set = if k == cached.k && verts == cached.verts {
        cached.clone()
    } else {
        VertexSet::new(fm, verts, k)
    };
    set.virt = virt.clone();
    let dense = match dense {
        Some((d, weight)) => {
            let sum: f64 = set
                .verts
                .iter()
                .map(|&v| d.w[v as usize])
                .sum::<f64>()
                .max(1e-300);
            set.verts
                .iter()
                .enumerate()
                .map(|(i, &v)| Corr {
                    slot: i as u32,
                    target: d.targets[v as usize],
                    weight: (weight as f64 * d.w[v as usize] / sum) as f32,
                    normal: [0.0; 3],
                })
                .collect()
        }
        None => Vec::new(),
    };
    Stage { set, dense }
}

/// LM iterations of the screening solve of each landmark-only start (orientation
/// and limb hypotheses): enough to tell a right basin from a wrong one.
const SCREEN_ITERATIONS: usize = 8;

/// Whether the mirrored labelling (cost `c[1]`) beats the given one (`c[0]`) by the
/// margin: the given labelling is right in ~95 % of images, and with noisy world
/// landmarks the two costs are often within a few tens of percent.
fn mirror_wins(c: &[f64], margin: f32) -> bool {
    c.len() > 1 && c[1].is_finite() && c[1] < margin as f64 * c[0]
}

fn check_weight(name: &str, v: f32) -> Result<(), FitError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(FitError::Input(format!(
            "{name} must be finite and >= 0, got {v}"
        )))
    }
}
