//! The guided fit's landmark-only initialisation: body orientation from the world
//! landmarks' torso and head (and from the 2D torso,
//! with the two yaws a weak-perspective view cannot tell apart), limb directions from
//! the world landmarks (a rotation per limb joint about its pivot, parents first),
//! scale and translation from the 2D landmarks' extent.

use crate::keypoints::Obs;
use crate::landmarks::{idx, LANDMARK_MIRROR, NUM_LANDMARKS};
use crate::pose_prior::PosePrior;
use crate::posing::{Frame, State, VertexSet};
use crate::prepared::FitModel;
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

/// The model's landmarks at rest (model frame).
pub(crate) fn rest_landmarks(fm: &FitModel, set: &VertexSet) -> Vec<Vector3<f64>> {
    let st = State {
        log_s: 0.0,
        r0: Matrix3::identity(),
        t: Vector3::zeros(),
        rots: vec![Matrix3::identity(); fm.num_joints()],
        beta: vec![0.0; set.k],
    };
    posed_landmarks(fm, set, &st).0
}

/// The crop camera's axis flip: model +Y up -> map -y, model front +Z -> map -z.
pub(crate) fn crop_flip() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)
}

/// Anchor (input frame) and scale (input units per world metre) that place the
/// world landmarks on the fitted ones `x` (input frame): targets are
/// `anchor + scale * (w - w_mean)`. Least squares over the seen landmarks (the
/// centroids match: root-relative without depending on the hips being seen); the
/// scale stays within 0.6-1.6 x the model's `s` (input units per model metre: the
/// world landmarks carry no body size).
pub(crate) fn world_alignment(
    x: &[Vector3<f32>],
    w: &[Vector3<f32>; NUM_LANDMARKS],
    conf: &[f32; NUM_LANDMARKS],
    s: f64,
) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
    let seen: Vec<usize> = (0..NUM_LANDMARKS).filter(|&l| conf[l] > 0.0).collect();
    let cs: f64 = seen.iter().map(|&l| conf[l] as f64).sum();
    if seen.len() < 3 || cs <= 0.0 {
        return None;
    }
    let cx = seen
        .iter()
        .map(|&l| x[l].cast::<f64>() * conf[l] as f64)
        .sum::<Vector3<f64>>()
        / cs;
    let cw = seen
        .iter()
        .map(|&l| w[l].cast::<f64>() * conf[l] as f64)
        .sum::<Vector3<f64>>()
        / cs;
    let (mut num, mut den) = (0.0, 0.0);
    for &l in &seen {
        let c = conf[l] as f64;
        let wl = w[l].cast::<f64>() - cw;
        num += c * (x[l].cast::<f64>() - cx).dot(&wl);
        den += c * wl.norm_squared();
    }
    if den <= 1e-12 {
        return None;
    }
    Some((cx, cw, (num / den).clamp(0.6 * s, 1.6 * s)))
}

/// Rotation maximising tr(R^T M).
fn kabsch(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Matrix3::identity();
    };
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    u * d * vt
}

/// Limb segments (proximal landmark, distal landmark), left side; the right side
/// mirrors them. Each turns the joint nearest the proximal landmark among the
/// distal landmark's ancestors.
const SEGMENTS: [(usize, usize); 10] = [
    (11, 13),
    (13, 15),
    (15, 17),
    (15, 19),
    (15, 21),
    (23, 25),
    (25, 27),
    (27, 29),
    (27, 31),
    (11, 0),
];

/// Posed slot positions (model frame) of the 33 landmark slots of `set`.
fn posed_landmarks(fm: &FitModel, set: &VertexSet, st: &State) -> (Vec<Vector3<f64>>, Frame) {
    let fr = Frame::new(fm, st);
    let base = set.verts.len();
    let p = (0..NUM_LANDMARKS)
        .map(|l| crate::posing::pose_model(fm, set, &fr, base + l).cast::<f64>())
        .collect();
    (p, fr)
}

