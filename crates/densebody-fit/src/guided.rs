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
pub use crate::guided_io::{DenseTargets, GuidedFit, GuidedOptions, Keypoints};
use crate::keypoints::{limb_parent, Obs};
use crate::landmarks::{LandmarkRegressor, NUM_LANDMARKS};
use crate::posing::{pose_input, Frame, State, VertexSet};
use crate::prepared::FitModel;
use crate::solve::{self, Corr, GmmTerm, SolveOptions, SolveStats};
use crate::virtual_slots::VirtualSlots;
use crate::{init, result, FitError};
use nalgebra::Vector3;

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

/// Fits the model to keypoints and, optionally, dense targets (one per model vertex,
/// input frame, with optional confidences). See the module docs.
pub fn fit_guided(
    fm: &FitModel,
    reg: &LandmarkRegressor,
    dense: Option<DenseTargets<'_>>,
    kp: &Keypoints,
    opts: &GuidedOptions,
) -> Result<GuidedFit, FitError> {
    let model = fm.model;
    reg.check_model(model)?;
    for (n, v) in [
        ("dense_weight", opts.dense_weight),
        ("landmark_weight", opts.landmark_weight),
        ("world_weight", opts.world_weight),
        ("prior_weight", opts.prior_weight),
        ("min_confidence", opts.min_confidence),
        ("compare_world_weight", opts.compare_world_weight),
        ("mirror_margin", opts.mirror_margin),
    ] {
        check_weight(n, v)?;
    }
    for (n, v) in [
        ("compare_scale_m", opts.compare_scale_m),
        ("min_robust_scale_m", opts.min_robust_scale_m),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(FitError::Input(format!("{n} must be > 0, got {v}")));
        }
    }
    let obs = Obs::new(kp, opts.min_confidence)?;
    let dense = match dense {
        Some((t, w)) if opts.dense_weight > 0.0 => Some(dense_input(fm, t, w)?),
        _ => None,
    };
    if dense.is_none() && obs.seen() < 4 {
        return Err(FitError::Input(format!(
            "{} landmarks seen and no dense targets: at least 4 needed",
            obs.seen()
        )));
    }
    let k = opts.fit.shapes(model.num_shapes);
    let virt = VirtualSlots::new(fm, reg.terms(), k);
    let rotation = opts.fit.rotation_f64()?;
    let scale = opts.fit.scale_f64()?;
    let decidable = dense.is_some() || (obs.world.is_some() && opts.world_weight > 0.0);
    let mut hyps: Vec<Obs> = if opts.mirrored_hypothesis && decidable {
        vec![obs.clone(), obs.mirrored()]
    } else {
        vec![obs.clone()]
    };
    // The landmark slots alone (no dense vertices): what the landmark-only steps
    // before the solve pose.
    let landmark_set = {
        let mut set = VertexSet::empty();
        set.k = k;
        set.virt = virt.clone();
        set
    };
    if opts.repair_swaps {
        let rest = guided_init::rest_landmarks(fm, &landmark_set);
        hyps = hyps.iter().map(|h| h.repair_swaps(&rest)).collect();
    }
    let gmm = match &opts.pose_prior {
        Some(p) => Some(GmmTerm {
            joints: p.bind(fm)?,
            prior: p.clone(),
            weight: opts.prior_weight as f64,
        }),
        None => None,
    };
    let (st, stage_fin, win, stats, world_scale, other) = if let Some(d) = &dense {
        let verts = fm.subsample(&d.usable, opts.fit.subsample);
        let mut st = init::initial_state(fm, &d.tv, &d.w, &verts, k, rotation, scale)?;
        // World-led limbs start turned to the world landmarks of the given
        // labelling (the mirrored one, should it win, starts from the same state).
        guided_init::align_world_led_limbs(fm, &landmark_set, &mut st, &hyps[0]);
        let mut so = opts.fit.solve_options(fm.num_joints(), st.log_s.exp())?;
        so.gmm = gmm;
        so.c_min = opts.min_robust_scale_m as f64;
        let ctx = Ctx { fm, opts, so };
        let fine = stage(
            fm,
            &fm.default_set,
            verts,
            k,
            &virt,
            Some((d, opts.dense_weight)),
        );
        let pick = |st: &State| -> usize {
            let c: Vec<f64> = hyps
                .iter()
                .map(|h| ctx.compare_cost(&fine, h, st))
                .collect();
            mirror_wins(&c, opts.mirror_margin) as usize
        };
        let mut win = pick(&st);
        let mut stats_c = None;
        let coarse_n = opts.fit.coarse_subsample;
        if coarse_n > 0 && fine.set.verts.len() >= 2 * coarse_n {
            let cv = fm.subsample(&d.usable, coarse_n);
            let coarse = stage(
                fm,
                &fm.coarse_set,
                cv,
                k,
                &virt,
                Some((d, opts.dense_weight)),
            );
            let mut cso = ctx.so.clone();
            cso.tolerance = cso.tolerance.max(crate::COARSE_TOLERANCE);
            cso.iterations = crate::COARSE_ITERATIONS.min(cso.iterations);
            stats_c = Some(ctx.run(&coarse, &hyps[win], &mut st, &cso, 1));
            win = pick(&st);
        }
        let mut so = ctx.so.clone();
        so.start_scale = stats_c.map(|c| c.robust_scale).filter(|c| c.is_finite());
        let mut stats = ctx.run(&fine, &hyps[win], &mut st, &so, 1);
        if let Some(c) = stats_c {
            stats.iterations += c.iterations;
        }
        let other = (hyps.len() > 1).then(|| ctx.compare_cost(&fine, &hyps[1 - win], &st));
        let (_, ws) = ctx.landmark_corr(&fine, &hyps[win], &st);
        let cost = ctx.compare_cost(&fine, &hyps[win], &st);
        (st, fine, (win, cost), stats, ws, other)
    } else {
        let mut so = opts.fit.solve_options(fm.num_joints(), 1.0)?;
        so.gmm = gmm;
        so.c_min = opts.min_robust_scale_m as f64;
        let only = stage(fm, &VertexSet::empty(), Vec::new(), k, &virt, None);
        let r0 = rotation.unwrap_or_else(guided_init::crop_flip);
        let mut best: Vec<Option<(f64, State, SolveStats)>> = vec![None; hyps.len()];
        for (h, ob) in hyps.iter().enumerate() {
            let starts = guided_init::landmark_starts(
                fm,
                &only.set,
                ob,
                r0,
                k,
                opts.pose_prior.as_deref(),
                scale,
            );
            // Every start gets a short screening solve; the best is solved in full.
            let mut screened: Option<(f64, State, SolveStats)> = None;
            for mut st in starts {
                let mut sso = so.clone();
                sso.s_ref = st.log_s.exp();
                sso.iterations = SCREEN_ITERATIONS.min(so.iterations);
                let ctx = Ctx {
                    fm,
                    opts,
                    so: sso.clone(),
                };
                let stats = ctx.run(&only, ob, &mut st, &sso, 1);
                let cost = ctx.compare_cost(&only, ob, &st);
                tracing::debug!(hypothesis = h, cost, "guided start screened");
                if screened.as_ref().is_none_or(|b| cost < b.0) {
                    screened = Some((cost, st, stats));
                }
            }
            if let Some((_, mut st, first)) = screened {
                let mut so = so.clone();
                so.s_ref = st.log_s.exp();
                let ctx = Ctx {
                    fm,
                    opts,
                    so: so.clone(),
                };
                let mut stats = ctx.run(&only, ob, &mut st, &so, opts.world_rounds);
                stats.iterations += first.iterations;
                let cost = ctx.compare_cost(&only, ob, &st);
                tracing::debug!(
                    hypothesis = h,
                    cost,
                    iterations = stats.iterations,
                    "guided fit"
                );
                best[h] = Some((cost, st, stats));
            }
        }
        let costs: Vec<f64> = best
            .iter()
            .map(|b| b.as_ref().map_or(f64::INFINITY, |b| b.0))
            .collect();
        let win = mirror_wins(&costs, opts.mirror_margin) as usize;
        let Some((cost, st, stats)) = best.swap_remove(win) else {
            return Err(FitError::Input("no starting state".into()));
        };
        so.s_ref = st.log_s.exp();
        let ctx = Ctx { fm, opts, so };
        let (_, ws) = ctx.landmark_corr(&only, &hyps[win], &st);
        let other = (hyps.len() > 1).then(|| costs[1 - win]);
        (st, only, (win, cost), stats, ws, other)
    };
    let mut res = result::finish(fm, &st, stats)?;
    let lm = reg.apply(&res.vertices_input);
    let ob = &hyps[win.0];
    // Per landmark, the 2D distance of the seen ones.
    let errors: Vec<Option<f64>> = (0..NUM_LANDMARKS)
        .map(|l| {
            (ob.conf[l] > 0.0)
                .then(|| ((lm[l][0] - ob.p2[l][0]) as f64).hypot((lm[l][1] - ob.p2[l][1]) as f64))
        })
        .collect();
    let mut d2: Vec<(f64, f64)> = (errors.iter().enumerate())
        .filter_map(|(l, e)| e.map(|e| (e, ob.conf[l] as f64)))
        .collect();
    let reprojection: Vec<Option<f32>> = errors.iter().map(|e| e.map(|e| e as f32)).collect();
    let reproj = if d2.is_empty() {
        f32::NAN
    } else {
        result::weighted_mean_median(&mut d2.clone()).1 as f32
    };
    match &dense {
        Some(d) => res.set_residual(&d.targets, &d.w),
        None => {
            d2.iter_mut().for_each(|x| x.0 *= 1000.0 / res.scale as f64);
            let (mean, med) = result::weighted_mean_median(&mut d2);
            res.residual_mm = mean as f32;
            res.residual_median_mm = med as f32;
        }
    }
    let prior_component = opts.pose_prior.as_ref().and_then(|p| {
        let joints = p.bind(fm).ok()?;
        Some(p.best(&solve::prior_theta(&st, &joints)).0)
    });
    drop(stage_fin);
    Ok(GuidedFit {
        fit: res,
        mirrored: win.0 == 1,
        cost: win.1,
        other_cost: other,
        landmarks_input: lm,
        reprojection_median: reproj,
        reprojection,
        world_scale: world_scale.map(|s| s as f32),
        prior_component,
    })
}
