//! What the keypoint-guided fit needs besides the body model, loaded once from the
//! pose model's folder (the landmark regressor, required; the pose prior,
//! optional), and the options the fit runs with: one definition for `reconstruct`,
//! `batch` and `densebody eval`.

use std::path::Path;
use std::sync::Arc;

use densebody_body::BodyModel;
use densebody_fit::{FitModel, GuidedOptions, LandmarkRegressor, PosePrior};

use crate::error::{PipelineError, Result};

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

/// The options the pipeline's guided fit runs with.
pub fn guided_options(prior: Option<Arc<PosePrior>>) -> GuidedOptions {
    GuidedOptions {
        pose_prior: prior,
        dense_weight: GUIDED_DENSE_WEIGHT,
        landmark_weight: GUIDED_LANDMARK_WEIGHT,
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
