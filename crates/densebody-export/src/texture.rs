//! `--texture`: the photo projected onto the fitted body, baked into the model's UV
//! layout. Texels whose surface point faces the camera and is not hidden (z-buffer)
//! take the photo's colour there; the others take the colour of their left/right
//! mirror point when that one is visible; what is still empty is filled by
//! push-pull (a smooth fill from the nearest known texels, also past island edges
//! so mip-maps do not bleed background).

use crate::error::{ExportError, Result};
use densebody_body::BodyModel;
use image::{Rgb, RgbImage};

/// Where the fitted body lies in the photo.
pub struct TextureSource<'a> {
    pub photo: &'a RgbImage,
    /// Per model vertex of the posed, fitted mesh: photo pixels x (right), y (down),
    /// and depth (any units, larger = farther from the camera).
    pub vertex_image: &'a [[f32; 3]],
}

/// How the texels of a bake were filled.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BakeStats {
    pub from_photo: usize,
    pub from_mirror: usize,
    pub filled: usize,
}

struct ZBuffer {
    w: usize,
    h: usize,
    scale: f32,
    depth: Vec<f32>,
}

fn edge(a: [f32; 2], b: [f32; 2], p: [f32; 2]) -> f32 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

/// Calls `f(x, y, barycentrics)` for every pixel centre inside triangle `t`.
fn raster(t: [[f32; 2]; 3], w: usize, h: usize, mut f: impl FnMut(usize, usize, [f32; 3])) {
    let area = edge(t[0], t[1], t[2]);
    if area.abs() < 1e-12 {
        return;
    }
    let lo = |k: usize| {
        t.iter()
            .map(|p| p[k])
            .fold(f32::INFINITY, f32::min)
            .floor()
            .max(0.0) as usize
    };
    let hi = |k: usize, n: usize| {
        (t.iter()
            .map(|p| p[k])
            .fold(f32::NEG_INFINITY, f32::max)
            .ceil()
            .max(0.0) as usize)
            .min(n)
    };
    for y in lo(1)..hi(1, h) {
        for x in lo(0)..hi(0, w) {
            let p = [x as f32 + 0.5, y as f32 + 0.5];
            let b = [
                edge(t[1], t[2], p) / area,
                edge(t[2], t[0], p) / area,
                edge(t[0], t[1], p) / area,
            ];
            if b.iter().all(|&v| v >= -1e-4) {
                f(x, y, b);
            }
        }
    }
}

impl ZBuffer {
    fn new(model: &BodyModel, img: &[[f32; 3]], w: u32, h: u32) -> ZBuffer {
        // At most ~1024 px on the long side: plenty for visibility.
        let scale = (1024.0 / w.max(h) as f32).min(1.0);
        let (w, h) = (
            ((w as f32) * scale).ceil() as usize,
            ((h as f32) * scale).ceil() as usize,
        );
        let mut depth = vec![f32::INFINITY; w * h];
        for f in &model.faces {
            let t = f.map(|v| [img[v as usize][0] * scale, img[v as usize][1] * scale]);
            let d = f.map(|v| img[v as usize][2]);
            raster(t, w, h, |x, y, b| {
                let z = b[0] * d[0] + b[1] * d[1] + b[2] * d[2];
                let cell = &mut depth[y * w + x];
                if z < *cell {
                    *cell = z;
                }
            });
        }
        ZBuffer { w, h, scale, depth }
    }

    fn visible(&self, p: [f32; 2], z: f32, eps: f32) -> bool {
        let (x, y) = (p[0] * self.scale, p[1] * self.scale);
        if x < 0.0 || y < 0.0 || x >= self.w as f32 || y >= self.h as f32 {
            return false;
        }
        z <= self.depth[y as usize * self.w + x as usize] + eps
    }
}

fn bilinear(img: &RgbImage, x: f32, y: f32) -> [f32; 3] {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let (fx, fy) = (x - 0.5, y - 0.5);
    let (x0, y0) = (fx.floor() as i64, fy.floor() as i64);
    let (ax, ay) = (fx - x0 as f32, fy - y0 as f32);
    let px = |x: i64, y: i64| {
        img.get_pixel(x.clamp(0, w - 1) as u32, y.clamp(0, h - 1) as u32)
            .0
            .map(f32::from)
    };
    let (a, b, c, d) = (
        px(x0, y0),
        px(x0 + 1, y0),
        px(x0, y0 + 1),
        px(x0 + 1, y0 + 1),
    );
    [0, 1, 2].map(|k| {
        (a[k] * (1.0 - ax) + b[k] * ax) * (1.0 - ay) + (c[k] * (1.0 - ax) + d[k] * ax) * ay
    })
}

