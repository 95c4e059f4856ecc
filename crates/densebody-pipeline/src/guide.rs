//! What the keypoint-guided fit needs besides the body model, loaded once from the
//! pose model's folder (the landmark regressor, required; the pose prior,
//! optional), and the options the fit runs with: one definition for `reconstruct`,
//! `batch` and `densebody eval`.

use std::path::Path;
use std::sync::Arc;

use densebody_body::BodyModel;
use densebody_fit::{FitModel, GuidedOptions, LandmarkRegressor, PosePrior};

use densebody_photo::CropBox;
use densebody_pose::{Landmark, NUM_LANDMARKS};

use crate::error::{PipelineError, Result};
use crate::people;

/// File names of the keypoint fit's data, beside the pose model's files.
pub const REGRESSOR_FILE: &str = "landmark_regressor.safetensors";
pub const POSE_PRIOR_FILE: &str = "pose_prior.safetensors";

/// Weights of the keypoint-guided fit's dense (network map) and 2D landmark terms.
/// The landmarks come from a real-data model and decide the pose; the dense term
/// (the network's map, synthetic-trained) keeps the surface shape and depth. 0.2
/// was chosen on a validation split for the conditioned network (0.05, 0.2, 0.5:
/// docs/evaluation.md); the weaker RGB network's map wanted 0.05.
pub const GUIDED_DENSE_WEIGHT: f32 = 0.2;
pub const GUIDED_LANDMARK_WEIGHT: f32 = 1.0;
/// Weight of the world (3D) landmarks. Weak on our renders (depth error 144 mm
/// against the map's 112); raising it costs validation accuracy (0.15: +2 mm
/// PA-MPJPE, 0.3: +7 mm; docs/evaluation.md).
pub const GUIDED_WORLD_WEIGHT: f32 = 0.05;
/// The world term's gain on the landmarks of the limbs out of view. Those limbs
/// are left out of the dense term, so nothing but the landmark model's guess shows
/// their depth; at gain 1 the prior kept them in line with the torso (on real
/// photos a forward lean laid the whole body out diagonally in depth, legs
/// trailing a metre behind). A gain above 1 makes them world-led (see
/// `densebody_fit::Keypoints::world_gain`). 30 puts the 3D guess at 1.5 times
/// the 2D guess's weight: with the 2D guesses leading (gain 10) a head-and-
/// shoulders portrait got legs in a running stride, the 2D guesses far past the
/// frame being foreshortened against the body's bone lengths. On the validation
/// split with the lower body covered or cut off (`densebody eval --occlude`) gains
/// 3 to 30 are within 3 mm, 30 the best (docs/evaluation.md).
pub const OUT_OF_VIEW_WORLD_GAIN: f32 = 1.5 * GUIDED_LANDMARK_WEIGHT / GUIDED_WORLD_WEIGHT;

/// The options the pipeline's guided fit runs with.
pub fn guided_options(prior: Option<Arc<PosePrior>>) -> GuidedOptions {
    GuidedOptions {
        pose_prior: prior,
        dense_weight: GUIDED_DENSE_WEIGHT,
        landmark_weight: GUIDED_LANDMARK_WEIGHT,
        world_weight: GUIDED_WORLD_WEIGHT,
        ..GuidedOptions::default()
    }
}

/// The guided fit's data (see the module docs).
pub struct Guide {
    pub regressor: LandmarkRegressor,
    pub prior: Option<Arc<PosePrior>>,
}

impl Guide {
    /// Loads the data from the pose model's folder `dir`.
    pub fn load(dir: &Path, model: &BodyModel, fit_model: &FitModel<'_>) -> Result<Guide> {
        let bad = |e: densebody_fit::FitError| PipelineError::BadInput(e.to_string());
        let regressor = LandmarkRegressor::load(&dir.join(REGRESSOR_FILE), model).map_err(bad)?;
        let prior_path = dir.join(POSE_PRIOR_FILE);
        let prior = if prior_path.is_file() {
            Some(Arc::new(
                PosePrior::load(&prior_path, fit_model).map_err(bad)?,
            ))
        } else {
            tracing::info!(
                "no {}: the keypoint fit runs without the pose prior",
                prior_path.display()
            );
            None
        };
        Ok(Guide { regressor, prior })
    }

    /// The options of the fit with this guide's prior.
    pub fn options(&self) -> GuidedOptions {
        guided_options(self.prior.clone())
    }
}

/// The keypoint-guided fit's inputs for one person ([`guided_evidence`]).
#[derive(Debug, Clone)]
pub struct GuidedEvidence {
    /// The landmarks in the crop's map frame, with the fit's confidences.
    pub keypoints: densebody_fit::Keypoints,
    /// Per-vertex confidences of the dense term (None: all 1). The term keeps its
    /// weight: the vertices left share it (measured on cut-off real photos, that
    /// keeps the torso on the network's map where a share scaled down let the
    /// guesses of the limbs outside tilt it).
    pub dense_confidence: Option<Vec<f32>>,
}

/// What the keypoint-guided fit gets for a person with `landmarks` (their `seen`
/// and `in_view` flags, [`people::in_view`], and `world` landmarks), the network
/// having seen `crop`: the keypoints ([`people::fit_keypoints`]) and the dense
/// term's per-vertex confidences, 0 on the parts of the body out of view
/// ([`people::parts_out_of_view`]: past the frame or hidden behind something),
/// where the network's map shows nothing and the landmark model's guess and the
/// pose prior decide: the world landmarks of those parts get the gain
/// [`OUT_OF_VIEW_WORLD_GAIN`].
pub fn guided_evidence(
    fit_model: &FitModel<'_>,
    landmarks: &[Landmark],
    seen: &[bool; NUM_LANDMARKS],
    in_view: &[bool; NUM_LANDMARKS],
    world: &[[f32; 3]],
    crop: &CropBox,
) -> GuidedEvidence {
    let mut keypoints = people::fit_keypoints(landmarks, seen, in_view, world, crop);
    let parts = people::parts_out_of_view(in_view);
    if parts.is_empty() {
        return GuidedEvidence {
            keypoints,
            dense_confidence: None,
        };
    }
    // A body model without the SMPL-24 limb joints cannot say which vertices are
    // out of view: the whole map stays in the dense term then.
    let dense_confidence = match fit_model.vertices_below(&parts) {
        Ok(below) => Some(below.iter().map(|&b| if b { 0.0 } else { 1.0 }).collect()),
        Err(e) => {
            tracing::warn!("the dense term keeps the limbs out of view: {e}");
            None
        }
    };
    if dense_confidence.is_some() && keypoints.world.is_some() {
        let mut gain = vec![1.0; NUM_LANDMARKS];
        for l in people::landmarks_below(&parts) {
            gain[l] = OUT_OF_VIEW_WORLD_GAIN;
        }
        keypoints.world_gain = Some(gain);
    }
    GuidedEvidence {
        keypoints,
        dense_confidence,
    }
}
