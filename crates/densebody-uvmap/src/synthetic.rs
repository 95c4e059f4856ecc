//! Small synthetic, UV-mapped, mirror-symmetric body models for tests (here and
//! in other crates): a curved sheet with two islands and a seam, and a closed
//! cube with six islands. Quads are split into 4 triangles around their centre,
//! so the triangulation is symmetric and every face has a mirror face.

use densebody_body::{BodyModel, JointSet, Rig, SkinWeights, UvLayout, SMPL24_NAMES};
use std::collections::HashMap;

#[derive(Default)]
struct Builder {
    verts: Vec<[f32; 3]>,
    vlook: HashMap<[i64; 3], u32>,
    uvs: Vec<[f32; 2]>,
    uvlook: HashMap<(i64, i64, u16), u32>,
    faces: Vec<[u32; 3]>,
    face_uvs: Vec<[u32; 3]>,
    face_island: Vec<u16>,
}

fn q(x: f32) -> i64 {
    (x as f64 * 1e5).round() as i64
}

impl Builder {
    fn vertex(&mut self, p: [f32; 3]) -> u32 {
        let key = [q(p[0]), q(p[1]), q(p[2])];
        let n = self.verts.len() as u32;
        *self.vlook.entry(key).or_insert_with(|| {
            self.verts.push(p);
            n
        })
    }

    fn uv(&mut self, uv: [f32; 2], island: u16) -> u32 {
        let key = (q(uv[0]), q(uv[1]), island);
        let n = self.uvs.len() as u32;
        *self.uvlook.entry(key).or_insert_with(|| {
            self.uvs.push(uv);
            n
        })
    }

    /// A quad (corners in order) as 4 triangles around its centre.
    fn quad(&mut self, p: [[f32; 3]; 4], uv: [[f32; 2]; 4], island: u16) {
        let cp = [0, 1, 2].map(|k| (p[0][k] + p[1][k] + p[2][k] + p[3][k]) * 0.25);
        let cu = [0, 1].map(|k| (uv[0][k] + uv[1][k] + uv[2][k] + uv[3][k]) * 0.25);
        let vi = p.map(|x| self.vertex(x));
        let ui = uv.map(|x| self.uv(x, island));
        let vc = self.vertex(cp);
        let uc = self.uv(cu, island);
        for k in 0..4 {
            let j = (k + 1) % 4;
            self.faces.push([vi[k], vi[j], vc]);
            self.face_uvs.push([ui[k], ui[j], uc]);
            self.face_island.push(island);
        }
    }

    fn finish(self, name: &str, num_islands: usize) -> BodyModel {
        let nv = self.verts.len();
        let mirror: Vec<u32> = self
            .verts
            .iter()
            .map(|p| {
                *self
                    .vlook
                    .get(&[q(-p[0]), q(p[1]), q(p[2])])
                    .expect("synthetic mesh is mirror-symmetric")
            })
            .collect();
        let ymid = self.verts.iter().map(|p| p[1]).sum::<f32>() / nv as f32;
        // Three joints: a root and one joint per side, so posing bends the sides.
        let joints = vec![[0.0, ymid, 0.0], [0.25, ymid, 0.0], [-0.25, ymid, 0.0]];
        let mut skin_j = Vec::with_capacity(nv * 2);
        let mut skin_w = Vec::with_capacity(nv * 2);
        for p in &self.verts {
            let t = ((p[0].abs() - 0.1) / 0.2).clamp(0.0, 1.0);
            let side = if p[0] >= 0.0 { 1u16 } else { 2 };
            let (a, b) = if t >= 0.5 {
                ((side, t), (0, 1.0 - t))
            } else {
                ((0, 1.0 - t), (side, t))
            };
            skin_j.extend([a.0, if b.1 > 0.0 { b.0 } else { 0 }]);
            skin_w.extend([a.1, b.1]);
        }
        let dirs = |pts: &[[f32; 3]]| {
            pts.iter()
                .flat_map(|p| [p[0] * 0.1, p[1] * 0.1, p[2] * 0.1])
                .collect::<Vec<f32>>()
        };
        let rig = Rig {
            name: "body".into(),
            joint_names: vec!["root".into(), "upperarm01.L".into(), "upperarm01.R".into()],
            parents: vec![None, Some(0), Some(0)],
            joint_shape_dirs: dirs(&joints),
            tail_template: joints
                .iter()
                .map(|j| [j[0] * 1.5, j[1] + 0.1, j[2]])
                .collect(),
            tail_shape_dirs: dirs(&joints),
            joint_template: joints,
            skin: SkinWeights {
                influences: 2,
                joints: skin_j,
                weights: skin_w,
            },
        };
        BodyModel {
            name: name.into(),
            licence: "synthetic test model".into(),
            shape_dirs: dirs(&self.verts),
            template: self.verts,
            faces: self.faces,
            num_shapes: 1,
            pose_dirs: None,
            uv: Some(UvLayout {
                id: format!("{name}-uv"),
                coords: self.uvs,
                face_uvs: self.face_uvs,
                face_island: self.face_island,
                num_islands,
            }),
            part_names: vec!["body".into()],
            vertex_part: vec![0; nv],
            mirror: Some(mirror),
            rigs: vec![rig],
            fit_rig: 0,
            smpl24: JointSet {
                names: SMPL24_NAMES.iter().map(|s| s.to_string()).collect(),
                rig: 0,
                terms: vec![vec![(0, 1.0)]; 24],
            },
        }
    }
}

