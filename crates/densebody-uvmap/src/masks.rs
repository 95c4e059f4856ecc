//! Loss weight mask and per-part masks for the total-variation term.
//!
//! Parts are finer than the model's labels: head, hands and feet come from the
//! model's part labels; the rest of the body is split by the arg-max skinning
//! bone of the fitting rig (bone-name keywords, table in docs/uvmap.md), and
//! the side by the sign of the rest-pose x (the subject's left is +x).
//! Weight per support pixel = 1 / (support pixels of its part), times
//! (1 + joint_boost) if its rest surface point lies within `joint_radius` of a
//! joint of the fitting rig; normalised to mean 1 over the support.

use crate::error::{Result, UvMapError};
use crate::raster::RasterTable;
use densebody_body::BodyModel;

/// Names of the parts, index = part id in [`LossMasks::part`].
pub const PART_NAMES: [&str; 14] = [
    "torso",
    "head",
    "upper_arm_l",
    "upper_arm_r",
    "lower_arm_l",
    "lower_arm_r",
    "hand_l",
    "hand_r",
    "thigh_l",
    "thigh_r",
    "shin_l",
    "shin_r",
    "foot_l",
    "foot_r",
];

/// Part id of pixels outside the support.
pub const NO_PART: u8 = u8::MAX;

/// Options of the loss weight mask.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaskOptions {
    /// Surface points within this distance (metres, rest pose) of a joint get extra weight.
    pub joint_radius: f32,
    /// Extra weight near joints: weight * (1 + joint_boost).
    pub joint_boost: f32,
}

