//! Choice of UV layout: the model's native layout, or a deterministic repack
//! that gives the body more of the square than the head and hands.
//!
//! The repack keeps the topology (same faces, islands) and each island's shape
//! (uniform scale, optional 90 degree turn); it rescales every island so that
//! its UV area is proportional to `weight * surface area`, then packs the island
//! footprints greedily into the unit square with a gap (crate::pack), at the
//! largest global scale that fits (bisection).

use crate::error::{Result, UvMapError};
use crate::pack::{pack_at, temp_px, PackIsland};
use densebody_body::{BodyModel, UvLayout};
use std::collections::HashMap;

/// Which UV layout to use for a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// The model's own layout.
    Native,
    /// Body-weighted repack for maps of `resolution` (sets the gap between islands).
    Repacked { resolution: usize },
}

/// The layout densebody's maps use (chosen by `densebody uvmap error`; docs/uvmap.md).
pub const DEFAULT_LAYOUT: Layout = Layout::Native;

/// Island weights of the repack: relative UV area per surface area. The
/// default measured best of a small grid (docs/uvmap.md); the largest island
/// keeps its scale and the others then grow into the space left, so the
/// weights only rank the smaller islands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RepackWeights {
    /// Torso, arms, legs (and any unclassified island).
    pub body: f32,
    /// Head and cavities.
    pub head: f32,
    /// Hands.
    pub hand: f32,
    /// Feet.
    pub foot: f32,
}

impl Default for RepackWeights {
    fn default() -> Self {
        RepackWeights {
            body: 1.0,
            head: 1.0,
            hand: 0.5,
            foot: 0.6,
        }
    }
}

/// Gap between packed islands, in pixels of the target resolution: two border
/// rings (docs/uvmap.md) plus a pixel.
pub const REPACK_GAP_PX: f32 = 5.0;

/// Returns the layout for `model`.
pub fn layout_for(model: &BodyModel, layout: Layout) -> Result<UvLayout> {
    let native = model
        .uv
        .as_ref()
        .ok_or_else(|| UvMapError::NoUvLayout(model.name.clone()))?;
    match layout {
        Layout::Native => Ok(native.clone()),
        Layout::Repacked { resolution } => {
            repack(model, native, resolution, RepackWeights::default())
        }
    }
}

/// Classifies an island by the part labels of its vertices (majority).
fn island_weight(model: &BodyModel, verts: &[u32], w: &RepackWeights) -> f32 {
    let mut counts: HashMap<u8, usize> = HashMap::new();
    for &v in verts {
        if let Some(&p) = model.vertex_part.get(v as usize) {
            *counts.entry(p).or_default() += 1;
        }
    }
    let label = counts
        .into_iter()
        .max_by_key(|&(l, c)| (c, std::cmp::Reverse(l)))
        .map(|x| x.0);
    let name = label
        .and_then(|l| model.part_names.get(l as usize))
        .map(|s| s.to_lowercase())
        .unwrap_or_default();
    if name.contains("head") || name.contains("cavity") {
        w.head
    } else if name.contains("hand") {
        w.hand
    } else if name.contains("foot") {
        w.foot
    } else {
        w.body
    }
}

