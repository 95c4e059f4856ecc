//! One reconstruction: the chosen person (or, without a pose model, the network's
//! own framing), the network pass, the fit (keypoint-guided with the pose model)
//! and the outputs.

use std::path::Path;

use densebody_fit::FitResult;
use densebody_net::PoseEvidence;
use densebody_photo::{load_photo, CropBox, Photo};
use image::RgbImage;

use crate::framing::{self, FrameError, NormBox};
use crate::outcome::ms_since;
use crate::{
    crowd, export, people, preview, FoundPerson, Outcome, OutputFile, PersonBox, PersonChoice,
    PersonInfo, Pipeline, PipelineError, ReconstructOptions, Result, StageTimes,
    NO_PERSON_RESIDUAL_MM, POOR_REPROJECTION, POOR_RESIDUAL_MM,
};

impl Pipeline {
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
    /// see [`crate::staging`]).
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
                let boxes: Vec<PersonBox> = people.iter().map(|(_, b)| *b).collect();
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
                o.times.movenet_ms = pose_times.movenet_ms;
                o.times.movenet_runs = pose_times.movenet_runs;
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
        // Points that show a neighbour are no evidence of this person.
        let crowd::LandmarkViews {
            seen,
            in_view,
            crowded,
        } = crowd::landmark_views(people, index, w, h);
        let crop = body_box.crop(framing::DEFAULT_MARGIN);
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
            in_view,
            crowded,
            world: person.world.clone(),
            score: person.detection.score,
        };
        let mut warnings = Vec::new();
        let hidden = people::out_of_view(person, &in_view);
        if !hidden.is_empty() {
            warnings.push(format!(
                "only part of the person is in view ({} outside the photo or hidden): those limbs are guessed",
                hidden.join(", ")
            ));
        }
        let mut outcome = self.fit_and_export(FitRequest {
            photo,
            crop,
            map,
            person: Some(&info),
            opts,
            outputs,
            preview,
        })?;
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
        bbox: Option<PersonBox>,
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
        let mut outcome = self.fit_and_export(FitRequest {
            photo,
            crop: framed.crop,
            map: framed.map,
            person: None,
            opts,
            outputs,
            preview,
        })?;
        outcome.first_pass = framed.first_pass;
        outcome.times.network_ms = network_ms;
        Ok(outcome)
    }

    /// Re-samples the map and fits the body model (`fit_map`), judges the fit
    /// (`assess`) and writes the outputs (`write_outputs`).
    fn fit_and_export(&self, req: FitRequest<'_>) -> Result<Outcome> {
        let name = req.photo.path.display().to_string();
        let crop = req.crop;
        let mut times = StageTimes::default();
        let Fitted {
            fit,
            reprojection_px,
            landmark_pck,
        } = self.fit_map(&req, &name, &mut times)?;
        let residual = f64::from(fit.residual_mm);
        let warnings = assess(&fit, reprojection_px, req.person, name)?;
        self.write_outputs(&req, &fit, &mut times)?;
        Ok(Outcome {
            crop,
            first_pass: None,
            fit_residual_mm: residual,
            warnings,
            person: None,
            landmark_error_px: reprojection_px,
            landmark_pck,
            joints_3d: fit
                .smpl24_input
                .iter()
                .map(|p| p.map(|v| v / fit.scale))
                .collect(),
            times,
            fit: std::sync::Arc::new(fit),
        })
    }

    /// Re-samples the request's map and fits the body model: keypoint-guided when
    /// the pose model found the person, else to the map's vertices alone.
    fn fit_map(&self, req: &FitRequest<'_>, name: &str, times: &mut StageTimes) -> Result<Fitted> {
        let t = std::time::Instant::now();
        let targets = self
            .mapper
            .resample(&req.map)
            .map_err(|e| PipelineError::failed(format!("re-sampling the map of {name}"), e))?;
        times.resample_ms = ms_since(t);
        let t = std::time::Instant::now();
        let fitted = match (req.person, &self.guide) {
            (Some(p), Some(g)) => {
                let mut ev =
                    self.guided_evidence(&p.landmarks, &p.seen, &p.in_view, &p.world, &req.crop);
                crowd::hide_crowded(&mut ev.keypoints, &p.crowded);
                let opts = g.options();
                densebody_fit::fit_guided(
                    self.fit_model(),
                    &g.regressor,
                    Some((&targets, ev.dense_confidence.as_deref())),
                    &ev.keypoints,
                    &opts,
                )
                .map(|g| {
                    // Map-frame units to photo pixels: half the crop side per unit. Only
                    // the seen landmarks count: the fit also holds the guesses out of view
                    // weakly, but those are no measurement.
                    let to_px = req.crop.w / 2.0;
                    let mut errors: Vec<f64> = g
                        .reprojection
                        .iter()
                        .zip(&p.seen)
                        .filter_map(|(e, &seen)| e.filter(|_| seen))
                        .map(|e| f64::from(e) * to_px)
                        .collect();
                    errors.sort_by(f64::total_cmp);
                    let px = errors.get(errors.len() / 2).copied();
                    let h = p.body_box.h;
                    let share = |f: f64| {
                        let n = errors.iter().filter(|&&e| e <= f * h).count();
                        n as f64 / errors.len() as f64
                    };
                    let pck = (!errors.is_empty() && h > 0.0).then(|| [share(0.05), share(0.1)]);
                    (g.fit, px, pck)
                })
            }
            _ => densebody_fit::fit_vertices_prepared(
                self.fit_model(),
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
                    path: name.to_string(),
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
        Ok(Fitted {
            fit,
            reprojection_px,
            landmark_pck,
        })
    }

    /// Writes the outputs (and the preview) of a fitted request.
    fn write_outputs(
        &self,
        req: &FitRequest<'_>,
        fit: &FitResult,
        times: &mut StageTimes,
    ) -> Result<()> {
        let ctx = export::ExportContext {
            model: self.model(),
            fit,
            crop: req.crop,
            photo: req.photo,
            opts: req.opts,
            weights: self.predictor.weights_name(),
            person: req.person,
        };
        let t = std::time::Instant::now();
        export::write_all(&ctx, req.outputs)?;
        times.export_ms = ms_since(t);
        let t = std::time::Instant::now();
        if let Some(p) = req.preview {
            let marks: Vec<preview::Mark> = req
                .person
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
            preview::write_preview(p, &req.photo.rgb, self.model(), fit, &req.crop, &marks)?;
            times.preview_ms = ms_since(t);
        }
        Ok(())
    }
}

/// One crop's map to fit and export, with what the outputs need.
struct FitRequest<'a> {
    photo: &'a Photo,
    crop: CropBox,
    map: Vec<f32>,
    /// The person the pose model found (it guides the fit), if any.
    person: Option<&'a PersonInfo>,
    opts: &'a ReconstructOptions,
    outputs: &'a [OutputFile],
    preview: Option<&'a Path>,
}

/// A fitted body and, with the pose model, how its landmarks agree with the
/// detected ones (median distance in photo pixels; PCK at 5 and 10 % of the height).
struct Fitted {
    fit: FitResult,
    reprojection_px: Option<f64>,
    landmark_pck: Option<[f64; 2]>,
}

/// Whether a fit is a usable body, and its warnings. Without a `person` from the
/// pose model, a fit residual over [`NO_PERSON_RESIDUAL_MM`] means no person (the
/// only person test there is then).
fn assess(
    fit: &FitResult,
    reprojection_px: Option<f64>,
    person: Option<&PersonInfo>,
    name: String,
) -> Result<Vec<String>> {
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
        let h = p.body_box.h.max(p.body_box.w);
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
    Ok(warnings)
}
