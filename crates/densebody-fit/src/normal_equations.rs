//! Assembly of the Gauss-Newton normal equations J^T W J, J^T W r.
//!
//! A vertex's Jacobian is non-zero only in the similarity and shape columns and in
//! the columns of its influences' ancestors. Grouping the residuals by dominant
//! joint and storing each group with just its columns makes the J^T J products
//! dense and small (a fraction of the full width) instead of one wide GEMM.

use crate::linalg;
use crate::posing::{jacobian, num_params, At, Scratch, VertexSet};
use crate::prepared::FitModel;
use crate::solve::Corr;

struct Group {
    /// Correspondence indices.
    corr: Vec<u32>,
    /// Global parameter columns used, ascending.
    cols: Vec<u16>,
    /// Global -> local column (meaningful only for `cols`).
    map: Vec<u16>,
}

/// The grouping of one correspondence list.
pub(crate) struct Layout {
    groups: Vec<Group>,
    n: usize,
    /// Groups before `split` go to the first worker, the rest to the second. A fixed
    /// split (balanced by rows x columns^2) summed in a fixed order: the result does not
    /// depend on the thread count or scheduling.
    split: usize,
}

/// One worker's buffers, reused across iterations (no allocation per assembly).
pub(crate) struct Workspace {
    /// Upper triangle of the worker's J^T W J (n x n) and its J^T W r.
    h: Vec<f64>,
    g: Vec<f64>,
    /// One group's local rows (rows x nc), residuals, J^T J (nc x nc) and J^T r.
    a: Vec<f64>,
    r: Vec<f64>,
    hl: Vec<f64>,
    gl: Vec<f64>,
    sc: Scratch,
}

impl Layout {
    pub fn new(fm: &FitModel, set: &VertexSet, corr: &[Corr]) -> Layout {
        let nj = fm.num_joints();
        let n = num_params(nj, set.k);
        let mut by_joint: Vec<Vec<u32>> = vec![Vec::new(); nj];
        for (ci, c) in corr.iter().enumerate() {
            by_joint[set.dominant(fm, c.slot as usize) as usize].push(ci as u32);
        }
        let mut groups = Vec::new();
        let mut cost = Vec::new();
        for members in by_joint.into_iter().filter(|m| !m.is_empty()) {
            let mut used = vec![false; nj];
            let mut rows = 0usize;
            for &ci in &members {
                let c = &corr[ci as usize];
                set.for_each_influence(fm, c.slot as usize, |j| {
                    for &a in &fm.chains[j as usize] {
                        used[a as usize] = true;
                    }
                });
                rows += if c.is_plane() { 1 } else { 3 };
            }
            let mut cols: Vec<u16> = (0..4).collect();
            for (a, _) in used.iter().enumerate().filter(|(_, &u)| u) {
                cols.extend((0..3).map(|q| (4 + 3 * a + q) as u16));
            }
            cols.extend((4 + 3 * nj..n).map(|c| c as u16));
            let mut map = vec![0u16; n];
            for (l, &c) in cols.iter().enumerate() {
                map[c as usize] = l as u16;
            }
            cost.push(rows as f64 * (cols.len() as f64).powi(2));
            groups.push(Group {
                corr: members,
                cols,
                map,
            });
        }
        let total: f64 = cost.iter().sum();
        let mut split = groups.len();
        let mut acc = 0.0;
        for (gi, c) in cost.iter().enumerate() {
            if acc + 0.5 * c >= 0.5 * total {
                split = gi;
                break;
            }
            acc += c;
        }
        Layout { groups, n, split }
    }

    /// Buffers for [`Layout::assemble`] (one per worker).
    pub fn workspaces(&self, nj: usize) -> [Workspace; 2] {
        let n = self.n;
        [0, 1].map(|_| Workspace {
            h: vec![0.0; n * n],
            g: vec![0.0; n],
            a: Vec::new(),
            r: Vec::new(),
            hl: Vec::new(),
            gl: Vec::new(),
            sc: Scratch::new(nj),
        })
    }

