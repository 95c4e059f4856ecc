//! A small synthetic SMPL-layout humanoid (24 joints, elliptic cylinders per bone,
//! smooth skin weights, a linear shape basis, optional pose correctives).
//!
//! Used by tests, benchmarks and `densebody fit --bench` when no real model is at
//! hand; it exercises the general code paths (any rig, any K, pose correctives),
//! and is generated, never derived from SMPL data.

use densebody_body::{BodyModel, JointSet, PoseDirs, Rig, SkinWeights, SMPL24_NAMES};

/// SMPL kinematic tree (parent per joint, root first).
pub const SMPL_PARENTS: [i32; 24] = [
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
];

/// Rest joint positions (metres, glTF frame, T-pose arms).
const JOINTS: [[f32; 3]; 24] = [
    [0.0, 0.95, 0.0],
    [0.09, 0.87, 0.0],
    [-0.09, 0.87, 0.0],
    [0.0, 1.05, -0.01],
    [0.1, 0.5, 0.01],
    [-0.1, 0.5, 0.01],
    [0.0, 1.18, -0.01],
    [0.1, 0.09, -0.02],
    [-0.1, 0.09, -0.02],
    [0.0, 1.3, -0.01],
    [0.1, 0.03, 0.11],
    [-0.1, 0.03, 0.11],
    [0.0, 1.52, -0.02],
    [0.07, 1.45, -0.02],
    [-0.07, 1.45, -0.02],
    [0.0, 1.62, 0.02],
    [0.18, 1.44, -0.02],
    [-0.18, 1.44, -0.02],
    [0.45, 1.44, -0.03],
    [-0.45, 1.44, -0.03],
    [0.7, 1.44, -0.02],
    [-0.7, 1.44, -0.02],
    [0.79, 1.44, -0.02],
    [-0.79, 1.44, -0.02],
];

/// Tail offsets of the leaf bones (feet, head, hands).
fn leaf_tail(j: usize) -> [f32; 3] {
    match j {
        10 | 11 => [0.0, 0.0, 0.07],
        15 => [0.0, 0.2, 0.0],
        22 => [0.09, 0.0, 0.0],
        23 => [-0.09, 0.0, 0.0],
        _ => [0.0, 0.05, 0.0],
    }
}

/// Radii (a, b) of the cylinder of the segment ending at joint `c`.
fn radii(c: usize) -> (f32, f32) {
    match c {
        1 | 2 => (0.08, 0.07),
        3 | 6 | 9 => (0.15, 0.1),
        4 | 5 => (0.075, 0.065),
        7 | 8 => (0.05, 0.045),
        10 | 11 => (0.04, 0.03),
        12 => (0.06, 0.055),
        13 | 14 => (0.06, 0.05),
        15 => (0.09, 0.1),
        16 | 17 => (0.055, 0.05),
        18 | 19 => (0.045, 0.04),
        20 | 21 => (0.035, 0.03),
        _ => (0.03, 0.015),
    }
}

/// Options of the synthetic model.
#[derive(Debug, Clone)]
pub struct SyntheticSpec {
    /// Rig name ("smpl" for the SMPL-format variant).
    pub rig_name: String,
    /// Vertices around each cylinder ring.
    pub ring: usize,
    /// Rings per segment.
    pub rings: usize,
    /// Add SMPL-style pose correctives (207 features).
    pub pose_dirs: bool,
}

impl Default for SyntheticSpec {
    fn default() -> Self {
        SyntheticSpec {
            rig_name: "smpl".into(),
            ring: 10,
            rings: 6,
            pose_dirs: true,
        }
    }
}

/// Number of shape directions of the synthetic model.
pub const SYNTHETIC_SHAPES: usize = 4;

