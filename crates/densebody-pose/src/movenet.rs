//! A second person detector: MoveNet MultiPose Lightning (up to six people,
//! 17 COCO keypoints each), for the people BlazePose's detector misses: it keys
//! on faces and upper bodies, MoveNet on whole bodies (back views, small
//! people, people cut off by the frame, crowds).
//!
//! `assets/pose/movenet_multipose.onnx` ends at the network's six heads
//! (`tools/pose_model/tfjs2onnx.py` cuts the TF.js graph there); the decoder
//! that follows them in the original graph is [`decode_movenet`], op for op the
//! same arithmetic, checked against the TF.js model's own output in the tests.
//! Each confident person becomes a BlazePose landmark crop ([`movenet_roi`]),
//! the same hip-centred, full-body, hip-to-shoulder-upright square that
//! BlazePose's detector gives.

use crate::detection::{Detection, NUM_KEYPOINTS};
use crate::roi::{CropTransform, Roi};
use crate::PoseError;

/// The model's input side (RGB 0..255, letterboxed photo).
pub const MOVENET_INPUT: usize = 256;
/// Heads' grid side: the input over the output stride 4.
pub const MOVENET_GRID: usize = MOVENET_INPUT / 4;
/// People the decoder returns (its top-k).
pub const MOVENET_PEOPLE: usize = 6;
/// COCO keypoints: nose, eyes, ears, shoulders, elbows, wrists, hips, knees,
/// ankles (left before right).
pub const MOVENET_KEYPOINTS: usize = 17;

/// The original graph's constants (fp16 values in the TF.js file, here exact).
/// A centre-heatmap cell is a peak when it is within this of its 5x5 maximum.
#[allow(clippy::excessive_precision)] // the fp16 value written out exactly
const PEAK_TOLERANCE: f32 = 1.013_278_961_181_640_6e-6;
const PEAK_WINDOW: usize = 5;
/// The keypoint search weighs the heatmap by exp(-d² / (grid * this)), d the
/// distance (cells) to the keypoint regressed from the centre.
#[allow(clippy::excessive_precision)]
const SPREAD: f32 = 0.300_048_828_125;
/// Keypoints scoring above this count towards the person's score.
#[allow(clippy::excessive_precision)]
const COUNTED_KEYPOINT: f32 = 0.126_953_125;

/// The COCO keypoints this module uses.
const NOSE: usize = 0;
const HEAD: [usize; 5] = [0, 1, 2, 3, 4];
const SHOULDERS: [usize; 2] = [5, 6];
const HIPS: [usize; 2] = [11, 12];
const KNEES: [usize; 2] = [13, 14];

/// The six heads, NHWC on the [`MOVENET_GRID`]² grid, as the model outputs them.
#[derive(Debug, Clone, Copy)]
pub struct MovenetHeads<'a> {
    /// Person-centre probability, 1 channel.
    pub center: &'a [f32],
    /// Per-keypoint probability, 17 channels.
    pub keypoint_heatmap: &'a [f32],
    /// (dy, dx) from a centre to each keypoint, cells, 34 channels.
    pub keypoint_regression: &'a [f32],
    /// (dy, dx) sub-cell offsets of each keypoint, 34 channels.
    pub keypoint_offset: &'a [f32],
    /// (height, width) of the person's box, cells, 2 channels.
    pub box_scale: &'a [f32],
    /// (dy, dx) sub-cell offset of the centre, 2 channels.
    pub box_offset: &'a [f32],
}

impl MovenetHeads<'_> {
    /// The output names in the ONNX file with their channels.
    pub const OUTPUTS: [(&'static str, usize); 6] = [
        ("center", 1),
        ("keypoint_heatmap", MOVENET_KEYPOINTS),
        ("keypoint_regression", 2 * MOVENET_KEYPOINTS),
        ("keypoint_offset", 2 * MOVENET_KEYPOINTS),
        ("box_scale", 2),
        ("box_offset", 2),
    ];

    fn check(&self) -> Result<(), PoseError> {
        let cells = MOVENET_GRID * MOVENET_GRID;
        let tensors = [
            self.center,
            self.keypoint_heatmap,
            self.keypoint_regression,
            self.keypoint_offset,
            self.box_scale,
            self.box_offset,
        ];
        for ((name, channels), t) in Self::OUTPUTS.iter().zip(tensors) {
            if t.len() != cells * channels {
                return Err(PoseError::BadOutputShape {
                    tensor: format!("MoveNet {name}"),
                    expected: cells * channels,
                    got: t.len(),
                });
            }
        }
        Ok(())
    }
}

