//! Found people built by hand for the tests of `people` and `crowd`.

use densebody_pose::{Landmark, Person, Roi, NUM_LANDMARKS};

/// A person with `landmarks` whose detection is `roi` and whose mask is the
/// `side` x `side` grid of `logits` over it.
pub(crate) fn person(landmarks: Vec<Landmark>, roi: Roi, logits: &[f32], side: usize) -> Person {
    let half = roi.size * 0.5;
    Person {
        detection: densebody_pose::Detection {
            score: 1.0,
            bbox: [roi.cx - half, roi.cy - half, roi.cx + half, roi.cy + half],
            keypoints: [[0.0; 2]; 4],
            roi,
        },
        landmarks,
        world: vec![[0.0; 3]; NUM_LANDMARKS],
        pose_score: 1.0,
        mask: densebody_pose::CropMask::from_logits(logits, side, &roi),
    }
}
