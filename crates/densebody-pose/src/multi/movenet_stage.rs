//! The search's MoveNet stage: MoveNet's people as candidates, checked like
//! window candidates (upright, a pose in the crop, plausible landmarks, not
//! someone already found).

use super::{ms_since, plausible, same_person, same_region, threshold, Candidate, Search};
use super::{DetectOptions, Source, Verdict};
use crate::movenet::{movenet_detection, MIN_KEYPOINT_SCORE};
use crate::roi::{normalize_radians, Roi};
use crate::{Person, PoseError, PoseModel};
use image::RgbImage;
use std::time::Instant;

impl PoseModel {
    /// Runs MoveNet on `photo` and checks its people scoring at least
    /// [`DetectOptions::min_movenet_score`], strongest first; the people kept
    /// join `kept`, every crop checked joins `checked`.
    pub(super) fn movenet_stage(
        &self,
        photo: &RgbImage,
        opts: &DetectOptions,
        s: &mut Search,
        kept: &mut Vec<(Person, Roi)>,
        checked: &mut Vec<Roi>,
    ) -> Result<(), PoseError> {
        let (w, h) = photo.dimensions();
        let t = Instant::now();
        let Some(mut found) = self.movenet_people(photo)? else {
            return Ok(());
        };
        s.movenet_runs += 1;
        s.movenet_ms += ms_since(t);
        let min_score = threshold(opts.min_movenet_score, 0.2);
        // False for NaN scores too.
        found.retain(|p| p.score >= min_score);
        found.sort_by(|a, b| b.score.total_cmp(&a.score));
        for p in &found {
            let Some(det) = movenet_detection(p, MIN_KEYPOINT_SCORE) else {
                let [x0, y0, x1, y1] = p.bbox;
                let centre = [0.5 * (x0 + x1), 0.5 * (y0 + y1)];
                let roi = Roi::from_keypoints(centre, centre);
                s.candidates.push(Candidate {
                    detection: crate::Detection {
                        score: p.score,
                        bbox: [x0, y0, x1 - x0, y1 - y0],
                        keypoints: [centre; crate::detection::NUM_KEYPOINTS],
                        roi,
                    },
                    window: None,
                    support: 1,
                    verdict: Verdict::NoCrop,
                    source: Source::Movenet,
                });
                continue;
            };
            // False for NaN too.
            let upright = normalize_radians(det.roi.rotation).abs() <= opts.max_tilt;
            let verdict = if checked.iter().any(|r| same_region(r, &det.roi)) {
                Verdict::SameRegion
            } else if !upright {
                Verdict::Tilted
            } else if s.landmark_runs >= opts.max_landmark_runs {
                Verdict::OverBudget
            } else {
                checked.push(det.roi);
                match self.check(photo, &det, s, |q| {
                    kept.iter().any(|(k, _)| same_person(k, q, w, h))
                })? {
                    Ok((q, _)) if !plausible(&q) => Verdict::Implausible,
                    Ok((q, own)) => {
                        checked.push(own);
                        kept.push((q, own));
                        Verdict::Person
                    }
                    Err(v) => v,
                }
            };
            s.candidates.push(Candidate {
                detection: det,
                window: None,
                support: 1,
                verdict,
                source: Source::Movenet,
            });
        }
        Ok(())
    }
}
