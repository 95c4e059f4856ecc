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

use std::path::{Path, PathBuf};

use densebody_body::BodyModel;
use densebody_net::PoseEvidence;
use densebody_photo::{load_photo, CropBox, Photo, PhotoLimits};
use densebody_uvmap::UvMapper;
use image::RgbImage;

pub mod assets;
pub mod batch;
pub mod error;
pub mod export;
pub mod flip;
pub mod framing;
pub mod guide;
pub mod options;
pub mod people;
pub mod predictor;
pub mod preview;
pub mod staging;

pub use error::{ErrorKind, PipelineError, Result};
pub use guide::{
    guided_evidence, guided_options, Guide, GuidedEvidence, GUIDED_DENSE_WEIGHT,
    GUIDED_LANDMARK_WEIGHT, POSE_PRIOR_FILE, REGRESSOR_FILE,
};
pub use options::{
    output_format, Format, Influences, OutputFile, PipelineOptions, PoseModelChoice,
    ReconstructOptions, RestPose, RigPreset,
};
pub use people::{keypoints_in_crop, PersonChoice};
pub use predictor::{NetPredictor, Predictor, TemplatePredictor};

use framing::{FrameError, NormBox};

/// A fit residual (mm) above which the result is reported as poor.
pub const POOR_RESIDUAL_MM: f64 = 40.0;

/// Median landmark reprojection error, as a share of the person's height, above
/// which a guided fit is reported as poor.
pub const POOR_REPROJECTION: f64 = 0.05;

/// A fit residual (mm) above which no body is taken to be in the photo.
pub const NO_PERSON_RESIDUAL_MM: f64 = 90.0;

/// A person the pose model found, with their box (x, y, w, h, photo pixels).
pub type FoundPerson = (densebody_pose::Person, [f64; 4]);

/// The person a reconstruction is of, as the pose model saw them.
#[derive(Debug, Clone)]
pub struct PersonInfo {
    /// Index from the left among the people found.
    pub index: usize,
    /// How many people were found.
    pub count: usize,
    /// The person's box (x, y, w, h, photo pixels).
    pub body_box: [f64; 4],
    /// The 33 landmarks (photo pixels, visibility), BlazePose order.
    pub landmarks: Vec<densebody_pose::Landmark>,
    /// Whether each landmark was seen (visible and inside the photo).
    pub seen: [bool; densebody_pose::NUM_LANDMARKS],
    /// The 33 world landmarks (metres, hip-centred, camera axes).
    pub world: Vec<[f32; 3]>,
    /// The detector's score.
    pub score: f32,
}

/// What one reconstruction produced, besides its files.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The crop of the final network pass, photo pixels.
    pub crop: CropBox,
    /// The crop of the locating pass (None with a given box).
    pub first_pass: Option<CropBox>,
    /// Mean fitted-to-predicted vertex distance, millimetres.
    pub fit_residual_mm: f64,
    /// Non-fatal problems, e.g. a poor fit.
    pub warnings: Vec<String>,
    /// The person, when the pose model framed the crop.
    pub person: Option<PersonInfo>,
    /// Median distance (photo pixels) of the fitted body's landmarks from the
    /// detected ones (keypoint-guided fits only).
    pub landmark_error_px: Option<f64>,
    /// Share of the seen landmarks whose fitted position lies within 0.05 and 0.1
    /// of the person's box height of the detected one (PCK against the landmark
    /// model: does the fit follow the evidence?); keypoint-guided fits only.
    pub landmark_pck: Option<[f64; 2]>,
    /// Wall time of each stage of this reconstruction.
    pub times: StageTimes,
}

/// Wall time of each stage of one reconstruction, milliseconds (0 for a stage that
/// did not run). `densebody bench pipeline` reports them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Reading and decoding the photo.
    pub decode_ms: f64,
    /// The person detector (every window searched).
    pub detector_ms: f64,
    /// The landmark model (every candidate confirmed).
    pub landmarks_ms: f64,
    /// Cropping, input encoding and the network passes (framing and flip views
    /// included).
    pub network_ms: f64,
    /// Re-sampling the map to vertices.
    pub resample_ms: f64,
    /// The body fit.
    pub fit_ms: f64,
    /// Building and writing the outputs (texture baking included).
    pub export_ms: f64,
    /// Drawing the preview.
    pub preview_ms: f64,
    /// Detector runs (the whole photo and each window searched).
    pub detector_runs: usize,
    /// Landmark-model runs (each candidate person).
    pub landmark_runs: usize,
}