/// Push-pull fill of the texels with weight 0.
fn push_pull(col: &mut [[f32; 3]], wt: &mut [f32], size: usize) {
    if size <= 1 {
        return;
    }
    let half = size.div_ceil(2);
    let mut c2 = vec![[0f32; 3]; half * half];
    let mut w2 = vec![0f32; half * half];
    for y in 0..size {
        for x in 0..size {
            let i = y * size + x;
            if wt[i] > 0.0 {
                let j = (y / 2) * half + x / 2;
                for k in 0..3 {
                    c2[j][k] += col[i][k] * wt[i];
                }
                w2[j] += wt[i];
            }
        }
    }
    for (c, w) in c2.iter_mut().zip(&w2) {
        if *w > 0.0 {
            *c = c.map(|v| v / w);
        }
    }
    let w2: Vec<f32> = w2
        .iter()
        .map(|&w| if w > 0.0 { 1.0 } else { 0.0 })
        .collect();
    let mut w2 = w2;
    if w2.contains(&0.0) && w2.iter().any(|&w| w > 0.0) {
        push_pull(&mut c2, &mut w2, half);
    }
    for y in 0..size {
        for x in 0..size {
            let i = y * size + x;
            if wt[i] == 0.0 {
                col[i] = c2[(y / 2) * half + x / 2];
            }
        }
    }
}

/// Bakes the photo into a `size` x `size` texture in `model`'s UV layout (glTF
/// orientation: row 0 is v = 1 in OBJ terms).
pub fn bake_texture(model: &BodyModel, src: &TextureSource<'_>, size: u32) -> Result<RgbImage> {
    bake_texture_stats(model, src, size).map(|(img, _)| img)
}

/// [`bake_texture`] with fill statistics.
pub fn bake_texture_stats(
    model: &BodyModel,
    src: &TextureSource<'_>,
    size: u32,
) -> Result<(RgbImage, BakeStats)> {
    let uv = model.uv.as_ref().ok_or_else(|| {
        ExportError::Param(format!(
            "body model '{}' has no UV layout: cannot bake a texture",
            model.name
        ))
    })?;
    let img = src.vertex_image;
    if img.len() != model.num_vertices() {
        return Err(ExportError::Param(format!(
            "{} vertex image positions given, the model has {} vertices",
            img.len(),
            model.num_vertices()
        )));
    }
    if img.iter().flatten().any(|x| !x.is_finite()) {
        return Err(ExportError::Param(
            "vertex image positions contain NaN or inf".into(),
        ));
    }
    if !(16..=8192).contains(&size) || src.photo.width() == 0 || src.photo.height() == 0 {
        return Err(ExportError::Param(format!(
            "texture size {size} must be 16..8192 and the photo non-empty"
        )));
    }
    let zb = ZBuffer::new(model, img, src.photo.width(), src.photo.height());
    let (zmin, zmax) = img
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| {
            (a.min(p[2]), b.max(p[2]))
        });
    let eps = 0.01 * (zmax - zmin).max(1e-6);
    let area = |t: [u32; 3]| {
        let p = t.map(|v| [img[v as usize][0], img[v as usize][1]]);
        edge(p[0], p[1], p[2])
    };
    // Which winding faces the camera: the one most visible area has.
    let mut votes = [0f64; 2];
    for f in &model.faces {
        let a = area(*f);
        let c = [0, 1, 2].map(|k| f.iter().map(|&v| img[v as usize][k]).sum::<f32>() / 3.0);
        if zb.visible([c[0], c[1]], c[2], eps) {
            votes[(a > 0.0) as usize] += a.abs() as f64;
        }
    }
    let front_positive = votes[1] >= votes[0];
    let faces_camera = |a: f32| if front_positive { a > 0.0 } else { a < 0.0 };
    let n = size as usize;
    let mut col = vec![[0f32; 3]; n * n];
    let mut wt = vec![0f32; n * n];
    let mut stats = BakeStats::default();
    for (fi, f) in model.faces.iter().enumerate() {
        let t = uv.face_uvs[fi].map(|c| {
            let p = uv.coords[c as usize];
            [p[0] * n as f32, (1.0 - p[1]) * n as f32]
        });
        let own_front = faces_camera(area(*f));
        let mf = model.mirror.as_ref().map(|m| f.map(|v| m[v as usize]));
        // The mirrored triangle has the opposite winding.
        let mirror_front = mf.is_some_and(|m| faces_camera(-area(m)));
        raster(t, n, n, |x, y, b| {
            let i = y * n + x;
            if wt[i] > 0.0 {
                return;
            }
            let at = |vs: [u32; 3]| {
                [0, 1, 2].map(|k| {
                    b[0] * img[vs[0] as usize][k]
                        + b[1] * img[vs[1] as usize][k]
                        + b[2] * img[vs[2] as usize][k]
                })
            };
            let p = at(*f);
            if own_front && zb.visible([p[0], p[1]], p[2], eps) {
                col[i] = bilinear(src.photo, p[0], p[1]);
                wt[i] = 1.0;
                stats.from_photo += 1;
            } else if let (true, Some(m)) = (mirror_front, mf) {
                let q = at(m);
                if zb.visible([q[0], q[1]], q[2], eps) {
                    col[i] = bilinear(src.photo, q[0], q[1]);
                    wt[i] = 1.0;
                    stats.from_mirror += 1;
                }
            }
        });
    }
    stats.filled = wt.iter().filter(|&&w| w == 0.0).count();
    if stats.from_photo == 0 {
        return Err(ExportError::Param(
            "no part of the body is visible in the photo: cannot bake a texture".into(),
        ));
    }
    push_pull(&mut col, &mut wt, n);
    let out = RgbImage::from_fn(size, size, |x, y| {
        Rgb(col[y as usize * n + x as usize].map(|v| v.round().clamp(0.0, 255.0) as u8))
    });
    Ok((out, stats))
}

#[cfg(test)]
mod tests;
