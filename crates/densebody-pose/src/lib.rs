//! Photo -> people (BlazePose GHUM 3D).
//!
//! Reproduces MediaPipe's legacy Pose still-image graph with its two models run on
//! the crate's own ONNX runtime (`graph`: the models' small op set on NHWC
//! kernels, checked against tract in the tests): the person detector on the letterboxed photo, then, for every person
//! (MediaPipe keeps only the first), the heavy landmark model on a rotated crop.
//! Crops are made with an exact emulation of OpenCV's fixed-point warp so that the
//! results match MediaPipe's to a fraction of a pixel.

mod anchors;
mod detection;
mod error;
mod graph;
mod homography;
mod landmarks;
mod mask;
mod model;
mod movenet;
mod multi;
mod paths;
mod pose;
mod roi;
mod warp;

/// The image crate this API takes photos from (`image::RgbImage`).
pub use image;

pub use anchors::{anchors, Anchor, DETECTOR_INPUT, NUM_ANCHORS};
pub use detection::{decode_detections, decode_detections_above, Detection, MIN_SCORE};
pub use error::PoseError;
pub use homography::Homography;
pub use landmarks::{
    decode_landmarks, project, refine_with_heatmap, unproject, CropLandmark, HEATMAP_KERNEL,
    HEATMAP_SIDE, LANDMARK_INPUT, MODEL_LANDMARKS,
};
pub use mask::CropMask;
pub use model::{set_pose_threads, POSE_THREADS_ENV};
pub use movenet::{
    decode_movenet, movenet_detection, movenet_roi, MovenetHeads, MovenetKeypoint, MovenetPerson,
    MIN_KEYPOINT_SCORE, MOVENET_GRID, MOVENET_INPUT, MOVENET_KEYPOINTS, MOVENET_PEOPLE,
};
pub use multi::{
    group_regions, mask_overlap, movenet_windows, plausible, same_person, same_region,
    turn_checked, windows, Candidate, DetectOptions, Search, Source, Verdict, Window,
    MAX_WINDOW_ASPECT, MAX_WINDOW_TALL, MIN_CROP_EXTENT, SAME_MASK_OVERLAP, SAME_REGION_DISTANCE,
    SAME_REGION_SCALE, SAME_TORSO_DISTANCE, TURN_DISAGREEMENT,
};
pub use paths::{DETECTOR_FILE, LANDMARK_FILE, MOVENET_FILE, POSE_DIR_ENV};
pub use pose::{PoseModel, MIN_POSE_SCORE};
pub use roi::{CropTransform, Roi};
pub use warp::{warp_fixed, Border};

pub use densebody_body::landmarks::{LANDMARK_MIRROR, LANDMARK_NAMES, NUM_LANDMARKS};

/// A body landmark on the photo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Landmark {
    /// Photo pixels.
    pub x: f32,
    pub y: f32,
    /// Depth relative to the hips, in units of the photo's width (MediaPipe's
    /// normalised z; smaller is nearer the camera).
    pub z: f32,
    /// Probability that the point is visible (not occluded), [0, 1].
    pub visibility: f32,
    /// Probability that the point is inside the photo, [0, 1].
    pub presence: f32,
}

/// One person: detection, landmarks, world landmarks and segmentation.
#[derive(Debug, Clone, PartialEq)]
pub struct Person {
    pub detection: Detection,
    /// [`NUM_LANDMARKS`] landmarks, in [`LANDMARK_NAMES`] order.
    pub landmarks: Vec<Landmark>,
    /// [`NUM_LANDMARKS`] points in metres, centred between the hips, image-aligned
    /// axes (x right, y down, z away from the camera).
    pub world: Vec<[f32; 3]>,
    /// The landmark model's pose presence probability.
    pub pose_score: f32,
    /// Segmentation in the landmark crop.
    pub mask: CropMask,
}

impl Person {
    /// The segmentation probability for every pixel of a `width` x `height` photo
    /// (row-major), 0 outside the person's crop.
    pub fn mask_in_photo(&self, width: u32, height: u32) -> Vec<f32> {
        self.mask.in_photo(width, height)
    }

    /// The segmentation probability at photo pixel (x, y).
    pub fn mask_at(&self, x: f32, y: f32) -> f32 {
        self.mask.at(x, y)
    }

    /// Bounding box (x, y, w, h, photo pixels) of the landmarks whose visibility
    /// is at least `min_visibility`; `None` if there are none.
    pub fn landmark_box(&self, min_visibility: f32) -> Option<[f32; 4]> {
        let mut pts = self
            .landmarks
            .iter()
            .filter(|l| l.visibility >= min_visibility && l.x.is_finite() && l.y.is_finite());
        let first = pts.next()?;
        let init = [first.x, first.y, first.x, first.y];
        let [x0, y0, x1, y1] = pts.fold(init, |[x0, y0, x1, y1], l| {
            [x0.min(l.x), y0.min(l.y), x1.max(l.x), y1.max(l.y)]
        });
        Some([x0, y0, x1 - x0, y1 - y0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirror_pairs_swap_left_and_right() {
        for (i, &j) in LANDMARK_MIRROR.iter().enumerate() {
            assert_eq!(LANDMARK_MIRROR[j], i, "mirror is an involution");
            let swapped = LANDMARK_NAMES[i]
                .replace("left", "@")
                .replace("right", "left")
                .replace('@', "right");
            assert_eq!(LANDMARK_NAMES[j], swapped, "{i} <-> {j}");
        }
    }

    #[test]
    fn landmark_box_uses_visible_points() {
        let lm = |x, y, visibility| Landmark {
            x,
            y,
            z: 0.0,
            visibility,
            presence: 1.0,
        };
        let roi = Roi {
            cx: 0.0,
            cy: 0.0,
            size: 1.0,
            rotation: 0.0,
        };
        let p = Person {
            detection: Detection {
                score: 1.0,
                bbox: [0.0; 4],
                keypoints: [[0.0; 2]; 4],
                roi,
            },
            landmarks: vec![
                lm(10.0, 20.0, 0.9),
                lm(30.0, 5.0, 0.8),
                lm(500.0, 500.0, 0.1),
            ],
            world: vec![],
            pose_score: 1.0,
            mask: CropMask::from_logits(&[0.0; 4], 2, &roi),
        };
        assert_eq!(p.landmark_box(0.5), Some([10.0, 5.0, 20.0, 15.0]));
        assert_eq!(p.landmark_box(0.95), None);
        assert_eq!(p.landmark_box(0.0), Some([10.0, 5.0, 490.0, 495.0]));
    }
}