impl StageTimes {
    /// The stages as (name, ms), in pipeline order.
    pub fn stages(&self) -> [(&'static str, f64); 8] {
        [
            ("decode", self.decode_ms),
            ("detector", self.detector_ms),
            ("landmarks", self.landmarks_ms),
            ("network", self.network_ms),
            ("resample", self.resample_ms),
            ("fit", self.fit_ms),
            ("export", self.export_ms),
            ("preview", self.preview_ms),
        ]
    }

    pub fn total_ms(&self) -> f64 {
        self.stages().iter().map(|s| s.1).sum()
    }
}

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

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

/// Everything loaded once per run.
pub struct Pipeline {
    model: &'static BodyModel,
    fit_model: densebody_fit::FitModel<'static>,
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
                pipeline.model.name
            );
        }
        Ok(pipeline)
    }

    /// A pipeline around any predictor (e.g. [`TemplatePredictor`] in tests).
    /// Refuses a predictor trained on another UV layout than the model's.
    pub fn new(model: BodyModel, predictor: Box<dyn Predictor>) -> Result<Pipeline> {
        // The model lives for the whole process; leaking it lets the prepared fitting
        // model borrow it without a self-referential struct.
        let model: &'static BodyModel = Box::leak(Box::new(model));
        let fit_model = densebody_fit::FitModel::new(model)
            .map_err(|e| PipelineError::BadInput(format!("body model {}: {e}", model.name)))?;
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
            model,
            fit_model,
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
        let guide = Guide::load(&dir, self.model, &self.fit_model)?;
        self.pose = Some(pose);
        self.guide = Some(guide);
        Ok(self)
    }

    /// Whether a pose model frames the crops.
    pub fn has_pose_model(&self) -> bool {
        self.pose.is_some()
    }

    /// The people the pose model finds in `photo`, left to right, with their boxes
    /// (None without a pose model).
    pub fn people(&self, photo: &Photo) -> Result<Option<Vec<FoundPerson>>> {
        Ok(self.search_people(photo)?.map(|(p, _)| p))
    }

    /// [`Pipeline::people`] with the detector's and the landmark model's time (ms).
    fn search_people(&self, photo: &Photo) -> Result<Option<(Vec<FoundPerson>, StageTimes)>> {
        let Some(pm) = &self.pose else {
            return Ok(None);
        };
        let (w, h) = photo.rgb.dimensions();
        let search = pm
            .search(&photo.rgb, &densebody_pose::DetectOptions::default())
            .map_err(|e| {
                PipelineError::failed(format!("finding people in {}", photo.path.display()), e)
            })?;
        let times = StageTimes {
            detector_ms: search.detector_ms,
            landmarks_ms: search.landmark_ms,
            detector_runs: search.detector_runs,
            landmark_runs: search.landmark_runs,
            ..StageTimes::default()
        };
        let found = search
            .people
            .into_iter()
            .filter_map(|p| people::body_box(&p, w, h).map(|b| (p, b)))
            .collect();
        Ok(Some((found, times)))
    }

    /// The body model in use.
    pub fn model(&self) -> &BodyModel {
        self.model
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

    /// The guided fit's inputs for a person with `landmarks` (their `seen` flags,
    /// `world` landmarks) in a `width` x `height` photo whose crop `crop` the
    /// network saw: [`guide::guided_evidence`] on this pipeline's body model.
    pub fn guided_evidence(
        &self,
        landmarks: &[densebody_pose::Landmark],
        seen: &[bool; densebody_pose::NUM_LANDMARKS],
        world: &[[f32; 3]],
        crop: &CropBox,
        width: u32,
        height: u32,
    ) -> GuidedEvidence {
        guide::guided_evidence(&self.fit_model, landmarks, seen, world, crop, width, height)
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

    /// Reads `path` and reconstructs it (see [`Pipeline::reconstruct`]).
    pub fn reconstruct_file(
        &self,
        path: &Path,
        opts: &ReconstructOptions,
        choice: PersonChoice,
        outputs: &[OutputFile],
        preview: Option<&Path>,
    ) -> Result<Outcome> {
        let t = std::time::Instant::now();
        let photo = load_photo(path, &self.limits)?;
        let decode_ms = ms_since(t);
        let mut o = self.reconstruct(&photo, opts, choice, outputs, preview)?;
        o.times.decode_ms = decode_ms;
        Ok(o)
    }

    /// Finds the chosen person, frames, predicts, fits and writes each of `outputs`
    /// to its `write_to` path (callers pass temp names and rename them on success,
    /// see [`staging`]).
    pub fn reconstruct(
        &self,
        photo: &Photo,
        opts: &ReconstructOptions,
        choice: PersonChoice,
        outputs: &[OutputFile],
        preview: Option<&Path>,
    ) -> Result<Outcome> {
        match self.search_people(photo)? {
            Some((people, pose_times)) => {
                let boxes: Vec<[f64; 4]> = people.iter().map(|(_, b)| *b).collect();
                let name = photo.path.display().to_string();
                if people.is_empty() {
                    return Err(PipelineError::NoPerson {
                        path: name,
                        reason: "the person detector found nobody".into(),
                    });
                }
                let Some(i) = people::choose(&boxes, choice) else {
                    return Err(match choice {
                        PersonChoice::Index(n) => PipelineError::Options(format!(
                            "--person {n}: {name} shows {} people (0 to {})",
                            people.len(),
                            people.len() - 1
                        )),
                        _ => PipelineError::NoPerson {
                            path: name,
                            reason: "no person found inside the given box".into(),
                        },
                    });
                };
                let mut o = self.reconstruct_person(photo, &people, i, opts, outputs, preview)?;
                o.times.detector_ms = pose_times.detector_ms;
                o.times.landmarks_ms = pose_times.landmarks_ms;
                o.times.detector_runs = pose_times.detector_runs;
                o.times.landmark_runs = pose_times.landmark_runs;
                Ok(o)
            }
            None => {
                let bbox = match choice {
                    PersonChoice::Box(b) => Some(b),
                    _ => None,
                };
                self.reconstruct_unguided(photo, opts, bbox, outputs, preview)
            }
        }
    }

    /// Reconstructs person `index` of `people` (from [`Pipeline::people`]): the
    /// crop comes from the person's box, one network pass (flip averaged).
    pub fn reconstruct_person(
        &self,
        photo: &Photo,
        people: &[FoundPerson],
        index: usize,
        opts: &ReconstructOptions,
        outputs: &[OutputFile],
        preview: Option<&Path>,
    ) -> Result<Outcome> {
        let name = photo.path.display().to_string();
        let Some((person, body_box)) = people.get(index) else {
            return Err(PipelineError::Options(format!(
                "person {index}: {name} shows {} people",
                people.len()
            )));
        };
        let (w, h) = photo.rgb.dimensions();
        let seen = people::seen(person, w, h);
        let crop = people::crop_around(*body_box, framing::DEFAULT_MARGIN);
        let t = std::time::Instant::now();
        let crop_rgb = densebody_photo::crop_resize(&photo.rgb, &crop, self.resolution());
        let evidence = self.evidence_for(person, &seen, &crop)?;
        let map = self.checked_predict(&crop_rgb, evidence.as_ref(), &name)?;
        let network_ms = ms_since(t);
        let info = PersonInfo {
            index,
            count: people.len(),
            body_box: *body_box,
            landmarks: person.landmarks.clone(),
            seen,
            world: person.world.clone(),
            score: person.detection.score,
        };
        let mut warnings = Vec::new();
        let outside = people::outside_photo(person, w, h);
        if !outside.is_empty() {
            warnings.push(format!(
                "only part of the person is in the photo ({} not in it): the limbs outside it are guessed",
                outside.join(", ")
            ));
        }
        let mut outcome =
            self.fit_and_export(photo, crop, map, Some(&info), opts, outputs, preview)?;
        outcome.times.network_ms = network_ms;
        warnings.append(&mut outcome.warnings);
        outcome.warnings = warnings;
        outcome.person = Some(info);
        Ok(outcome)
    }

    /// The network's map of a crop, refused if it holds non-finite values.
    fn checked_predict(
        &self,
        crop: &RgbImage,
        evidence: Option<&PoseEvidence>,
        name: &str,
    ) -> Result<Vec<f32>> {
        let map = self.predict(crop, evidence)?;
        let bad = self.non_finite(&map);
        if bad > 0 {
            return Err(PipelineError::Failed(format!(
                "the network predicted {bad} non-finite (NaN/inf) map pixels for {name}"
            )));
        }
        Ok(map)
    }

    /// Without a pose model: the network frames the person (two passes, or one
    /// inside a given box) and the fit residual decides whether a body is there.
    fn reconstruct_unguided(
        &self,
        photo: &Photo,
        opts: &ReconstructOptions,
        bbox: Option<[f64; 4]>,
        outputs: &[OutputFile],
        preview: Option<&Path>,
    ) -> Result<Outcome> {
        let name = photo.path.display().to_string();
        let predict = |crop: &RgbImage| -> Result<(Vec<f32>, Option<NormBox>)> {
            let map = self.checked_predict(crop, None, &name)?;
            let extent = self.body_extent(&map);
            Ok((map, extent))
        };
        let res = self.resolution();
        let margin = framing::DEFAULT_MARGIN;
        let t = std::time::Instant::now();
        let framed = match bbox {
            Some(b) => framing::frame_with_box(&photo.rgb, b, res, margin, &name, predict),
            None => framing::auto_frame(&photo.rgb, res, margin, &name, predict),
        }
        .map_err(|e| match e {
            FrameError::NoPerson { .. } => PipelineError::BadInput(e.to_string()),
            FrameError::Predict(inner) => match inner.downcast::<PipelineError>() {
                Ok(p) => *p,
                Err(other) => PipelineError::Failed(other.to_string()),
            },
            other => PipelineError::Failed(other.to_string()),
        })?;
        let network_ms = ms_since(t);
        let mut outcome =
            self.fit_and_export(photo, framed.crop, framed.map, None, opts, outputs, preview)?;
        outcome.first_pass = framed.first_pass;
        outcome.times.network_ms = network_ms;
        Ok(outcome)
    }

    /// Re-samples the map, fits the body model and writes the outputs. Without a
    /// `person` from the pose model, a fit residual over [`NO_PERSON_RESIDUAL_MM`]
    /// means no person (the only person test there is then).
    #[allow(clippy::too_many_arguments)]
    fn fit_and_export(
        &self,
        photo: &Photo,
        crop: CropBox,
        map: Vec<f32>,
        person: Option<&PersonInfo>,
        opts: &ReconstructOptions,
        outputs: &[OutputFile],
        preview: Option<&Path>,
    ) -> Result<Outcome> {
        let name = photo.path.display().to_string();
        let mut times = StageTimes::default();
        let t = std::time::Instant::now();
        let targets = self
            .mapper
            .resample(&map)
            .map_err(|e| PipelineError::failed(format!("re-sampling the map of {name}"), e))?;
        times.resample_ms = ms_since(t);
        let t = std::time::Instant::now();
        let fitted = match (person, &self.guide) {
            (Some(p), Some(g)) => {
                let (w, h) = photo.rgb.dimensions();
                let ev = self.guided_evidence(&p.landmarks, &p.seen, &p.world, &crop, w, h);
                let opts = g.options();
                densebody_fit::fit_guided(
                    &self.fit_model,
                    &g.regressor,
                    Some((&targets, ev.dense_confidence.as_deref())),
                    &ev.keypoints,
                    &opts,
                )
                .map(|g| {
                    // Map-frame units to photo pixels: half the crop side per unit. Only
                    // the seen landmarks count: the fit also holds the guesses outside
                    // the photo, weakly, but those are no measurement.
                    let to_px = crop.w / 2.0;
                    let mut errors: Vec<f64> = g
                        .reprojection
                        .iter()
                        .zip(&p.seen)
                        .filter_map(|(e, &seen)| e.filter(|_| seen))
                        .map(|e| f64::from(e) * to_px)
                        .collect();
                    errors.sort_by(f64::total_cmp);
                    let px = errors.get(errors.len() / 2).copied();
                    let h = p.body_box[3];
                    let share = |f: f64| {
                        let n = errors.iter().filter(|&&e| e <= f * h).count();
                        n as f64 / errors.len() as f64
                    };
                    let pck = (!errors.is_empty() && h > 0.0).then(|| [share(0.05), share(0.1)]);
                    (g.fit, px, pck)
                })
            }
            _ => densebody_fit::fit_vertices_prepared(
                &self.fit_model,
                &targets,
                None,
                &densebody_fit::FitOptions::default(),
            )
            .map(|f| (f, None, None)),
        };
        times.fit_ms = ms_since(t);
        let (fit, reprojection_px, landmark_pck) = match fitted {
            Ok(f) => f,
            // The targets are finite (checked above), so an input the fitter refuses
            // (e.g. a mirror image) means the prediction is no body at all.
            Err(e @ densebody_fit::FitError::Input(_)) => {
                return Err(PipelineError::NoPerson {
                    path: name,
                    reason: format!("the network's prediction is not a body ({e})"),
                })
            }
            Err(e) => {
                return Err(PipelineError::failed(
                    format!("fitting the body model to {name} failed"),
                    e,
                ))
            }
        };
        let residual = f64::from(fit.residual_mm);
        if !residual.is_finite() || fit.vertices_input.iter().flatten().any(|v| !v.is_finite()) {
            return Err(PipelineError::Failed(format!(
                "the body fit for {name} diverged (non-finite result)"
            )));
        }
        if person.is_none() && residual > NO_PERSON_RESIDUAL_MM {
            return Err(PipelineError::NoPerson {
                path: name,
                reason: format!("no body fits the network's prediction (fit residual {residual:.0} mm, over {NO_PERSON_RESIDUAL_MM} mm)"),
            });
        }
        let mut warnings = Vec::new();
        if let (Some(px), Some(p)) = (reprojection_px, person) {
            // With the pose model the landmarks are the evidence; the dense
            // residual measures the distance to the network's map, which the
            // keypoint fit is allowed to leave.
            let h = p.body_box[3].max(p.body_box[2]);
            if px > POOR_REPROJECTION * h {
                warnings.push(format!(
                    "poor result: the fitted body's landmarks are {px:.0} px (median) from the detected ones, over {:.0} % of the person's height",
                    100.0 * POOR_REPROJECTION
                ));
            }
        } else if residual > POOR_RESIDUAL_MM {
            warnings.push(format!(
                "poor result: fit residual {residual:.1} mm (over {POOR_RESIDUAL_MM} mm); is one person fully visible? try --person or --bbox"
            ));
        }
        let ctx = export::ExportContext {
            model: self.model,
            fit: &fit,
            crop,
            photo,
            opts,
            weights: self.predictor.weights_name(),
            person,
        };
        let t = std::time::Instant::now();
        export::write_all(&ctx, outputs)?;
        times.export_ms = ms_since(t);
        let t = std::time::Instant::now();
        if let Some(p) = preview {
            let marks: Vec<preview::Mark> = person
                .map(|i| {
                    i.landmarks
                        .iter()
                        .zip(i.seen)
                        .map(|(l, seen)| preview::Mark {
                            x: l.x,
                            y: l.y,
                            seen,
                        })
                        .collect()
                })
                .unwrap_or_default();
            preview::write_preview(p, &photo.rgb, self.model, &fit, &crop, &marks)?;
            times.preview_ms = ms_since(t);
        }
        Ok(Outcome {
            crop,
            first_pass: None,
            fit_residual_mm: residual,
            warnings,
            person: None,
            landmark_error_px: reprojection_px,
            landmark_pck,
            times,
        })
    }
}
