//! The two-stage pipeline: detector on the letterboxed photo, landmark model on
//! each person's rotated crop.

use crate::anchors::{DETECTOR_INPUT, NUM_ANCHORS};
use crate::detection::{decode_detections_above, Detection, DETECTOR_COORDS, MIN_SCORE};
use crate::landmarks::{
    decode_landmarks, decode_world, project, refine_with_heatmap, HEATMAP_KERNEL, HEATMAP_SIDE,
    LANDMARK_INPUT, MODEL_LANDMARKS,
};
use crate::mask::CropMask;
use crate::model::Net;
use crate::movenet::{decode_movenet, MovenetHeads, MovenetPerson, MOVENET_GRID, MOVENET_INPUT};
use crate::multi::DetectOptions;
use crate::paths::MOVENET_FILE;
use crate::roi::Roi;
use crate::warp::{to_tensor, warp_fixed, Border};
use crate::{Person, PoseError, NUM_LANDMARKS};
use image::RgbImage;
use std::path::Path;

/// The landmark model's pose presence must reach this to keep the person.
pub const MIN_POSE_SCORE: f32 = 0.5;

/// The landmark model's auxiliary points that align its next crop: the hips'
/// centre and a point on the circle through the shoulders (like the detector's
/// keypoints 0 and 1).
const AUX_HIPS: usize = NUM_LANDMARKS;
const AUX_SCALE: usize = NUM_LANDMARKS + 1;

/// The models, loaded once; `Send + Sync`, so batch workers can share one.
pub struct PoseModel {
    detector: Net,
    landmarks: Net,
    /// The second person detector (MoveNet MultiPose), when its file is there.
    movenet: Option<Net>,
}

impl std::fmt::Debug for PoseModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PoseModel")
            .field("detector", &self.detector.path())
            .field("landmarks", &self.landmarks.path())
            .field("movenet", &self.movenet.as_ref().map(Net::path))
            .finish()
    }
}

impl PoseModel {
    /// Loads `pose_detection.onnx` and `pose_landmark_heavy.onnx`, and
    /// [`MOVENET_FILE`] from the detector's folder when it is there (a folder
    /// without it, as before MoveNet was added, gives BlazePose's detector
    /// alone; a MoveNet file that is there but does not load is an error).
    pub fn load(detector: &Path, landmarks: &Path) -> Result<PoseModel, PoseError> {
        let movenet = detector
            .parent()
            .map(|d| d.join(MOVENET_FILE))
            .filter(|p| p.exists());
        PoseModel::load_with(detector, landmarks, movenet.as_deref())
    }

    /// [`PoseModel::load`] with the MoveNet file named (`None`: without MoveNet).
    pub fn load_with(
        detector: &Path,
        landmarks: &Path,
        movenet: Option<&Path>,
    ) -> Result<PoseModel, PoseError> {
        let detector = Net::load(
            detector,
            DETECTOR_INPUT,
            &[
                ("box regressors", NUM_ANCHORS * DETECTOR_COORDS),
                ("score logits", NUM_ANCHORS),
            ],
        )?;
        let side = LANDMARK_INPUT;
        let landmarks = Net::load(
            landmarks,
            side,
            &[
                ("landmarks", MODEL_LANDMARKS * 5),
                ("pose presence", 1),
                ("segmentation", side * side),
                ("heatmap", HEATMAP_SIDE * HEATMAP_SIDE * MODEL_LANDMARKS),
                ("world landmarks", MODEL_LANDMARKS * 3),
            ],
        )?;
        let cells = MOVENET_GRID * MOVENET_GRID;
        let heads = MovenetHeads::OUTPUTS.map(|(name, channels)| (name, cells * channels));
        let movenet = movenet
            .map(|p| Net::load_named(p, MOVENET_INPUT, &heads))
            .transpose()?;
        Ok(PoseModel {
            detector,
            landmarks,
            movenet,
        })
    }

    /// Whether the MoveNet detector is loaded.
    pub fn has_movenet(&self) -> bool {
        self.movenet.is_some()
    }

