//! Shading pass: perspective-correct interpolation of normals, positions and
//! pattern coordinates; Lambert + Blinn-Phong under a few directional lights and a
//! sky/ground ambient; silhouette anti-aliasing.

use crate::appearance::Outfit;
use crate::background::Canvas;
use crate::raster::{perspective_barycentrics, ScreenVertex, VisBuffer, NO_FACE};
use crate::vec3::normalize;
use rand::Rng;

/// Lighting of one sample, camera frame (x right, y down, z forward).
#[derive(Debug, Clone)]
pub struct Lights {
    /// Unit vectors from the surface towards each light.
    pub dirs: Vec<[f32; 3]>,
    pub colours: Vec<[f32; 3]>,
    pub sky: [f32; 3],
    pub ground: [f32; 3],
}

impl Lights {
    /// 2-3 lights: a key light from the camera's side of the person, fill and rim.
    pub fn sample(rng: &mut impl Rng) -> Self {
        let n = rng.random_range(2..4);
        let mut dirs = Vec::with_capacity(n);
        let mut colours = Vec::with_capacity(n);
        for i in 0..n {
            let d = if i == 0 {
                [
                    rng.random_range(-1f32..1.0),
                    rng.random_range(-1f32..0.1),
                    rng.random_range(-1f32..-0.2),
                ]
            } else {
                [
                    rng.random_range(-1f32..1.0),
                    rng.random_range(-1f32..0.5),
                    rng.random_range(-1f32..1.0),
                ]
            };
            dirs.push(normalize(d));
            let warm = rng.random_range(-0.15f32..0.15);
            let power = if i == 0 {
                rng.random_range(0.6f32..1.1)
            } else {
                rng.random_range(0.1f32..0.5)
            };
            colours.push([power * (1.0 + warm), power, power * (1.0 - warm)]);
        }
        let amb = rng.random_range(0.15f32..0.45);
        let tint = [
            rng.random_range(0.85f32..1.15),
            1.0,
            rng.random_range(0.85f32..1.15),
        ];
        Lights {
            dirs,
            colours,
            sky: [amb * tint[0], amb, amb * tint[2]],
            ground: [amb * 0.5, amb * 0.45, amb * 0.4],
        }
    }
}

