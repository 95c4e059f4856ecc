//! A small synthetic SMPL-format model (never real SMPL data): an octahedron of six
//! vertices around each of 24 joints laid out like SMPL's T-pose skeleton, symmetric
//! under x -> -x. Also shared by the CLI tests (included with `#[path]`).
#![allow(dead_code)]
// The reference SMPL math reads best with explicit indices.
#![allow(clippy::needless_range_loop)]

use densebody_body::pickle::NdArray;
use densebody_body::smpl::SmplArrays;

pub const PARENTS: [i64; 24] = [
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
];
pub const NJ: usize = 24;
pub const NV: usize = NJ * 6;
pub const NF: usize = NJ * 8;
pub const RADIUS: f64 = 0.03;

/// Joint positions (metres, +Y up, left = +X).
pub fn joints() -> [[f64; 3]; NJ] {
    let l = |x: f64, y: f64, z: f64| [x, y, z];
    [
        l(0.0, 0.90, 0.0),
        l(0.08, 0.82, 0.0),
        l(-0.08, 0.82, 0.0),
        l(0.0, 1.00, 0.0),
        l(0.09, 0.48, 0.0),
        l(-0.09, 0.48, 0.0),
        l(0.0, 1.12, 0.0),
        l(0.09, 0.08, 0.0),
        l(-0.09, 0.08, 0.0),
        l(0.0, 1.20, 0.0),
        l(0.10, 0.02, 0.10),
        l(-0.10, 0.02, 0.10),
        l(0.0, 1.42, 0.0),
        l(0.07, 1.35, 0.0),
        l(-0.07, 1.35, 0.0),
        l(0.0, 1.55, 0.0),
        l(0.17, 1.36, 0.0),
        l(-0.17, 1.36, 0.0),
        l(0.42, 1.36, 0.0),
        l(-0.42, 1.36, 0.0),
        l(0.66, 1.36, 0.0),
        l(-0.66, 1.36, 0.0),
        l(0.74, 1.36, 0.0),
        l(-0.74, 1.36, 0.0),
    ]
}