    /// MoveNet on the letterboxed photo: its six people (strongest centre
    /// first, weak ones included), in photo pixels. `Ok(None)` when MoveNet is
    /// not loaded.
    pub fn movenet_people(
        &self,
        photo: &RgbImage,
    ) -> Result<Option<Vec<MovenetPerson>>, PoseError> {
        let (w, h) = photo.dimensions();
        self.movenet_people_in(photo, Roi::letterbox(w, h))
    }

    /// MoveNet on the square `region` of the photo (upright; the part outside
    /// the photo black, as the letterbox): its six people in photo pixels.
    pub fn movenet_people_in(
        &self,
        photo: &RgbImage,
        region: Roi,
    ) -> Result<Option<Vec<MovenetPerson>>, PoseError> {
        let Some(out) = self.movenet_outputs_in(photo, region)? else {
            return Ok(None);
        };
        let [center, keypoint_heatmap, keypoint_regression, keypoint_offset, box_scale, box_offset] =
            &out[..]
        else {
            return Err(PoseError::BadOutputShape {
                tensor: "MoveNet outputs".into(),
                expected: 6,
                got: out.len(),
            });
        };
        let heads = MovenetHeads {
            center,
            keypoint_heatmap,
            keypoint_regression,
            keypoint_offset,
            box_scale,
            box_offset,
        };
        let to_photo = region.crop_transform(MOVENET_INPUT);
        Ok(Some(
            decode_movenet(&heads)?
                .iter()
                .map(|p| p.to_photo(&to_photo))
                .collect(),
        ))
    }

    /// MoveNet's six raw heads on the letterboxed photo (in
    /// [`MovenetHeads::OUTPUTS`] order), before [`decode_movenet`]; `Ok(None)`
    /// when MoveNet is not loaded.
    pub fn movenet_outputs(&self, photo: &RgbImage) -> Result<Option<Vec<Vec<f32>>>, PoseError> {
        let (w, h) = photo.dimensions();
        self.movenet_outputs_in(photo, Roi::letterbox(w, h))
    }

    /// [`PoseModel::movenet_outputs`] on the square `region` of the photo.
    pub fn movenet_outputs_in(
        &self,
        photo: &RgbImage,
        region: Roi,
    ) -> Result<Option<Vec<Vec<f32>>>, PoseError> {
        let Some(net) = &self.movenet else {
            return Ok(None);
        };
        let (w, h) = photo.dimensions();
        if w == 0 || h == 0 {
            return Err(PoseError::BadPhoto {
                width: w,
                height: h,
                problem: "the photo is empty".into(),
            });
        }
        if !region.is_finite() || region.size <= 0.0 {
            return Err(PoseError::BadPhoto {
                width: w,
                height: h,
                problem: format!("MoveNet region {region:?} is empty or not finite"),
            });
        }
        let input = to_tensor(
            &warp_fixed(
                photo,
                &region.crop_homography(MOVENET_INPUT),
                MOVENET_INPUT,
                Border::Zero,
            ),
            0.0,
            255.0,
        );
        net.run(input).map(Some)
    }

    /// Every person found with the default [`DetectOptions`] (the whole photo,
    /// then overlapping windows), left to right (by detection box centre).
    pub fn people(&self, photo: &RgbImage) -> Result<Vec<Person>, PoseError> {
        self.people_with(photo, &DetectOptions::default())
    }

    /// The detector stage alone: every detection above [`crate::MIN_SCORE`] after
    /// weighted NMS, left to right.
    pub fn detect(&self, photo: &RgbImage) -> Result<Vec<Detection>, PoseError> {
        self.detect_above(photo, MIN_SCORE)
    }

    /// [`PoseModel::detect`] with another score threshold (see
    /// [`crate::decode_detections_above`]).
    pub fn detect_above(
        &self,
        photo: &RgbImage,
        min_score: f32,
    ) -> Result<Vec<Detection>, PoseError> {
        let (regressors, logits) = self.detector_outputs(photo)?;
        let (w, h) = photo.dimensions();
        decode_detections_above(&regressors, &logits, w, h, min_score)
    }

