//! The detector's output tensors to people: box decoding against the SSD anchors,
//! sigmoid scores, weighted non-maximum suppression and letterbox removal
//! (MediaPipe's `TensorsToDetectionsCalculator`, `NonMaxSuppressionCalculator`
//! with the WEIGHTED algorithm and `DetectionLetterboxRemovalCalculator`).

use crate::anchors::{anchors, DETECTOR_INPUT, NUM_ANCHORS};
use crate::roi::Roi;
use crate::PoseError;

/// Values per detector row: box (x, y, w, h) then four keypoints (x, y).
pub const DETECTOR_COORDS: usize = 12;
pub const NUM_KEYPOINTS: usize = 4;
/// Minimum detection score (after the sigmoid).
pub const MIN_SCORE: f32 = 0.5;
/// Boxes overlapping the best one by more than this IoU merge into it.
const MIN_SUPPRESSION_IOU: f32 = 0.3;
/// Logits are clipped before the sigmoid, as MediaPipe's `score_clipping_thresh`.
const SCORE_CLIP: f32 = 100.0;

/// One person found by the detector, in photo pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    pub score: f32,
    /// x, y (top-left corner), width, height.
    pub bbox: [f32; 4],
    /// Mid-hip, a point on the circle through the shoulders, and two more the
    /// pipeline does not use.
    pub keypoints: [[f32; 2]; NUM_KEYPOINTS],
    /// The landmark model's crop.
    pub roi: Roi,
}

impl Detection {
    /// The same detection in the `width` x `height` photo turned by 180 degrees (or
    /// back): every point p goes to (width, height) - p, the crop turns by pi.
    pub fn turned_half(&self, width: u32, height: u32) -> Detection {
        let (w, h) = (width as f32, height as f32);
        let [x, y, bw, bh] = self.bbox;
        Detection {
            score: self.score,
            bbox: [w - x - bw, h - y - bh, bw, bh],
            keypoints: self.keypoints.map(|[kx, ky]| [w - kx, h - ky]),
            roi: Roi {
                cx: w - self.roi.cx,
                cy: h - self.roi.cy,
                size: self.roi.size,
                rotation: crate::roi::normalize_radians(self.roi.rotation + std::f32::consts::PI),
            },
        }
    }
}

/// A detection in the detector's normalised (letterboxed) frame.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    score: f32,
    /// xmin, ymin, xmax, ymax.
    corners: [f32; 4],
    keypoints: [[f32; 2]; NUM_KEYPOINTS],
}

impl Candidate {
    fn area(&self) -> f32 {
        let [x0, y0, x1, y1] = self.corners;
        (x1 - x0).max(0.0) * (y1 - y0).max(0.0)
    }

    fn iou(&self, other: &Candidate) -> f32 {
        let [a0, b0, a1, b1] = self.corners;
        let [c0, d0, c1, d1] = other.corners;
        let iw = a1.min(c1) - a0.max(c0);
        let ih = b1.min(d1) - b0.max(d0);
        if iw <= 0.0 || ih <= 0.0 {
            return 0.0;
        }
        let inter = iw * ih;
        let union = self.area() + other.area() - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }

