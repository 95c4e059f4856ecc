//! The photo-to-avatar pipeline as a library: photo -> framing + crop -> UV
//! position map ([`Predictor`]) -> re-sampled vertices -> body fit -> export of one
//! reconstruction to several files, plus preview, staged (atomic) outputs and the
//! batch runner. [`Pipeline`] holds what is loaded once (body model, predictor, UV
//! tables) and is shared by the batch's worker threads.
//!
//! ```no_run
//! use densebody_pipeline::{OutputFile, PersonChoice, Pipeline, PipelineOptions, ReconstructOptions};
//! let pipeline = Pipeline::load(&PipelineOptions::default())?;
//! let out = std::path::Path::new("avatar.glb");
//! let outputs = [OutputFile::new(out, out)?];
//! let outcome = pipeline.reconstruct_file(
//!     "photo.jpg".as_ref(), &ReconstructOptions::default(), PersonChoice::Largest, &outputs, None)?;
//! println!("fit residual {:.1} mm", outcome.fit_residual_mm);
//! # Ok::<(), densebody_pipeline::PipelineError>(())
//! ```

// Deny, not forbid: `shared_model` allows the `unsafe impl` of yoke's derive.
#![deny(unsafe_code)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use densebody_body::BodyModel;
use densebody_net::PoseEvidence;
use densebody_photo::{CropBox, Photo, PhotoLimits};
use densebody_uvmap::UvMapper;
use image::RgbImage;

pub mod assets;
pub mod batch;
pub mod crowd;
pub mod error;
pub mod export;
pub mod flip;
pub mod framing;
pub mod guide;
pub mod options;
pub mod outcome;
pub mod people;
mod person_box;
pub mod predictor;
pub mod preview;
mod reconstruct;
pub mod scene;
mod shared_model;
pub mod staging;
#[cfg(test)]
mod test_person;
mod to_files;

pub use error::{ErrorKind, PipelineError, Result};
pub use guide::{
    guided_evidence, guided_options, Guide, GuidedEvidence, GUIDED_DENSE_WEIGHT,
    GUIDED_LANDMARK_WEIGHT, POSE_PRIOR_FILE, REGRESSOR_FILE,
};
pub use options::{
    output_format, Format, Influences, OutputFile, PipelineOptions, PoseModelChoice,
    ReconstructOptions, RestPose, RigPreset,
};
pub use outcome::{Outcome, PersonInfo, StageTimes};
pub use people::{keypoints_in_crop, PersonChoice};
pub use person_box::PersonBox;
pub use predictor::{NetPredictor, Predictor, TemplatePredictor};
pub use to_files::{all_people_outputs, scene_outputs, GroupOutputs, People, PhotoOp};

use framing::NormBox;
use shared_model::SharedFitModel;

/// A fit residual (mm) above which the result is reported as poor.
pub const POOR_RESIDUAL_MM: f64 = 40.0;

/// Median landmark reprojection error, as a share of the person's height, above
/// which a guided fit is reported as poor.
pub const POOR_REPROJECTION: f64 = 0.05;

/// A fit residual (mm) above which no body is taken to be in the photo.
pub const NO_PERSON_RESIDUAL_MM: f64 = 90.0;

/// A person the pose model found, with their box.
pub type FoundPerson = (densebody_pose::Person, PersonBox);

/// The default network weights ([`assets`]' search order, shared with `eval`); the
/// error lists the places tried.
pub fn default_weights() -> Result<PathBuf> {
    assets::find_weights().map_err(|e| PipelineError::BadInput(e.to_string()))
}

/// The body model at `path` (.safetensors asset, SMPL .npz/.pkl), or the embedded
/// one.
pub fn load_body(path: Option<&Path>) -> Result<BodyModel> {
    match path {
        Some(p) => BodyModel::load(p).map_err(|e| PipelineError::BadInput(e.to_string())),
        None => densebody_body::default_model()
            .map_err(|e| PipelineError::failed("the embedded body model cannot be loaded", e)),
    }
}

/// The pose model `choice` names (None when it is off).
pub fn load_pose(choice: &PoseModelChoice) -> Result<Option<densebody_pose::PoseModel>> {
    Ok(load_pose_from(choice)?.map(|(p, _)| p))
}