    /// The detector's raw outputs on the letterboxed photo: box regressors and
    /// score logits.
    pub(crate) fn detector_outputs(
        &self,
        photo: &RgbImage,
    ) -> Result<(Vec<f32>, Vec<f32>), PoseError> {
        let (w, h) = photo.dimensions();
        if w == 0 || h == 0 {
            return Err(PoseError::BadPhoto {
                width: w,
                height: h,
                problem: "the photo is empty".into(),
            });
        }
        let t = Roi::letterbox(w, h).crop_homography(DETECTOR_INPUT);
        let input = to_tensor(
            &warp_fixed(photo, &t, DETECTOR_INPUT, Border::Zero),
            -1.0,
            1.0,
        );
        let out = self.detector.run(input)?;
        let [regressors, logits]: [Vec<f32>; 2] =
            out.try_into()
                .map_err(|out: Vec<Vec<f32>>| PoseError::BadOutputShape {
                    tensor: "detector outputs".into(),
                    expected: 2,
                    got: out.len(),
                })?;
        Ok((regressors, logits))
    }

    /// The landmark stage for one detection. `None` when the model says there is
    /// no pose in the crop (presence below [`MIN_POSE_SCORE`]) or the ROI is
    /// degenerate.
    pub fn landmarks(
        &self,
        photo: &RgbImage,
        det: &Detection,
    ) -> Result<Option<Person>, PoseError> {
        Ok(self
            .landmarks_above(photo, det, MIN_POSE_SCORE)?
            .map(|(person, _)| person))
    }

    /// [`PoseModel::landmarks`], keeping the person when the pose presence is at
    /// least `min_pose_score`; also returns the ROI the landmark model itself
    /// puts on the person (from its two auxiliary alignment points, as MediaPipe
    /// tracks people from frame to frame).
    pub(crate) fn landmarks_above(
        &self,
        photo: &RgbImage,
        det: &Detection,
        min_pose_score: f32,
    ) -> Result<Option<(Person, Roi)>, PoseError> {
        let (w, h) = photo.dimensions();
        if w == 0 || h == 0 {
            return Err(PoseError::BadPhoto {
                width: w,
                height: h,
                problem: "the photo is empty".into(),
            });
        }
        let roi = det.roi;
        if !roi.is_finite() || roi.size <= 0.0 {
            return Ok(None);
        }
        let side = LANDMARK_INPUT;
        let crop = warp_fixed(photo, &roi.crop_homography(side), side, Border::Replicate);
        let out = self.landmarks.run(to_tensor(&crop, 0.0, 1.0))?;
        let [raw, presence, segmentation, heatmap, world] = &out[..] else {
            return Err(PoseError::BadOutputShape {
                tensor: "landmark model outputs".into(),
                expected: 5,
                got: out.len(),
            });
        };
        let pose_score = presence.first().copied().unwrap_or(f32::NAN);
        if pose_score.is_nan() || pose_score < min_pose_score {
            return Ok(None);
        }
        let mut crop_lms = decode_landmarks(raw)?;
        refine_with_heatmap(&mut crop_lms, heatmap, HEATMAP_SIDE, HEATMAP_KERNEL)?;
        let mut landmarks: Vec<_> = crop_lms.iter().map(|l| project(l, &roi, w)).collect();
        let own_roi = Roi::from_keypoints(
            [landmarks[AUX_HIPS].x, landmarks[AUX_HIPS].y],
            [landmarks[AUX_SCALE].x, landmarks[AUX_SCALE].y],
        );
        landmarks.truncate(NUM_LANDMARKS);
        let mut world = decode_world(world, &roi)?;
        world.truncate(NUM_LANDMARKS);
        let person = Person {
            detection: det.clone(),
            landmarks,
            world,
            pose_score,
            mask: CropMask::from_logits(segmentation, side, &roi),
        };
        Ok(Some((person, own_roi)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_model_is_send_and_sync() {
        fn check<T: Send + Sync>() {}
        check::<PoseModel>();
    }
}
