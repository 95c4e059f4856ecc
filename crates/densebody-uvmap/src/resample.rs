//! Re-sampling vertices from a position map.
//!
//! Every vertex becomes a fixed linear combination of texels ("taps"),
//! precomputed once per layout and resolution:
//! - each UV corner of the vertex is sampled bilinearly from the 4 texels
//!   around it, using only texels of the corner's own island (weights
//!   renormalised), so islands never blend;
//! - a corner with none of its 4 texels in its island takes the nearest
//!   texel of its island;
//! - a vertex averages its corners (seam copies averaged);
//! - a vertex none of whose corners found a texel (an island too small to
//!   own one at this resolution) averages its mesh neighbours, and as a last
//!   resort copies the nearest resolved vertex. So re-sampling never fails.

use crate::raster::{uv_to_pixel, RasterTable};
use densebody_body::UvLayout;

/// A sparse linear map texels -> items (CSR): item i = sum of weight * texel value
/// over `texel[offsets[i]..offsets[i+1]]`.
#[derive(Debug, Clone, Default)]
pub struct Taps {
    /// Item start offsets, len = items + 1.
    pub offsets: Vec<u32>,
    /// Texel (pixel) index per tap.
    pub texel: Vec<u32>,
    /// Weight per tap (the weights of one item sum to 1).
    pub weight: Vec<f32>,
}

impl Taps {
    /// Number of items (rows).
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// Whether there are no items.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The taps of item `i`.
    pub fn item(&self, i: usize) -> impl Iterator<Item = (u32, f32)> + '_ {
        let (a, b) = (self.offsets[i] as usize, self.offsets[i + 1] as usize);
        self.texel[a..b]
            .iter()
            .copied()
            .zip(self.weight[a..b].iter().copied())
    }

    fn push(&mut self, taps: &[(u32, f32)]) {
        if self.offsets.is_empty() {
            self.offsets.push(0);
        }
        for &(t, w) in taps {
            self.texel.push(t);
            self.weight.push(w);
        }
        self.offsets.push(self.texel.len() as u32);
    }

    /// Applies the taps to an HWC map with 3 channels.
    pub fn apply3(&self, map: &[f32]) -> Vec<[f32; 3]> {
        (0..self.len())
            .map(|i| {
                let mut acc = [0.0f32; 3];
                for (t, w) in self.item(i) {
                    let o = t as usize * 3;
                    acc[0] += w * map[o];
                    acc[1] += w * map[o + 1];
                    acc[2] += w * map[o + 2];
                }
                acc
            })
            .collect()
    }
}

/// How the vertices of a table were resolved (diagnostics).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ResampleStats {
    /// UV corners sampled bilinearly (>= 1 of their 4 texels in their island).
    pub bilinear_corners: usize,
    /// UV corners that took the nearest texel of their island.
    pub nearest_corners: usize,
    /// UV corners whose island owns no texel at all.
    pub unresolved_corners: usize,
    /// Vertices filled from their mesh neighbours.
    pub neighbour_vertices: usize,
    /// Vertices that copied the nearest resolved vertex (disconnected leftovers).
    pub copied_vertices: usize,
}

/// Sorts and merges duplicate texels.
pub(crate) fn merge(mut taps: Vec<(u32, f32)>) -> Vec<(u32, f32)> {
    taps.sort_by_key(|t| t.0);
    let mut out: Vec<(u32, f32)> = Vec::with_capacity(taps.len());
    for (t, w) in taps {
        match out.last_mut() {
            Some(last) if last.0 == t => last.1 += w,
            _ => out.push((t, w)),
        }
    }
    out
}