/// A keypoint: position (normalised to the model input by [`decode_movenet`],
/// photo pixels after [`MovenetPerson::to_photo`]) and probability.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MovenetKeypoint {
    pub x: f32,
    pub y: f32,
    pub score: f32,
}

/// One person found by MoveNet.
#[derive(Debug, Clone, PartialEq)]
pub struct MovenetPerson {
    /// Centre probability times the mean score of its counted keypoints (the
    /// model's own person score).
    pub score: f32,
    /// x0, y0, x1, y1 (same frame as the keypoints).
    pub bbox: [f32; 4],
    pub keypoints: [MovenetKeypoint; MOVENET_KEYPOINTS],
}

impl MovenetPerson {
    /// From the letterboxed model input (coordinates in [0, 1]) to photo
    /// pixels: `t` maps input pixels to photo pixels.
    pub fn to_photo(&self, t: &CropTransform) -> MovenetPerson {
        let n = MOVENET_INPUT as f64;
        let map = |x: f32, y: f32| {
            let [px, py] = t.apply(f64::from(x) * n, f64::from(y) * n);
            [px as f32, py as f32]
        };
        let [a, b] = map(self.bbox[0], self.bbox[1]);
        let [c, d] = map(self.bbox[2], self.bbox[3]);
        MovenetPerson {
            score: self.score,
            bbox: [a.min(c), b.min(d), a.max(c), b.max(d)],
            keypoints: self.keypoints.map(|k| {
                let [x, y] = map(k.x, k.y);
                MovenetKeypoint {
                    x,
                    y,
                    score: k.score,
                }
            }),
        }
    }
}

/// The decoder of the original TF.js graph (CenterNet): the [`MOVENET_PEOPLE`]
/// highest centre-heatmap peaks (5x5 non-maximum suppression); for each, its
/// box from the box heads, and each keypoint at the strongest heatmap cell
/// inside the box, weighted by nearness to the keypoint regressed from the
/// centre, refined by the offset head. Coordinates are normalised to the
/// model input ([0, 1]); people come strongest centre first, as the model
/// gives them (including empty ones: filter by score).
pub fn decode_movenet(heads: &MovenetHeads) -> Result<Vec<MovenetPerson>, PoseError> {
    heads.check()?;
    let g = MOVENET_GRID;
    let gf = g as f32;
    let k_n = MOVENET_KEYPOINTS;
    let c = heads.center;

    // Centre peaks: a cell equal (within PEAK_TOLERANCE) to its window's maximum
    // keeps its value, the others become 0; top-k, ties to the lower index.
    let r = PEAK_WINDOW / 2;
    let mut peak = vec![0.0f32; g * g];
    for y in 0..g {
        for x in 0..g {
            let mut m = f32::NEG_INFINITY;
            for yy in y.saturating_sub(r)..(y + r + 1).min(g) {
                for xx in x.saturating_sub(r)..(x + r + 1).min(g) {
                    m = m.max(c[yy * g + xx]);
                }
            }
            let v = c[y * g + x];
            peak[y * g + x] = if (v - m).abs() < PEAK_TOLERANCE {
                v
            } else {
                0.0
            };
        }
    }
    let mut order: Vec<usize> = (0..g * g).collect();
    // NaN sorts last; equal values keep index order (stable sort).
    order.sort_by(|&a, &b| {
        let (va, vb) = (peak[a], peak[b]);
        vb.partial_cmp(&va)
            .unwrap_or_else(|| va.is_nan().cmp(&vb.is_nan()))
    });
    order.truncate(MOVENET_PEOPLE);

    struct Centre {
        score: f32,
        /// Regressed keypoints (y, x), cells.
        regressed: Vec<[f32; 2]>,
        /// ymin, xmin, ymax, xmax, cells, clipped to the grid.
        bbox: [f32; 4],
    }
    let centres: Vec<Centre> = order
        .iter()
        .map(|&idx| {
            let (y, x) = ((idx / g) as f32, (idx % g) as f32);
            let reg = &heads.keypoint_regression[idx * 2 * k_n..(idx + 1) * 2 * k_n];
            let regressed = (0..k_n)
                .map(|k| [y + reg[2 * k], x + reg[2 * k + 1]])
                .collect();
            let (bh, bw) = (
                heads.box_scale[idx * 2].max(0.0),
                heads.box_scale[idx * 2 + 1].max(0.0),
            );
            let (cy, cx) = (
                y + heads.box_offset[idx * 2],
                x + heads.box_offset[idx * 2 + 1],
            );
            let clip = |v: f32| v.min(gf).max(0.0);
            Centre {
                score: peak[idx],
                regressed,
                bbox: [
                    clip(cy - bh * 0.5),
                    clip(cx - bw * 0.5),
                    clip(cy + bh * 0.5),
                    clip(cx + bw * 0.5),
                ],
            }
        })
        .collect();

    // Per person and keypoint: heatmap x nearness x inside-the-box, on every cell.
    let n = centres.len();
    let denom = gf * SPREAD;
    let mut weighted = vec![0.0f32; g * g * n * k_n];
    for gy in 0..g {
        for gx in 0..g {
            let cell = gy * g + gx;
            let heat = &heads.keypoint_heatmap[cell * k_n..(cell + 1) * k_n];
            let (fy, fx) = (gy as f32, gx as f32);
            for (i, ctr) in centres.iter().enumerate() {
                let [y0, x0, y1, x1] = ctr.bbox;
                if !(fy >= y0 && fy < y1 && fx >= x0 && fx < x1) {
                    continue;
                }
                let out = &mut weighted[(cell * n + i) * k_n..(cell * n + i + 1) * k_n];
                for (k, o) in out.iter_mut().enumerate() {
                    let [ry, rx] = ctr.regressed[k];
                    let d2 = (fy - ry) * (fy - ry) + (fx - rx) * (fx - rx);
                    *o = heat[k] * (-d2 / denom).exp();
                }
            }
        }
    }
    let input_scale = 4.0 / MOVENET_INPUT as f32;
    let mut people = Vec::with_capacity(n);
    for (i, ctr) in centres.iter().enumerate() {
        let mut keypoints = [MovenetKeypoint {
            x: 0.0,
            y: 0.0,
            score: 0.0,
        }; MOVENET_KEYPOINTS];
        let (mut sum, mut counted) = (0.0f32, 0usize);
        for (k, kp) in keypoints.iter_mut().enumerate() {
            // First maximum in cell order, as TF's ArgMax.
            let mut best = (0usize, f32::NEG_INFINITY);
            for cell in 0..g * g {
                let v = weighted[(cell * n + i) * k_n + k];
                if v > best.1 {
                    best = (cell, v);
                }
            }
            let cell = best.0;
            // The graph scores a keypoint by the largest value of any person at
            // its cell.
            let score = (0..n)
                .map(|j| weighted[(cell * n + j) * k_n + k])
                .fold(f32::NEG_INFINITY, f32::max);
            let off = &heads.keypoint_offset[(cell * k_n + k) * 2..(cell * k_n + k) * 2 + 2];
            *kp = MovenetKeypoint {
                y: ((cell / g) as f32 + off[0]) * input_scale,
                x: ((cell % g) as f32 + off[1]) * input_scale,
                score,
            };
            if score > COUNTED_KEYPOINT {
                sum += ctr.score * score;
                counted += 1;
            }
        }
        let [y0, x0, y1, x1] = ctr
            .bbox
            .map(|v| (v * 4.0 / MOVENET_INPUT as f32).clamp(0.0, 1.0));
        people.push(MovenetPerson {
            score: sum / counted.max(1) as f32,
            bbox: [x0, y0, x1, y1],
            keypoints,
        });
    }
    Ok(people)
}

