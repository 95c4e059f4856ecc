//! Virtual vertices: points that are fixed convex combinations of model vertices
//! (the regressed landmarks), posed and differentiated like vertices.
//!
//! A combination `sum_m a_m p_m` of skinned vertices `p_m = sum_j w_mj A_j(x_m)` (A_j
//! the affine skinning transform of joint j) equals `sum_j W_j A_j(X_j)` with
//! `W_j = sum_m a_m w_mj` and `X_j = sum_m a_m w_mj x_m / W_j`: one rest point per
//! influence (shape and pose blends likewise), so the combination is exact, not the
//! skinning of an averaged vertex.

use crate::posing::{At, Frame, Scratch};
use crate::prepared::FitModel;
use nalgebra::Vector3;

/// Slots made of convex combinations of model vertices.
#[derive(Debug, Clone, Default)]
pub(crate) struct VirtualSlots {
    /// Per slot, its parts `start[s]..start[s + 1]`.
    start: Vec<u32>,
    joint: Vec<u16>,
    weight: Vec<f32>,
    rest: Vec<Vector3<f32>>,
    /// Per part 3 x K, component-major (as `VertexSet::shape`).
    shape: Vec<f32>,
    /// Per part P x 3 (as `VertexSet::pose`), empty without correctives.
    pose: Vec<f32>,
    /// Dominant joint per slot.
    dominant: Vec<u16>,
    k: usize,
    p: usize,
}

impl VirtualSlots {
    /// One slot per term list of (vertex, weight) (weights summing to 1, vertices
    /// valid: checked by the regressor), with `k` shape directions.
    pub fn new(fm: &FitModel, terms: &[Vec<(u32, f32)>], k: usize) -> Self {
        let m = fm.model;
        let nv = m.num_vertices();
        let nj = fm.num_joints();
        let p = fm.num_pose_features;
        let mut vs = VirtualSlots {
            k,
            p,
            ..Default::default()
        };
        // Per joint accumulators (f64: many small products).
        let mut wj = vec![0.0f64; nj];
        let mut xj = vec![Vector3::<f64>::zeros(); nj];
        let mut sj = vec![0.0f64; nj * 3 * k];
        let mut pj = vec![0.0f64; nj * p * 3];
        for t in terms {
            vs.start.push(vs.joint.len() as u32);
            wj.fill(0.0);
            xj.fill(Vector3::zeros());
            sj.fill(0.0);
            pj.fill(0.0);
            for &(v, a) in t {
                let v = v as usize;
                let x = Vector3::from(m.template[v]).cast::<f64>();
                for &(j, w) in fm.influences(v) {
                    let (j, c) = (j as usize, a as f64 * w as f64);
                    wj[j] += c;
                    xj[j] += x * c;
                    for ax in 0..3 {
                        for kk in 0..k {
                            sj[(j * 3 + ax) * k + kk] +=
                                c * m.shape_dirs[(kk * nv + v) * 3 + ax] as f64;
                        }
                    }
                    if let Some(pd) = &m.pose_dirs {
                        for f in 0..p {
                            for ax in 0..3 {
                                pj[(j * p + f) * 3 + ax] +=
                                    c * pd.dirs[(f * nv + v) * 3 + ax] as f64;
                            }
                        }
                    }
                }
            }
            let mut best = (0u16, -1.0f64);
            for j in 0..nj {
                if wj[j] <= 0.0 {
                    continue;
                }
                let inv = 1.0 / wj[j];
                vs.joint.push(j as u16);
                vs.weight.push(wj[j] as f32);
                vs.rest.push((xj[j] * inv).cast::<f32>());
                vs.shape.extend(
                    sj[j * 3 * k..(j + 1) * 3 * k]
                        .iter()
                        .map(|&s| (s * inv) as f32),
                );
                vs.pose.extend(
                    pj[j * p * 3..(j + 1) * p * 3]
                        .iter()
                        .map(|&s| (s * inv) as f32),
                );
                if wj[j] > best.1 {
                    best = (j as u16, wj[j]);
                }
            }
            vs.dominant.push(best.0);
        }
        vs.start.push(vs.joint.len() as u32);
        vs
    }

    pub fn dominant(&self, s: usize) -> u16 {
        self.dominant[s]
    }