/// Bilinear taps at continuous pixel position `px`, restricted to `island`.
pub(crate) fn bilinear_taps(
    table: &RasterTable,
    px: [f32; 2],
    island: u16,
) -> Option<Vec<(u32, f32)>> {
    let r = table.resolution as i64;
    let (x0, y0) = (px[0].floor(), px[1].floor());
    let (fx, fy) = (px[0] - x0, px[1] - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let mut taps = Vec::with_capacity(4);
    let mut sum = 0.0f32;
    for (dy, wy) in [(0i64, 1.0 - fy), (1, fy)] {
        for (dx, wx) in [(0i64, 1.0 - fx), (1, fx)] {
            let (x, y) = (x0 + dx, y0 + dy);
            let w = wx * wy;
            if x < 0 || y < 0 || x >= r || y >= r || w <= 0.0 {
                continue;
            }
            let p = (y * r + x) as usize;
            if table.island[p] == island {
                taps.push((p as u32, w));
                sum += w;
            }
        }
    }
    if sum <= 1e-6 {
        return None;
    }
    for t in &mut taps {
        t.1 /= sum;
    }
    Some(taps)
}

/// The texel of `island` nearest to `px` (ring search), if the island owns any.
pub(crate) fn nearest_texel(table: &RasterTable, px: [f32; 2], island: u16) -> Option<u32> {
    let r = table.resolution as i64;
    let (cx, cy) = (px[0].round() as i64, px[1].round() as i64);
    let mut best: Option<(f32, u32)> = None;
    for rad in 0..(2 * r + 2) {
        // Any texel on ring `rad` is at least rad - 0.5 px away from px.
        if let Some((d, _)) = best {
            if (rad as f32 - 0.5).max(0.0).powi(2) > d {
                break;
            }
        }
        for y in (cy - rad)..=(cy + rad) {
            if y < 0 || y >= r {
                continue;
            }
            let step = if y == cy - rad || y == cy + rad {
                1
            } else {
                (2 * rad).max(1)
            };
            let mut x = cx - rad;
            while x <= cx + rad {
                if x >= 0 && x < r {
                    let p = (y * r + x) as usize;
                    if table.island[p] == island {
                        let d = (x as f32 - px[0]).powi(2) + (y as f32 - px[1]).powi(2);
                        if best.is_none_or(|(bd, _)| d < bd) {
                            best = Some((d, p as u32));
                        }
                    }
                }
                x += step;
            }
        }
    }
    best.map(|b| b.1)
}

/// Taps for a UV point in `island`: bilinear, else nearest texel of the island.
pub(crate) fn point_taps(
    table: &RasterTable,
    uv: [f32; 2],
    island: u16,
) -> (Option<Vec<(u32, f32)>>, bool) {
    let px = uv_to_pixel(uv, table.resolution);
    if let Some(t) = bilinear_taps(table, px, island) {
        return (Some(t), true);
    }
    (
        nearest_texel(table, px, island).map(|p| vec![(p, 1.0)]),
        false,
    )
}

/// Builds the per-vertex re-sampling taps of `table`.
///
/// `faces` are the mesh triangles, `template` the rest vertices (only used to
/// pick the nearest vertex for disconnected leftovers).
pub fn vertex_taps(
    table: &RasterTable,
    layout: &UvLayout,
    faces: &[[u32; 3]],
    template: &[[f32; 3]],
) -> (Taps, ResampleStats) {
    let nv = template.len();
    // Unique (uv index, island) corners per vertex.
    let mut corners: Vec<Vec<(u32, u16)>> = vec![Vec::new(); nv];
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); nv];
    for (f, tri) in faces.iter().enumerate() {
        let isl = layout.face_island[f];
        for k in 0..3 {
            let v = tri[k] as usize;
            let c = (layout.face_uvs[f][k], isl);
            if !corners[v].contains(&c) {
                corners[v].push(c);
            }
            for o in [tri[(k + 1) % 3], tri[(k + 2) % 3]] {
                if !neighbours[v].contains(&o) {
                    neighbours[v].push(o);
                }
            }
        }
    }
    let mut stats = ResampleStats::default();
    let mut per_vertex: Vec<Option<Vec<(u32, f32)>>> = Vec::with_capacity(nv);
    for cs in &corners {
        let mut acc = Vec::new();
        let mut n = 0usize;
        for &(uvi, isl) in cs {
            match point_taps(table, layout.coords[uvi as usize], isl) {
                (Some(t), bilinear) => {
                    if bilinear {
                        stats.bilinear_corners += 1;
                    } else {
                        stats.nearest_corners += 1;
                    }
                    n += 1;
                    acc.extend(t);
                }
                (None, _) => stats.unresolved_corners += 1,
            }
        }
        if n == 0 {
            per_vertex.push(None);
        } else {
            let s = 1.0 / n as f32;
            per_vertex.push(Some(merge(
                acc.into_iter().map(|(t, w)| (t, w * s)).collect(),
            )));
        }
    }
    // Unresolved vertices: average resolved neighbours, layer by layer (BFS order).
    loop {
        let pending: Vec<usize> = (0..nv).filter(|&v| per_vertex[v].is_none()).collect();
        let mut filled = Vec::new();
        for &v in &pending {
            let resolved: Vec<&Vec<(u32, f32)>> = neighbours[v]
                .iter()
                .filter_map(|&o| per_vertex[o as usize].as_ref())
                .collect();
            if resolved.is_empty() {
                continue;
            }
            let s = 1.0 / resolved.len() as f32;
            let acc: Vec<(u32, f32)> = resolved
                .iter()
                .flat_map(|t| t.iter().map(|&(p, w)| (p, w * s)))
                .collect();
            filled.push((v, merge(acc)));
        }
        if filled.is_empty() {
            break;
        }
        stats.neighbour_vertices += filled.len();
        for (v, t) in filled {
            per_vertex[v] = Some(t);
        }
    }
    // Leftovers (no faces, or a component without texels): nearest resolved vertex.
    let resolved: Vec<usize> = (0..nv).filter(|&v| per_vertex[v].is_some()).collect();
    for v in 0..nv {
        if per_vertex[v].is_some() {
            continue;
        }
        stats.copied_vertices += 1;
        let p = template[v];
        let near = resolved.iter().copied().min_by(|&a, &b| {
            let da: f32 = (0..3).map(|k| (template[a][k] - p[k]).powi(2)).sum();
            let db: f32 = (0..3).map(|k| (template[b][k] - p[k]).powi(2)).sum();
            da.total_cmp(&db)
        });
        // With no texel anywhere the map is empty: fall back to texel 0 (value 0).
        per_vertex[v] = Some(
            near.and_then(|n| per_vertex[n].clone())
                .unwrap_or_else(|| vec![(0, 1.0)]),
        );
    }
    let mut taps = Taps::default();
    taps.offsets.push(0);
    for t in per_vertex.into_iter().flatten() {
        taps.push(&t);
    }
    (taps, stats)
}