/// Deterministic pseudo-random numbers in [-1, 1] (splitmix64).
pub struct Rng(pub u64);
impl Rng {
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// The six octahedron offsets: +x, -x, +y, -y, +z, -z.
const OFFS: [[f64; 3]; 6] = [
    [1., 0., 0.],
    [-1., 0., 0.],
    [0., 1., 0.],
    [0., -1., 0.],
    [0., 0., 1.],
    [0., 0., -1.],
];
/// Octahedron faces (counter-clockwise seen from outside).
const OCT: [[u32; 3]; 8] = [
    [0, 2, 4],
    [2, 1, 4],
    [1, 3, 4],
    [3, 0, 4],
    [2, 0, 5],
    [1, 2, 5],
    [3, 1, 5],
    [0, 3, 5],
];

/// A synthetic SMPL model with `k` shape directions.
pub fn smpl_arrays(k: usize) -> SmplArrays {
    let js = joints();
    let mut rng = Rng(7);
    let mut v = Vec::with_capacity(NV * 3);
    for j in &js {
        for o in OFFS {
            for a in 0..3 {
                v.push(j[a] + RADIUS * o[a]);
            }
        }
    }
    let f: Vec<f64> = (0..NJ as u32)
        .flat_map(|j| OCT.iter().flat_map(move |t| t.map(|c| (j * 6 + c) as f64)))
        .collect();
    let shapedirs: Vec<f64> = (0..NV * 3 * k).map(|_| 0.01 * rng.next()).collect();
    let posedirs: Vec<f64> = (0..NV * 3 * 207).map(|_| 0.002 * rng.next()).collect();
    let mut jreg = vec![0.0; NJ * NV];
    let mut weights = vec![0.0; NV * NJ];
    for j in 0..NJ {
        for c in 0..6 {
            let vi = j * 6 + c;
            jreg[j * NV + vi] = 1.0 / 6.0;
            if PARENTS[j] < 0 {
                weights[vi * NJ + j] = 1.0;
            } else {
                weights[vi * NJ + j] = 0.7;
                weights[vi * NJ + PARENTS[j] as usize] = 0.3;
            }
        }
    }
    let mut kt = vec![0.0; 2 * NJ];
    for j in 0..NJ {
        kt[j] = if PARENTS[j] < 0 {
            4294967295.0
        } else {
            PARENTS[j] as f64
        };
        kt[NJ + j] = j as f64;
    }
    SmplArrays {
        v_template: NdArray {
            shape: vec![NV, 3],
            data: v,
        },
        shapedirs: NdArray {
            shape: vec![NV, 3, k],
            data: shapedirs,
        },
        posedirs: Some(NdArray {
            shape: vec![NV, 3, 207],
            data: posedirs,
        }),
        j_regressor: NdArray {
            shape: vec![NJ, NV],
            data: jreg,
        },
        weights: NdArray {
            shape: vec![NV, NJ],
            data: weights,
        },
        kintree_table: NdArray {
            shape: vec![2, NJ],
            data: kt,
        },
        f: NdArray {
            shape: vec![NF, 3],
            data: f,
        },
    }
}

/// A UV .obj for the synthetic model: each octahedron gets its own island in a
/// 5 x 5 grid of cells, its 6 vertices laid out in the cell.
pub fn uv_obj_text(a: &SmplArrays) -> String {
    let mut s = String::from("# synthetic SMPL-format UV layout\n");
    for p in a.v_template.data.chunks_exact(3) {
        s += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    let cell = 1.0 / 5.0;
    for j in 0..NJ {
        let (cx, cy) = ((j % 5) as f64 * cell, (j / 5) as f64 * cell);
        for o in OFFS {
            let u = cx + cell * (0.5 + 0.35 * o[0] + 0.2 * o[2]);
            let w = cy + cell * (0.5 + 0.35 * o[1] - 0.1 * o[2]);
            s += &format!("vt {u} {w}\n");
        }
    }
    for t in a.f.data.chunks_exact(3) {
        let i: Vec<usize> = t.iter().map(|&x| x as usize + 1).collect();
        s += &format!("f {}/{} {}/{} {}/{}\n", i[0], i[0], i[1], i[1], i[2], i[2]);
    }
    s
}

/// Rodrigues' formula (f64), independent of the crate's rotation code.
pub fn rodrigues(aa: [f64; 3]) -> [[f64; 3]; 3] {
    let th = (aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2]).sqrt();
    if th < 1e-12 {
        return [[1., 0., 0.], [0., 1., 0.], [0., 0., 1.]];
    }
    let (x, y, z) = (aa[0] / th, aa[1] / th, aa[2] / th);
    let (c, s, t) = (th.cos(), th.sin(), 1.0 - th.cos());
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

/// Straightforward SMPL forward pass on the raw arrays (the reference the crate's
/// conversion + LBS is checked against). Returns (vertices, joints).
pub fn reference_smpl(
    a: &SmplArrays,
    beta: &[f64],
    theta: &[[f64; 3]],
    trans: [f64; 3],
) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let nv = a.v_template.shape[0];
    let k = a.shapedirs.shape[2];
    let nj = a.kintree_table.shape[1];
    let mut vs = vec![[0.0; 3]; nv];
    for vi in 0..nv {
        for c in 0..3 {
            let mut x = a.v_template.data[vi * 3 + c];
            for (kk, b) in beta.iter().enumerate() {
                x += b * a.shapedirs.data[(vi * 3 + c) * k + kk];
            }
            vs[vi][c] = x;
        }
    }
    let mut jr = vec![[0.0; 3]; nj];
    for j in 0..nj {
        for vi in 0..nv {
            for c in 0..3 {
                jr[j][c] += a.j_regressor.data[j * nv + vi] * vs[vi][c];
            }
        }
    }
    let rots: Vec<[[f64; 3]; 3]> = theta.iter().map(|&t| rodrigues(t)).collect();
    if let Some(pd) = &a.posedirs {
        let p = pd.shape[2];
        let mut feat = Vec::with_capacity(p);
        for r in &rots[1..] {
            for (ra, row) in r.iter().enumerate() {
                for (cb, x) in row.iter().enumerate() {
                    feat.push(x - if ra == cb { 1.0 } else { 0.0 });
                }
            }
        }
        for vi in 0..nv {
            for c in 0..3 {
                for (pi, f) in feat.iter().enumerate() {
                    vs[vi][c] += pd.data[(vi * 3 + c) * p + pi] * f;
                }
            }
        }
    }
    // World transforms as (R, t).
    let parents: Vec<Option<usize>> = (0..nj)
        .map(|j| {
            if j == 0 {
                None
            } else {
                Some(a.kintree_table.data[j] as usize)
            }
        })
        .collect();
    let mut gr = vec![[[0.0; 3]; 3]; nj];
    let mut gt = vec![[0.0; 3]; nj];
    for j in 0..nj {
        match parents[j] {
            None => {
                gr[j] = rots[j];
                gt[j] = [
                    jr[j][0] + trans[0],
                    jr[j][1] + trans[1],
                    jr[j][2] + trans[2],
                ];
            }
            Some(p) => {
                let d = [
                    jr[j][0] - jr[p][0],
                    jr[j][1] - jr[p][1],
                    jr[j][2] - jr[p][2],
                ];
                let mut r = [[0.0; 3]; 3];
                let mut t = gt[p];
                for a2 in 0..3 {
                    for b in 0..3 {
                        for c in 0..3 {
                            r[a2][b] += gr[p][a2][c] * rots[j][c][b];
                        }
                        t[a2] += gr[p][a2][b] * d[b];
                    }
                }
                gr[j] = r;
                gt[j] = t;
            }
        }
    }
    let mut out = vec![[0.0; 3]; nv];
    for vi in 0..nv {
        for j in 0..nj {
            let w = a.weights.data[vi * nj + j];
            if w == 0.0 {
                continue;
            }
            let rel = [
                vs[vi][0] - jr[j][0],
                vs[vi][1] - jr[j][1],
                vs[vi][2] - jr[j][2],
            ];
            for a2 in 0..3 {
                let mut x = gt[j][a2];
                for b in 0..3 {
                    x += gr[j][a2][b] * rel[b];
                }
                out[vi][a2] += w * x;
            }
        }
    }
    (out, gt)
}
