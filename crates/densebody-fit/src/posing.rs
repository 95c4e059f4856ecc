//! Posing a subset of vertices and the analytic Jacobian of linear blend skinning.
//!
//! Parameters (column order): log s, t (3), one local perturbation delta_a (3) per
//! joint with R_a <- R_a exp([delta_a]x), beta (K). Perturbing joint a rotates its
//! whole subtree about the joint's world position g_a by the world axis W_a delta_a,
//! so d p / d delta_a = -[p - g_a]x W_a for every point p moved by the subtree.

use crate::prepared::FitModel;
use crate::virtual_slots::VirtualSlots;
use nalgebra::{Matrix3, Vector3};

/// Fit state (f64: the chain of rotations is composed many times).
#[derive(Debug, Clone)]
pub(crate) struct State {
    pub log_s: f64,
    /// Fixed similarity rotation (model frame -> input frame).
    pub r0: Matrix3<f64>,
    pub t: Vector3<f64>,
    /// Local joint rotations of the fitting rig.
    pub rots: Vec<Matrix3<f64>>,
    pub beta: Vec<f64>,
}

/// The model data of the vertices taking part in a fit, gathered slot-major so the
/// inner loops read memory in order.
#[derive(Debug, Clone)]
pub(crate) struct VertexSet {
    pub verts: Vec<u32>,
    pub template: Vec<Vector3<f32>>,
    /// N x 3 x K (per vertex, the x, y and z components of the K directions, each
    /// contiguous: the Jacobian's shape columns are then plain vector loops).
    pub shape: Vec<f32>,
    /// N x P x 3 (pose correctives), empty without.
    pub pose: Vec<f32>,
    pub k: usize,
    pub p: usize,
    /// Slots after the `verts.len()` vertex slots: convex combinations of vertices.
    pub virt: VirtualSlots,
}

impl VertexSet {
    pub fn empty() -> Self {
        VertexSet {
            verts: Vec::new(),
            template: Vec::new(),
            shape: Vec::new(),
            pose: Vec::new(),
            k: 0,
            p: 0,
            virt: VirtualSlots::default(),
        }
    }

    pub fn new(fm: &FitModel, verts: Vec<u32>, k: usize) -> Self {
        let m = fm.model;
        let nv = m.num_vertices();
        let p = fm.num_pose_features;
        let mut shape = Vec::with_capacity(verts.len() * k * 3);
        let mut pose = Vec::with_capacity(verts.len() * p * 3);
        for &v in &verts {
            let v = v as usize;
            for a in 0..3 {
                shape.extend((0..k).map(|kk| m.shape_dirs[(kk * nv + v) * 3 + a]));
            }
            if let Some(pd) = &m.pose_dirs {
                for f in 0..p {
                    pose.extend_from_slice(&pd.dirs[(f * nv + v) * 3..(f * nv + v) * 3 + 3]);
                }
            }
        }
        let template = verts
            .iter()
            .map(|&v| Vector3::from(m.template[v as usize]))
            .collect();
        VertexSet {
            verts,
            template,
            shape,
            pose,
            k,
            p,
            virt: VirtualSlots::default(),
        }
    }

    /// Dominant joint of slot `i` (vertex or virtual).
    pub fn dominant(&self, fm: &FitModel, i: usize) -> u16 {
        match self.verts.get(i) {
            Some(&v) => fm.dominant[v as usize].0,
            None => self.virt.dominant(i - self.verts.len()),
        }
    }

    /// Calls `f` with the joint of every influence of slot `i`.
    pub fn for_each_influence(&self, fm: &FitModel, i: usize, mut f: impl FnMut(u16)) {
        match self.verts.get(i) {
            Some(&v) => fm.influences(v as usize).iter().for_each(|&(j, _)| f(j)),
            None => self
                .virt
                .influences(i - self.verts.len())
                .for_each(|(j, _)| f(j)),
        }
    }
}

/// Everything per-iteration that the per-vertex loops need, in f32.
pub(crate) struct Frame {
    pub w: Vec<Matrix3<f32>>,
    pub g: Vec<Vector3<f32>>,
    pub rest: Vec<Vector3<f32>>,
    /// Q (d g_c / d beta_k - W_c d j_c / d beta_k) per joint, nj x 3 x K (component-major).
    pub qe: Vec<f32>,
    /// Q W_c and R0 W_c per joint (input-frame skinning rotations, scaled and not).
    pub qw: Vec<Matrix3<f32>>,
    pub rw: Vec<Matrix3<f32>>,
    /// s R0.
    pub q: Matrix3<f32>,
    pub t: Vector3<f32>,
    pub beta: Vec<f32>,
    pub feat: Vec<f32>,
    pub k: usize,
}