/// The joints the limb segments turn: per segment, the fitting-rig joint (among the
/// ancestors of the distal landmark's dominant joint) nearest the proximal landmark
/// at rest, and only joints that are one of the 24 SMPL-named joints (the clips
/// animate those).
fn segment_owners(
    fm: &FitModel,
    set: &VertexSet,
    rest: &[Vector3<f64>],
) -> Vec<(usize, Vec<usize>)> {
    let rig = &fm.model.rigs[fm.rig];
    let named: Vec<usize> = fm
        .model
        .smpl24
        .terms
        .iter()
        .filter(|t| t.len() == 1)
        .map(|t| t[0].0)
        .collect();
    let mut owners: Vec<(usize, Vec<usize>)> = Vec::new();
    let mut segs: Vec<(usize, usize)> = SEGMENTS.to_vec();
    segs.extend(
        SEGMENTS
            .iter()
            .map(|&(a, b)| (LANDMARK_MIRROR[a], LANDMARK_MIRROR[b])),
    );
    for (a, b) in segs {
        let dom = set.virt.dominant(b) as usize;
        let owner = fm.chains[dom]
            .iter()
            .map(|&j| j as usize)
            .filter(|&j| j != 0 && named.contains(&j))
            .min_by(|&i, &j| {
                let d = |q: usize| {
                    (Vector3::from(rig.joint_template[q]).cast::<f64>() - rest[a]).norm()
                };
                d(i).total_cmp(&d(j))
            });
        if let Some(o) = owner {
            match owners.iter_mut().find(|(j, _)| *j == o) {
                Some((_, d)) => d.push(b),
                None => owners.push((o, vec![b])),
            }
        }
    }
    // Parents first (parents precede children in the rig).
    owners.sort_by_key(|o| o.0);
    owners
}

/// Starting states for the landmark-only fit with labelling `obs`: one per
/// orientation hypothesis.
pub(crate) fn landmark_starts(
    fm: &FitModel,
    set: &VertexSet,
    obs: &Obs,
    r0: Matrix3<f64>,
    k: usize,
    prior: Option<&PosePrior>,
    scale: Option<f64>,
) -> Vec<State> {
    let nj = fm.num_joints();
    let mut rots = vec![Matrix3::identity(); nj];
    // The prior's most likely component's mean: a natural pose to start from.
    if let Some(p) = prior {
        if let Ok(joints) = p.bind(fm) {
            let kbest = (0..p.num_components())
                .max_by(|&a, &b| p.weights()[a].total_cmp(&p.weights()[b]))
                .unwrap_or(0);
            let m = p.mean(kbest);
            for (b, &j) in joints.iter().enumerate() {
                let v = Vector3::new(m[3 * b], m[3 * b + 1], m[3 * b + 2]);
                rots[j] = *Rotation3::new(v).matrix();
            }
        }
    }
    let st = State {
        log_s: 0.0,
        r0,
        t: Vector3::zeros(),
        rots,
        beta: vec![0.0; k],
    };
    let seen = |l: usize| obs.conf[l] > 0.0;
    let (p, _) = posed_landmarks(fm, set, &st);
    // Orientation starts: from the world landmarks of the torso and head (a robust
    // fit: one swapped pair must not turn the body round), and the 2D hypotheses
    // (the world landmarks are weak); the fit keeps the best.
    let mut bodies: Vec<Matrix3<f64>> = Vec::new();
    if let Some(w) = &obs.world {
        let used: Vec<usize> = [
            0,
            7,
            8,
            idx::L_SHOULDER,
            idx::R_SHOULDER,
            idx::L_HIP,
            idx::R_HIP,
        ]
        .into_iter()
        .filter(|&l| seen(l))
        .collect();
        if used.len() >= 3 {
            bodies.push(robust_orientation(&p, w, &obs.conf, &used));
        }
    }
    bodies.extend(orientation_from_2d(obs, &p));
    let owners = segment_owners(fm, set, &rest_landmarks(fm, set));
    // Each orientation with the prior's limbs, and, with world landmarks, also with
    // the limbs turned to them (better when they are right, worse when a label is
    // wrong): the fit keeps the best.
    let mut out = Vec::new();
    for body in bodies {
        let mut s = st.clone();
        // Model-frame body orientation R0^T R_body (R0 maps the model to the input).
        s.rots[0] = r0.transpose() * body;
        if let Some(w) = &obs.world {
            let mut a = s.clone();
            align_limbs(fm, set, &mut a, obs, w, &owners);
            place(fm, set, &mut a, obs, scale);
            out.push(a);
        }
        place(fm, set, &mut s, obs, scale);
        out.push(s);
    }
    out
}

