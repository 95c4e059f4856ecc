//! A small synthetic humanoid ("tube man") with the embedded model's body-rig joint
//! names, UVs, parts and a linear shape basis. Tests and benchmarks use it where the
//! real asset is not needed; it is a stand-in, never a training body.

use crate::vec3::{cross, normalize};
use densebody_body::{BodyModel, JointSet, Rig, SkinWeights, UvLayout};

struct Bone {
    name: String,
    parent: Option<usize>,
    head: [f32; 3],
    tail: [f32; 3],
    radius: f32,
}

const RINGS: usize = 6;
const SEGS: usize = 8;

fn add(a: [f32; 3], b: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

fn skeleton() -> Vec<Bone> {
    let mut bones: Vec<Bone> = Vec::new();
    let push = |name: &str,
                parent: Option<&str>,
                head: [f32; 3],
                tail: [f32; 3],
                radius: f32,
                bones: &mut Vec<Bone>| {
        let parent = parent.map(|p| {
            bones
                .iter()
                .position(|b| b.name == p)
                .expect("parent defined first")
        });
        bones.push(Bone {
            name: name.to_string(),
            parent,
            head,
            tail,
            radius,
        });
    };
    let b = &mut bones;
    push("root", None, [0.0, 0.95, 0.0], [0.0, 1.0, 0.0], 0.13, b);
    let spine = [
        ("spine05", 1.0),
        ("spine04", 1.1),
        ("spine03", 1.2),
        ("spine02", 1.3),
        ("spine01", 1.4),
    ];
    let mut parent = "root";
    for (name, y) in spine {
        push(
            name,
            Some(parent),
            [0.0, y, 0.0],
            [0.0, y + 0.1, 0.0],
            0.14,
            b,
        );
        parent = name;
    }
    push(
        "neck01",
        Some("spine01"),
        [0.0, 1.5, 0.0],
        [0.0, 1.53, 0.0],
        0.06,
        b,
    );
    push(
        "neck02",
        Some("neck01"),
        [0.0, 1.53, 0.0],
        [0.0, 1.56, 0.0],
        0.06,
        b,
    );
    push(
        "neck03",
        Some("neck02"),
        [0.0, 1.56, 0.0],
        [0.0, 1.6, 0.0],
        0.06,
        b,
    );
    push(
        "head",
        Some("neck03"),
        [0.0, 1.6, 0.0],
        [0.0, 1.8, 0.0],
        0.1,
        b,
    );
    for (side, sx) in [("L", 1.0f32), ("R", -1.0f32)] {
        let n = |s: &str| format!("{s}.{side}");
        let m = |p: [f32; 3]| [p[0] * sx, p[1], p[2]];
        push(
            &n("pelvis"),
            Some("root"),
            [0.0, 0.95, 0.0],
            m([0.09, 0.92, 0.0]),
            0.1,
            b,
        );
        let legs = [
            ("upperleg01", 0.92, 0.70, 0.08),
            ("upperleg02", 0.70, 0.50, 0.07),
            ("lowerleg01", 0.50, 0.30, 0.055),
            ("lowerleg02", 0.30, 0.08, 0.045),
        ];
        let mut parent = n("pelvis");
        for (name, y0, y1, r) in legs {
            push(
                &n(name),
                Some(&parent),
                m([0.09, y0, 0.0]),
                m([0.09, y1, 0.0]),
                r,
                b,
            );
            parent = n(name);
        }
        push(
            &n("foot"),
            Some(&parent),
            m([0.09, 0.08, 0.0]),
            m([0.09, 0.02, 0.16]),
            0.04,
            b,
        );
        push(
            &n("clavicle"),
            Some("spine01"),
            m([0.02, 1.45, 0.0]),
            m([0.15, 1.46, 0.0]),
            0.05,
            b,
        );
        push(
            &n("shoulder01"),
            Some(&n("clavicle")),
            m([0.15, 1.46, 0.0]),
            m([0.19, 1.44, 0.0]),
            0.05,
            b,
        );
        // A-pose: upper arms ~48 degrees below horizontal, like the embedded model.
        let dir = m([0.669, -0.743, 0.0]);
        let arm = [
            ("upperarm01", 0.14, 0.045),
            ("upperarm02", 0.14, 0.04),
            ("lowerarm01", 0.125, 0.035),
            ("lowerarm02", 0.125, 0.03),
            ("wrist", 0.17, 0.025),
        ];
        let mut at = m([0.19, 1.44, 0.0]);
        let mut parent = n("shoulder01");
        for (name, len, r) in arm {
            let tail = add(at, dir, len);
            push(&n(name), Some(&parent), at, tail, r, b);
            parent = n(name);
            at = tail;
        }
    }
    bones
}

/// Linear shape directions as 3x3 maps applied to every point (so joints follow).
fn shape_maps() -> Vec<[[f32; 3]; 3]> {
    vec![
        // overall size
        [[0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.05]],
        // width / girth
        [[0.06, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.06]],
        // height only
        [[0.0, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, 0.0]],
    ]
}

fn apply_maps(points: &[[f32; 3]]) -> Vec<f32> {
    let mut out = Vec::new();
    for a in shape_maps() {
        for p in points {
            for row in &a {
                out.push(row[0] * p[0] + row[1] * p[1] + row[2] * p[2]);
            }
        }
    }
    out
}

/// Builds the tube-man body model: one open tube per bone, one UV island per tube.
pub fn tube_man() -> BodyModel {
    let bones = skeleton();
    let nb = bones.len();
    let mut verts = Vec::new();
    let mut faces = Vec::new();
    let mut coords = Vec::new();
    let mut face_uvs = Vec::new();
    let mut face_island = Vec::new();
    let mut vertex_part = Vec::new();
    let mut skin_j = Vec::new();
    let mut skin_w = Vec::new();
    let grid = (nb as f32).sqrt().ceil() as usize;
    let cell = 1.0 / grid as f32;
    for (bi, bone) in bones.iter().enumerate() {
        let d = normalize([
            bone.tail[0] - bone.head[0],
            bone.tail[1] - bone.head[1],
            bone.tail[2] - bone.head[2],
        ]);
        let reference = if d[2].abs() < 0.9 {
            [0.0, 0.0, 1.0]
        } else {
            [1.0, 0.0, 0.0]
        };
        let e1 = normalize(cross(d, reference));
        let e2 = cross(d, e1);
        let part = match bone.name.as_str() {
            "head" | "neck03" => 1u8,
            "wrist.L" => 2,
            "wrist.R" => 3,
            "foot.L" => 4,
            "foot.R" => 5,
            _ => 0,
        };
        let v0 = verts.len() as u32;
        let c0 = coords.len() as u32;
        for r in 0..=RINGS {
            let t = r as f32 / RINGS as f32;
            let centre = add(
                bone.head,
                [
                    bone.tail[0] - bone.head[0],
                    bone.tail[1] - bone.head[1],
                    bone.tail[2] - bone.head[2],
                ],
                t,
            );
            for s in 0..SEGS {
                let phi = s as f32 / SEGS as f32 * std::f32::consts::TAU;
                let off = add([0.0; 3], e1, phi.cos() * bone.radius);
                verts.push(add(add(centre, off, 1.0), e2, phi.sin() * bone.radius));
                vertex_part.push(part);
                // The first ring blends with the parent so joints bend smoothly.
                match (r, bone.parent) {
                    (0, Some(p)) => {
                        skin_j.extend([bi as u16, p as u16]);
                        skin_w.extend([0.5f32, 0.5]);
                    }
                    _ => {
                        skin_j.extend([bi as u16, 0]);
                        skin_w.extend([1.0f32, 0.0]);
                    }
                }
            }
            let (gx, gy) = (bi % grid, bi / grid);
            for s in 0..=SEGS {
                let u = (gx as f32 + 0.05 + 0.9 * s as f32 / SEGS as f32) * cell;
                let v = (gy as f32 + 0.05 + 0.9 * t) * cell;
                coords.push([u, v]);
            }
        }
        for r in 0..RINGS {
            for s in 0..SEGS {
                let vi = |r: usize, s: usize| v0 + (r * SEGS + s % SEGS) as u32;
                let ci = |r: usize, s: usize| c0 + (r * (SEGS + 1) + s) as u32;
                faces.push([vi(r, s), vi(r, s + 1), vi(r + 1, s)]);
                face_uvs.push([ci(r, s), ci(r, s + 1), ci(r + 1, s)]);
                faces.push([vi(r, s + 1), vi(r + 1, s + 1), vi(r + 1, s)]);
                face_uvs.push([ci(r, s + 1), ci(r + 1, s + 1), ci(r + 1, s)]);
                face_island.push(bi as u16);
                face_island.push(bi as u16);
            }
        }
    }
    let joints: Vec<[f32; 3]> = bones.iter().map(|b| b.head).collect();
    let tails: Vec<[f32; 3]> = bones.iter().map(|b| b.tail).collect();
    let idx = |n: &str| bones.iter().position(|b| b.name == n).expect("known bone");
    let smpl_src = [
        "root",
        "upperleg01.L",
        "upperleg01.R",
        "spine04",
        "lowerleg01.L",
        "lowerleg01.R",
        "spine03",
        "foot.L",
        "foot.R",
        "spine01",
        "foot.L",
        "foot.R",
        "neck01",
        "clavicle.L",
        "clavicle.R",
        "head",
        "upperarm01.L",
        "upperarm01.R",
        "lowerarm01.L",
        "lowerarm01.R",
        "wrist.L",
        "wrist.R",
        "wrist.L",
        "wrist.R",
    ];
    let rig = Rig {
        name: "body".into(),
        joint_names: bones.iter().map(|b| b.name.clone()).collect(),
        parents: bones.iter().map(|b| b.parent).collect(),
        joint_shape_dirs: apply_maps(&joints),
        tail_shape_dirs: apply_maps(&tails),
        joint_template: joints,
        tail_template: tails,
        skin: SkinWeights {
            influences: 2,
            joints: skin_j,
            weights: skin_w,
        },
    };
    BodyModel {
        name: "tube-man".into(),
        licence: "synthetic test model (densebody)".into(),
        shape_dirs: apply_maps(&verts),
        num_shapes: shape_maps().len(),
        template: verts,
        faces,
        pose_dirs: None,
        uv: Some(UvLayout {
            id: "tube-man-v1".into(),
            coords,
            face_uvs,
            face_island,
            num_islands: nb,
        }),
        part_names: [
            "body", "head", "hand_l", "hand_r", "foot_l", "foot_r", "cavity",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        vertex_part,
        mirror: None,
        rigs: vec![rig],
        fit_rig: 0,
        smpl24: JointSet {
            names: densebody_body::SMPL24_NAMES
                .iter()
                .map(|s| s.to_string())
                .collect(),
            rig: 0,
            terms: smpl_src.iter().map(|n| vec![(idx(n), 1.0)]).collect(),
        },
    }
}