/// Number of parameters for `nj` joints and `k` shape directions.
pub(crate) fn num_params(nj: usize, k: usize) -> usize {
    4 + 3 * nj + k
}

impl Frame {
    pub fn new(fm: &FitModel, st: &State) -> Frame {
        let rig = &fm.model.rigs[fm.rig];
        let nj = fm.num_joints();
        let k = st.beta.len();
        let jdirs = &rig.joint_shape_dirs;
        let mut rest = Vec::with_capacity(nj);
        for c in 0..nj {
            let mut j = Vector3::from(rig.joint_template[c]).cast::<f64>();
            for (kk, &b) in st.beta.iter().enumerate() {
                let d = &jdirs[(kk * nj + c) * 3..(kk * nj + c) * 3 + 3];
                j += Vector3::new(d[0] as f64, d[1] as f64, d[2] as f64) * b;
            }
            rest.push(j);
        }
        let dj = |c: usize, kk: usize| {
            let d = &jdirs[(kk * nj + c) * 3..(kk * nj + c) * 3 + 3];
            Vector3::new(d[0] as f64, d[1] as f64, d[2] as f64)
        };
        let mut w: Vec<Matrix3<f64>> = Vec::with_capacity(nj);
        let mut g: Vec<Vector3<f64>> = Vec::with_capacity(nj);
        let mut dg: Vec<Vector3<f64>> = vec![Vector3::zeros(); nj * k];
        for c in 0..nj {
            match fm.parents[c] {
                None => {
                    w.push(st.rots[c]);
                    g.push(rest[c]);
                    for kk in 0..k {
                        dg[c * k + kk] = dj(c, kk);
                    }
                }
                Some(p) => {
                    w.push(w[p] * st.rots[c]);
                    g.push(g[p] + w[p] * (rest[c] - rest[p]));
                    for kk in 0..k {
                        dg[c * k + kk] = dg[p * k + kk] + w[p] * (dj(c, kk) - dj(p, kk));
                    }
                }
            }
        }
        let s = st.log_s.exp();
        let q64 = st.r0 * s;
        let mut qe = vec![0.0f32; nj * 3 * k];
        for c in 0..nj {
            for kk in 0..k {
                let e = q64 * (dg[c * k + kk] - w[c] * dj(c, kk));
                for a in 0..3 {
                    qe[(c * 3 + a) * k + kk] = e[a] as f32;
                }
            }
        }
        let mut feat = Vec::with_capacity(fm.num_pose_features);
        if fm.num_pose_features > 0 {
            for r in st.rots.iter().skip(1) {
                for a in 0..3 {
                    for b in 0..3 {
                        // SMPL flattens (R - I) row-major.
                        feat.push((r[(a, b)] - if a == b { 1.0 } else { 0.0 }) as f32);
                    }
                }
            }
        }
        Frame {
            qw: w.iter().map(|m| (q64 * m).cast::<f32>()).collect(),
            rw: w.iter().map(|m| (st.r0 * m).cast::<f32>()).collect(),
            w: w.iter().map(|m| m.cast::<f32>()).collect(),
            g: g.iter().map(|v| v.cast::<f32>()).collect(),
            rest: rest.iter().map(|v| v.cast::<f32>()).collect(),
            qe,
            q: q64.cast::<f32>(),
            t: st.t.cast::<f32>(),
            beta: st.beta.iter().map(|&b| b as f32).collect(),
            feat,
            k,
        }
    }
}

/// Scratch buffers for the per-vertex Jacobian (one per thread).
pub(crate) struct Scratch {
    pub(crate) q: Vec<Vector3<f32>>,
    pub(crate) m: Vec<f32>,
    pub(crate) touched: Vec<u16>,
    pub(crate) pc: Vec<Vector3<f32>>,
    /// 3 x K: the shape columns' rows.
    pub(crate) e: Vec<f32>,
}

impl Scratch {
    pub fn new(nj: usize) -> Self {
        Scratch {
            q: vec![Vector3::zeros(); nj],
            m: vec![0.0; nj],
            touched: Vec::with_capacity(nj),
            pc: Vec::with_capacity(16),
            e: Vec::new(),
        }
    }
}

