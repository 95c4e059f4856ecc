//! Assembly of the Gauss-Newton normal equations J^T W J, J^T W r.
//!
//! A vertex's Jacobian is non-zero only in the similarity and shape columns and in
//! the columns of its influences' ancestors. Grouping the residuals by dominant
//! joint and storing each group with just its columns makes the J^T J products
//! dense and small (a fraction of the full width) instead of one wide GEMM.

use crate::eval::{jacobian, num_params, Frame, Scratch, VertexSet};
use crate::prepared::FitModel;
use crate::solve::Corr;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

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
}

impl Layout {
    pub fn new(fm: &FitModel, set: &VertexSet, corr: &[Corr]) -> Layout {
        let nj = fm.num_joints();
        let n = num_params(nj, set.k);
        let mut by_joint: Vec<Vec<u32>> = vec![Vec::new(); nj];
        for (ci, c) in corr.iter().enumerate() {
            let v = set.verts[c.slot as usize] as usize;
            by_joint[fm.dominant[v].0 as usize].push(ci as u32);
        }
        let mut groups = Vec::new();
        for members in by_joint.into_iter().filter(|m| !m.is_empty()) {
            let mut used = vec![false; nj];
            for &ci in &members {
                let v = set.verts[corr[ci as usize].slot as usize] as usize;
                for &(j, _) in fm.influences(v) {
                    for &a in &fm.chains[j as usize] {
                        used[a as usize] = true;
                    }
                }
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
            groups.push(Group {
                corr: members,
                cols,
                map,
            });
        }
        Layout { groups, n }
    }

    /// J^T W J and J^T W r at frame `fr`, with per-correspondence sqrt-weights `sw`.
    pub fn assemble(
        &self,
        fm: &FitModel,
        set: &VertexSet,
        fr: &Frame,
        corr: &[Corr],
        sw: &[f32],
    ) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.n;
        let nj = fm.num_joints();
        let (h, g) = self
            .groups
            .par_iter()
            .fold(
                || {
                    (
                        vec![0.0f64; n * n],
                        vec![0.0f64; n],
                        Scratch::new(nj),
                        Vec::<f32>::new(),
                        Vec::<f32>::new(),
                    )
                },
                |(mut h, mut g, mut sc, mut a, mut r), grp| {
                    let nc = grp.cols.len();
                    let rows = 3 * grp.corr.len();
                    a.clear();
                    a.resize(rows * nc, 0.0);
                    r.clear();
                    r.resize(rows, 0.0);
                    for (k, &ci) in grp.corr.iter().enumerate() {
                        let c = &corr[ci as usize];
                        let w = sw[ci as usize];
                        let y = jacobian(
                            fm,
                            set,
                            fr,
                            c.slot as usize,
                            w,
                            &mut a[3 * k * nc..3 * (k + 1) * nc],
                            &grp.map,
                            &mut sc,
                        );
                        if c.is_plane() {
                            // Point-to-plane: row 0 = n^T J, the other two rows zero.
                            let n3 = c.normal;
                            let blk = &mut a[3 * k * nc..3 * (k + 1) * nc];
                            for j in 0..nc {
                                let v =
                                    n3[0] * blk[j] + n3[1] * blk[nc + j] + n3[2] * blk[2 * nc + j];
                                blk[j] = v;
                                blk[nc + j] = 0.0;
                                blk[2 * nc + j] = 0.0;
                            }
                            r[3 * k] =
                                (0..3).map(|q| (y[q] - c.target[q]) * n3[q]).sum::<f32>() * w;
                            r[3 * k + 1] = 0.0;
                            r[3 * k + 2] = 0.0;
                        } else {
                            for q in 0..3 {
                                r[3 * k + q] = (y[q] - c.target[q]) * w;
                            }
                        }
                    }
                    // f64 products: J^T J squares J's condition number, and near-redundant
                    // joints (twist bones, coincident heads) make f32 lose the Newton step.
                    let a64: Vec<f64> = a.iter().map(|&x| x as f64).collect();
                    let mut hl = vec![0.0f64; nc * nc];
                    // SAFETY: a64 is rows x nc row-major; A^T is read with strides (1, nc); hl is nc x nc.
                    unsafe {
                        matrixmultiply::dgemm(
                            nc,
                            rows,
                            nc,
                            1.0,
                            a64.as_ptr(),
                            1,
                            nc as isize,
                            a64.as_ptr(),
                            nc as isize,
                            1,
                            0.0,
                            hl.as_mut_ptr(),
                            nc as isize,
                            1,
                        );
                    }
                    for (li, &gi) in grp.cols.iter().enumerate() {
                        let hrow = &mut h[gi as usize * n..(gi as usize + 1) * n];
                        for (lj, &gj) in grp.cols.iter().enumerate() {
                            hrow[gj as usize] += hl[li * nc + lj];
                        }
                    }
                    let mut gl = vec![0.0f64; nc];
                    for (row, &ri) in a64.chunks_exact(nc).zip(&r) {
                        if ri != 0.0 {
                            for (x, &aj) in gl.iter_mut().zip(row) {
                                *x += aj * ri as f64;
                            }
                        }
                    }
                    for (li, &gi) in grp.cols.iter().enumerate() {
                        g[gi as usize] += gl[li];
                    }
                    (h, g, sc, a, r)
                },
            )
            .map(|(h, g, ..)| (h, g))
            .reduce(
                || (vec![0.0f64; n * n], vec![0.0f64; n]),
                |(mut h1, mut g1), (h2, g2)| {
                    h1.iter_mut().zip(&h2).for_each(|(a, b)| *a += b);
                    g1.iter_mut().zip(&g2).for_each(|(a, b)| *a += b);
                    (h1, g1)
                },
            );
        (DMatrix::from_row_slice(n, n, &h), DVector::from_vec(g))
    }
}