/// Body-weighted repack of `native` for maps of `resolution` (see module docs).
pub fn repack(
    model: &BodyModel,
    native: &UvLayout,
    resolution: usize,
    weights: RepackWeights,
) -> Result<UvLayout> {
    crate::raster::check_layout(native, &model.faces, model.num_vertices(), &model.name)?;
    if resolution < 16 {
        return Err(UvMapError::Param(format!(
            "repack resolution {resolution} < 16"
        )));
    }
    let ni = native.num_islands;
    let mut uv_sets: Vec<Vec<u32>> = vec![Vec::new(); ni];
    let mut vert_sets: Vec<Vec<u32>> = vec![Vec::new(); ni];
    let mut area3 = vec![0.0f64; ni];
    let mut area_uv = vec![0.0f64; ni];
    for (f, tri) in model.faces.iter().enumerate() {
        let i = native.face_island[f] as usize;
        uv_sets[i].extend(native.face_uvs[f]);
        vert_sets[i].extend(tri);
        let p = tri.map(|v| model.template[v as usize]);
        let e1 = [0, 1, 2].map(|k| (p[1][k] - p[0][k]) as f64);
        let e2 = [0, 1, 2].map(|k| (p[2][k] - p[0][k]) as f64);
        let c = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        area3[i] += 0.5 * (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        let t = native.face_uvs[f].map(|c| native.coords[c as usize]);
        area_uv[i] += 0.5
            * (((t[1][0] - t[0][0]) * (t[2][1] - t[0][1])
                - (t[2][0] - t[0][0]) * (t[1][1] - t[0][1])) as f64)
                .abs();
    }
    let mut islands: Vec<PackIsland> = Vec::new();
    let mut local_index: HashMap<(u32, u16), u32> = HashMap::new();
    for i in 0..ni {
        let mut uvs = std::mem::take(&mut uv_sets[i]);
        uvs.sort_unstable();
        uvs.dedup();
        let (mut min, mut max) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for &c in &uvs {
            let p = native.coords[c as usize];
            for k in 0..2 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
            }
        }
        let w = island_weight(model, &vert_sets[i], &weights) as f64;
        let k = if uvs.is_empty() || area_uv[i] <= 0.0 {
            1.0
        } else {
            (w * area3[i] / area_uv[i]).sqrt() as f32
        };
        let local: Vec<(u32, [f32; 2])> = uvs
            .iter()
            .enumerate()
            .map(|(j, &c)| {
                local_index.insert((c, i as u16), j as u32);
                let p = native.coords[c as usize];
                (c, [(p[0] - min[0]) * k, (p[1] - min[1]) * k])
            })
            .collect();
        let size = if uvs.is_empty() {
            [0.0, 0.0]
        } else {
            [(max[0] - min[0]) * k, (max[1] - min[1]) * k]
        };
        islands.push(PackIsland {
            local,
            tris: Vec::new(),
            size,
        });
    }
    for (t, &i) in native.face_uvs.iter().zip(&native.face_island) {
        islands[i as usize]
            .tris
            .push(t.map(|c| local_index[&(c, i)]));
    }
    // Largest (scaled) area first.
    let mut order: Vec<usize> = (0..ni).filter(|&i| !islands[i].local.is_empty()).collect();
    let area = |i: usize| islands[i].size[0] * islands[i].size[1];
    order.sort_by(|&a, &b| area(b).total_cmp(&area(a)).then(a.cmp(&b)));
    let ordered: Vec<&PackIsland> = order.iter().map(|&i| &islands[i]).collect();
    let r = resolution as f32;
    let biggest = ordered
        .iter()
        .map(|isl| isl.size[0].max(isl.size[1]))
        .fold(0.0f32, f32::max);
    if biggest <= 0.0 {
        return Err(UvMapError::Param(format!(
            "repack of '{}': islands have no extent",
            native.id
        )));
    }
    // Bisection on the global scale: the largest that still packs. Then the
    // largest island keeps its scale and the others grow into the space left.
    let n = ordered.len();
    let uniform = |g: f32| vec![g; n];
    let (mut lo, mut hi) = (0.0f32, (1.0 - 2.0 * REPACK_GAP_PX / r) / biggest);
    let mut best =
        pack_at(&ordered, &uniform(hi), resolution, REPACK_GAP_PX).map(|p| (uniform(hi), p));
    if best.is_none() {
        for _ in 0..14 {
            let mid = 0.5 * (lo + hi);
            match pack_at(&ordered, &uniform(mid), resolution, REPACK_GAP_PX) {
                Some(p) => {
                    lo = mid;
                    best = Some((uniform(mid), p));
                }
                None => hi = mid,
            }
        }
    }
    let (scales, placements) = best.ok_or_else(|| {
        UvMapError::Param(format!(
            "repack of '{}': islands do not fit at {resolution}^2",
            native.id
        ))
    })?;
    let g = scales[0];
    let grown = |h: f32| {
        (0..n)
            .map(|k| if k == 0 { g } else { g * h })
            .collect::<Vec<f32>>()
    };
    let (mut lo, mut hi) = (1.0f32, 4.0f32);
    let mut best = (scales, placements);
    for _ in 0..10 {
        let mid = 0.5 * (lo + hi);
        match pack_at(&ordered, &grown(mid), resolution, REPACK_GAP_PX) {
            Some(p) => {
                lo = mid;
                best = (grown(mid), p);
            }
            None => hi = mid,
        }
    }
    let (scales, placements) = best;
    let margin = crate::pack::margin(0.5 * REPACK_GAP_PX);
    // New coords per (old uv index, island): an old index shared by two islands is split.
    let mut coords = Vec::new();
    let mut remap: HashMap<(u32, u16), u32> = HashMap::new();
    for ((&i, pl), &g) in order.iter().zip(&placements).zip(&scales) {
        let isl = &islands[i];
        for &(c, uv) in &isl.local {
            let p = temp_px(isl, uv, g, pl.turned, resolution, margin);
            let (x, y) = (p[0] + pl.shift[0], p[1] + pl.shift[1]);
            remap.insert((c, i as u16), coords.len() as u32);
            coords.push([
                ((x + 0.5) / r).clamp(0.0, 1.0),
                (1.0 - (y + 0.5) / r).clamp(0.0, 1.0),
            ]);
        }
    }
    let face_uvs = native
        .face_uvs
        .iter()
        .zip(&native.face_island)
        .map(|(t, &i)| t.map(|c| remap[&(c, i)]))
        .collect();
    Ok(UvLayout {
        id: format!("{}-repack{}", native.id, resolution),
        coords,
        face_uvs,
        face_island: native.face_island.clone(),
        num_islands: ni,
    })
}