/// The pose model and the folder it came from.
fn load_pose_from(
    choice: &PoseModelChoice,
) -> Result<Option<(densebody_pose::PoseModel, PathBuf)>> {
    let (det, lm) = match choice {
        PoseModelChoice::Off => return Ok(None),
        PoseModelChoice::Dir(d) => assets::pose_files(d),
        PoseModelChoice::Default => {
            assets::find_pose_models().map_err(|e| PipelineError::BadInput(e.to_string()))?
        }
    };
    let dir = det.parent().map(Path::to_path_buf).unwrap_or_default();
    densebody_pose::PoseModel::load(&det, &lm)
        .map(|p| Some((p, dir)))
        .map_err(|e| PipelineError::BadInput(e.to_string()))
}

/// The people `pose` finds in `photo`, left to right, with their boxes (people
/// without a box are left out), and the detector's and the landmark model's time
/// (ms): the search of [`Pipeline::people`], for callers without a network.
pub fn find_people(
    pose: &densebody_pose::PoseModel,
    photo: &Photo,
) -> Result<(Vec<FoundPerson>, StageTimes)> {
    let (w, h) = photo.rgb.dimensions();
    let search = pose
        .search(&photo.rgb, &densebody_pose::DetectOptions::default())
        .map_err(|e| {
            PipelineError::failed(format!("finding people in {}", photo.path.display()), e)
        })?;
    let times = StageTimes {
        detector_ms: search.detector_ms,
        movenet_ms: search.movenet_ms,
        landmarks_ms: search.landmark_ms,
        detector_runs: search.detector_runs,
        movenet_runs: search.movenet_runs,
        landmark_runs: search.landmark_runs,
        ..StageTimes::default()
    };
    let found = search
        .people
        .into_iter()
        .filter_map(|p| people::body_box(&p, w, h).map(|b| (p, b)))
        .collect();
    Ok((found, times))
}

/// Everything loaded once per run.
pub struct Pipeline {
    /// The body model (shared: `Arc`) and the fitting model prepared on it.
    shared: SharedFitModel,
    mapper: UvMapper,
    predictor: Box<dyn Predictor>,
    pose: Option<densebody_pose::PoseModel>,
    /// The keypoint fit's landmark regressor and pose prior (with the pose model).
    guide: Option<Guide>,
    /// Bounds on input photos.
    pub limits: PhotoLimits,
}

impl Pipeline {
    /// Loads the body model and the network weights (`opts`).
    pub fn load(opts: &PipelineOptions) -> Result<Pipeline> {
        let model = load_body(opts.body.as_deref())?;
        let weights = match &opts.weights {
            Some(p) => p.clone(),
            None => default_weights()?,
        };
        let net = NetPredictor::open(&weights, opts.flip_test)?;
        let pipeline = Pipeline::new(model, Box::new(net))?.with_pose_choice(&opts.pose)?;
        if opts.flip_test && !pipeline.mapper.can_flip() {
            tracing::info!(
                "body model {} has no mirror table: no test-time flip averaging",
                pipeline.model().name
            );
        }
        Ok(pipeline)
    }

    /// A pipeline around any predictor (e.g. [`TemplatePredictor`] in tests).
    /// Refuses a predictor trained on another UV layout than the model's.
    pub fn new(model: BodyModel, predictor: Box<dyn Predictor>) -> Result<Pipeline> {
        Pipeline::with_shared_model(Arc::new(model), predictor)
    }

    /// [`Pipeline::new`] on a body model shared with the caller.
    pub fn with_shared_model(
        model: Arc<BodyModel>,
        predictor: Box<dyn Predictor>,
    ) -> Result<Pipeline> {
        let shared = SharedFitModel::new(model)?;
        let model = shared.model();
        let name = predictor.weights_name().unwrap_or_default();
        let mapper = UvMapper::for_model(model, predictor.resolution() as usize).map_err(|e| {
            PipelineError::BadInput(format!(
                "network weights {name} do not fit body model {}: {e}",
                model.name
            ))
        })?;
        if let Some(trained) = predictor.uv_layout() {
            if trained != mapper.layout_id() {
                return Err(PipelineError::BadInput(format!(
                    "network weights {name} were trained for UV layout {trained:?}, the body model uses {:?}",
                    mapper.layout_id()
                )));
            }
        }
        Ok(Pipeline {
            shared,
            mapper,
            predictor,
            pose: None,
            guide: None,
            limits: PhotoLimits::default(),
        })
    }

    /// Uses `pose` (or no pose model) to find and frame people.
    pub fn with_pose(mut self, pose: Option<densebody_pose::PoseModel>) -> Pipeline {
        self.pose = pose;
        self
    }