fn smooth(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Joint positions for shape coefficients `b` (linear in `b`).
fn joints_for(b: &[f32; SYNTHETIC_SHAPES]) -> Vec<[f32; 3]> {
    JOINTS
        .iter()
        .enumerate()
        .map(|(j, p)| {
            let mut q = *p;
            // 0: height (vertical stretch about the floor).
            q[1] += 0.06 * b[0] * p[1];
            // 2: arm span.
            if matches!(j, 16..=23) {
                q[0] += 0.05 * b[2] * (p[0] - 0.18 * p[0].signum());
            }
            // 3: leg length vs torso (moves hips and knees).
            if p[1] < 0.9 {
                q[1] += 0.03 * b[3] * (0.9 - p[1]);
            }
            q
        })
        .collect()
}

struct Geometry {
    verts: Vec<[f32; 3]>,
    faces: Vec<[u32; 3]>,
    skin: Vec<[(u16, f32); 3]>,
}

/// Vertices for shape `b`; faces and weights do not depend on `b`.
fn geometry(spec: &SyntheticSpec, b: &[f32; SYNTHETIC_SHAPES]) -> Geometry {
    let rest = joints_for(&[0.0; SYNTHETIC_SHAPES]);
    let js = joints_for(b);
    let mut g = Geometry {
        verts: Vec::new(),
        faces: Vec::new(),
        skin: Vec::new(),
    };
    // One segment per (parent -> joint) and per leaf (joint -> tail).
    // (parent, joint, rest start, rest end, shaped start, shaped end).
    type Segment = (usize, usize, [f32; 3], [f32; 3], [f32; 3], [f32; 3]);
    let mut segs: Vec<Segment> = Vec::new();
    for c in 1..24 {
        let p = SMPL_PARENTS[c] as usize;
        segs.push((p, c, rest[p], rest[c], js[p], js[c]));
    }
    for leaf in [10usize, 11, 15, 22, 23] {
        let t = leaf_tail(leaf);
        let add = |q: [f32; 3]| [q[0] + t[0], q[1] + t[1], q[2] + t[2]];
        segs.push((
            leaf,
            leaf,
            rest[leaf],
            add(rest[leaf]),
            js[leaf],
            add(js[leaf]),
        ));
    }
    for (si, &(p, c, r0, r1, a, bb)) in segs.iter().enumerate() {
        let leaf = p == c;
        // Frame from the rest direction only, so geometry stays linear in b.
        let d = [r1[0] - r0[0], r1[1] - r0[1], r1[2] - r0[2]];
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-6);
        let u = [d[0] / n, d[1] / n, d[2] / n];
        let helper = if u[1].abs() < 0.9 {
            [0.0, 1.0, 0.0]
        } else {
            [0.0, 0.0, 1.0]
        };
        let mut e1 = cross(u, helper);
        normalize(&mut e1);
        let e2 = cross(u, e1);
        let (ra, rb) = radii(c);
        let (ra, rb) = (
            ra * (1.0 + 0.12 * b[1]),
            rb * (1.0 + 0.12 * b[1] + 0.03 * b[0]),
        );
        let base = g.verts.len() as u32;
        for k in 0..spec.rings {
            let t = k as f32 / (spec.rings - 1) as f32;
            let centre = [
                a[0] + t * (bb[0] - a[0]),
                a[1] + t * (bb[1] - a[1]),
                a[2] + t * (bb[2] - a[2]),
            ];
            // Slight taper breaks the cylinder's symmetry along the bone.
            let taper = 1.0 - 0.15 * t + 0.02 * (si % 3) as f32;
            for m in 0..spec.ring {
                let phi = std::f32::consts::TAU * m as f32 / spec.ring as f32;
                let (s, co) = phi.sin_cos();
                let mut v = centre;
                for ax in 0..3 {
                    v[ax] += taper * (ra * co * e1[ax] + rb * s * e2[ax]);
                }
                g.verts.push(v);
                let w = if leaf {
                    [(c as u16, 1.0), (0, 0.0), (0, 0.0)]
                } else {
                    // Blend into the child near the joint and into the grandparent near the start.
                    let wc = 0.5 * smooth((t - 0.55) / 0.45);
                    let gp = SMPL_PARENTS[p];
                    let wg = if gp >= 0 {
                        0.3 * (1.0 - smooth(t / 0.35))
                    } else {
                        0.0
                    };
                    let wp = 1.0 - wc - wg;
                    let mut e = [(p as u16, wp), (c as u16, wc), (gp.max(0) as u16, wg)];
                    e.sort_by(|x, y| y.1.total_cmp(&x.1));
                    e
                };
                g.skin.push(w);
            }
        }
        for k in 0..spec.rings - 1 {
            for m in 0..spec.ring {
                let m1 = (m + 1) % spec.ring;
                let i = |kk: usize, mm: usize| base + (kk * spec.ring + mm) as u32;
                g.faces.push([i(k, m), i(k, m1), i(k + 1, m1)]);
                g.faces.push([i(k, m), i(k + 1, m1), i(k + 1, m)]);
            }
        }
    }
    g
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(v: &mut [f32; 3]) {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-12);
    for x in v.iter_mut() {
        *x /= n;
    }
}