/// Keypoints scoring at least this shape the landmark crop.
pub const MIN_KEYPOINT_SCORE: f32 = 0.3;
/// The full-body circle reaches this much past the farthest keypoint (the head
/// above the eyes, the feet below the ankles).
const REACH_MARGIN: f32 = 1.15;
/// Hips missing: the torso (shoulders' to hips' midpoint) taken as this many
/// shoulder widths ...
const TORSO_PER_SHOULDER_WIDTH: f32 = 1.3;
/// ... or this many nose-to-shoulders distances, whichever is longer.
const TORSO_PER_NECK: f32 = 2.2;

/// The midpoint of the keypoints in `ids` scoring at least `min`; `None` if
/// none does.
fn mean_of(p: &MovenetPerson, ids: &[usize], min: f32) -> Option<[f32; 2]> {
    let pts: Vec<[f32; 2]> = ids
        .iter()
        .map(|&i| p.keypoints[i])
        .filter(|k| k.score >= min && k.x.is_finite() && k.y.is_finite())
        .map(|k| [k.x, k.y])
        .collect();
    (!pts.is_empty()).then(|| {
        let n = pts.len() as f32;
        let s = pts
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]]);
        [s[0] / n, s[1] / n]
    })
}

fn unit(v: [f32; 2]) -> Option<[f32; 2]> {
    let n = v[0].hypot(v[1]);
    (n > 1e-6 && n.is_finite()).then(|| [v[0] / n, v[1] / n])
}