/// Turns the limbs whose landmarks have a world gain above 1 (`Obs::world_gain`:
/// the caller's word that nothing but the world landmarks shows them, e.g. limbs
/// outside the photo, without dense targets) to the world landmarks, in a state
/// initialised from the dense targets. From the rest pose the solve does not
/// reach a knee bent 90 degrees (a bounded loss gives up the far landmarks).
pub(crate) fn align_world_led_limbs(fm: &FitModel, set: &VertexSet, st: &mut State, obs: &Obs) {
    let Some(w) = &obs.world else {
        return;
    };
    let led = |l: usize| obs.world_gain[l] > 1.0 && obs.conf[l] > 0.0;
    if !(0..NUM_LANDMARKS).any(led) {
        return;
    }
    let owners: Vec<(usize, Vec<usize>)> = segment_owners(fm, set, &rest_landmarks(fm, set))
        .into_iter()
        .filter_map(|(j, distal)| {
            let d: Vec<usize> = distal.into_iter().filter(|&l| led(l)).collect();
            (!d.is_empty()).then_some((j, d))
        })
        .collect();
    align_limbs(fm, set, st, obs, w, &owners);
}

/// Rotation (model -> camera axes) of the world landmarks `used` onto the posed
/// ones `p`: scaled Procrustes, re-weighted (Cauchy about the median residual).
fn robust_orientation(
    p: &[Vector3<f64>],
    w: &[Vector3<f32>; NUM_LANDMARKS],
    conf: &[f32; NUM_LANDMARKS],
    used: &[usize],
) -> Matrix3<f64> {
    let mut wt: Vec<f64> = used.iter().map(|&l| conf[l] as f64).collect();
    let mut r = Matrix3::identity();
    for _ in 0..4 {
        let ws: f64 = wt.iter().sum::<f64>().max(1e-12);
        let cp = used
            .iter()
            .zip(&wt)
            .map(|(&l, c)| p[l] * *c)
            .sum::<Vector3<f64>>()
            / ws;
        let cw = used
            .iter()
            .zip(&wt)
            .map(|(&l, c)| w[l].cast::<f64>() * *c)
            .sum::<Vector3<f64>>()
            / ws;
        let mut m = Matrix3::zeros();
        let mut vp = 0.0;
        for (&l, c) in used.iter().zip(&wt) {
            m += (w[l].cast::<f64>() - cw) * (p[l] - cp).transpose() * *c;
            vp += c * (p[l] - cp).norm_squared();
        }
        r = kabsch(&m);
        let sigma = (r.transpose() * m).trace() / vp.max(1e-12);
        let res: Vec<f64> = used
            .iter()
            .map(|&l| (r * (p[l] - cp) * sigma - (w[l].cast::<f64>() - cw)).norm())
            .collect();
        let mut sorted = res.clone();
        sorted.sort_by(|a, b| a.total_cmp(b));
        let c = 1.5 * sorted[sorted.len() / 2] + 1e-3;
        for ((x, &l), e) in wt.iter_mut().zip(used).zip(&res) {
            *x = conf[l] as f64 / (1.0 + (e / c).powi(2));
        }
    }
    r
}

