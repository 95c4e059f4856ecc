//! `--preview P.png`: the fitted mesh's outline, skeleton and joints drawn over the
//! photo, to judge a reconstruction at a glance.

use std::path::Path;

use densebody_body::BodyModel;
use densebody_fit::FitResult;
use image::{Rgb, RgbImage};

use densebody_photo::CropBox;

use crate::error::{PipelineError, Result};

pub mod group;

/// Previews are drawn at most this many pixels on the longer side.
const MAX_SIDE: u32 = 2048;

const OUTLINE: Rgb<u8> = Rgb([40, 255, 80]);
const BONE: Rgb<u8> = Rgb([255, 200, 0]);
const JOINT: Rgb<u8> = Rgb([255, 40, 40]);
/// The pose model's landmarks: seen ones and unseen ones.
const LANDMARK: Rgb<u8> = Rgb([0, 200, 255]);
const LANDMARK_UNSEEN: Rgb<u8> = Rgb([120, 120, 255]);

/// BlazePose landmark pairs drawn as the detected skeleton (arms, torso, legs).
const LANDMARK_BONES: [(usize, usize); 16] = [
    (11, 12),
    (11, 13),
    (13, 15),
    (12, 14),
    (14, 16),
    (11, 23),
    (12, 24),
    (23, 24),
    (23, 25),
    (25, 27),
    (27, 31),
    (24, 26),
    (26, 28),
    (28, 32),
    (0, 11),
    (0, 12),
];

/// A landmark to draw: photo pixels and whether it was seen.
#[derive(Debug, Clone, Copy)]
pub struct Mark {
    pub x: f32,
    pub y: f32,
    pub seen: bool,
}

/// The side view's background, the body's fill in it, and the camera marker.
const SIDE_BACKGROUND: Rgb<u8> = Rgb([48, 48, 48]);
const SIDE_FILL: Rgb<u8> = Rgb([110, 110, 110]);
const CAMERA: Rgb<u8> = Rgb([255, 255, 255]);
/// Bones of the body's right side (its left side uses [`BONE`]), so that the
/// photo and the side view can be matched limb by limb.
const BONE_RIGHT: Rgb<u8> = Rgb([255, 60, 200]);
/// The side view is the body's depth range plus this margin on either side (a
/// fraction of the range), but at least [`SIDE_MIN`] and at most [`SIDE_MAX`] of
/// the photo's height wide.
const SIDE_MARGIN: f64 = 0.1;
const SIDE_MIN: f64 = 0.3;
const SIDE_MAX: f64 = 1.5;
/// The canvas extends at most this many photo heights above and below the photo
/// for a body that reaches out of it (a landscape photo cut at the hips hangs the
/// legs about one photo height below it; a broken fit must not grow the canvas
/// without bound).
const MAX_OVERHANG: f64 = 2.0;

/// SMPL-24 joints of the body's right side (hip, knee, ankle, foot, collar,
/// shoulder, elbow, wrist, hand).
const RIGHT_JOINTS: [usize; 9] = [2, 5, 8, 11, 14, 17, 19, 21, 23];

