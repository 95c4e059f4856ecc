//! A contact sheet of a pose corpus: each pose drawn as the posed body seen from the
//! camera and, beside it, from the side (the pipeline's preview), so that a corpus's
//! depths can be checked by eye. Lifted poses carry the orientation the photo's
//! camera saw, so the front view is that camera's.

use std::path::Path;

use densebody_body::{BodyModel, Pose};
use densebody_pipeline::preview::draw_preview;
use densebody_synth::pose::MotionClip;
use densebody_uvmap::CropBox;
use image::{Rgb, RgbImage};

use crate::TrainError;

/// The photo panel's background (the side panel draws its own).
const BACKGROUND: Rgb<u8> = Rgb([200, 200, 200]);
/// Gap between tiles, pixels.
const GAP: u32 = 6;
/// The body's extent as a share of the photo panel's side.
const FILL: f64 = 0.85;

/// What the sheet shows.
#[derive(Debug, Clone, Copy)]
pub struct SheetOptions {
    /// Poses shown, evenly spaced over all the clips' frames in order.
    pub count: usize,
    /// Tiles per row.
    pub columns: usize,
    /// Side of each tile's photo panel, pixels.
    pub tile: u32,
}

impl Default for SheetOptions {
    fn default() -> Self {
        SheetOptions {
            count: 24,
            columns: 6,
            tile: 192,
        }
    }
}

/// Which frames (clip, frame) the sheet shows: `count` evenly spaced over the
/// frames of all clips in order (every frame when there are fewer).
pub fn sheet_frames(clips: &[MotionClip], count: usize) -> Vec<(usize, usize)> {
    let all: Vec<(usize, usize)> = clips
        .iter()
        .enumerate()
        .flat_map(|(c, clip)| (0..clip.frames.len()).map(move |f| (c, f)))
        .collect();
    if all.len() <= count {
        return all;
    }
    (0..count).map(|i| all[i * all.len() / count]).collect()
}

/// Draws the sheet of `clips` (mean shape, root at the origin). Fails on a sheet
/// with nothing to show or a pose the body model refuses.
pub fn pose_sheet(
    model: &BodyModel,
    clips: &[MotionClip],
    opts: &SheetOptions,
) -> Result<RgbImage, TrainError> {
    if opts.count == 0 || opts.columns == 0 || opts.tile < 32 {
        return Err(TrainError::Options(format!(
            "a pose sheet needs count >= 1, columns >= 1 and tiles of at least 32 px (got {}, {}, {})",
            opts.count, opts.columns, opts.tile
        )));
    }
    let frames = sheet_frames(clips, opts.count);
    if frames.is_empty() {
        return Err(TrainError::Options(
            "a pose sheet needs at least one pose".into(),
        ));
    }
    let beta = vec![0.0f32; model.num_shapes];
    let mut tiles = Vec::with_capacity(frames.len());
    for &(c, f) in &frames {
        let clip = &clips[c];
        let pose = Pose {
            rotations: clip.frames[f].rotations.clone(),
            translation: [0.0; 3],
        };
        let posed = model
            .pose(clip.rig, &beta, &pose)
            .map_err(|e| TrainError::Sample {
                index: f as u64,
                problem: format!("{}: {e}", clip.name),
            })?;
        // The rig's frame (y up, the camera on +z) to the map frame (y down, z away).
        let to_map = |p: &[f32; 3]| [p[0], -p[1], -p[2]];
        let mut points: Vec<[f32; 3]> = posed.vertices.iter().map(to_map).collect();
        let mut joints: Vec<[f32; 3]> = model
            .smpl24_joints(&posed.joints)
            .iter()
            .map(to_map)
            .collect();
        frame_in_panel(&mut points, &mut joints);
        let photo = RgbImage::from_pixel(opts.tile, opts.tile, BACKGROUND);
        let crop = CropBox {
            x: 0.0,
            y: 0.0,
            w: f64::from(opts.tile),
            h: f64::from(opts.tile),
        };
        tiles.push(draw_preview(
            &photo,
            &model.faces,
            &points,
            &joints,
            &crop,
            &[],
        ));
    }
    Ok(tile_grid(&tiles, opts.columns))
}

/// Draws the sheet ([`pose_sheet`]) and writes it as a PNG at `path` (temp file
/// and rename: nothing is left on failure).
pub fn write_pose_sheet(
    model: &BodyModel,
    clips: &[MotionClip],
    opts: &SheetOptions,
    path: &Path,
) -> Result<(), TrainError> {
    let img = pose_sheet(model, clips, opts)?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| TrainError::Write {
            path: path.to_path_buf(),
            error: std::io::Error::other(e),
        })?;
    densebody_body::fsutil::write_atomic(path, &png).map_err(|error| TrainError::Write {
        path: path.to_path_buf(),
        error,
    })
}

/// Centres the body on the panel and scales it to [`FILL`] of the panel's side
/// (the map frame spans -1..1), depth scaled alike.
fn frame_in_panel(points: &mut [[f32; 3]], joints: &mut [[f32; 3]]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points.iter() {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-6);
    let s = (2.0 * FILL) as f32 / extent;
    let mid = [
        0.5 * (lo[0] + hi[0]),
        0.5 * (lo[1] + hi[1]),
        0.5 * (lo[2] + hi[2]),
    ];
    for p in points.iter_mut().chain(joints.iter_mut()) {
        for a in 0..3 {
            p[a] = (p[a] - mid[a]) * s;
        }
    }
}

/// Lays `tiles` out `columns` wide, each cell as wide as the widest tile.
fn tile_grid(tiles: &[RgbImage], columns: usize) -> RgbImage {
    let cols = columns.clamp(1, tiles.len().max(1)) as u32;
    let rows = tiles.len().div_ceil(cols as usize) as u32;
    let cell_w = tiles.iter().map(|t| t.width()).max().unwrap_or(1);
    let cell_h = tiles.iter().map(|t| t.height()).max().unwrap_or(1);
    let mut sheet = RgbImage::from_pixel(
        cols * cell_w + (cols - 1) * GAP,
        rows * cell_h + (rows - 1) * GAP,
        Rgb([255, 255, 255]),
    );
    for (i, t) in tiles.iter().enumerate() {
        let (c, r) = (i as u32 % cols, i as u32 / cols);
        image::imageops::replace(
            &mut sheet,
            t,
            i64::from(c * (cell_w + GAP)),
            i64::from(r * (cell_h + GAP)),
        );
    }
    sheet
}