/// Orientation hypotheses from the 2D torso: roll from the hips-to-shoulders line,
/// facing from the left/right order, |yaw| from the width-to-height ratio against
/// the model's (both signs: weak perspective cannot tell them apart).
fn orientation_from_2d(obs: &Obs, p: &[Vector3<f64>]) -> Vec<Matrix3<f64>> {
    let seen = |l: usize| obs.conf[l] > 0.0;
    let v2 = |l: usize| Vector2::new(obs.p2[l][0] as f64, obs.p2[l][1] as f64);
    let mean = |ls: &[usize]| -> Option<Vector2<f64>> {
        let s: Vec<usize> = ls.iter().copied().filter(|&l| seen(l)).collect();
        (!s.is_empty()).then(|| s.iter().map(|&l| v2(l)).sum::<Vector2<f64>>() / s.len() as f64)
    };
    let up = match (
        mean(&[idx::L_SHOULDER, idx::R_SHOULDER]),
        mean(&[idx::L_HIP, idx::R_HIP]),
    ) {
        (Some(a), Some(b)) if (a - b).norm() > 1e-9 => a - b,
        _ => Vector2::new(0.0, -1.0),
    };
    let roll = up.x.atan2(-up.y);
    let mut e = Vector2::zeros();
    let mut em = Vector3::zeros();
    for (l, r) in [(idx::L_SHOULDER, idx::R_SHOULDER), (idx::L_HIP, idx::R_HIP)] {
        if seen(l) && seen(r) {
            e += v2(l) - v2(r);
            em += p[l] - p[r];
        }
    }
    // Un-roll the left-right vector into the body's upright image frame.
    let (sn, cs) = roll.sin_cos();
    let ex = cs * e.x + sn * e.y;
    let up_m = (p[idx::L_SHOULDER] + p[idx::R_SHOULDER] - p[idx::L_HIP] - p[idx::R_HIP]) * 0.5;
    let ratio_model = em.x.abs() / up_m.y.abs().max(1e-9);
    let yaws: Vec<f64> = if e.norm() < 1e-12 || ratio_model < 1e-9 {
        vec![0.0, std::f64::consts::PI]
    } else {
        let c = (ex.abs() / up.norm() / ratio_model).clamp(0.0, 1.0);
        let a = c.acos();
        let front = ex > 0.0;
        let mut y = if a < 0.15 { vec![0.0] } else { vec![a, -a] };
        if !front {
            y.iter_mut().for_each(|v| *v = std::f64::consts::PI - *v);
        }
        y
    };
    let rz = *Rotation3::from_axis_angle(&Vector3::z_axis(), roll).matrix();
    yaws.into_iter()
        .map(|y| rz * crop_flip() * Rotation3::from_axis_angle(&Vector3::y_axis(), y).matrix())
        .collect()
}

