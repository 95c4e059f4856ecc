//! `--people all --preview P.png`: every reconstructed person's outline, skeleton
//! and landmarks over the photo, each labelled with their index (the N of
//! `photo.personN.glb`). No side view: with several people the photo is the view.

use std::path::Path;

use densebody_fit::FitResult;
use densebody_photo::CropBox;
use image::{Rgb, RgbImage};

use super::{
    draw_disc, draw_line, draw_outline, draw_skeleton, silhouette, Mark, LANDMARK, LANDMARK_BONES,
    LANDMARK_UNSEEN, MAX_SIDE,
};
use crate::error::Result;

/// One person to draw: their index, fit, crop and the pose model's landmarks.
pub struct GroupMember<'a> {
    pub index: usize,
    pub fit: &'a FitResult,
    pub crop: CropBox,
    pub landmarks: Vec<Mark>,
}

const LABEL: Rgb<u8> = Rgb([255, 255, 255]);
const LABEL_BACK: Rgb<u8> = Rgb([0, 0, 0]);

/// 3 x 5 pixel digits, one row per 3 bits (most significant bit left).
const DIGITS: [[u8; 5]; 10] = [
    [0b111, 0b101, 0b101, 0b101, 0b111],
    [0b010, 0b110, 0b010, 0b010, 0b111],
    [0b111, 0b001, 0b111, 0b100, 0b111],
    [0b111, 0b001, 0b111, 0b001, 0b111],
    [0b101, 0b101, 0b111, 0b001, 0b001],
    [0b111, 0b100, 0b111, 0b001, 0b111],
    [0b111, 0b100, 0b111, 0b101, 0b111],
    [0b111, 0b001, 0b010, 0b010, 0b010],
    [0b111, 0b101, 0b111, 0b101, 0b111],
    [0b111, 0b101, 0b111, 0b001, 0b111],
];

/// Draws `n` in digits `cell` pixels per font pixel, its top-left at (x, y), on a
/// dark box so it reads over any photo.
fn draw_number(img: &mut RgbImage, n: usize, x: i64, y: i64, cell: i64) {
    let text = n.to_string();
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    let width = (4 * text.len() as i64 + 1) * cell;
    let mut fill = |px: i64, py: i64, c: Rgb<u8>| {
        if (0..w).contains(&px) && (0..h).contains(&py) {
            img.put_pixel(px as u32, py as u32, c);
        }
    };
    for py in y..y + 7 * cell {
        for px in x..x + width {
            fill(px, py, LABEL_BACK);
        }
    }
    for (k, ch) in text.bytes().enumerate() {
        let glyph = DIGITS[usize::from(ch - b'0')];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..3 {
                if bits >> (2 - col) & 1 == 1 {
                    let gx = x + (1 + 4 * k as i64 + col) * cell;
                    let gy = y + (1 + row as i64) * cell;
                    for dy in 0..cell {
                        for dx in 0..cell {
                            fill(gx + dx, gy + dy, LABEL);
                        }
                    }
                }
            }
        }
    }
}

/// The group preview: the photo (at most `MAX_SIDE` pixels on its longer side)
/// with every member drawn and labelled above their head.
pub fn draw_group_preview(
    photo: &RgbImage,
    faces: &[[u32; 3]],
    members: &[GroupMember],
) -> RgbImage {
    let (w, h) = photo.dimensions();
    let scale = (f64::from(MAX_SIDE) / f64::from(w.max(h))).min(1.0);
    let mut img = if scale < 1.0 {
        let pw = ((f64::from(w) * scale).round() as u32).max(1);
        let ph = ((f64::from(h) * scale).round() as u32).max(1);
        image::imageops::resize(photo, pw, ph, image::imageops::FilterType::Triangle)
    } else {
        photo.clone()
    };
    let (pw, ph) = img.dimensions();
    let radius = (f64::from(pw.max(ph)) / 200.0).max(2.0);
    let cell = ((f64::from(pw.max(ph)) / 150.0).round() as i64).max(2);
    for m in members {
        let to_px = |p: &[f32; 3]| {
            let (x, y) = m.crop.norm_to_image(f64::from(p[0]), f64::from(p[1]));
            (x * scale, y * scale)
        };
        let projected: Vec<(f64, f64)> = m.fit.vertices_input.iter().map(to_px).collect();
        draw_outline(&mut img, &silhouette(faces, &projected, pw, ph));
        let joints: Vec<(f64, f64)> = m.fit.smpl24_input.iter().map(to_px).collect();
        draw_skeleton(&mut img, &joints, radius);
        let lp = |k: &Mark| (f64::from(k.x) * scale, f64::from(k.y) * scale);
        for &(a, b) in &LANDMARK_BONES {
            if let (Some(a), Some(b)) = (m.landmarks.get(a), m.landmarks.get(b)) {
                if a.seen && b.seen {
                    draw_line(&mut img, lp(a), lp(b), LANDMARK);
                }
            }
        }
        for k in &m.landmarks {
            let c = if k.seen { LANDMARK } else { LANDMARK_UNSEEN };
            draw_disc(&mut img, lp(k), radius * 0.7, c);
        }
        // The label over the body's top, centred on it, kept inside the photo.
        let xs = projected.iter().map(|p| p.0).filter(|v| v.is_finite());
        let (x_lo, x_hi) = xs.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        let top = projected
            .iter()
            .map(|p| p.1)
            .filter(|v| v.is_finite())
            .fold(f64::MAX, f64::min);
        if x_lo <= x_hi {
            let width = (4 * m.index.to_string().len() as i64 + 1) * cell;
            let x = ((x_lo + x_hi) / 2.0) as i64 - width / 2;
            let y = (top as i64 - 8 * cell).max(0);
            draw_number(
                &mut img,
                m.index,
                x.clamp(0, i64::from(pw) - width),
                y,
                cell,
            );
        }
    }
    img
}

/// Writes the group preview PNG (temp file + rename).
pub fn write_group_preview(
    path: &Path,
    photo: &RgbImage,
    faces: &[[u32; 3]],
    members: &[GroupMember],
) -> Result<()> {
    super::write_png(path, &draw_group_preview(photo, faces, members))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_drawn_in_white_on_black() {
        let mut img = RgbImage::from_pixel(40, 20, Rgb([100, 100, 100]));
        draw_number(&mut img, 10, 2, 2, 2);
        let count = |c: Rgb<u8>| img.pixels().filter(|p| **p == c).count();
        // "1" has 8 font pixels, "0" 12: 20 cells of 2 x 2.
        assert_eq!(count(LABEL), 20 * 4);
        assert_eq!(count(LABEL) + count(LABEL_BACK), 9 * 2 * 7 * 2);
        // Clipped at the border without a panic.
        draw_number(&mut img, 7, 35, 15, 3);
    }
}