impl Default for MaskOptions {
    fn default() -> Self {
        MaskOptions {
            joint_radius: 0.08,
            joint_boost: 1.0,
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Group {
    Torso,
    Head,
    UpperArm,
    LowerArm,
    Hand,
    Thigh,
    Shin,
    Foot,
}

/// Classifies a bone or label name by keywords (lower-cased); None = no keyword.
fn classify(name: &str) -> Option<Group> {
    let n = name.to_lowercase();
    let has = |ks: &[&str]| ks.iter().any(|k| n.contains(k));
    if has(&[
        "hand",
        "wrist",
        "finger",
        "thumb",
        "metacarpal",
        "palm",
        "index",
        "pinky",
    ]) {
        Some(Group::Hand)
    } else if has(&["foot", "toe", "ankle"]) {
        Some(Group::Foot)
    } else if has(&["forearm", "lowerarm", "lower_arm", "elbow"]) {
        Some(Group::LowerArm)
    } else if has(&["arm"]) {
        Some(Group::UpperArm)
    } else if has(&["upleg", "upperleg", "upper_leg", "thigh"]) {
        Some(Group::Thigh)
    } else if has(&["leg", "shin", "calf", "knee"]) {
        Some(Group::Shin)
    } else if has(&["head", "neck", "jaw", "eye", "skull", "cavity"]) {
        Some(Group::Head)
    } else {
        None
    }
}

fn part_id(g: Group, left: bool) -> u8 {
    let side = if left { 0 } else { 1 };
    match g {
        Group::Torso => 0,
        Group::Head => 1,
        Group::UpperArm => 2 + side,
        Group::LowerArm => 4 + side,
        Group::Hand => 6 + side,
        Group::Thigh => 8 + side,
        Group::Shin => 10 + side,
        Group::Foot => 12 + side,
    }
}

/// The fitting rig: the rig named "body" if any, else `fit_rig`.
fn fit_rig(model: &BodyModel) -> Result<usize> {
    let r = model.rig_index("body").unwrap_or(model.fit_rig);
    if r >= model.rigs.len() {
        return Err(UvMapError::Param(format!(
            "model '{}' has no rig {r}",
            model.name
        )));
    }
    Ok(r)
}

/// Per-vertex part id (index into [`PART_NAMES`]).
pub fn vertex_parts(model: &BodyModel) -> Result<Vec<u8>> {
    let rig = &model.rigs[fit_rig(model)?];
    let m = rig.skin.influences;
    let nv = model.num_vertices();
    if rig.skin.joints.len() != nv * m {
        return Err(UvMapError::Param(format!(
            "rig '{}' has skin weights for {} vertices, model has {nv}",
            rig.name,
            rig.skin.joints.len() / m.max(1)
        )));
    }
    // Group per bone: its own keyword, else the nearest classified ancestor's, else torso.
    let mut bone_group = Vec::with_capacity(rig.joint_names.len());
    for (j, name) in rig.joint_names.iter().enumerate() {
        let g = classify(name)
            .or_else(|| rig.parents[j].and_then(|p| bone_group.get(p).copied().flatten()));
        bone_group.push(g);
    }
    let labels: Vec<Option<Group>> = model
        .part_names
        .iter()
        .map(|n| classify(n).filter(|g| matches!(g, Group::Head | Group::Hand | Group::Foot)))
        .collect();
    Ok((0..nv)
        .map(|v| {
            let label = model
                .vertex_part
                .get(v)
                .and_then(|&l| labels.get(l as usize).copied().flatten());
            // Weights are sorted descending: slot 0 is the arg-max bone.
            let bone = rig.skin.joints[v * m] as usize;
            let g = label
                .or_else(|| bone_group.get(bone).copied().flatten())
                .unwrap_or(Group::Torso);
            part_id(g, model.template[v][0] >= 0.0)
        })
        .collect())
}

/// Loss masks of one raster table (all arrays R * R, row-major like the maps).
#[derive(Debug, Clone)]
pub struct LossMasks {
    pub resolution: usize,
    /// Part names, index = part id.
    pub part_names: Vec<String>,
    /// Per pixel part id, [`NO_PART`] outside the support.
    pub part: Vec<u8>,
    /// Per pixel loss weight: 0 outside the support, mean 1 over the support.
    pub weight: Vec<f32>,
    /// 1 where the pixel and its right neighbour are support pixels of the same part.
    pub tv_right: Vec<f32>,
    /// 1 where the pixel and the pixel below are support pixels of the same part.
    pub tv_down: Vec<f32>,
    /// Support pixels per part.
    pub part_pixels: Vec<usize>,
}

impl LossMasks {
    /// Builds the masks for `table` (built from one of `model`'s layouts).
    pub fn new(model: &BodyModel, table: &RasterTable, opts: MaskOptions) -> Result<Self> {
        if table.num_vertices != model.num_vertices() {
            return Err(UvMapError::Size {
                what: format!("raster table '{}' vertices", table.layout_id),
                expected: model.num_vertices(),
                got: table.num_vertices,
            });
        }
        if !(opts.joint_radius >= 0.0 && opts.joint_boost >= 0.0) {
            return Err(UvMapError::Param(format!(
                "mask options {opts:?}: radius and boost must be >= 0"
            )));
        }
        let vparts = vertex_parts(model)?;
        let joints = &model.rigs[fit_rig(model)?].joint_template;
        let r = table.resolution;
        let n = r * r;
        let mut part = vec![NO_PART; n];
        let mut near_joint = vec![false; n];
        let rad2 = opts.joint_radius * opts.joint_radius;
        for ((&p, vs), b) in table
            .support
            .iter()
            .zip(&table.support_verts)
            .zip(&table.support_bary)
        {
            // The pixel's part: the corner with the largest barycentric.
            let k = (0..3).max_by(|&a, &c| b[a].total_cmp(&b[c])).unwrap_or(0);
            part[p as usize] = vparts[vs[k] as usize];
            let s = [0, 1, 2].map(|a| {
                (0..3)
                    .map(|c| b[c] * model.template[vs[c] as usize][a])
                    .sum::<f32>()
            });
            near_joint[p as usize] = joints
                .iter()
                .any(|j| (0..3).map(|a| (j[a] - s[a]).powi(2)).sum::<f32>() <= rad2);
        }
        let mut part_pixels = vec![0usize; PART_NAMES.len()];
        for &p in &part {
            if p != NO_PART {
                part_pixels[p as usize] += 1;
            }
        }
        let mut weight = vec![0.0f32; n];
        let mut sum = 0.0f64;
        for &p in &table.support {
            let p = p as usize;
            let w = (1.0 / part_pixels[part[p] as usize] as f64)
                * if near_joint[p] {
                    1.0 + opts.joint_boost as f64
                } else {
                    1.0
                };
            weight[p] = w as f32;
            sum += w;
        }
        if !table.support.is_empty() {
            let scale = table.support.len() as f64 / sum;
            for &p in &table.support {
                weight[p as usize] = (weight[p as usize] as f64 * scale) as f32;
            }
        }
        let mut tv_right = vec![0.0f32; n];
        let mut tv_down = vec![0.0f32; n];
        for y in 0..r {
            for x in 0..r {
                let p = y * r + x;
                if part[p] == NO_PART {
                    continue;
                }
                if x + 1 < r && part[p + 1] == part[p] {
                    tv_right[p] = 1.0;
                }
                if y + 1 < r && part[p + r] == part[p] {
                    tv_down[p] = 1.0;
                }
            }
        }
        Ok(LossMasks {
            resolution: r,
            part_names: PART_NAMES.iter().map(|s| s.to_string()).collect(),
            part,
            weight,
            tv_right,
            tv_down,
            part_pixels,
        })
    }

    /// 1 on the support pixels of part `id`, 0 elsewhere (R * R).
    pub fn part_mask(&self, id: u8) -> Vec<f32> {
        self.part
            .iter()
            .map(|&p| if p == id { 1.0 } else { 0.0 })
            .collect()
    }
}

impl LossMasks {
    /// The masks as safetensors, for trainers outside this workspace
    /// (`densebody uvmap masks`, tools/train/gpu, docs/training.md): `weight`,
    /// `tv_right`, `tv_down` (f32) and `part` (u8), each `[R, R]` row-major, with
    /// metadata naming the layout, the body model and the options they were made with.
    pub fn to_safetensors(
        &self,
        layout_id: &str,
        body_model: &str,
        opts: MaskOptions,
    ) -> Result<Vec<u8>> {
        use safetensors::tensor::{Dtype, TensorView};
        let r = self.resolution;
        let f32_bytes = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let tensors: Vec<(&str, Dtype, Vec<u8>)> = vec![
            ("weight", Dtype::F32, f32_bytes(&self.weight)),
            ("tv_right", Dtype::F32, f32_bytes(&self.tv_right)),
            ("tv_down", Dtype::F32, f32_bytes(&self.tv_down)),
            ("part", Dtype::U8, self.part.clone()),
        ];
        let encode = |e: safetensors::SafeTensorError| {
            UvMapError::Encode(format!(
                "loss masks of layout '{layout_id}' as safetensors: {e}"
            ))
        };
        let views = tensors
            .iter()
            .map(|(name, dtype, bytes)| {
                TensorView::new(*dtype, vec![r, r], bytes).map(|v| (name.to_string(), v))
            })
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(encode)?;
        let meta = std::collections::HashMap::from([
            ("uv_layout".to_string(), layout_id.to_string()),
            ("body_model".to_string(), body_model.to_string()),
            ("resolution".to_string(), r.to_string()),
            ("joint_boost".to_string(), opts.joint_boost.to_string()),
            ("joint_radius".to_string(), opts.joint_radius.to_string()),
            ("part_names".to_string(), self.part_names.join(",")),
            (
                "layout".to_string(),
                "row-major [R, R]; part 255 = outside the UV support".to_string(),
            ),
        ]);
        safetensors::serialize(views, Some(meta)).map_err(encode)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bone_keywords() {
        let cases = [
            ("upperarm01.L", Some(Group::UpperArm)),
            ("LeftArm", Some(Group::UpperArm)),
            ("LeftForeArm", Some(Group::LowerArm)),
            ("lowerarm02.R", Some(Group::LowerArm)),
            ("wrist.L", Some(Group::Hand)),
            ("LeftUpLeg", Some(Group::Thigh)),
            ("upperleg01.R", Some(Group::Thigh)),
            ("lowerleg01.L", Some(Group::Shin)),
            ("LeftLeg", Some(Group::Shin)),
            ("foot.L", Some(Group::Foot)),
            ("neck01", Some(Group::Head)),
            ("spine03", None),
            ("clavicle.L", None),
        ];
        for (name, g) in cases {
            assert!(classify(name) == g, "{name}");
        }
        assert_eq!(part_id(Group::Shin, false), 11);
        assert_eq!(PART_NAMES[part_id(Group::Hand, true) as usize], "hand_l");
    }
}
