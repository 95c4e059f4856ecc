//! Procedural backgrounds (gradients, value noise, shapes, textures, a floor in
//! perspective under the person) and occluders drawn over the person.

use crate::camera::Camera;
use rand::Rng;

/// An RGB image being composed, f32 in [0, 1], HWC.
pub struct Canvas<'a> {
    pub width: usize,
    pub height: usize,
    pub rgb: &'a mut [f32],
}

fn rand_colour(rng: &mut impl Rng) -> [f32; 3] {
    [rng.random(), rng.random(), rng.random()]
}

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

/// Bilinear value noise: a random grid of `g x g` colours, smoothly interpolated.
fn value_noise(
    canvas: &mut Canvas,
    g: usize,
    amp: f32,
    rng: &mut impl Rng,
    base: Option<[f32; 3]>,
) {
    let g = g.max(2);
    let grid: Vec<[f32; 3]> = (0..(g + 1) * (g + 1)).map(|_| rand_colour(rng)).collect();
    let (w, h) = (canvas.width, canvas.height);
    let sx = g as f32 / w as f32;
    let sy = g as f32 / h as f32;
    for y in 0..h {
        let fy = (y as f32 + 0.5) * sy;
        let (iy, ty) = (fy as usize, fy.fract());
        let ty = ty * ty * (3.0 - 2.0 * ty);
        for x in 0..w {
            let fx = (x as f32 + 0.5) * sx;
            let (ix, tx) = (fx as usize, fx.fract());
            let tx = tx * tx * (3.0 - 2.0 * tx);
            let i = iy * (g + 1) + ix;
            let top = lerp3(grid[i], grid[i + 1], tx);
            let bot = lerp3(grid[i + g + 1], grid[i + g + 2], tx);
            let c = lerp3(top, bot, ty);
            let o = &mut canvas.rgb[(y * w + x) * 3..(y * w + x) * 3 + 3];
            match base {
                Some(_) => {
                    for k in 0..3 {
                        o[k] = (o[k] + (c[k] - 0.5) * amp).clamp(0.0, 1.0);
                    }
                }
                None => o.copy_from_slice(&c),
            }
        }
    }
}

fn gradient(canvas: &mut Canvas, rng: &mut impl Rng) {
    let (a, b) = (rand_colour(rng), rand_colour(rng));
    let ang = rng.random_range(0f32..std::f32::consts::TAU);
    let (dx, dy) = (ang.cos(), ang.sin());
    let (w, h) = (canvas.width as f32, canvas.height as f32);
    for y in 0..canvas.height {
        for x in 0..canvas.width {
            let t = (((x as f32 / w - 0.5) * dx + (y as f32 / h - 0.5) * dy) * 1.2 + 0.5)
                .clamp(0.0, 1.0);
            let c = lerp3(a, b, t);
            canvas.rgb[(y * canvas.width + x) * 3..(y * canvas.width + x) * 3 + 3]
                .copy_from_slice(&c);
        }
    }
}

/// Fills an axis-aligned or rotated rectangle / ellipse with a colour (alpha blended).
fn shape(
    canvas: &mut Canvas,
    centre: [f32; 2],
    half: [f32; 2],
    angle: f32,
    ellipse: bool,
    colour: [f32; 3],
    alpha: f32,
) {
    let (s, c) = angle.sin_cos();
    let r = half[0].max(half[1]);
    let x0 = ((centre[0] - r).floor().max(0.0)) as usize;
    let x1 = ((centre[0] + r).ceil().min(canvas.width as f32)) as usize;
    let y0 = ((centre[1] - r).floor().max(0.0)) as usize;
    let y1 = ((centre[1] + r).ceil().min(canvas.height as f32)) as usize;
    for y in y0..y1 {
        for x in x0..x1 {
            let (px, py) = (x as f32 + 0.5 - centre[0], y as f32 + 0.5 - centre[1]);
            let (u, v) = ((c * px + s * py) / half[0], (-s * px + c * py) / half[1]);
            let inside = if ellipse {
                u * u + v * v <= 1.0
            } else {
                u.abs() <= 1.0 && v.abs() <= 1.0
            };
            if inside {
                let o = &mut canvas.rgb[(y * canvas.width + x) * 3..(y * canvas.width + x) * 3 + 3];
                for k in 0..3 {
                    o[k] += (colour[k] - o[k]) * alpha;
                }
            }
        }
    }
}