/// Deterministic pseudo-random numbers in [-1, 1] (splitmix64), for pose correctives.
fn hash_unit(seed: u64) -> f32 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
}

/// Builds the synthetic humanoid.
pub fn synthetic_humanoid(spec: &SyntheticSpec) -> BodyModel {
    let zero = [0.0; SYNTHETIC_SHAPES];
    let g0 = geometry(spec, &zero);
    let nv = g0.verts.len();
    let j0 = joints_for(&zero);
    let mut shape_dirs = Vec::with_capacity(SYNTHETIC_SHAPES * nv * 3);
    let mut joint_shape_dirs = Vec::with_capacity(SYNTHETIC_SHAPES * 24 * 3);
    let tails0: Vec<[f32; 3]> = (0..24).map(|j| tail_of(&j0, j)).collect();
    let mut tail_shape_dirs = Vec::new();
    for k in 0..SYNTHETIC_SHAPES {
        let mut b = zero;
        b[k] = 1.0;
        let gk = geometry(spec, &b);
        for (v, v0) in gk.verts.iter().zip(&g0.verts) {
            shape_dirs.extend((0..3).map(|a| v[a] - v0[a]));
        }
        let jk = joints_for(&b);
        for (j, jz) in jk.iter().zip(&j0) {
            joint_shape_dirs.extend((0..3).map(|a| j[a] - jz[a]));
        }
        for (j, t0) in tails0.iter().enumerate() {
            let t = tail_of(&jk, j);
            tail_shape_dirs.extend((0..3).map(|a| t[a] - t0[a]));
        }
    }
    let pose_dirs = spec.pose_dirs.then(|| {
        let p = 9 * 23;
        let mut dirs = vec![0.0f32; p * nv * 3];
        for (i, d) in dirs.iter_mut().enumerate() {
            // Smooth-ish in the vertex index, ~2 mm per unit feature.
            let v = (i / 3) % nv;
            let f = i / (3 * nv);
            *d = 0.002 * hash_unit((f as u64) << 20 ^ ((v / 7) as u64) << 2 ^ (i % 3) as u64);
        }
        PoseDirs {
            num_features: p,
            dirs,
        }
    });
    let mut joints = Vec::with_capacity(nv * 3);
    let mut weights = Vec::with_capacity(nv * 3);
    for s in &g0.skin {
        for &(j, w) in s {
            joints.push(j);
            weights.push(w);
        }
    }
    let rig = Rig {
        name: spec.rig_name.clone(),
        joint_names: SMPL24_NAMES.iter().map(|s| s.to_string()).collect(),
        parents: SMPL_PARENTS
            .iter()
            .map(|&p| (p >= 0).then_some(p as usize))
            .collect(),
        joint_template: j0.clone(),
        joint_shape_dirs,
        tail_template: tails0,
        tail_shape_dirs,
        skin: SkinWeights {
            influences: 3,
            joints,
            weights,
        },
    };
    BodyModel {
        name: "synthetic-humanoid".into(),
        licence: "generated by densebody-fit tests (public domain)".into(),
        template: g0.verts,
        faces: g0.faces,
        num_shapes: SYNTHETIC_SHAPES,
        shape_dirs,
        pose_dirs,
        uv: None,
        part_names: vec!["body".into()],
        vertex_part: vec![0; nv],
        mirror: None,
        rigs: vec![rig],
        fit_rig: 0,
        smpl24: JointSet {
            names: SMPL24_NAMES.iter().map(|s| s.to_string()).collect(),
            rig: 0,
            terms: (0..24).map(|j| vec![(j, 1.0)]).collect(),
        },
    }
}

fn tail_of(js: &[[f32; 3]], j: usize) -> [f32; 3] {
    match (0..24).find(|&c| SMPL_PARENTS[c] == j as i32) {
        Some(c) => js[c],
        None => {
            let t = leaf_tail(j);
            [js[j][0] + t[0], js[j][1] + t[1], js[j][2] + t[2]]
        }
    }
}
