//! [`fit_guided`] in steps: the set-up shared by both starts, the dense start or
//! the landmark-led one (each a [`Solved`]), and the result.

use super::{check_weight, dense_input, mirror_wins, stage, Ctx, Dense, SCREEN_ITERATIONS};
use crate::guided_init;
use crate::guided_io::{DenseTargets, GuidedFit, GuidedOptions, Keypoints};
use crate::keypoints::Obs;
use crate::landmarks::{LandmarkRegressor, NUM_LANDMARKS};
use crate::posing::{State, VertexSet};
use crate::prepared::FitModel;
use crate::solve::{self, GmmTerm, SolveStats};
use crate::virtual_slots::VirtualSlots;
use crate::{init, result, FitError};
use nalgebra::Matrix3;

impl GuidedOptions {
    /// Checks the weights (finite, >= 0) and the scales (> 0). [`fit_guided`] calls
    /// it; callers that build options from user input can call it first.
    pub fn validate(&self) -> Result<(), FitError> {
        for (n, v) in [
            ("dense_weight", self.dense_weight),
            ("landmark_weight", self.landmark_weight),
            ("world_weight", self.world_weight),
            ("prior_weight", self.prior_weight),
            ("min_confidence", self.min_confidence),
            ("compare_world_weight", self.compare_world_weight),
            ("mirror_margin", self.mirror_margin),
        ] {
            check_weight(n, v)?;
        }
        for (n, v) in [
            ("compare_scale_m", self.compare_scale_m),
            ("min_robust_scale_m", self.min_robust_scale_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(FitError::Input(format!("{n} must be > 0, got {v}")));
            }
        }
        Ok(())
    }
}

/// What both starts share: the options, the shape directions fitted, the
/// landmark slots and the labelling hypotheses (the given one first).
struct Setup<'a> {
    fm: &'a FitModel<'a>,
    opts: &'a GuidedOptions,
    k: usize,
    virt: VirtualSlots,
    /// A fixed rotation and scale of the fit, if the options set them.
    rotation: Option<Matrix3<f64>>,
    scale: Option<f64>,
    /// The landmark slots alone (no dense vertices): what the landmark-only steps
    /// before the solve pose.
    landmark_set: VertexSet,
    hyps: Vec<Obs>,
}

/// The outcome of one start: the winning hypothesis solved in full.
struct Solved {
    st: State,
    stats: SolveStats,
    /// Index of the winning hypothesis (1: the mirrored labelling) and its cost.
    win: usize,
    cost: f64,
    /// The other hypothesis's cost, when there was one.
    other_cost: Option<f64>,
    /// The fitted world scale of the winner's landmark correspondences.
    world_scale: Option<f64>,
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
    opts.validate()?;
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
    let setup = Setup {
        fm,
        opts,
        k,
        virt,
        rotation,
        scale,
        landmark_set,
        hyps,
    };
    let solved = match &dense {
        Some(d) => dense_start(&setup, d, gmm)?,
        None => landmark_led(&setup, gmm)?,
    };
    finish_guided(&setup, reg, dense.as_ref(), solved)
}

/// With dense targets: one state started from the dense vertices, the labelling
/// chosen on the landmark cost at the start and after the coarse pass.
fn dense_start(s: &Setup, d: &Dense, gmm: Option<GmmTerm>) -> Result<Solved, FitError> {
    let (fm, opts, k, hyps) = (s.fm, s.opts, s.k, &s.hyps);
    let verts = fm.subsample(&d.usable, opts.fit.subsample);
    let mut st = init::initial_state(fm, &d.tv, &d.w, &verts, k, s.rotation, s.scale)?;
    // World-led limbs start turned to the world landmarks of the given
    // labelling (the mirrored one, should it win, starts from the same state).
    guided_init::align_world_led_limbs(fm, &s.landmark_set, &mut st, &hyps[0]);
    let mut so = opts.fit.solve_options(fm.num_joints(), st.log_s.exp())?;
    so.gmm = gmm;
    so.c_min = opts.min_robust_scale_m as f64;
    let ctx = Ctx { fm, opts, so };
    let fine = stage(
        fm,
        &fm.default_set,
        verts,
        k,
        &s.virt,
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
            &s.virt,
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
    let other_cost = (hyps.len() > 1).then(|| ctx.compare_cost(&fine, &hyps[1 - win], &st));
    let (_, world_scale) = ctx.landmark_corr(&fine, &hyps[win], &st);
    let cost = ctx.compare_cost(&fine, &hyps[win], &st);
    Ok(Solved {
        st,
        stats,
        win,
        cost,
        other_cost,
        world_scale,
    })
}

/// Without dense targets: per hypothesis, several landmark-only starts screened
/// briefly, the best solved in full; the lower final cost wins.
fn landmark_led(s: &Setup, gmm: Option<GmmTerm>) -> Result<Solved, FitError> {
    let (fm, opts, k, hyps) = (s.fm, s.opts, s.k, &s.hyps);
    let mut so = opts.fit.solve_options(fm.num_joints(), 1.0)?;
    so.gmm = gmm;
    so.c_min = opts.min_robust_scale_m as f64;
    let only = stage(fm, &VertexSet::empty(), Vec::new(), k, &s.virt, None);
    let r0 = s.rotation.unwrap_or_else(guided_init::crop_flip);
    let mut best: Vec<Option<(f64, State, SolveStats)>> = vec![None; hyps.len()];
    for (h, ob) in hyps.iter().enumerate() {
        let starts = guided_init::landmark_starts(
            fm,
            &only.set,
            ob,
            r0,
            k,
            opts.pose_prior.as_deref(),
            s.scale,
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
    let (_, world_scale) = ctx.landmark_corr(&only, &hyps[win], &st);
    let other_cost = (hyps.len() > 1).then(|| costs[1 - win]);
    Ok(Solved {
        st,
        stats,
        win,
        cost,
        other_cost,
        world_scale,
    })
}

/// The fit's result and how well its landmarks match the winning labelling: the
/// residual is the dense one with dense targets, else the landmarks' 2D distance
/// (in model mm).
fn finish_guided(
    s: &Setup,
    reg: &LandmarkRegressor,
    dense: Option<&Dense>,
    solved: Solved,
) -> Result<GuidedFit, FitError> {
    let (fm, opts) = (s.fm, s.opts);
    let Solved {
        st,
        stats,
        win,
        cost,
        other_cost,
        world_scale,
    } = solved;
    let mut res = result::finish(fm, &st, stats)?;
    let lm = reg.apply(&res.vertices_input);
    let ob = &s.hyps[win];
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
    match dense {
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
    Ok(GuidedFit {
        fit: res,
        mirrored: win == 1,
        cost,
        other_cost,
        landmarks_input: lm,
        reprojection_median: reproj,
        reprojection,
        world_scale: world_scale.map(|s| s as f32),
        prior_component,
    })
}