    /// The (joint, weight) influences of slot `s`.
    pub fn influences(&self, s: usize) -> impl Iterator<Item = (u16, f32)> + '_ {
        let r = self.start[s] as usize..self.start[s + 1] as usize;
        self.joint[r.clone()]
            .iter()
            .copied()
            .zip(self.weight[r].iter().copied())
    }

    /// Shaped rest point of part `q`.
    #[inline]
    fn shaped(&self, fr: &Frame, q: usize) -> Vector3<f32> {
        let k = self.k;
        let sd = &self.shape[q * 3 * k..(q + 1) * 3 * k];
        let mut x = self.rest[q];
        for a in 0..3 {
            x[a] += sd[a * k..(a + 1) * k]
                .iter()
                .zip(&fr.beta)
                .map(|(d, b)| d * b)
                .sum::<f32>();
        }
        if self.p > 0 {
            let pd = &self.pose[q * self.p * 3..(q + 1) * self.p * 3];
            for (f, &c) in fr.feat.iter().enumerate() {
                if c != 0.0 {
                    x += Vector3::new(pd[f * 3], pd[f * 3 + 1], pd[f * 3 + 2]) * c;
                }
            }
        }
        x
    }

    /// Posed slot `s`, model frame.
    pub fn pose_model(&self, fr: &Frame, s: usize) -> Vector3<f32> {
        let mut v = Vector3::zeros();
        for q in self.start[s] as usize..self.start[s + 1] as usize {
            let c = self.joint[q] as usize;
            v += (fr.w[c] * (self.shaped(fr, q) - fr.rest[c]) + fr.g[c]) * self.weight[q];
        }
        v
    }

    /// Input-frame position of slot `s` and its Jacobian rows (as `posing::jacobian`,
    /// with a rest point and shape block per influence).
    pub fn jacobian(
        &self,
        at: At,
        s: usize,
        sw: f32,
        rows: &mut [f64],
        map: &[u16],
        sc: &mut Scratch,
    ) -> Vector3<f32> {
        let At { fm, fr, .. } = at;
        let n = rows.len() / 3;
        let parts = self.start[s] as usize..self.start[s + 1] as usize;
        let mut v = Vector3::zeros();
        sc.pc.clear();
        for q in parts.clone() {
            let c = self.joint[q] as usize;
            let p = fr.w[c] * (self.shaped(fr, q) - fr.rest[c]) + fr.g[c];
            v += p * self.weight[q];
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
        for (q, p) in parts.clone().zip(&sc.pc) {
            let w = self.weight[q];
            for &a in &fm.chains[self.joint[q] as usize] {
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
            let qu = fr.q * (sc.q[a] - fr.g[a] * sc.m[a]);
            for cc in 0..3 {
                let col = fr.rw[a].column(cc).cross(&qu);
                for r in 0..3 {
                    put(r, 4 + 3 * a + cc, col[r]);
                }
            }
            sc.q[a] = Vector3::zeros();
            sc.m[a] = 0.0;
        }
        sc.touched.clear();
        // Shape: sum over parts of w (Q W_c S_part + Q e_c).
        let k = fr.k;
        if k == 0 {
            return y;
        }
        let nj = fr.w.len();
        let base = map[4 + 3 * nj] as usize;
        sc.e.clear();
        sc.e.resize(3 * k, 0.0);
        for q in parts {
            let c = self.joint[q] as usize;
            let w = self.weight[q];
            let ec = &fr.qe[c * 3 * k..(c + 1) * 3 * k];
            let sd = &self.shape[q * 3 * k..(q + 1) * 3 * k];
            let qw = &fr.qw[c];
            for r in 0..3 {
                let (m0, m1, m2) = (qw[(r, 0)] * w, qw[(r, 1)] * w, qw[(r, 2)] * w);
                let out = &mut sc.e[r * k..(r + 1) * k];
                for (kk, o) in out.iter_mut().enumerate() {
                    *o += m0 * sd[kk] + m1 * sd[k + kk] + m2 * sd[2 * k + kk] + w * ec[r * k + kk];
                }
            }
        }
        for r in 0..3 {
            for kk in 0..k {
                rows[r * n + base + kk] = (sc.e[r * k + kk] * sw) as f64;
            }
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::posing::{jacobian, num_params, pose_input, State, VertexSet};
    use crate::synthetic::{synthetic_humanoid, SyntheticSpec};
    use nalgebra::Rotation3;

    fn state(fm: &FitModel, k: usize) -> State {
        let nj = fm.num_joints();
        State {
            log_s: 0.1,
            r0: *Rotation3::from_euler_angles(0.3, -0.5, 2.0).matrix(),
            t: Vector3::new(0.1, -0.2, 0.3),
            rots: (0..nj)
                .map(|c| {
                    *Rotation3::from_euler_angles(0.1 * c as f64 % 0.7, -0.3, 0.05 * c as f64)
                        .matrix()
                })
                .collect(),
            beta: (0..k).map(|i| 0.5 - 0.3 * i as f64).collect(),
        }
    }

    /// Virtual slots pose exactly like the combination of their posed vertices, and
    /// their analytic Jacobian matches central differences.
    #[test]
    fn virtual_slots_are_exact_and_differentiate() {
        for pd in [true, false] {
            check(pd);
        }
    }

    /// Pose correctives enter the residual but not the Jacobian: with them only
    /// the exactness is checked.
    fn check(pose_dirs: bool) {
        let model = synthetic_humanoid(&SyntheticSpec {
            pose_dirs,
            ..Default::default()
        });
        let fm = FitModel::new(&model).unwrap();
        let k = model.num_shapes;
        let reg = crate::landmark_testing::proxy_regressor(&model).unwrap();
        let mut set = VertexSet::new(&fm, vec![3, 50], k);
        set.virt = VirtualSlots::new(&fm, reg.terms(), k);
        let st = state(&fm, k);
        let fr = Frame::new(&fm, &st);
        // Exactness against the posed full mesh (the body crate's LBS).
        let beta: Vec<f32> = st.beta.iter().map(|&b| b as f32).collect();
        let pose = densebody_body::Pose {
            rotations: st
                .rots
                .iter()
                .map(|r| {
                    let v = Rotation3::from_matrix_unchecked(*r).scaled_axis();
                    [v.x as f32, v.y as f32, v.z as f32]
                })
                .collect(),
            translation: [0.0; 3],
        };
        let posed = model.pose(0, &beta, &pose).unwrap();
        let lm = reg.apply(&posed.vertices);
        let mut worst = 0.0f32;
        for (l, q) in lm.iter().enumerate() {
            let p = set.virt.pose_model(&fr, l);
            worst = worst.max((p - Vector3::from(*q)).norm());
        }
        assert!(worst < 1e-4, "virtual vs combined vertices: {worst} m");
        if pose_dirs {
            return;
        }
        let nj = fm.num_joints();
        let n = num_params(nj, k);
        let map: Vec<u16> = (0..n as u16).collect();
        let mut sc = Scratch::new(nj);
        let mut err = 0.0f64;
        for i in 2..2 + 33 {
            let mut rows = vec![0.0f64; 3 * n];
            let at = At {
                fm: &fm,
                set: &set,
                fr: &fr,
            };
            jacobian(at, i, 1.0, &mut rows, &map, &mut sc);
            for col in 0..n {
                let h = 1e-4;
                let shift = |sgn: f64| {
                    let mut s = st.clone();
                    match col {
                        0 => s.log_s += sgn * h,
                        1..=3 => s.t[col - 1] += sgn * h,
                        c if c < 4 + 3 * nj => {
                            let mut d = Vector3::zeros();
                            d[(c - 4) % 3] = sgn * h;
                            s.rots[(c - 4) / 3] *= Rotation3::new(d).into_inner();
                        }
                        c => s.beta[c - 4 - 3 * nj] += sgn * h,
                    }
                    pose_input(&fm, &set, &Frame::new(&fm, &s), i)
                };
                let (p, m) = (shift(1.0), shift(-1.0));
                for r in 0..3 {
                    let fd = (p[r] - m[r]) as f64 / (2.0 * h);
                    err = err.max((fd - rows[r * n + col]).abs());
                }
            }
        }
        assert!(err < 2e-3, "max |analytic - numeric| = {err}");
    }
}