fn shapes(canvas: &mut Canvas, n: usize, rng: &mut impl Rng) {
    let (w, h) = (canvas.width as f32, canvas.height as f32);
    for _ in 0..n {
        let centre = [rng.random_range(0.0..w), rng.random_range(0.0..h)];
        let half = [
            rng.random_range(0.02..0.35) * w,
            rng.random_range(0.02..0.35) * h,
        ];
        let alpha = if rng.random::<f32>() < 0.7 {
            1.0
        } else {
            rng.random_range(0.3..0.8)
        };
        shape(
            canvas,
            centre,
            half,
            rng.random_range(0.0..3.2),
            rng.random::<bool>(),
            rand_colour(rng),
            alpha,
        );
    }
}

/// Stripes or checks in the image plane, rotated, two colours.
fn texture(canvas: &mut Canvas, rng: &mut impl Rng) {
    let (a, b) = (rand_colour(rng), rand_colour(rng));
    let ang = rng.random_range(0f32..3.2);
    let (s, c) = ang.sin_cos();
    let period = rng.random_range(4f32..48.0);
    let checks = rng.random::<bool>();
    for y in 0..canvas.height {
        for x in 0..canvas.width {
            let (u, v) = (
                (c * x as f32 + s * y as f32) / period,
                (-s * x as f32 + c * y as f32) / period,
            );
            let on = if checks {
                (u.floor() as i64 + v.floor() as i64) & 1 == 0
            } else {
                u.fract().abs() < 0.5
            };
            let col = if on { a } else { b };
            canvas.rgb[(y * canvas.width + x) * 3..(y * canvas.width + x) * 3 + 3]
                .copy_from_slice(&col);
        }
    }
}

/// A room: the floor plane y = `floor_y` (world) seen through `camera`, tiled or
/// planked, under a wall/sky gradient.
fn floor_scene(canvas: &mut Canvas, camera: &Camera, floor_y: f32, rng: &mut impl Rng) {
    let (wall_a, wall_b) = (rand_colour(rng), rand_colour(rng));
    let (fa, fb) = (rand_colour(rng), rand_colour(rng));
    let tile = rng.random_range(0.2f32..1.2);
    let planks = rng.random::<bool>();
    let c = camera.centre();
    let r = &camera.rotation;
    for y in 0..canvas.height {
        for x in 0..canvas.width {
            // Ray direction in world: R^T K^-1 [u v 1].
            let d_cam = [
                (x as f32 + 0.5 - camera.cx) / camera.fx,
                (y as f32 + 0.5 - camera.cy) / camera.fy,
                1.0,
            ];
            let d = [
                r[0][0] * d_cam[0] + r[1][0] * d_cam[1] + r[2][0] * d_cam[2],
                r[0][1] * d_cam[0] + r[1][1] * d_cam[1] + r[2][1] * d_cam[2],
                r[0][2] * d_cam[0] + r[1][2] * d_cam[1] + r[2][2] * d_cam[2],
            ];
            let t = (floor_y - c[1]) / d[1];
            let col = if d[1] < 0.0 && t > 0.0 {
                let (px, pz) = (c[0] + t * d[0], c[2] + t * d[2]);
                let on = if planks {
                    let row = (pz / (tile * 0.25)).floor();
                    ((px / tile + row * 0.37).floor() as i64 + row as i64) & 1 == 0
                } else {
                    ((px / tile).floor() as i64 + (pz / tile).floor() as i64) & 1 == 0
                };
                // Fade to a flat colour far away (no aliasing soup at the horizon).
                let fade = (t / 25.0).min(1.0);
                lerp3(if on { fa } else { fb }, lerp3(fa, fb, 0.5), fade)
            } else {
                lerp3(
                    wall_a,
                    wall_b,
                    (y as f32 / canvas.height as f32).clamp(0.0, 1.0),
                )
            };
            canvas.rgb[(y * canvas.width + x) * 3..(y * canvas.width + x) * 3 + 3]
                .copy_from_slice(&col);
        }
    }
}