    /// J^T W J (`h`, n x n row-major, both triangles) and J^T W r (`g`) at `at`,
    /// with per-correspondence sqrt-weights `sw`.
    pub fn assemble(
        &self,
        ws: &mut [Workspace; 2],
        at: At,
        corr: &[Corr],
        sw: &[f32],
        h: &mut [f64],
        g: &mut [f64],
    ) {
        let n = self.n;
        let (w0, w1) = ws.split_at_mut(1);
        let (lo, hi) = self.groups.split_at(self.split);
        // Two workers of about equal cost; with tiny work (few groups) the second
        // costs little, and rayon runs both in turn when it has one thread.
        rayon::join(
            || work(lo, n, &mut w0[0], at, corr, sw),
            || work(hi, n, &mut w1[0], at, corr, sw),
        );
        let (a, b) = (&w0[0], &w1[0]);
        for i in 0..n {
            for j in i..n {
                let v = a.h[i * n + j] + b.h[i * n + j];
                h[i * n + j] = v;
                h[j * n + i] = v;
            }
            g[i] = a.g[i] + b.g[i];
        }
    }
}

/// One worker: the upper triangle of J^T W J and J^T W r over `groups`, into `ws.h`, `ws.g`.
fn work(groups: &[Group], n: usize, ws: &mut Workspace, at: At, corr: &[Corr], sw: &[f32]) {
    ws.h.fill(0.0);
    ws.g.fill(0.0);
    for grp in groups {
        // Local rows padded to whole vectors (zero columns) for the kernel.
        let nc = grp.cols.len().div_ceil(linalg::PAD) * linalg::PAD;
        ws.a.clear();
        ws.r.clear();
        for &ci in &grp.corr {
            let c = &corr[ci as usize];
            let w = sw[ci as usize];
            if w == 0.0 {
                // Zero weight: zero rows, nothing to add.
                continue;
            }
            let off = ws.a.len();
            ws.a.resize(off + 3 * nc, 0.0);
            let blk = &mut ws.a[off..];
            let y = jacobian(at, c.slot as usize, w, blk, &grp.map, &mut ws.sc);
            if c.is_plane() {
                // Point-to-plane: one row, n^T J.
                let n3 = c.normal.map(|x| x as f64);
                let (r0, rest) = blk.split_at_mut(nc);
                let (r1, r2) = rest.split_at(nc);
                for ((x, &b), &c) in r0.iter_mut().zip(r1.iter()).zip(r2) {
                    *x = n3[0] * *x + n3[1] * b + n3[2] * c;
                }
                ws.a.truncate(off + nc);
                let e = (0..3)
                    .map(|q| (y[q] - c.target[q]) * c.normal[q])
                    .sum::<f32>()
                    * w;
                ws.r.push(e as f64);
            } else {
                for q in 0..3 {
                    ws.r.push(((y[q] - c.target[q]) * w) as f64);
                }
            }
        }
        if ws.r.is_empty() {
            continue;
        }
        // f64 products: J^T J squares J's condition number, and near-redundant joints
        // (twist bones, coincident heads) make f32 lose the Newton step.
        ws.hl.clear();
        ws.hl.resize(nc * nc, 0.0);
        ws.gl.clear();
        ws.gl.resize(nc, 0.0);
        linalg::syrk_upper(&ws.a, &ws.r, nc, &mut ws.hl, &mut ws.gl);
        for (li, &gi) in grp.cols.iter().enumerate() {
            let hrow = &mut ws.h[gi as usize * n..(gi as usize + 1) * n];
            for (lj, &gj) in grp.cols.iter().enumerate().skip(li) {
                hrow[gj as usize] += ws.hl[li * nc + lj];
            }
            ws.g[gi as usize] += ws.gl[li];
        }
    }
}
