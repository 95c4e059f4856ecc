//! Greedy bitmap packing of UV islands: each island's footprint (its pixels
//! dilated by half the gap) is rasterised at the target resolution, and islands
//! are placed largest first at the first free position (top row first, then
//! left), trying both orientations. Small islands thus nest in the gaps of
//! large ones, which bounding-box shelves cannot do.

use crate::raster::RasterTable;
use densebody_body::UvLayout;

/// One island to pack, in local UV units (v up, bounding box from 0).
pub(crate) struct PackIsland {
    /// (old uv index, local uv at global scale 1).
    pub local: Vec<(u32, [f32; 2])>,
    /// Triangles as indices into `local`.
    pub tris: Vec<[u32; 3]>,
    /// Local bounding-box size at global scale 1.
    pub size: [f32; 2],
}

/// Where an island went: orientation and pixel shift of its temp-grid coordinates.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Placement {
    pub turned: bool,
    pub shift: [f32; 2],
}

struct Footprint {
    w: usize,
    h: usize,
    rows: Vec<Vec<u64>>,
    /// Cropped cell (0, 0) is temp cell `crop`.
    crop: [usize; 2],
}

/// Continuous pixel coordinates (x right, y down) of a local uv in the temp grid.
pub(crate) fn temp_px(
    isl: &PackIsland,
    uv: [f32; 2],
    g: f32,
    turned: bool,
    resolution: usize,
    margin: f32,
) -> [f32; 2] {
    let r = resolution as f32;
    let (a, b) = (uv[0] * g, uv[1] * g);
    // A +90 degree turn: (a, b) -> (height - b, a); keeps the winding.
    let (a, b, h) = if turned {
        (isl.size[1] * g - b, a, isl.size[0] * g)
    } else {
        (a, b, isl.size[1] * g)
    };
    [a * r + margin, (h - b) * r + margin]
}

/// Temp-grid margin (pixels) around an island's footprint.
pub(crate) fn margin(half_gap: f32) -> f32 {
    half_gap.ceil() + 1.0
}

fn footprint(
    isl: &PackIsland,
    g: f32,
    turned: bool,
    resolution: usize,
    half_gap: f32,
) -> Option<Footprint> {
    let margin = margin(half_gap);
    let r = resolution as f32;
    let extent = isl.size[0].max(isl.size[1]) * g * r;
    let s = (extent + 2.0 * margin).ceil() as usize + 2;
    if s > 4 * resolution + 64 {
        return None;
    }
    let coords: Vec<[f32; 2]> = isl
        .local
        .iter()
        .map(|&(_, uv)| {
            let p = temp_px(isl, uv, g, turned, resolution, margin);
            [(p[0] + 0.5) / s as f32, 1.0 - (p[1] + 0.5) / s as f32]
        })
        .collect();
    let layout = UvLayout {
        id: "pack".into(),
        coords,
        face_uvs: isl.tris.clone(),
        face_island: vec![0; isl.tris.len()],
        num_islands: 1,
    };
    let table = RasterTable::build(
        &layout,
        &vec![[0, 0, 0]; isl.tris.len()],
        1,
        s,
        half_gap.min(16.0),
    )
    .ok()?;
    let (mut c0, mut c1, mut r0, mut r1) = (usize::MAX, 0, usize::MAX, 0);
    for &p in &table.support {
        let (y, x) = (p as usize / s, p as usize % s);
        c0 = c0.min(x);
        c1 = c1.max(x);
        r0 = r0.min(y);
        r1 = r1.max(y);
    }
    if c0 == usize::MAX {
        return None;
    }
    let (w, h) = (c1 - c0 + 1, r1 - r0 + 1);
    let words = w.div_ceil(64);
    let mut rows = vec![vec![0u64; words]; h];
    for &p in &table.support {
        let (y, x) = (p as usize / s - r0, p as usize % s - c0);
        rows[y][x / 64] |= 1 << (x % 64);
    }
    Some(Footprint {
        w,
        h,
        rows,
        crop: [c0, r0],
    })
}

struct Grid {
    r: usize,
    rows: Vec<Vec<u64>>,
}

impl Grid {
    fn new(r: usize) -> Self {
        Grid {
            r,
            rows: vec![vec![0u64; r.div_ceil(64) + 2]; r],
        }
    }

    fn fits(&self, f: &Footprint, ox: usize, oy: usize) -> bool {
        let (base, s) = (ox / 64, ox % 64);
        for (fr, occ) in f.rows.iter().zip(&self.rows[oy..]) {
            for (i, &w) in fr.iter().enumerate() {
                if w == 0 {
                    continue;
                }
                let lo = w << s;
                let hi = if s == 0 { 0 } else { w >> (64 - s) };
                if occ[base + i] & lo != 0 || occ[base + i + 1] & hi != 0 {
                    return false;
                }
            }
        }
        true
    }

    fn put(&mut self, f: &Footprint, ox: usize, oy: usize) {
        let (base, s) = (ox / 64, ox % 64);
        for (fr, occ) in f.rows.iter().zip(&mut self.rows[oy..]) {
            for (i, &w) in fr.iter().enumerate() {
                occ[base + i] |= w << s;
                if s != 0 {
                    occ[base + i + 1] |= w >> (64 - s);
                }
            }
        }
    }

    fn first_fit(&self, f: &Footprint) -> Option<(usize, usize)> {
        if f.w > self.r || f.h > self.r {
            return None;
        }
        (0..=self.r - f.h).find_map(|oy| {
            (0..=self.r - f.w)
                .find(|&ox| self.fits(f, ox, oy))
                .map(|ox| (ox, oy))
        })
    }
}

/// Packs all islands, island k at scale `scales[k]` (order = packing order);
/// None if one does not fit.
pub(crate) fn pack_at(
    islands: &[&PackIsland],
    scales: &[f32],
    resolution: usize,
    gap_px: f32,
) -> Option<Vec<Placement>> {
    let half_gap = 0.5 * gap_px;
    let mut grid = Grid::new(resolution);
    let mut out = Vec::with_capacity(islands.len());
    for (isl, &g) in islands.iter().zip(scales) {
        let mut best: Option<((usize, usize), bool, Footprint)> = None;
        for turned in [false, true] {
            let Some(f) = footprint(isl, g, turned, resolution, half_gap) else {
                continue;
            };
            if let Some((ox, oy)) = grid.first_fit(&f) {
                if best.as_ref().is_none_or(|b| (oy, ox) < (b.0 .1, b.0 .0)) {
                    best = Some(((ox, oy), turned, f));
                }
            }
        }
        let ((ox, oy), turned, f) = best?;
        grid.put(&f, ox, oy);
        out.push(Placement {
            turned,
            shift: [ox as f32 - f.crop[0] as f32, oy as f32 - f.crop[1] as f32],
        });
    }
    Some(out)
}