/// Shaped rest position of slot `i` (template + shape + pose correctives).
#[inline]
fn shaped(set: &VertexSet, fr: &Frame, i: usize) -> Vector3<f32> {
    let mut x = set.template[i];
    let k = set.k;
    let sd = &set.shape[i * k * 3..(i + 1) * k * 3];
    for a in 0..3 {
        let mut acc = x[a];
        for (&d, &b) in sd[a * k..(a + 1) * k].iter().zip(&fr.beta) {
            acc += d * b;
        }
        x[a] = acc;
    }
    if set.p > 0 {
        let pd = &set.pose[i * set.p * 3..(i + 1) * set.p * 3];
        for (f, &c) in fr.feat.iter().enumerate() {
            if c != 0.0 {
                x += Vector3::new(pd[f * 3], pd[f * 3 + 1], pd[f * 3 + 2]) * c;
            }
        }
    }
    x
}

/// Posed vertex of slot `i` in the model frame.
#[inline]
pub(crate) fn pose_model(fm: &FitModel, set: &VertexSet, fr: &Frame, i: usize) -> Vector3<f32> {
    if i >= set.verts.len() {
        return set.virt.pose_model(fr, i - set.verts.len());
    }
    let x = shaped(set, fr, i);
    let mut v = Vector3::zeros();
    for &(c, w) in fm.influences(set.verts[i] as usize) {
        let c = c as usize;
        v += (fr.w[c] * (x - fr.rest[c]) + fr.g[c]) * w;
    }
    v
}

/// Posed vertex of slot `i` in the input frame.
#[inline]
pub(crate) fn pose_input(fm: &FitModel, set: &VertexSet, fr: &Frame, i: usize) -> Vector3<f32> {
    fr.q * pose_model(fm, set, fr, i) + fr.t
}

/// Where a Jacobian is taken: the prepared model, the vertex set and the current
/// frame, which travel together through the normal equations.
#[derive(Clone, Copy)]
pub(crate) struct At<'a> {
    pub fm: &'a FitModel<'a>,
    pub set: &'a VertexSet,
    pub fr: &'a Frame,
}