/// Draws the preview of a fit over `photo`. `points` are map-frame x, y, z of the
/// posed vertices, `joints` of the SMPL-24 joints; `crop` maps them to the photo.
/// `landmarks` (photo pixels, BlazePose order) are the pose model's evidence,
/// drawn beside the fitted skeleton.
///
/// Right of the photo, a side view of the same body at the same scale shows
/// what the photo cannot: depth. The camera (white triangle) is on the panel's
/// left edge looking right, so a limb drawn left of the torso reaches towards the
/// camera. Heights match the photo's rows.
pub fn draw_preview(
    photo: &RgbImage,
    faces: &[[u32; 3]],
    points: &[[f32; 3]],
    joints: &[[f32; 3]],
    crop: &CropBox,
    landmarks: &[Mark],
) -> RgbImage {
    let (w, h) = photo.dimensions();
    let scale = (f64::from(MAX_SIDE) / f64::from(w.max(h))).min(1.0);
    let front = if scale < 1.0 {
        let (pw, ph) = (
            ((f64::from(w) * scale).round() as u32).max(1),
            ((f64::from(h) * scale).round() as u32).max(1),
        );
        image::imageops::resize(photo, pw, ph, image::imageops::FilterType::Triangle)
    } else {
        photo.clone()
    };
    let (pw, ph) = front.dimensions();
    let photo_px = |p: &[f32; 3]| {
        let (x, y) = crop.norm_to_image(f64::from(p[0]), f64::from(p[1]));
        (x * scale, y * scale)
    };
    // The canvas reaches above or below the photo as far as the body does (parts
    // outside the photo stay in view), up to MAX_OVERHANG photo heights each way.
    let (y_lo, y_hi) = finite_range(points.iter().map(|p| photo_px(p).1));
    let margin = f64::from(ph) * 0.02;
    let overhang = f64::from(ph) * MAX_OVERHANG;
    let top = (y_lo - margin).clamp(-overhang, 0.0).floor();
    let bottom = (y_hi + margin)
        .clamp(f64::from(ph), f64::from(ph) + overhang)
        .ceil();
    let (oy, canvas_h) = ((-top) as u32, (bottom - top) as u32);

    // Side view: the panel's x is depth, at the photo's pixels per map unit,
    // centred on the body's depth range; its y is the photo's.
    let px_per_unit = 0.5 * crop.w * scale;
    let (z0, z1) = finite_range(points.iter().chain(joints).map(|p| f64::from(p[2])));
    let (z_mid, range_px) = if z0 <= z1 {
        (0.5 * (z0 + z1), (z1 - z0) * px_per_unit)
    } else {
        (0.0, 0.0)
    };
    let side_w = (range_px * (1.0 + 2.0 * SIDE_MARGIN))
        .clamp(f64::from(ph) * SIDE_MIN, f64::from(ph) * SIDE_MAX)
        .round()
        .max(16.0) as u32;
    // The two views are drawn apart, so that neither spills into the other.
    let mut front_view = RgbImage::from_pixel(pw, canvas_h, SIDE_BACKGROUND);
    image::imageops::replace(&mut front_view, &front, 0, i64::from(oy));
    let mut side_view = RgbImage::from_pixel(side_w, canvas_h, SIDE_BACKGROUND);

    let to_px = |p: &[f32; 3]| {
        let (x, y) = photo_px(p);
        (x, y + f64::from(oy))
    };
    let projected: Vec<(f64, f64)> = points.iter().map(to_px).collect();
    draw_outline(
        &mut front_view,
        &silhouette(faces, &projected, pw, canvas_h),
    );

    let to_side = |p: &[f32; 3]| {
        let (_, y) = to_px(p);
        (
            f64::from(side_w) * 0.5 + (f64::from(p[2]) - z_mid) * px_per_unit,
            y,
        )
    };
    let side: Vec<(f64, f64)> = points.iter().map(to_side).collect();
    let side_mask = silhouette(faces, &side, side_w, canvas_h);
    for (i, &inside) in side_mask.iter().enumerate() {
        if inside {
            side_view.put_pixel(i as u32 % side_w, i as u32 / side_w, SIDE_FILL);
        }
    }
    draw_outline(&mut side_view, &side_mask);
    let radius = (f64::from(pw.max(ph)) / 200.0).max(2.0);
    draw_camera(&mut side_view, oy + ph / 2, radius * 3.0);

    let jp: Vec<(f64, f64)> = joints.iter().map(to_px).collect();
    let js: Vec<(f64, f64)> = joints.iter().map(to_side).collect();
    draw_skeleton(&mut front_view, &jp, radius);
    draw_skeleton(&mut side_view, &js, radius);
    let lp = |m: &Mark| {
        (
            f64::from(m.x) * scale,
            f64::from(m.y) * scale + f64::from(oy),
        )
    };
    for &(a, b) in &LANDMARK_BONES {
        if let (Some(a), Some(b)) = (landmarks.get(a), landmarks.get(b)) {
            if a.seen && b.seen {
                draw_line(&mut front_view, lp(a), lp(b), LANDMARK);
            }
        }
    }
    for m in landmarks {
        let c = if m.seen { LANDMARK } else { LANDMARK_UNSEEN };
        draw_disc(&mut front_view, lp(m), radius * 0.7, c);
    }
    let mut img = RgbImage::new(pw + side_w, canvas_h);
    image::imageops::replace(&mut img, &front_view, 0, 0);
    image::imageops::replace(&mut img, &side_view, i64::from(pw), 0);
    img
}