/// Per-vertex normals of a mesh (area-weighted face normals), into `out`.
pub fn vertex_normals(verts: &[[f32; 3]], faces: &[[u32; 3]], out: &mut Vec<[f32; 3]>) {
    out.clear();
    out.resize(verts.len(), [0.0; 3]);
    for f in faces {
        let (a, b, c) = (
            verts[f[0] as usize],
            verts[f[1] as usize],
            verts[f[2] as usize],
        );
        let (u, v) = (
            [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
            [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
        );
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        for &i in f {
            let o = &mut out[i as usize];
            o[0] += n[0];
            o[1] += n[1];
            o[2] += n[2];
        }
    }
    for n in out.iter_mut() {
        *n = normalize(*n);
    }
}

/// Inputs of the shading pass for one sample.
pub struct ShadeInputs<'a> {
    pub vis: &'a VisBuffer,
    pub screen: &'a [ScreenVertex],
    pub cam_verts: &'a [[f32; 3]],
    pub normals: &'a [[f32; 3]],
    /// Pattern coordinates per vertex (rest template, metres).
    pub pattern_coords: &'a [[f32; 3]],
    pub materials: &'a [u8],
    pub faces: &'a [[u32; 3]],
    pub outfit: &'a Outfit,
    pub lights: &'a Lights,
}

/// Shades every covered pixel of the canvas.
pub fn shade(canvas: &mut Canvas, s: &ShadeInputs) {
    let w = canvas.width;
    for (p, &f) in s.vis.face.iter().enumerate() {
        if f == NO_FACE {
            continue;
        }
        let tri = s.faces[f as usize];
        let (i0, i1, i2) = (tri[0] as usize, tri[1] as usize, tri[2] as usize);
        let (px, py) = ((p % w) as f32 + 0.5, (p / w) as f32 + 0.5);
        let b = perspective_barycentrics(s.screen[i0], s.screen[i1], s.screen[i2], px, py);
        let interp = |a: &[[f32; 3]]| {
            let (x, y, z) = (a[i0], a[i1], a[i2]);
            [
                b[0] * x[0] + b[1] * y[0] + b[2] * z[0],
                b[0] * x[1] + b[1] * y[1] + b[2] * z[1],
                b[0] * x[2] + b[1] * y[2] + b[2] * z[2],
            ]
        };
        let corner = if b[0] >= b[1] && b[0] >= b[2] {
            i0
        } else if b[1] >= b[2] {
            i1
        } else {
            i2
        };
        let mat = &s.outfit.materials[s.materials[corner] as usize];
        let albedo = mat.albedo(interp(s.pattern_coords));
        let pos = interp(s.cam_verts);
        let view = normalize([-pos[0], -pos[1], -pos[2]]);
        let mut n = normalize(interp(s.normals));
        // Two-sided: a surface seen from behind (open meshes, creases) faces the viewer.
        if n[0] * view[0] + n[1] * view[1] + n[2] * view[2] < 0.0 {
            n = [-n[0], -n[1], -n[2]];
        }
        let up = (-n[1]) * 0.5 + 0.5;
        let l = s.lights;
        let mut diffuse = [
            l.ground[0] + (l.sky[0] - l.ground[0]) * up,
            l.ground[1] + (l.sky[1] - l.ground[1]) * up,
            l.ground[2] + (l.sky[2] - l.ground[2]) * up,
        ];
        let mut spec = [0.0f32; 3];
        for (d, c) in l.dirs.iter().zip(&l.colours) {
            let ndl = n[0] * d[0] + n[1] * d[1] + n[2] * d[2];
            if ndl <= 0.0 {
                continue;
            }
            let h = normalize([d[0] + view[0], d[1] + view[1], d[2] + view[2]]);
            let mut sp = (n[0] * h[0] + n[1] * h[1] + n[2] * h[2]).max(0.0);
            for _ in 0..mat.shininess_log2 {
                sp *= sp;
            }
            for k in 0..3 {
                diffuse[k] += ndl * c[k];
                spec[k] += sp * c[k] * mat.specular;
            }
        }
        let o = &mut canvas.rgb[p * 3..p * 3 + 3];
        for k in 0..3 {
            o[k] = (albedo[k] * diffuse[k] + spec[k]).min(1.0);
        }
    }
}

/// Softens the silhouette: pixels on the coverage border become the mean of their
/// 3x3 neighbourhood (a cheap stand-in for supersampling).
pub fn antialias_silhouette(canvas: &mut Canvas, vis: &VisBuffer, scratch: &mut Vec<f32>) {
    let (w, h) = (canvas.width, canvas.height);
    scratch.clear();
    scratch.extend_from_slice(canvas.rgb);
    for y in 1..h.saturating_sub(1) {
        for x in 1..w - 1 {
            let p = y * w + x;
            let c = vis.face[p] != NO_FACE;
            let border = (vis.face[p - 1] != NO_FACE) != c
                || (vis.face[p + 1] != NO_FACE) != c
                || (vis.face[p - w] != NO_FACE) != c
                || (vis.face[p + w] != NO_FACE) != c;
            if !border {
                continue;
            }
            for k in 0..3 {
                let mut acc = 0.0;
                for dy in [-1isize, 0, 1] {
                    for dx in [-1isize, 0, 1] {
                        let q = (p as isize + dy * w as isize + dx) as usize;
                        acc += scratch[q * 3 + k];
                    }
                }
                canvas.rgb[p * 3 + k] = (acc / 9.0 + scratch[p * 3 + k]) * 0.5;
            }
        }
    }
}
