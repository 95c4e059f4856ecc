//! The search's MoveNet stage: MoveNet's people as candidates, checked like
//! window candidates (upright, a pose in the crop, plausible landmarks, not
//! someone already found).

use super::{ms_since, same_region, threshold, Candidate, Search};
use super::{DetectOptions, Source, Verdict};
use crate::movenet::{movenet_detection, MIN_KEYPOINT_SCORE};
use crate::roi::Roi;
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
        if !self.has_movenet() {
            return Ok(());
        }
        // The letterboxed photo, then the windows, side by side on the pool.
        let regions: Vec<Roi> = std::iter::once(Roi::letterbox(w, h))
            .chain(movenet_windows(w, h, opts.movenet_windows))
            .collect();
        let mut found = Vec::new();
        for run in crate::model::map_on_pool(&regions, |r| self.movenet_people_in(photo, *r)) {
            found.extend(run?.unwrap_or_default());
        }
        s.movenet_runs += regions.len();
        s.movenet_ms += ms_since(t);
        let min_score = threshold(opts.min_movenet_score, 0.1);
        // False for NaN scores too. The same person seen in several regions is
        // one candidate: the later ones fall to the SameRegion check below.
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
            let verdict = if checked.iter().any(|r| same_region(r, &det.roi)) {
                Verdict::SameRegion
            } else {
                self.confirm(photo, &det, opts, s, kept, checked)?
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

/// Share of a window's side by which neighbouring MoveNet windows overlap at
/// least.
const WINDOW_OVERLAP: f32 = 1.0 / 3.0;

/// The square windows MoveNet runs on besides the letterboxed photo, at most
/// `max`: squares of the photo's shorter side along its longer one (a wide
/// photo's people at 1.5x the letterbox's scale and more), then, budget
/// permitting, a grid of squares of 0.6 of that side. Each level overlaps by
/// a third (`WINDOW_OVERLAP`); a level that does not fit in what is left of `max` is
/// left out. MoveNet's input is 256 pixels: a person under a fifth of a
/// landscape photo's height is some 30 pixels tall in the letterbox, where it
/// misses most of them.
pub fn movenet_windows(width: u32, height: u32, max: usize) -> Vec<Roi> {
    let (w, h) = (width as f32, height as f32);
    let short = w.min(h);
    if short < 1.0 {
        return Vec::new();
    }
    let mut out: Vec<Roi> = Vec::new();
    for side in [short, 0.6 * short] {
        // Starts along each axis: evenly spread, overlapping by at least
        // WINDOW_OVERLAP of the side.
        let starts = |len: f32| -> Vec<f32> {
            if len <= side * 1.05 {
                return vec![0.5 * (len - side)];
            }
            let step = side * (1.0 - WINDOW_OVERLAP);
            // (Less a hair, so that an exact fit takes no extra window.)
            let n = ((len - side) / step - 1e-3).ceil() as usize + 1;
            (0..n)
                .map(|i| (len - side) * i as f32 / (n - 1) as f32)
                .collect()
        };
        let level: Vec<Roi> = starts(h)
            .into_iter()
            .flat_map(|y| {
                starts(w).into_iter().map(move |x| Roi {
                    cx: x + 0.5 * side,
                    cy: y + 0.5 * side,
                    size: side,
                    rotation: 0.0,
                })
            })
            .collect();
        // A square photo's first level is the letterbox itself.
        if level.len() == 1 && (w - h).abs() <= 0.05 * short {
            continue;
        }
        if out.len() + level.len() > max {
            break;
        }
        out.extend(level);
    }
    out
}