/// The smallest and largest finite value ((MAX, MIN) when there is none).
fn finite_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values
        .filter(|v| v.is_finite())
        .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

/// Which pixels of a `w` x `h` image the triangles `faces` of the projected
/// points cover.
fn silhouette(faces: &[[u32; 3]], projected: &[(f64, f64)], w: u32, h: u32) -> Vec<bool> {
    let mut mask = vec![false; (w * h) as usize];
    for f in faces {
        let (Some(a), Some(b), Some(c)) = (
            projected.get(f[0] as usize),
            projected.get(f[1] as usize),
            projected.get(f[2] as usize),
        ) else {
            continue;
        };
        fill_triangle(&mut mask, w, h, *a, *b, *c);
    }
    mask
}

/// Draws the boundary pixels of `mask` (one per pixel of `img`) into `img`.
fn draw_outline(img: &mut RgbImage, mask: &[bool]) {
    let (w, h) = img.dimensions();
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            if !mask[i] {
                continue;
            }
            let edge = x == 0
                || y == 0
                || x + 1 == w
                || y + 1 == h
                || !mask[i - 1]
                || !mask[i + 1]
                || !mask[i - w as usize]
                || !mask[i + w as usize];
            if edge {
                img.put_pixel(x, y, OUTLINE);
            }
        }
    }
}

/// The SMPL-24 bones (the body's right side in [`BONE_RIGHT`]) and joints.
fn draw_skeleton(img: &mut RgbImage, joints: &[(f64, f64)], radius: f64) {
    for (j, parent) in densebody_body::SMPL24_PARENTS.iter().enumerate() {
        if let (Some(a), Some(b)) = (joints.get(j), parent.and_then(|p| joints.get(p))) {
            let c = if RIGHT_JOINTS.contains(&j) {
                BONE_RIGHT
            } else {
                BONE
            };
            draw_line(img, *a, *b, c);
        }
    }
    for p in joints {
        draw_disc(img, *p, radius, JOINT);
    }
}

/// A triangle on the side view's left edge at row `cy` (the photo's middle),
/// pointing right (the camera's viewing direction).
fn draw_camera(img: &mut RgbImage, cy: u32, size: f64) {
    let cy = f64::from(cy);
    let ri = size.ceil() as i64;
    for dx in 0..=ri {
        let half = size * 0.6 * (1.0 - dx as f64 / size);
        for dy in -(half.ceil() as i64)..=(half.ceil() as i64) {
            if (dy as f64).abs() <= half {
                put(img, 1.0 + dx as f64, cy + dy as f64, CAMERA);
            }
        }
    }
}

/// Writes the preview PNG (temp file + rename).
pub fn write_preview(
    path: &Path,
    photo: &RgbImage,
    model: &BodyModel,
    fit: &FitResult,
    crop: &CropBox,
    landmarks: &[Mark],
) -> Result<()> {
    let img = draw_preview(
        photo,
        &model.faces,
        &fit.vertices_input,
        &fit.smpl24_input,
        crop,
        landmarks,
    );
    write_png(path, &img)
}

/// Encodes `img` as PNG and writes it to `path` (temp file + rename).
fn write_png(path: &Path, img: &RgbImage) -> Result<()> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| PipelineError::failed(format!("cannot encode preview {}", path.display()), e))?;
    crate::staging::write_atomic(path, &bytes)
}

