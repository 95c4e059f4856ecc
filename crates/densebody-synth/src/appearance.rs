//! Appearance: skin tones, clothing by body region with patterns, shoes and hair.
//!
//! Regions come from the fitting rig's dominant skinning bone (walked up to the
//! nearest recognised limb joint) and the model's part labels; a position along the
//! limb (shoulder -> wrist, hip -> ankle, hips -> neck) sets sleeve, trouser and
//! waist lengths. Patterns are evaluated on rest-pose template coordinates, so they
//! stay on the body as it moves.

use crate::error::SynthError;
use crate::material::{Material, Pattern};
use crate::roles::{classify_in, Role, Side};
use crate::vec3::{dot, sub};
use densebody_body::BodyModel;
use rand::Rng;

/// Body region of a vertex.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Region {
    Torso,
    Arm,
    Leg,
    Foot,
    Head,
    Hand,
    Neck,
}

/// Material slot of a vertex in one sample.
pub const SKIN: u8 = 0;
pub const TOP: u8 = 1;
pub const BOTTOM: u8 = 2;
pub const SHOE: u8 = 3;
pub const HAIR: u8 = 4;
pub const GLOVE: u8 = 5;
pub const NUM_MATERIALS: usize = 6;

/// Per-vertex region data of a model (built once).
#[derive(Debug, Clone)]
pub struct RegionTable {
    pub region: Vec<Region>,
    /// Position along the limb or torso, 0 at the root end, 1 at the far joint.
    pub t: Vec<f32>,
    /// Head-relative coordinates (unit-ish sphere around the head centre).
    pub head_q: Vec<[f32; 3]>,
}

fn seg_t(p: [f32; 3], a: [f32; 3], b: [f32; 3]) -> f32 {
    let ab = sub(b, a);
    dot(sub(p, a), ab) / dot(ab, ab).max(1e-9)
}

impl RegionTable {
    /// Classifies every vertex of `model` using the rig of its 24 SMPL-named joints.
    pub fn new(model: &BodyModel) -> Result<Self, SynthError> {
        let rig_i = model.smpl24.rig;
        let rig = model.rigs.get(rig_i).ok_or_else(|| SynthError::Model {
            model: model.name.clone(),
            problem: "smpl24 rig index out of range".into(),
        })?;
        let rest = model.rest_joints(rig_i, &[])?;
        let smpl_naming = rig
            .joint_names
            .iter()
            .any(|n| n.to_ascii_lowercase().contains("collar"));
        let roles: Vec<(Role, Side)> = rig
            .joint_names
            .iter()
            .map(|n| classify_in(n, smpl_naming))
            .collect();
        // Limb of each joint: its own role, else the nearest recognised ancestor's.
        let limb: Vec<Role> = (0..roles.len())
            .map(|j| {
                let mut k = Some(j);
                while let Some(i) = k {
                    if roles[i].0 != Role::Other {
                        return roles[i].0;
                    }
                    k = rig.parents[i];
                }
                Role::Root
            })
            .collect();
        let find = |role: Role, side: Side| {
            roles
                .iter()
                .position(|r| *r == (role, side))
                .map(|i| rest[i])
        };
        let neck = roles
            .iter()
            .position(|r| r.0 == Role::Neck || r.0 == Role::Head)
            .map(|i| rest[i]);
        let hips: Vec<[f32; 3]> = [Side::Left, Side::Right]
            .iter()
            .filter_map(|s| find(Role::Hip, *s))
            .collect();
        let hip_y = if hips.is_empty() {
            rest[0][1]
        } else {
            hips.iter().map(|h| h[1]).sum::<f32>() / hips.len() as f32
        };
        let neck_y = neck.map(|n| n[1]).unwrap_or(hip_y + 0.5);
        let part_of = |v: usize| {
            model
                .vertex_part
                .get(v)
                .and_then(|&p| model.part_names.get(p as usize))
                .map(|s| s.as_str())
        };
        let m = rig.skin.influences;
        let n = model.num_vertices();
        let mut region = Vec::with_capacity(n);
        let mut t = Vec::with_capacity(n);
        for v in 0..n {
            let j = rig.skin.joints[v * m] as usize;
            let side = roles[j].1;
            let p = model.template[v];
            let (r, tv) = match (part_of(v), limb[j]) {
                (Some("head"), _) | (_, Role::Head) => (Region::Head, 0.0),
                (Some(h), _) if h.starts_with("hand") => (Region::Hand, 1.0),
                (Some(f), _) if f.starts_with("foot") => (Region::Foot, 1.0),
                (_, Role::Wrist) => (Region::Hand, 1.0),
                (_, Role::Ankle) => (Region::Foot, 1.0),
                (_, Role::Neck) => (Region::Neck, 1.0),
                (_, Role::Shoulder | Role::Elbow) => {
                    match (find(Role::Shoulder, side), find(Role::Wrist, side)) {
                        (Some(a), Some(b)) => (Region::Arm, seg_t(p, a, b)),
                        _ => (Region::Arm, 0.5),
                    }
                }
                (_, Role::Hip | Role::Knee) => {
                    match (find(Role::Hip, side), find(Role::Ankle, side)) {
                        (Some(a), Some(b)) => (Region::Leg, seg_t(p, a, b)),
                        _ => (Region::Leg, 0.5),
                    }
                }
                _ => (Region::Torso, (p[1] - hip_y) / (neck_y - hip_y).max(1e-3)),
            };
            region.push(r);
            t.push(tv);
        }
        // Head frame from the head vertices' bounding box.
        let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
        for (v, r) in region.iter().enumerate() {
            if *r == Region::Head {
                for a in 0..3 {
                    lo[a] = lo[a].min(model.template[v][a]);
                    hi[a] = hi[a].max(model.template[v][a]);
                }
            }
        }
        if lo[0] > hi[0] {
            lo = [-0.1, neck_y, -0.1];
            hi = [0.1, neck_y + 0.25, 0.1];
        }
        let c = [
            (lo[0] + hi[0]) * 0.5,
            (lo[1] + hi[1]) * 0.5,
            (lo[2] + hi[2]) * 0.5,
        ];
        let e = [
            (hi[0] - lo[0]).max(1e-3) * 0.5,
            (hi[1] - lo[1]).max(1e-3) * 0.5,
            (hi[2] - lo[2]).max(1e-3) * 0.5,
        ];
        let head_q = model
            .template
            .iter()
            .map(|p| {
                [
                    (p[0] - c[0]) / e[0],
                    (p[1] - c[1]) / e[1],
                    (p[2] - c[2]) / e[2],
                ]
            })
            .collect();
        Ok(RegionTable { region, t, head_q })
    }
}