    /// Loads the pose model `choice` names and, from the same folder, the keypoint
    /// fit's landmark regressor (required) and pose prior (optional).
    pub fn with_pose_choice(mut self, choice: &PoseModelChoice) -> Result<Pipeline> {
        let Some((pose, dir)) = load_pose_from(choice)? else {
            self.pose = None;
            self.guide = None;
            return Ok(self);
        };
        let guide = Guide::load(&dir, self.model(), self.fit_model())?;
        self.pose = Some(pose);
        self.guide = Some(guide);
        Ok(self)
    }

    /// Whether a pose model frames the crops.
    pub fn has_pose_model(&self) -> bool {
        self.pose.is_some()
    }

    /// The people the pose model finds in `photo`, left to right, with their boxes
    /// (None without a pose model). What of each shows among the others:
    /// [`crowd::landmark_views`].
    pub fn people(&self, photo: &Photo) -> Result<Option<Vec<FoundPerson>>> {
        Ok(self.search_people(photo)?.map(|(p, _)| p))
    }

    /// [`Pipeline::people`] with the detector's and the landmark model's time (ms).
    fn search_people(&self, photo: &Photo) -> Result<Option<(Vec<FoundPerson>, StageTimes)>> {
        self.pose
            .as_ref()
            .map(|pm| find_people(pm, photo))
            .transpose()
    }

    /// The body model in use.
    pub fn model(&self) -> &BodyModel {
        self.shared.model()
    }

    /// The body model in use, shared.
    pub fn shared_model(&self) -> &Arc<BodyModel> {
        self.shared.shared_model()
    }

    /// The body model prepared for fitting.
    pub(crate) fn fit_model(&self) -> &densebody_fit::FitModel<'_> {
        self.shared.fit_model()
    }

    /// Network input and map resolution.
    pub fn resolution(&self) -> u32 {
        self.predictor.resolution()
    }

    /// The UV mapper at the predictor's resolution.
    pub fn mapper(&self) -> &UvMapper {
        &self.mapper
    }

    /// Crop pixels (and the pose model's evidence for the crop, where the network
    /// takes it) in, position map (R x R x 3, HWC) out.
    pub fn predict(&self, crop: &RgbImage, evidence: Option<&PoseEvidence>) -> Result<Vec<f32>> {
        self.predictor.predict(crop, evidence, &self.mapper)
    }

    /// What the network sees (RGB, RGB + pose evidence, or the evidence alone).
    pub fn network_input(&self) -> densebody_net::InputKind {
        self.predictor.input()
    }

    /// The guided fit's inputs for a person with `landmarks` (their `seen` and
    /// `in_view` flags, `world` landmarks) whose crop `crop` the network saw:
    /// [`guide::guided_evidence`] on this pipeline's body model.
    pub fn guided_evidence(
        &self,
        landmarks: &[densebody_pose::Landmark],
        seen: &[bool; densebody_pose::NUM_LANDMARKS],
        in_view: &[bool; densebody_pose::NUM_LANDMARKS],
        world: &[[f32; 3]],
        crop: &CropBox,
    ) -> GuidedEvidence {
        guide::guided_evidence(self.fit_model(), landmarks, seen, in_view, world, crop)
    }

    /// The evidence of `person` for the crop `crop`, when the network takes it.
    pub fn evidence_for(
        &self,
        person: &densebody_pose::Person,
        seen: &[bool; densebody_pose::NUM_LANDMARKS],
        crop: &CropBox,
    ) -> Result<Option<PoseEvidence>> {
        if !self.network_input().uses_pose() {
            return Ok(None);
        }
        people::evidence_in_crop(person, seen, crop, self.resolution() as usize)
            .map(Some)
            .map_err(|e| PipelineError::failed("the pose model's evidence for the network", e))
    }

    /// The map-frame x, y extent of the map's body pixels (for framing).
    fn body_extent(&self, map: &[f32]) -> Option<NormBox> {
        let raster = &self.mapper.raster;
        let pts = (0..raster.num_pixels())
            .filter(|&p| raster.in_support(p))
            .map(|p| [map[3 * p], map[3 * p + 1]]);
        framing::xy_extent(pts)
    }

    /// Counts non-finite values on the map's support (a broken network or input).
    fn non_finite(&self, map: &[f32]) -> usize {
        let raster = &self.mapper.raster;
        (0..raster.num_pixels())
            .filter(|&p| {
                raster.in_support(p) && !map[3 * p..3 * p + 3].iter().all(|v| v.is_finite())
            })
            .count()
    }
}