/// Input-frame position of slot `i` and its 3 Jacobian rows, scaled by `sw`, written
/// into `rows` (3 x nc, row-major, zeroed by the caller); parameter column `c` goes to
/// local column `map[c]` (every column this vertex touches must be mapped).
pub(crate) fn jacobian(
    at: At,
    i: usize,
    sw: f32,
    rows: &mut [f64],
    map: &[u16],
    sc: &mut Scratch,
) -> Vector3<f32> {
    let At { fm, set, fr } = at;
    if i >= set.verts.len() {
        return set
            .virt
            .jacobian(at, i - set.verts.len(), sw, rows, map, sc);
    }
    let n = rows.len() / 3;
    let x = shaped(set, fr, i);
    let infl = fm.influences(set.verts[i] as usize);
    let mut v = Vector3::zeros();
    let mut qm = Matrix3::zeros();
    sc.pc.clear();
    for &(c, w) in infl {
        let c = c as usize;
        let p = fr.w[c] * (x - fr.rest[c]) + fr.g[c];
        v += p * w;
        qm += fr.qw[c] * w;
        sc.pc.push(p);
    }
    let qv = fr.q * v;
    let y = qv + fr.t;
    let mut put =
        |r: usize, col: usize, val: f32| rows[r * n + map[col] as usize] = (val * sw) as f64;
    for r in 0..3 {
        put(r, 0, qv[r]);
        put(r, 1 + r, 1.0);
    }
    // Joints: accumulate w p and w over each influence's ancestors.
    for (&(c, w), p) in infl.iter().zip(&sc.pc) {
        for &a in &fm.chains[c as usize] {
            let a = a as usize;
            if sc.m[a] == 0.0 {
                sc.touched.push(a as u16);
            }
            sc.q[a] += p * w;
            sc.m[a] += w;
        }
    }
    for &a in &sc.touched {
        let a = a as usize;
        let u = sc.q[a] - fr.g[a] * sc.m[a];
        // Q (-[u]x W_a) = -[Q u]x (R0 W_a), Q = s R0: column cc is (R0 W_a)_cc x (Q u).
        let qu = fr.q * u;
        let rw = &fr.rw[a];
        for cc in 0..3 {
            let col = rw.column(cc).cross(&qu);
            for r in 0..3 {
                put(r, 4 + 3 * a + cc, col[r]);
            }
        }
        sc.q[a] = Vector3::zeros();
        sc.m[a] = 0.0;
    }
    sc.touched.clear();
    // Shape, row r: (Q M S)_r + sum_c w_c (Q e_c)_r with M = sum_c w_c W_c; contiguous
    // K-long loops over the component-major layouts.
    let nj = fr.w.len();
    let k = fr.k;
    sc.e.clear();
    sc.e.resize(3 * k, 0.0);
    for &(c, w) in infl {
        let ec = &fr.qe[c as usize * 3 * k..(c as usize + 1) * 3 * k];
        for (acc, &e) in sc.e.iter_mut().zip(ec) {
            *acc += e * w;
        }
    }
    let sd = &set.shape[i * k * 3..(i + 1) * k * 3];
    let (sx, syz) = sd.split_at(k);
    let (sy, sz) = syz.split_at(k);
    let base = if k > 0 { map[4 + 3 * nj] as usize } else { 0 };
    for r in 0..3 {
        let (m0, m1, m2) = (qm[(r, 0)], qm[(r, 1)], qm[(r, 2)]);
        let out = &mut rows[r * n + base..r * n + base + k];
        let e = &sc.e[r * k..(r + 1) * k];
        for ((((o, &e), &a), &b), &c) in out.iter_mut().zip(e).zip(sx).zip(sy).zip(sz) {
            *o = ((m0 * a + m1 * b + m2 * c + e) * sw) as f64;
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{synthetic_humanoid, SyntheticSpec};
    use nalgebra::Rotation3;

    fn apply(st: &State, col: usize, h: f64, nj: usize) -> State {
        let mut s = st.clone();
        match col {
            0 => s.log_s += h,
            1..=3 => s.t[col - 1] += h,
            c if c < 4 + 3 * nj => {
                let (a, ax) = ((c - 4) / 3, (c - 4) % 3);
                let mut d = Vector3::zeros();
                d[ax] = h;
                s.rots[a] *= Rotation3::new(d).into_inner();
            }
            c => s.beta[c - 4 - 3 * nj] += h,
        }
        s
    }

    /// The analytic Jacobian matches central differences (shape, pose, similarity).
    #[test]
    fn jacobian_matches_finite_differences() {
        let model = synthetic_humanoid(&SyntheticSpec {
            pose_dirs: false,
            ..Default::default()
        });
        let fm = FitModel::new(&model).unwrap();
        let nj = fm.num_joints();
        let k = model.num_shapes;
        let st = State {
            log_s: 0.2,
            r0: *Rotation3::from_euler_angles(0.3, -0.5, 2.0).matrix(),
            t: Vector3::new(0.1, -0.2, 0.3),
            rots: (0..nj)
                .map(|c| {
                    *Rotation3::from_euler_angles(0.1 * c as f64 % 0.7, -0.3, 0.05 * c as f64)
                        .matrix()
                })
                .collect(),
            beta: (0..k).map(|i| 0.5 - 0.3 * i as f64).collect(),
        };
        let verts: Vec<u32> = (0..model.num_vertices() as u32).step_by(37).collect();
        let set = VertexSet::new(&fm, verts, k);
        let fr = Frame::new(&fm, &st);
        let n = num_params(nj, k);
        let mut sc = Scratch::new(nj);
        let mut worst = 0.0f64;
        for i in 0..set.verts.len() {
            let mut rows = vec![0.0f64; 3 * n];
            let map: Vec<u16> = (0..n as u16).collect();
            let at = At {
                fm: &fm,
                set: &set,
                fr: &fr,
            };
            jacobian(at, i, 1.0, &mut rows, &map, &mut sc);
            for col in 0..n {
                let h = 1e-4;
                let p = pose_input(&fm, &set, &Frame::new(&fm, &apply(&st, col, h, nj)), i);
                let m = pose_input(&fm, &set, &Frame::new(&fm, &apply(&st, col, -h, nj)), i);
                for r in 0..3 {
                    let fd = (p[r] - m[r]) as f64 / (2.0 * h);
                    worst = worst.max((fd - rows[r * n + col]).abs());
                }
            }
        }
        assert!(worst < 2e-3, "max |analytic - numeric| = {worst}");
    }
}