/// Everything one sample wears.
#[derive(Debug, Clone)]
pub struct Outfit {
    pub materials: [Material; NUM_MATERIALS],
    pub has_top: bool,
    pub sleeve: f32,
    pub waist: f32,
    pub neckline: f32,
    pub has_bottom: bool,
    pub leg_length: f32,
    pub shoes: bool,
    pub shoe_height: f32,
    pub gloves: bool,
    pub hair: bool,
    pub hair_threshold: f32,
    pub hair_back: f32,
}

#[inline]
fn fract(x: f32) -> f32 {
    x - x.floor()
}

fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h6 = fract(h) * 6.0;
    let c = v * s;
    let x = c * (1.0 - (h6 % 2.0 - 1.0).abs());
    let (r, g, b) = match h6 as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

fn random_unit(rng: &mut impl Rng) -> [f32; 3] {
    loop {
        let v = [
            rng.random_range(-1f32..1.0),
            rng.random_range(-1f32..1.0),
            rng.random_range(-1f32..1.0),
        ];
        let l = dot(v, v).sqrt();
        if l > 0.1 && l <= 1.0 {
            return [v[0] / l, v[1] / l, v[2] / l];
        }
    }
}

/// A garment colour: mostly muted, sometimes saturated, sometimes near black/white.
fn cloth_colour(rng: &mut impl Rng) -> [f32; 3] {
    match rng.random_range(0..10) {
        0 | 1 => {
            let g = rng.random_range(0.05f32..0.95);
            [g, g, g * rng.random_range(0.95f32..1.05)]
        }
        2..=6 => hsv(
            rng.random(),
            rng.random_range(0.15f32..0.6),
            rng.random_range(0.2f32..0.8),
        ),
        _ => hsv(
            rng.random(),
            rng.random_range(0.6f32..1.0),
            rng.random_range(0.4f32..1.0),
        ),
    }
}