/// Turns each limb joint (parents first) so its segments point where the world
/// landmarks say, about the joint's current position.
fn align_limbs(
    fm: &FitModel,
    set: &VertexSet,
    st: &mut State,
    obs: &Obs,
    w: &[Vector3<f32>; NUM_LANDMARKS],
    owners: &[(usize, Vec<usize>)],
) {
    // World offsets in the model frame about the seen landmarks' centroid, scaled to
    // the model's size.
    let seen: Vec<usize> = (0..NUM_LANDMARKS).filter(|&l| obs.conf[l] > 0.0).collect();
    let centroid = |p: &[Vector3<f64>]| {
        seen.iter().map(|&l| p[l]).sum::<Vector3<f64>>() / seen.len().max(1) as f64
    };
    let (p, _) = posed_landmarks(fm, set, st);
    let wm: Vec<Vector3<f64>> = w
        .iter()
        .map(|v| st.r0.transpose() * v.cast::<f64>())
        .collect();
    let (cp, cw) = (centroid(&p), centroid(&wm));
    let wm: Vec<Vector3<f64>> = wm.iter().map(|v| v - cw).collect();
    let (mut num, mut den) = (0.0, 0.0);
    for &l in &seen {
        num += (p[l] - cp).dot(&wm[l]);
        den += wm[l].norm_squared();
    }
    let sigma = if den > 1e-12 {
        (num / den).clamp(0.6, 1.6)
    } else {
        1.0
    };
    for (c, distal) in owners {
        let (p, fr) = posed_landmarks(fm, set, st);
        let cp = centroid(&p);
        let g = fr.g[*c].cast::<f64>();
        let mut m = Matrix3::zeros();
        let (mut da, mut db) = (Vector3::zeros(), Vector3::zeros());
        let mut n = 0;
        for &l in distal {
            if obs.conf[l] <= 0.0 {
                continue;
            }
            let a = p[l] - g;
            let b = cp + wm[l] * sigma - g;
            if a.norm() < 0.03 || b.norm() < 0.03 {
                continue;
            }
            let c = obs.conf[l] as f64;
            m += b * a.transpose() * c;
            da += a.normalize() * c;
            db += b.normalize() * c;
            n += 1;
        }
        if n == 0 {
            continue;
        }
        let sv = m.svd(false, false).singular_values;
        let mut s = [sv[0], sv[1], sv[2]];
        s.sort_by(|x, y| y.total_cmp(x));
        let turn = if n >= 2 && s[1] > 0.2 * s[0] {
            kabsch(&m)
        } else {
            Rotation3::rotation_between(&da, &db).map_or_else(Matrix3::identity, |r| *r.matrix())
        };
        // World turn about the pivot -> local: R_c <- W_p^T turn W_p R_c.
        let wp = match fm.parents[*c] {
            Some(pp) => fr.w[pp].cast::<f64>(),
            None => Matrix3::identity(),
        };
        st.rots[*c] = wp.transpose() * turn * wp * st.rots[*c];
    }
}

/// Scale from the 2D extent (RMS about the centroid) of the seen landmarks,
/// translation from their centroid; depth so that the root is at z = 0.
fn place(fm: &FitModel, set: &VertexSet, st: &mut State, obs: &Obs, scale: Option<f64>) {
    let (p, fr) = posed_landmarks(fm, set, st);
    let seen: Vec<usize> = (0..NUM_LANDMARKS).filter(|&l| obs.conf[l] > 0.0).collect();
    let wsum: f64 = seen
        .iter()
        .map(|&l| obs.conf[l] as f64)
        .sum::<f64>()
        .max(1e-12);
    let u: Vec<Vector2<f64>> = p.iter().map(|q| (st.r0 * q).xy()).collect();
    let x = |l: usize| Vector2::new(obs.p2[l][0] as f64, obs.p2[l][1] as f64);
    let cu = seen
        .iter()
        .map(|&l| u[l] * obs.conf[l] as f64)
        .sum::<Vector2<f64>>()
        / wsum;
    let cx = seen
        .iter()
        .map(|&l| x(l) * obs.conf[l] as f64)
        .sum::<Vector2<f64>>()
        / wsum;
    let vu: f64 = seen
        .iter()
        .map(|&l| (u[l] - cu).norm_squared() * obs.conf[l] as f64)
        .sum();
    let vx: f64 = seen
        .iter()
        .map(|&l| (x(l) - cx).norm_squared() * obs.conf[l] as f64)
        .sum();
    let s = scale.unwrap_or_else(|| {
        if vu > 1e-18 && vx > 1e-18 {
            (vx / vu).sqrt()
        } else {
            1.0
        }
    });
    let root = st.r0 * fr.g[0].cast::<f64>() * s;
    st.log_s = s.ln();
    st.t = Vector3::new(cx.x - s * cu.x, cx.y - s * cu.y, -root.z);
}