fn fill_triangle(mask: &mut [bool], w: u32, h: u32, a: (f64, f64), b: (f64, f64), c: (f64, f64)) {
    if ![a.0, a.1, b.0, b.1, c.0, c.1].iter().all(|v| v.is_finite()) {
        return;
    }
    let x0 = a.0.min(b.0).min(c.0).floor().max(0.0);
    let x1 = a.0.max(b.0).max(c.0).ceil().min(f64::from(w) - 1.0);
    let y0 = a.1.min(b.1).min(c.1).floor().max(0.0);
    let y1 = a.1.max(b.1).max(c.1).ceil().min(f64::from(h) - 1.0);
    if x0 > x1 || y0 > y1 {
        return;
    }
    let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
    if area.abs() < 1e-12 {
        return;
    }
    for y in y0 as u32..=y1 as u32 {
        for x in x0 as u32..=x1 as u32 {
            let p = (f64::from(x) + 0.5, f64::from(y) + 0.5);
            let e = |u: (f64, f64), v: (f64, f64)| {
                ((v.0 - u.0) * (p.1 - u.1) - (v.1 - u.1) * (p.0 - u.0)) * area.signum()
            };
            if e(a, b) >= 0.0 && e(b, c) >= 0.0 && e(c, a) >= 0.0 {
                mask[(y * w + x) as usize] = true;
            }
        }
    }
}

fn put(img: &mut RgbImage, x: f64, y: f64, c: Rgb<u8>) {
    if x >= 0.0 && y >= 0.0 && x < f64::from(img.width()) && y < f64::from(img.height()) {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn draw_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
    let len = ((b.0 - a.0).hypot(b.1 - a.1)).ceil();
    if !len.is_finite() || len > 1e5 {
        return;
    }
    let n = len.max(1.0) as usize;
    for i in 0..=n {
        let t = i as f64 / n as f64;
        put(img, a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1), c);
    }
}