fn cloth_material(rng: &mut impl Rng) -> Material {
    let base = cloth_colour(rng);
    let alt = if rng.random::<f32>() < 0.5 {
        cloth_colour(rng)
    } else {
        let k = rng.random_range(0.4f32..0.8);
        [base[0] * k, base[1] * k, base[2] * k]
    };
    let pattern = match rng.random_range(0..10) {
        0..=3 => Pattern::Solid,
        4 | 5 => {
            let axis = if rng.random::<f32>() < 0.7 {
                [0.0, 1.0, 0.0]
            } else {
                random_unit(rng)
            };
            Pattern::Stripes {
                axis,
                freq: rng.random_range(4f32..30.0),
                duty: rng.random_range(0.2f32..0.6),
            }
        }
        6 => Pattern::Checks {
            a: [1.0, 0.0, 0.0],
            b: [0.0, 1.0, 0.0],
            freq: rng.random_range(5f32..25.0),
        },
        7 | 8 => {
            let f = rng.random_range(5f32..40.0);
            let mut k = [[0.0; 3]; 3];
            for kk in &mut k {
                let u = random_unit(rng);
                *kk = [u[0] * f, u[1] * f, u[2] * f];
            }
            Pattern::Plasma {
                k,
                phase: [
                    rng.random_range(0f32..6.3),
                    rng.random_range(0f32..6.3),
                    rng.random_range(0f32..6.3),
                ],
            }
        }
        _ => Pattern::Dots {
            freq: rng.random_range(8f32..30.0),
            radius: rng.random_range(0.15f32..0.4),
        },
    };
    Material {
        base,
        alt,
        pattern,
        specular: rng.random_range(0.0f32..0.25),
        shininess_log2: rng.random_range(2..5),
    }
}

/// Skin tones from very light to very dark (sRGB), jittered per sample.
const SKIN_TONES: [[f32; 3]; 8] = [
    [0.96, 0.80, 0.69],
    [0.92, 0.72, 0.60],
    [0.85, 0.64, 0.50],
    [0.76, 0.55, 0.42],
    [0.65, 0.45, 0.33],
    [0.52, 0.36, 0.26],
    [0.40, 0.27, 0.20],
    [0.28, 0.19, 0.14],
];

const HAIR_COLOURS: [[f32; 3]; 7] = [
    [0.05, 0.04, 0.03],
    [0.18, 0.11, 0.06],
    [0.35, 0.22, 0.12],
    [0.62, 0.47, 0.28],
    [0.85, 0.72, 0.48],
    [0.55, 0.23, 0.10],
    [0.70, 0.70, 0.70],
];

impl Outfit {
    /// Samples an outfit.
    pub fn sample(rng: &mut impl Rng) -> Self {
        let tone = SKIN_TONES[rng.random_range(0..SKIN_TONES.len())];
        let j = |rng: &mut dyn rand::RngCore| rng.random_range(0.93f32..1.07);
        let skin_base = [tone[0] * j(rng), tone[1] * j(rng), tone[2] * j(rng)];
        let f = rng.random_range(20f32..60.0);
        let skin = Material {
            base: skin_base,
            alt: [skin_base[0] * 0.9, skin_base[1] * 0.86, skin_base[2] * 0.86],
            pattern: Pattern::Plasma {
                k: [[f, 0.3 * f, 0.0], [0.0, f, 0.5 * f], [0.6 * f, 0.0, f]],
                phase: [
                    rng.random_range(0f32..6.3),
                    rng.random_range(0f32..6.3),
                    rng.random_range(0f32..6.3),
                ],
            },
            specular: rng.random_range(0.05f32..0.2),
            shininess_log2: 4,
        };
        let hc = HAIR_COLOURS[rng.random_range(0..HAIR_COLOURS.len())];
        let hair_mat = Material {
            base: hc,
            alt: [hc[0] * 0.6, hc[1] * 0.6, hc[2] * 0.6],
            pattern: Pattern::Strands {
                freq: rng.random_range(150f32..400.0),
            },
            specular: rng.random_range(0.1f32..0.35),
            shininess_log2: 5,
        };
        let mut shoe = cloth_material(rng);
        if rng.random::<f32>() < 0.5 {
            let g = rng.random_range(0.03f32..0.3);
            shoe.base = [g, g * 0.9, g * 0.8];
            shoe.pattern = Pattern::Solid;
        }
        shoe.specular = rng.random_range(0.1f32..0.5);
        shoe.shininess_log2 = 5;
        let top = cloth_material(rng);
        let bottom = cloth_material(rng);
        let glove = cloth_material(rng);
        let sleeve = [-0.1f32, 0.25, 0.45, 0.7, 1.05][rng.random_range(0..5)];
        let leg_length = [0.2f32, 0.45, 0.7, 0.9, 1.02][rng.random_range(0..5)];
        Outfit {
            materials: [skin, top, bottom, shoe, hair_mat, glove],
            has_top: rng.random::<f32>() < 0.95,
            sleeve,
            waist: rng.random_range(0.02f32..0.3),
            neckline: rng.random_range(0.8f32..1.02),
            has_bottom: rng.random::<f32>() < 0.98,
            leg_length,
            shoes: rng.random::<f32>() < 0.9,
            shoe_height: rng.random_range(0.0f32..0.12),
            gloves: rng.random::<f32>() < 0.05,
            hair: rng.random::<f32>() < 0.92,
            hair_threshold: rng.random_range(-0.2f32..0.45),
            hair_back: rng.random_range(0.2f32..1.6),
        }
    }