/// The BlazePose landmark crop for a MoveNet person (photo pixels), as
/// BlazePose's detector would give it: centred on the hips' midpoint, turned so
/// that the shoulders are straight above the hips, its side 2.5 times the
/// radius of the circle around the hips that holds the whole body.
///
/// Only keypoints scoring at least `min_score` count. Without hips (cut off by
/// the frame, hidden in a crowd), the hip centre is put one torso below the
/// shoulders (the torso from the shoulder width or the neck); without
/// shoulders, the body's up is from the knees to the hips, or upright. The
/// radius reaches the farthest keypoint and the box's far edge along the body,
/// so a body cut off by the frame still gets its full circle from what shows.
/// `None` without either hips or shoulders, or with a degenerate geometry.
pub fn movenet_roi(p: &MovenetPerson, min_score: f32) -> Option<Roi> {
    let hips = mean_of(p, &HIPS, min_score);
    let shoulders = mean_of(p, &SHOULDERS, min_score);
    let head = mean_of(p, &HEAD, min_score);
    let (centre, up) = match (hips, shoulders) {
        (Some(h), Some(s)) => (h, unit([s[0] - h[0], s[1] - h[1]])?),
        (None, Some(s)) => {
            let [l, r] = SHOULDERS.map(|i| p.keypoints[i]);
            let width = if l.score >= min_score && r.score >= min_score {
                (l.x - r.x).hypot(l.y - r.y)
            } else {
                0.0
            };
            let nose = p.keypoints[NOSE];
            let neck = if nose.score >= min_score {
                (nose.x - s[0]).hypot(nose.y - s[1])
            } else {
                0.0
            };
            // Up: from the shoulders towards the head, else perpendicular to the
            // shoulder line (the side facing up on screen), else upright.
            let up = head
                .and_then(|h| unit([h[0] - s[0], h[1] - s[1]]))
                .or_else(|| {
                    (width > 0.0)
                        .then(|| unit([r.y - l.y, l.x - r.x]))
                        .flatten()
                        .map(|u| if u[1] > 0.0 { [-u[0], -u[1]] } else { u })
                })
                .unwrap_or([0.0, -1.0]);
            let torso = (width * TORSO_PER_SHOULDER_WIDTH).max(neck * TORSO_PER_NECK);
            // NaN too.
            if torso.is_nan() || torso <= 0.0 {
                return None;
            }
            ([s[0] - up[0] * torso, s[1] - up[1] * torso], up)
        }
        (Some(h), None) => {
            let up = head
                .and_then(|t| unit([t[0] - h[0], t[1] - h[1]]))
                .or_else(|| {
                    mean_of(p, &KNEES, min_score).and_then(|k| unit([h[0] - k[0], h[1] - k[1]]))
                })
                .unwrap_or([0.0, -1.0]);
            (h, up)
        }
        (None, None) => return None,
    };
    // The farthest confident keypoint, and the box's far edges along the body
    // axis (the box covers what MoveNet saw of the person).
    let mut reach = p
        .keypoints
        .iter()
        .filter(|k| k.score >= min_score)
        .map(|k| (k.x - centre[0]).hypot(k.y - centre[1]))
        .fold(0.0f32, f32::max)
        * REACH_MARGIN;
    let [x0, y0, x1, y1] = p.bbox;
    for [bx, by] in [[x0, y0], [x1, y0], [x0, y1], [x1, y1]] {
        let along = ((bx - centre[0]) * up[0] + (by - centre[1]) * up[1]).abs();
        reach = reach.max(along);
    }
    if !(reach > 0.0 && reach.is_finite()) {
        return None;
    }
    let circle = [centre[0] + up[0] * reach, centre[1] + up[1] * reach];
    let roi = Roi::from_keypoints(centre, circle);
    roi.is_finite().then_some(roi)
}

/// A MoveNet person as a [`Detection`] for the landmark stage: its score, box
/// (x, y, w, h) and crop; the keypoints are the crop's two (hip centre and the
/// body circle's point above it), the last two repeat them.
pub fn movenet_detection(p: &MovenetPerson, min_keypoint_score: f32) -> Option<Detection> {
    let roi = movenet_roi(p, min_keypoint_score)?;
    let centre = [roi.cx, roi.cy];
    // The circle point back from the crop: straight "up" in the crop's frame.
    let r = roi.size / 2.5;
    let circle = [
        roi.cx + r * roi.rotation.sin(),
        roi.cy - r * roi.rotation.cos(),
    ];
    let keypoints: [[f32; 2]; NUM_KEYPOINTS] = [centre, circle, centre, circle];
    let [x0, y0, x1, y1] = p.bbox;
    Some(Detection {
        score: p.score,
        bbox: [x0, y0, x1 - x0, y1 - y0],
        keypoints,
        roi,
    })
}

#[cfg(test)]
mod tests;