fn draw_disc(img: &mut RgbImage, p: (f64, f64), r: f64, c: Rgb<u8>) {
    if !(p.0.is_finite() && p.1.is_finite()) {
        return;
    }
    let ri = r.ceil() as i64;
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            if ((dx * dx + dy * dy) as f64) <= r * r {
                put(img, p.0 + dx as f64, p.1 + dy as f64, c);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square crop box at (x, y).
    fn square(x: f64, y: f64, side: f64) -> CropBox {
        CropBox {
            x,
            y,
            w: side,
            h: side,
        }
    }

    #[test]
    fn outline_and_joints_land_where_the_crop_says() {
        let photo = RgbImage::from_pixel(200, 100, Rgb([0, 0, 0]));
        let crop = square(50.0, 0.0, 100.0);
        // A square in the map frame from -0.5 to 0.5 -> photo x 75..125, y 25..75.
        let pts = [
            [-0.5, -0.5, 0.0],
            [0.5, -0.5, 0.0],
            [0.5, 0.5, 0.0],
            [-0.5, 0.5, 0.0],
        ];
        let faces = [[0, 1, 2], [0, 2, 3]];
        let joints = vec![[0.0f32, 0.0, 0.0]; 24];
        let marks = [
            Mark {
                x: 180.0,
                y: 10.0,
                seen: true,
            },
            Mark {
                x: 10.0,
                y: 90.0,
                seen: false,
            },
        ];
        let img = draw_preview(&photo, &faces, &pts, &joints, &crop, &marks);
        assert_eq!(*img.get_pixel(180, 10), LANDMARK, "seen landmark");
        assert_eq!(*img.get_pixel(10, 90), LANDMARK_UNSEEN, "unseen landmark");
        assert_eq!(*img.get_pixel(75, 40), OUTLINE, "left edge");
        assert_eq!(*img.get_pixel(124, 40), OUTLINE, "right edge");
        assert_eq!(
            *img.get_pixel(90, 40),
            Rgb([0, 0, 0]),
            "inside stays the photo"
        );
        assert_eq!(
            *img.get_pixel(70, 40),
            Rgb([0, 0, 0]),
            "outside stays the photo"
        );
        assert_eq!(*img.get_pixel(100, 50), JOINT, "joint at the crop centre");
    }

    #[test]
    fn large_photos_are_previewed_smaller_and_nan_is_skipped() {
        let photo = RgbImage::new(4096, 1024);
        let crop = square(0.0, 0.0, 4096.0);
        let pts = [[f32::NAN, 0.0, 0.0], [0.5, -0.5, 0.0], [0.5, 0.9, 0.0]];
        let img = draw_preview(
            &photo,
            &[[0, 1, 2]],
            &pts,
            &[[f32::INFINITY, 0.0, 0.0]],
            &crop,
            &[Mark {
                x: f32::NAN,
                y: 0.0,
                seen: true,
            }],
        );
        // The photo at 2048 x 512, the side view beside it: no depth range, so its
        // narrowest, 0.3 x 512. The body reaches to row 1946, far below the photo:
        // the canvas grows by two photo heights at most.
        assert_eq!(img.dimensions(), (2048 + 154, 512 * 3));
    }

    #[test]
    fn side_view_shows_depth_with_the_camera_on_its_left() {
        let photo = RgbImage::from_pixel(100, 100, Rgb([0, 0, 0]));
        let crop = square(0.0, 0.0, 100.0);
        // A narrow vertical sheet turned 45 degrees about the vertical (the torso)
        // ...
        let pts = [
            [-0.1, -0.6, -0.1],
            [0.1, -0.6, 0.1],
            [0.1, 0.6, 0.1],
            [-0.1, 0.6, -0.1],
        ];
        let faces = [[0, 1, 2], [0, 2, 3]];
        // ... the pelvis at its centre, the right elbow (19) and wrist (21) reaching
        // towards the camera, the left wrist (20) away from it (values exact in
        // binary, so that pixel rows do not round across a boundary).
        let mut joints = vec![[0.0f32, 0.0, 0.0]; 24];
        joints[19] = [0.0, -0.25, -0.25];
        joints[21] = [0.0, -0.25, -0.5];
        joints[20] = [0.0, 0.25, 0.5];
        // The left hand (22) past the photo's right edge (front x 125).
        joints[22] = [1.5, 0.9, 0.5];
        let img = draw_preview(&photo, &faces, &pts, &joints, &crop, &[]);
        // 50 px per map unit: the depth range -0.5..0.5 is 50 px, the panel 60 px
        // (10 % margins), centred on it.
        assert_eq!(img.dimensions(), (160, 100));
        let (x0, mid) = (100u32, 130.0f64);
        let at = |z: f64| (mid + z * 50.0) as u32;
        assert_eq!(*img.get_pixel(at(0.0), 50), JOINT, "pelvis at the centre");
        assert_eq!(
            *img.get_pixel(at(-0.5), 37),
            JOINT,
            "right wrist nearer the camera"
        );
        assert_eq!(*img.get_pixel(at(0.5), 62), JOINT, "left wrist farther");
        // Elbow to wrist is a right-side bone; its middle at z -0.375, row 37.
        assert_eq!(*img.get_pixel(at(-0.375), 37), BONE_RIGHT, "right forearm");
        // The sheet from the side: depth -0.1..0.1, filled, outlined.
        assert_eq!(
            *img.get_pixel(at(-0.1), 30),
            OUTLINE,
            "the sheet's near edge"
        );
        assert_eq!(*img.get_pixel(at(0.0), 30), SIDE_FILL, "the sheet's inside");
        assert_eq!(*img.get_pixel(x0 + 5, 90), SIDE_BACKGROUND, "background");
        assert_eq!(
            *img.get_pixel(x0 + 2, 50),
            CAMERA,
            "camera on the left edge"
        );
        // The hand beyond the photo is not drawn over the side view.
        assert_eq!(*img.get_pixel(125, 95), SIDE_BACKGROUND, "no spill");
        assert_eq!(
            *img.get_pixel(at(0.5), 95),
            JOINT,
            "the hand in the side view"
        );
        // The front view is unchanged by the panel: the sheet's outline at x 45.
        assert_eq!(*img.get_pixel(45, 30), OUTLINE, "front outline");
    }
}