    /// Material slot of every vertex, into `out`.
    pub fn assign(&self, regions: &RegionTable, out: &mut Vec<u8>) {
        out.clear();
        out.extend(
            regions
                .region
                .iter()
                .zip(&regions.t)
                .zip(&regions.head_q)
                .map(|((r, &t), q)| {
                    let hair = self.hair
                        && q[1] + self.hair_back * (-q[2]).max(0.0) > self.hair_threshold
                        && !(q[2] > 0.3 && q[1] < 0.5);
                    match r {
                        Region::Head => {
                            if hair {
                                HAIR
                            } else {
                                SKIN
                            }
                        }
                        Region::Neck => {
                            if hair && q[2] < -0.2 && self.hair_back > 1.2 {
                                HAIR
                            } else {
                                SKIN
                            }
                        }
                        Region::Hand => {
                            if self.gloves {
                                GLOVE
                            } else {
                                SKIN
                            }
                        }
                        Region::Foot => {
                            if self.shoes {
                                SHOE
                            } else {
                                SKIN
                            }
                        }
                        Region::Arm => {
                            if self.has_top && t < self.sleeve {
                                TOP
                            } else {
                                SKIN
                            }
                        }
                        Region::Leg => {
                            if self.shoes && t > 1.0 - self.shoe_height {
                                SHOE
                            } else if self.has_bottom && t < self.leg_length {
                                BOTTOM
                            } else {
                                SKIN
                            }
                        }
                        Region::Torso => {
                            if self.has_bottom && t < self.waist {
                                BOTTOM
                            } else if self.has_top && t < self.neckline {
                                TOP
                            } else {
                                SKIN
                            }
                        }
                    }
                }),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn tube_man_regions_and_outfits() {
        let model = crate::testmodel::tube_man();
        let table = RegionTable::new(&model).unwrap();
        let count = |r: Region| table.region.iter().filter(|&&x| x == r).count();
        for r in [
            Region::Torso,
            Region::Arm,
            Region::Leg,
            Region::Foot,
            Region::Head,
            Region::Hand,
            Region::Neck,
        ] {
            assert!(count(r) > 0, "{r:?} missing");
        }
        // Arms go from ~0 at the shoulder to ~1 at the wrist.
        let arm_t: Vec<f32> = table
            .region
            .iter()
            .zip(&table.t)
            .filter(|(r, _)| **r == Region::Arm)
            .map(|(_, t)| *t)
            .collect();
        assert!(arm_t.iter().cloned().fold(f32::MAX, f32::min) < 0.1);
        assert!(arm_t.iter().cloned().fold(f32::MIN, f32::max) > 0.9);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut slots = Vec::new();
        let mut seen = [false; NUM_MATERIALS];
        for _ in 0..40 {
            Outfit::sample(&mut rng).assign(&table, &mut slots);
            assert_eq!(slots.len(), model.num_vertices());
            for &s in &slots {
                seen[s as usize] = true;
            }
        }
        assert!(
            seen[SKIN as usize]
                && seen[TOP as usize]
                && seen[BOTTOM as usize]
                && seen[SHOE as usize]
                && seen[HAIR as usize]
        );
    }
}
