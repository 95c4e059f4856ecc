//! Choice of UV layout: the model's native layout, or a deterministic repack
//! that gives the body more of the square than the head and hands.
//!
//! The repack keeps the topology (same faces, islands) and each island's shape
//! (uniform scale, optional 90 degree turn); it rescales every island so that
//! its UV area is proportional to `weight * surface area`, then shelf-packs the
//! island bounding boxes into the unit square with a gap, at the largest global
//! scale that fits (bisection).

use crate::error::{Result, UvMapError};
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

/// Island weights of the repack: relative texel density per surface area.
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
            head: 0.35,
            hand: 0.35,
            foot: 0.6,
        }
    }
}

/// Gap between packed islands, in pixels of the target resolution: two border
/// rings (docs/uvmap.md) plus a pixel.
pub const REPACK_GAP_PX: f32 = 5.0;

/// Returns the layout for `model`.
pub fn layout_for(model: &BodyModel, layout: Layout) -> Result<UvLayout> {
    let native = model.uv.as_ref().ok_or_else(|| UvMapError::NoUvLayout(model.name.clone()))?;
    match layout {
        Layout::Native => Ok(native.clone()),
        Layout::Repacked { resolution } => repack(model, native, resolution, RepackWeights::default()),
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
    let label = counts.into_iter().max_by_key(|&(l, c)| (c, std::cmp::Reverse(l))).map(|x| x.0);
    let name = label.and_then(|l| model.part_names.get(l as usize)).map(|s| s.to_lowercase()).unwrap_or_default();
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

struct Island {
    /// (old uv index) of the corners in this island, deduplicated.
    uvs: Vec<u32>,
    min: [f32; 2],
    size: [f32; 2],
    /// Relative scale k_i (before the global scale).
    k: f32,
    /// Turned by 90 degrees (packed landscape).
    turned: bool,
}

/// Shelf-packs rectangles (w, h) into width 1; returns origins or None if the
/// height exceeds 1. Input order is the packing order.
fn shelf_pack(rects: &[[f32; 2]], gap: f32) -> Option<Vec<[f32; 2]>> {
    let mut out = Vec::with_capacity(rects.len());
    let (mut x, mut y, mut shelf_h) = (gap, gap, 0.0f32);
    for r in rects {
        if r[0] + 2.0 * gap > 1.0 {
            return None;
        }
        if x + r[0] + gap > 1.0 {
            y += shelf_h + gap;
            x = gap;
            shelf_h = 0.0;
        }
        out.push([x, y]);
        x += r[0] + gap;
        shelf_h = shelf_h.max(r[1]);
    }
    (y + shelf_h + gap <= 1.0).then_some(out)
}

/// Body-weighted repack of `native` for maps of `resolution` (see module docs).
pub fn repack(model: &BodyModel, native: &UvLayout, resolution: usize, weights: RepackWeights) -> Result<UvLayout> {
    crate::raster::check_layout(native, &model.faces, model.num_vertices(), &model.name)?;
    if resolution < 16 {
        return Err(UvMapError::Param(format!("repack resolution {resolution} < 16")));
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
        let c = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
        area3[i] += 0.5 * (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        let t = native.face_uvs[f].map(|c| native.coords[c as usize]);
        area_uv[i] += 0.5 * (((t[1][0] - t[0][0]) * (t[2][1] - t[0][1]) - (t[2][0] - t[0][0]) * (t[1][1] - t[0][1])) as f64).abs();
    }
    let mut islands: Vec<Island> = Vec::new();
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
        let k = if uvs.is_empty() || area_uv[i] <= 0.0 { 1.0 } else { (w * area3[i] / area_uv[i]).sqrt() as f32 };
        let size = if uvs.is_empty() { [0.0, 0.0] } else { [max[0] - min[0], max[1] - min[1]] };
        islands.push(Island {
            uvs,
            min,
            size,
            k,
            turned: size[1] > size[0],
        });
    }
    // Largest (scaled) height first: the classic shelf order.
    let mut order: Vec<usize> = (0..ni).filter(|&i| !islands[i].uvs.is_empty()).collect();
    let dims = |isl: &Island| if isl.turned { [isl.size[1] * isl.k, isl.size[0] * isl.k] } else { [isl.size[0] * isl.k, isl.size[1] * isl.k] };
    order.sort_by(|&a, &b| dims(&islands[b])[1].total_cmp(&dims(&islands[a])[1]).then(a.cmp(&b)));
    let gap = REPACK_GAP_PX / resolution as f32;
    let rects_at = |g: f32| order.iter().map(|&i| dims(&islands[i]).map(|d| d * g)).collect::<Vec<_>>();
    let (mut lo, mut hi) = (0.0f32, 1.0f32);
    while shelf_pack(&rects_at(hi), gap).is_some() {
        hi *= 2.0;
        if hi > 1e6 {
            return Err(UvMapError::Param("repack: islands have no extent".into()));
        }
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if shelf_pack(&rects_at(mid), gap).is_some() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let g = lo;
    let origins = shelf_pack(&rects_at(g), gap).ok_or_else(|| UvMapError::Param("repack: islands do not fit".into()))?;
    // New coords per (old uv index, island): an old index shared by two islands is split.
    let mut coords = Vec::new();
    let mut remap: HashMap<(u32, u16), u32> = HashMap::new();
    for (slot, &i) in order.iter().enumerate() {
        let isl = &islands[i];
        let s = isl.k * g;
        let o = origins[slot];
        for &c in &isl.uvs {
            let p = native.coords[c as usize];
            let (a, b) = ((p[0] - isl.min[0]) * s, (p[1] - isl.min[1]) * s);
            // A turn by +90 degrees: (a, b) -> (h - b, a) keeps the orientation.
            let (a, b) = if isl.turned { (isl.size[1] * s - b, a) } else { (a, b) };
            // Shelves run top-down from v = 1.
            remap.insert((c, i as u16), coords.len() as u32);
            coords.push([o[0] + a, 1.0 - o[1] - dims(isl)[1] * g + b]);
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