/// Kind of background drawn (recorded in the metadata).
pub fn draw_background(
    canvas: &mut Canvas,
    camera: &Camera,
    floor_y: f32,
    rng: &mut impl Rng,
) -> &'static str {
    let kind = match rng.random_range(0..6) {
        0 => {
            gradient(canvas, rng);
            "gradient"
        }
        1 => {
            let g = rng.random_range(2..12);
            value_noise(canvas, g, 1.0, rng, None);
            "noise"
        }
        2 => {
            gradient(canvas, rng);
            let n = rng.random_range(4..30);
            shapes(canvas, n, rng);
            "shapes"
        }
        3 => {
            texture(canvas, rng);
            "texture"
        }
        _ => {
            floor_scene(canvas, camera, floor_y, rng);
            "floor"
        }
    };
    // Extra detail over any kind: fine noise and a few objects.
    if rng.random::<f32>() < 0.5 {
        let g = rng.random_range(12..48);
        value_noise(canvas, g, rng.random_range(0.05..0.3), rng, Some([0.0; 3]));
    }
    if kind != "shapes" && rng.random::<f32>() < 0.3 {
        let n = rng.random_range(1..6);
        shapes(canvas, n, rng);
    }
    kind
}

/// Draws 1-3 occluders (rectangles, ellipses, bars) overlapping the person's box
/// `bbox` = [x0, y0, x1, y1]; each covers at most ~12 % of the box.
pub fn draw_occluders(canvas: &mut Canvas, bbox: [f32; 4], rng: &mut impl Rng) -> usize {
    let n = rng.random_range(1..4);
    let (bw, bh) = ((bbox[2] - bbox[0]).max(4.0), (bbox[3] - bbox[1]).max(4.0));
    for _ in 0..n {
        let centre = [
            rng.random_range(bbox[0]..bbox[0] + bw),
            rng.random_range(bbox[1]..bbox[1] + bh),
        ];
        let area = rng.random_range(0.02f32..0.12) * bw * bh;
        let aspect = rng.random_range(0.15f32..1.0);
        let a = (area / aspect / std::f32::consts::PI).sqrt();
        let half = [a, a * aspect];
        shape(
            canvas,
            centre,
            half,
            rng.random_range(0.0..3.2),
            rng.random::<bool>(),
            rand_colour(rng),
            1.0,
        );
    }
    n
}

/// Bilinear resize of an RGB float image (pixel centres aligned), `src` -> `dst`.
pub fn resize_bilinear(src: &[f32], sw: usize, sh: usize, dst: &mut [f32], dw: usize, dh: usize) {
    let (fx, fy) = (sw as f32 / dw as f32, sh as f32 / dh as f32);
    let xs: Vec<(usize, usize, f32)> = (0..dw)
        .map(|x| {
            let s = ((x as f32 + 0.5) * fx - 0.5).clamp(0.0, (sw - 1) as f32);
            let i = s as usize;
            (i, (i + 1).min(sw - 1), s - i as f32)
        })
        .collect();
    for y in 0..dh {
        let s = ((y as f32 + 0.5) * fy - 0.5).clamp(0.0, (sh - 1) as f32);
        let (j0, j1, ty) = (
            s as usize,
            (s as usize + 1).min(sh - 1),
            s - (s as usize) as f32,
        );
        let (r0, r1) = (
            &src[j0 * sw * 3..(j0 + 1) * sw * 3],
            &src[j1 * sw * 3..(j1 + 1) * sw * 3],
        );
        let row = &mut dst[y * dw * 3..(y + 1) * dw * 3];
        for (o, &(i0, i1, tx)) in row.chunks_exact_mut(3).zip(&xs) {
            for k in 0..3 {
                let a = r0[i0 * 3 + k] + (r0[i1 * 3 + k] - r0[i0 * 3 + k]) * tx;
                let b = r1[i0 * 3 + k] + (r1[i1 * 3 + k] - r1[i0 * 3 + k]) * tx;
                o[k] = a + (b - a) * ty;
            }
        }
    }
}