/// A curved sheet x in [-0.5, 0.5], y in [0.5, 1.5] (`n` quads per half-row,
/// `n` rows), z = 0.1 cos(pi x) sin(pi (y - 0.5)). Left half (x > 0, the
/// subject's left) is island 0 at u in [0.05, 0.45], right half island 1 at u in
/// [0.55, 0.95]; the x = 0 column is a seam (two UVs per vertex).
pub fn sheet(n: usize) -> BodyModel {
    let mut b = Builder::default();
    let pos = |x: f32, y: f32| {
        [
            x,
            y + 0.5,
            0.1 * (std::f32::consts::PI * x).cos() * (std::f32::consts::PI * y).sin(),
        ]
    };
    let nf = n as f32;
    for (island, sign) in [(0u16, 1.0f32), (1, -1.0)] {
        for j in 0..n {
            for i in 0..n {
                let (x0, x1) = (sign * i as f32 / nf * 0.5, sign * (i + 1) as f32 / nf * 0.5);
                let (y0, y1) = (j as f32 / nf, (j + 1) as f32 / nf);
                // u grows away from the seam on both halves (mirror-image islands).
                let u = |x: f32| {
                    if island == 0 {
                        0.05 + 0.8 * x
                    } else {
                        0.55 + 0.8 * -x
                    }
                };
                let v = |y: f32| 0.05 + 0.9 * y;
                b.quad(
                    [pos(x0, y0), pos(x1, y0), pos(x1, y1), pos(x0, y1)],
                    [
                        [u(x0), v(y0)],
                        [u(x1), v(y0)],
                        [u(x1), v(y1)],
                        [u(x0), v(y1)],
                    ],
                    island,
                );
            }
        }
    }
    b.finish("synthetic-sheet", 2)
}

/// A closed cube of side 0.6 centred at (0, 1, 0), `n` x `n` quads per side,
/// one island per side in a 3 x 2 atlas; cube edges are seams.
pub fn cube(n: usize) -> BodyModel {
    let mut b = Builder::default();
    let h = 0.3f32;
    // Per side: origin corner, two edge directions (scaled to the side length).
    let sides: [([f32; 3], [f32; 3], [f32; 3]); 6] = [
        ([h, -h, h], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]),
        ([-h, -h, -h], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
        ([-h, h, h], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]),
        ([-h, -h, -h], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ([-h, -h, h], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        ([h, -h, -h], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
    ];
    let nf = n as f32;
    for (s, (o, du, dv)) in sides.iter().enumerate() {
        let (col, row) = ((s % 3) as f32, (s / 3) as f32);
        let cell = 1.0 / 3.0;
        let p = |a: f32, c: f32| {
            [0, 1, 2]
                .map(|k| o[k] + 2.0 * h * (a * du[k] + c * dv[k]) + if k == 1 { 1.0 } else { 0.0 })
        };
        let uv = |a: f32, c: f32| {
            [
                col * cell + cell * (0.08 + 0.84 * a),
                0.5 * row + 0.5 * (0.08 + 0.84 * c),
            ]
        };
        for j in 0..n {
            for i in 0..n {
                let (a0, a1) = (i as f32 / nf, (i + 1) as f32 / nf);
                let (c0, c1) = (j as f32 / nf, (j + 1) as f32 / nf);
                b.quad(
                    [p(a0, c0), p(a1, c0), p(a1, c1), p(a0, c1)],
                    [uv(a0, c0), uv(a1, c0), uv(a1, c1), uv(a0, c1)],
                    s as u16,
                );
            }
        }
    }
    b.finish("synthetic-cube", 6)
}