    fn is_finite(&self) -> bool {
        self.score.is_finite()
            && self.corners.iter().all(|v| v.is_finite())
            && self.keypoints.iter().flatten().all(|v| v.is_finite())
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Decodes the detector's outputs for a photo of `width` x `height` pixels:
/// `regressors` is `Identity` ([1, 2254, 12]), `logits` is `Identity_1`
/// ([1, 2254, 1]). Returns every person (not only the best, unlike MediaPipe)
/// scoring at least [`MIN_SCORE`], left to right by box centre. Never panics;
/// rows with non-finite values are dropped.
pub fn decode_detections(
    regressors: &[f32],
    logits: &[f32],
    width: u32,
    height: u32,
) -> Result<Vec<Detection>, PoseError> {
    decode_detections_above(regressors, logits, width, height, MIN_SCORE)
}

/// [`decode_detections`] with another score threshold (boxes under it take no
/// part in the weighted NMS either, so only `MIN_SCORE` matches MediaPipe).
pub fn decode_detections_above(
    regressors: &[f32],
    logits: &[f32],
    width: u32,
    height: u32,
    min_score: f32,
) -> Result<Vec<Detection>, PoseError> {
    if regressors.len() != NUM_ANCHORS * DETECTOR_COORDS {
        return Err(PoseError::BadOutputShape {
            tensor: "detector regressors (Identity)".into(),
            expected: NUM_ANCHORS * DETECTOR_COORDS,
            got: regressors.len(),
        });
    }
    if logits.len() != NUM_ANCHORS {
        return Err(PoseError::BadOutputShape {
            tensor: "detector scores (Identity_1)".into(),
            expected: NUM_ANCHORS,
            got: logits.len(),
        });
    }
    if width == 0 || height == 0 {
        return Err(PoseError::BadPhoto {
            width,
            height,
            problem: "the photo is empty".into(),
        });
    }
    let scale = DETECTOR_INPUT as f32;
    let mut candidates = Vec::new();
    for ((anchor, row), &logit) in anchors()
        .iter()
        .zip(regressors.chunks_exact(DETECTOR_COORDS))
        .zip(logits)
    {
        let score = sigmoid(logit.clamp(-SCORE_CLIP, SCORE_CLIP));
        if score.is_nan() || score < min_score {
            continue;
        }
        // Anchor sizes are fixed at 1, so offsets only need the input scale.
        let cx = row[0] / scale + anchor.x;
        let cy = row[1] / scale + anchor.y;
        let (w, h) = (row[2] / scale, row[3] / scale);
        let mut keypoints = [[0.0; 2]; NUM_KEYPOINTS];
        for (k, kp) in keypoints.iter_mut().enumerate() {
            let o = 4 + 2 * k;
            *kp = [row[o] / scale + anchor.x, row[o + 1] / scale + anchor.y];
        }
        let c = Candidate {
            score,
            corners: [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0],
            keypoints,
        };
        // MediaPipe drops boxes of negative size (b/171391719); we also drop NaN/inf.
        if c.is_finite() && w >= 0.0 && h >= 0.0 {
            candidates.push(c);
        }
    }
    let merged = weighted_nms(candidates);
    let mut out: Vec<Detection> = merged
        .iter()
        .filter_map(|c| to_photo(c, width, height))
        .collect();
    out.sort_by(|a, b| (a.bbox[0] + 0.5 * a.bbox[2]).total_cmp(&(b.bbox[0] + 0.5 * b.bbox[2])));
    Ok(out)
}

/// Weighted NMS: the best remaining box absorbs every box overlapping it, and
/// becomes their score-weighted mean (keeping its own score).
fn weighted_nms(mut remaining: Vec<Candidate>) -> Vec<Candidate> {
    remaining.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut out = Vec::new();
    while let Some(top) = remaining.first().copied() {
        // The top box always joins its own group, even when degenerate (zero area).
        let (mut group, mut rest) = (Vec::new(), Vec::new());
        for (i, c) in remaining.iter().enumerate() {
            if i == 0 || c.iou(&top) > MIN_SUPPRESSION_IOU {
                group.push(*c);
            } else {
                rest.push(*c);
            }
        }
        let total: f32 = group.iter().map(|c| c.score).sum();
        let mut merged = top;
        if total > 0.0 {
            let mut corners = [0.0f32; 4];
            let mut keypoints = [[0.0f32; 2]; NUM_KEYPOINTS];
            for c in &group {
                for (m, v) in corners.iter_mut().zip(c.corners) {
                    *m += v * c.score;
                }
                for (m, v) in keypoints.iter_mut().zip(c.keypoints) {
                    m[0] += v[0] * c.score;
                    m[1] += v[1] * c.score;
                }
            }
            merged.corners = corners.map(|v| v / total);
            merged.keypoints = keypoints.map(|[x, y]| [x / total, y / total]);
        }
        if merged.is_finite() {
            out.push(merged);
        }
        remaining = rest;
    }
    out
}

/// Normalised padding (left/right, top/bottom) of the square letterbox, as
/// MediaPipe's `PadRoi` computes it.
fn letterbox_padding(width: u32, height: u32) -> (f32, f32) {
    let roi_aspect = height as f32 / width as f32;
    if 1.0 > roi_aspect {
        (0.0, (1.0 - roi_aspect) / 2.0)
    } else {
        ((1.0 - 1.0 / roi_aspect) / 2.0, 0.0)
    }
}

/// From the letterboxed frame to photo pixels, with the landmark ROI.
fn to_photo(c: &Candidate, width: u32, height: u32) -> Option<Detection> {
    let (px, py) = letterbox_padding(width, height);
    let (w, h) = (width as f32, height as f32);
    let x = |v: f32| (v - px) / (1.0 - 2.0 * px) * w;
    let y = |v: f32| (v - py) / (1.0 - 2.0 * py) * h;
    let [x0, y0, x1, y1] = c.corners;
    let bbox = [x(x0), y(y0), x(x1) - x(x0), y(y1) - y(y0)];
    let keypoints = c.keypoints.map(|[kx, ky]| [x(kx), y(ky)]);
    let roi = Roi::from_keypoints(keypoints[0], keypoints[1]);
    let finite = bbox
        .iter()
        .chain(keypoints.iter().flatten())
        .all(|v| v.is_finite());
    (finite && roi.is_finite()).then_some(Detection {
        score: c.score,
        bbox,
        keypoints,
        roi,
    })
}

#[cfg(test)]
mod tests;
