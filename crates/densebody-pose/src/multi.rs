//! Several people per photo.
//!
//! BlazePose's detector behaves as if made for one person per photo: on a group
//! photo it finds one of them, or nobody (all scores under 0.5). Cropping the photo into
//! overlapping columns gives each person a window of their own, but windows also
//! make the detector see people in textures, so a window's candidate is only
//! believed when
//!
//! 1. it scores at least [`DetectOptions::min_tile_score`] somewhere, and at least
//!    [`DetectOptions::min_support_score`] in [`DetectOptions::min_support`]
//!    windows (the whole photo counts as one): false candidates come and go with
//!    the framing, people stay;
//! 2. it stands roughly upright (tilt at most [`DetectOptions::max_tilt`]);
//! 3. the landmark model sees a pose in its crop (presence >= [`MIN_POSE_SCORE`]);
//! 4. its landmarks look like a body ([`plausible`]): nose above the shoulders
//!    above the hips in the crop, spread over a sensible part of it;
//! 5. it is not someone already found ([`same_person`]: overlapping segmentation
//!    masks or coinciding torso landmarks).
//!
//! The whole photo's own detections (score >= 0.5, as MediaPipe) come first and
//! take none of the window checks, so that path stays MediaPipe-exact.

use crate::detection::{decode_detections_above, Detection, MIN_SCORE};
use crate::pose::MIN_POSE_SCORE;
use crate::roi::{normalize_radians, Roi};
use crate::{Person, PoseError, PoseModel};
use image::RgbImage;
use std::time::Instant;

/// How [`PoseModel::people_with`] searches a photo.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectOptions {
    /// Also run the detector on overlapping windows of the photo ([`windows`]).
    /// `false`: the whole photo only, as MediaPipe (one detector run).
    pub tiles: bool,
    /// A window candidate's best detector score must reach this.
    pub min_tile_score: f32,
    /// Detections down to this score count as support for a candidate.
    pub min_support_score: f32,
    /// Windows (the whole photo included) that must see a candidate with at
    /// least [`DetectOptions::min_support_score`].
    pub min_support: usize,
    /// Largest tilt of a window candidate's crop from upright, radians.
    pub max_tilt: f32,
    /// Landmark-model runs per photo at most, the whole photo's detections first.
    pub max_landmark_runs: usize,
    /// Windows per photo at most (detector runs besides the whole photo).
    pub max_windows: usize,
    /// Also run the detector on the photo turned by 180 degrees, and where the two
    /// runs put a person's crop at orientations more than
    /// [`TURN_DISAGREEMENT`] apart, keep the higher-scoring one (see
    /// [`turn_checked`]). `false`: MediaPipe's single run.
    pub turn_check: bool,
    /// Also run the second person detector, MoveNet MultiPose, when it is
    /// loaded ([`PoseModel::has_movenet`]): its people become candidates after
    /// the whole photo's and before the windows'.
    pub movenet: bool,
    /// A MoveNet person's score must reach this to be a candidate.
    pub min_movenet_score: f32,
    /// MoveNet runs on this many windows at most besides the whole photo
    /// ([`movenet_windows`]): 0 runs it on the whole photo only.
    pub movenet_windows: usize,
}

/// Crop orientations further apart than this (radians) are a disagreement
/// between the detector's runs on the photo and on the photo turned by 180
/// degrees.
pub const TURN_DISAGREEMENT: f32 = 1.0;

/// The whole photo's detections `whole`, each replaced by the detection of the
/// same region in the turned photo's run (`turned`, mapped back) where the two
/// orientations disagree by more than [`TURN_DISAGREEMENT`] and the turned run
/// scores higher. The detector sometimes reads a person upside down (its
/// shoulder keypoint below the hips): on 300 synthetic test renders 4 crops were
/// turned by about pi, and the landmark model then draws a body on the
/// background; seen upside down, the same person is read the right way up.
pub fn turn_checked(whole: Vec<Detection>, turned: &[Detection]) -> Vec<Detection> {
    whole
        .into_iter()
        .map(|d| {
            let rival = turned
                .iter()
                .filter(|t| same_region(&d.roi, &t.roi))
                .max_by(|a, b| a.score.total_cmp(&b.score));
            match rival {
                Some(t)
                    if t.score > d.score
                        && normalize_radians(t.roi.rotation - d.roi.rotation).abs()
                            > TURN_DISAGREEMENT =>
                {
                    t.clone()
                }
                _ => d,
            }
        })
        .collect()
}

impl Default for DetectOptions {
    fn default() -> DetectOptions {
        DetectOptions {
            tiles: true,
            min_tile_score: 0.5,
            min_support_score: 0.4,
            min_support: 2,
            max_tilt: 60f32.to_radians(),
            max_landmark_runs: 8,
            max_windows: 12,
            turn_check: true,
            movenet: true,
            min_movenet_score: 0.1,
            movenet_windows: 10,
        }
    }
}

impl DetectOptions {
    /// The whole photo only: MediaPipe's detector and threshold, every detection
    /// the landmark model confirms (up to [`DetectOptions::max_landmark_runs`]).
    pub fn whole_image() -> DetectOptions {
        DetectOptions {
            tiles: false,
            turn_check: false,
            movenet: false,
            ..DetectOptions::default()
        }
    }
}

/// What became of a candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Kept.
    Person,
    /// The landmark model sees no pose (presence below [`MIN_POSE_SCORE`]).
    NoPose { pose_score: f32 },
    /// Best window score under [`DetectOptions::min_tile_score`].
    WeakScore,
    /// Seen by too few windows.
    Unsupported,
    /// Tilted more than [`DetectOptions::max_tilt`].
    Tilted,
    /// Its crop coincides with a person (or candidate) checked before; no
    /// landmark run.
    SameRegion,
    /// The landmarks fail [`plausible`].
    Implausible,
    /// The landmark model found someone already found ([`same_person`]).
    Duplicate,
    /// [`DetectOptions::max_landmark_runs`] reached.
    OverBudget,
    /// A MoveNet person with neither hips nor shoulders to place a crop on
    /// ([`crate::movenet_roi`]).
    NoCrop,
}

/// Which detector run proposed a candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// BlazePose's detector on the whole photo.
    Whole,
    /// BlazePose's detector on a window (or the whole photo's weaker detections).
    Window,
    /// MoveNet MultiPose on the whole photo.
    Movenet,
}

/// One candidate: a whole-photo detection, or a group of window detections of
/// one person (its best one).
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub detection: Detection,
    /// The window of the best detection; `None` for the whole photo.
    pub window: Option<Window>,
    /// Windows (the whole photo included) that see it.
    pub support: usize,
    pub verdict: Verdict,
    pub source: Source,
}

/// Everything [`PoseModel::search`] did on one photo.
#[derive(Debug, Clone, PartialEq)]
pub struct Search {
    /// Left to right (by detection box centre).
    pub people: Vec<Person>,
    /// In the order they were considered.
    pub candidates: Vec<Candidate>,
    /// The windows searched besides the whole photo.
    pub windows: Vec<Window>,
    /// BlazePose detector runs.
    pub detector_runs: usize,
    /// MoveNet runs (0 without MoveNet; the whole photo and each window).
    pub movenet_runs: usize,
    pub landmark_runs: usize,
    /// Wall time in the detector stage (cropping, inference, decoding), ms.
    pub detector_ms: f64,
    /// Wall time in MoveNet (letterbox, inference, decoding), ms.
    pub movenet_ms: f64,
    /// Wall time in the landmark stage, ms.
    pub landmark_ms: f64,
}

/// Moves a detection made on a window to photo coordinates.
fn shifted(det: Detection, dx: f32, dy: f32) -> Detection {
    let keypoints = det.keypoints.map(|[x, y]| [x + dx, y + dy]);
    let [x, y, w, h] = det.bbox;
    Detection {
        score: det.score,
        bbox: [x + dx, y + dy, w, h],
        roi: Roi::from_keypoints(keypoints[0], keypoints[1]),
        keypoints,
    }
}

/// A landmark run's outcome: the person and the landmark model's own crop, or
/// why the candidate was dropped.
type Checked = Result<(Person, Roi), Verdict>;

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// A finite threshold in [0, 1]; NaN becomes `fallback`.
fn threshold(v: f32, fallback: f32) -> f32 {
    if v.is_nan() {
        fallback
    } else {
        v.clamp(0.0, 1.0)
    }
}

impl PoseModel {
    /// Every person found with `opts` (see [`PoseModel::search`]), left to right.
    pub fn people_with(
        &self,
        photo: &RgbImage,
        opts: &DetectOptions,
    ) -> Result<Vec<Person>, PoseError> {
        Ok(self.search(photo, opts)?.people)
    }

    /// The detector on one window of the photo (cropped, so that the rest of the
    /// photo does not show), in photo coordinates. A window reaching past the
    /// photo is clipped; an empty one finds nothing.
    pub fn detect_in(
        &self,
        photo: &RgbImage,
        window: Window,
        min_score: f32,
    ) -> Result<Vec<Detection>, PoseError> {
        let (w, h) = photo.dimensions();
        let x = window.x.min(w);
        let y = window.y.min(h);
        let ww = window.width.min(w - x);
        let wh = window.height.min(h - y);
        if ww == 0 || wh == 0 {
            return Ok(Vec::new());
        }
        let sub = image::imageops::crop_imm(photo, x, y, ww, wh).to_image();
        Ok(self
            .detect_above(&sub, min_score)?
            .into_iter()
            .map(|d| shifted(d, x as f32, y as f32))
            .collect())
    }

    /// The whole search, with what became of every candidate and the time each
    /// stage took (see the module documentation for the checks).
    pub fn search(&self, photo: &RgbImage, opts: &DetectOptions) -> Result<Search, PoseError> {
        let (w, h) = photo.dimensions();
        let min_support_score = threshold(opts.min_support_score, MIN_SCORE);
        let min_tile_score = threshold(opts.min_tile_score, MIN_SCORE);
        let mut s = Search {
            people: Vec::new(),
            candidates: Vec::new(),
            windows: Vec::new(),
            detector_runs: 0,
            movenet_runs: 0,
            landmark_runs: 0,
            detector_ms: 0.0,
            movenet_ms: 0.0,
            landmark_ms: 0.0,
        };
        let t = Instant::now();
        let tiles = if opts.tiles {
            windows(w, h, opts.max_windows)
        } else {
            Vec::new()
        };
        // The whole photo and every window side by side on the pose models' pool,
        // each run on one thread: runs this small gain more from that than from
        // splitting each op over the threads.
        let ((regressors, logits), in_tiles) = if tiles.is_empty() {
            (self.detector_outputs(photo)?, Vec::new())
        } else {
            // Job 0 is the whole photo, job i the window i - 1.
            let jobs: Vec<Option<Window>> = std::iter::once(None)
                .chain(tiles.iter().copied().map(Some))
                .collect();
            let mut runs = crate::model::map_on_pool(&jobs, |job| match job {
                None => DetectorRun::Whole(self.detector_outputs(photo)),
                Some(win) => DetectorRun::Window(self.detect_in(photo, *win, min_support_score)),
            })
            .into_iter();
            let Some(DetectorRun::Whole(whole)) = runs.next() else {
                unreachable!("job 0 is the whole photo")
            };
            let mut found = Vec::with_capacity(tiles.len());
            for run in runs {
                if let DetectorRun::Window(d) = run {
                    found.push(d?);
                }
            }
            (whole?, found)
        };
        let mut whole = decode_detections_above(&regressors, &logits, w, h, MIN_SCORE)?;
        s.detector_runs = 1 + tiles.len();
        if opts.turn_check && !whole.is_empty() {
            let turned_photo = image::imageops::rotate180(photo);
            let (tr, tl) = self.detector_outputs(&turned_photo)?;
            let turned: Vec<Detection> = decode_detections_above(&tr, &tl, w, h, MIN_SCORE)?
                .iter()
                .map(|d| d.turned_half(w, h))
                .collect();
            whole = turn_checked(whole, &turned);
            s.detector_runs += 1;
        }
        s.detector_ms += ms_since(t);

        // Stage 1: the whole photo, MediaPipe's way, strongest first.
        whole.sort_by(|a, b| b.score.total_cmp(&a.score));
        // (person, the landmark model's own crop) of everyone kept, and the crops
        // already checked.
        let mut kept: Vec<(Person, Roi)> = Vec::new();
        let mut checked: Vec<Roi> = Vec::new();
        for det in whole {
            let verdict = if s.landmark_runs >= opts.max_landmark_runs {
                Verdict::OverBudget
            } else {
                checked.push(det.roi);
                self.check(photo, &det, &mut s, |p| {
                    opts.tiles && kept.iter().any(|(k, _)| same_person(k, p, w, h))
                })?
                .map_or_else(
                    |v| v,
                    |(p, own)| {
                        checked.push(own);
                        kept.push((p, own));
                        Verdict::Person
                    },
                )
            };
            s.candidates.push(Candidate {
                detection: det,
                window: None,
                support: 1,
                verdict,
                source: Source::Whole,
            });
        }

        // Stage 1b: MoveNet's people, through the same landmark checks as
        // window candidates.
        if opts.movenet && self.has_movenet() {
            self.movenet_stage(photo, opts, &mut s, &mut kept, &mut checked)?;
        }

        if opts.tiles {
            // Stage 2: windows. Index 0 is the whole photo (at the lower
            // threshold: its candidates under 0.5 count too).
            let t = Instant::now();
            s.windows = tiles;
            let mut dets: Vec<(usize, Detection)> =
                decode_detections_above(&regressors, &logits, w, h, min_support_score)?
                    .into_iter()
                    .map(|d| (0, d))
                    .collect();
            for (i, found) in in_tiles.into_iter().enumerate() {
                dets.extend(found.into_iter().map(|d| (i + 1, d)));
            }
            s.detector_ms += ms_since(t);

            for group in group_regions(&dets) {
                let (win, det) = &dets[group[0]];
                let mut seen: Vec<usize> = group.iter().map(|&i| dets[i].0).collect();
                seen.sort_unstable();
                seen.dedup();
                let support = seen.len();
                let verdict = if det.score < min_tile_score {
                    Verdict::WeakScore
                } else if checked.iter().any(|r| same_region(r, &det.roi)) {
                    Verdict::SameRegion
                } else if support < opts.min_support {
                    Verdict::Unsupported
                } else {
                    self.confirm(photo, det, opts, &mut s, &mut kept, &mut checked)?
                };
                if det.score < min_tile_score {
                    // Weak groups are many and say little; not listed.
                    continue;
                }
                s.candidates.push(Candidate {
                    detection: det.clone(),
                    window: (*win > 0).then(|| s.windows[*win - 1]),
                    support,
                    verdict,
                    source: Source::Window,
                });
            }
        }

        s.people = kept.into_iter().map(|(p, _)| p).collect();
        s.people.sort_by(|a, b| {
            let c = |p: &Person| p.detection.bbox[0] + 0.5 * p.detection.bbox[2];
            c(a).total_cmp(&c(b))
        });
        Ok(s)
    }

    /// One landmark run on a candidate: the person and the model's own crop, or
    /// why not (no pose, or `duplicate` says it is someone already kept).
    /// The checks a candidate from the windows or from MoveNet takes once it is
    /// in a region not yet checked: upright, within the landmark budget, a pose
    /// in its crop, not someone already found, plausible landmarks. A person
    /// found joins `kept`; every crop checked joins `checked`.
    fn confirm(
        &self,
        photo: &RgbImage,
        det: &Detection,
        opts: &DetectOptions,
        s: &mut Search,
        kept: &mut Vec<(Person, Roi)>,
        checked: &mut Vec<Roi>,
    ) -> Result<Verdict, PoseError> {
        let (w, h) = photo.dimensions();
        // False for NaN too.
        let upright = normalize_radians(det.roi.rotation).abs() <= opts.max_tilt;
        if !upright {
            return Ok(Verdict::Tilted);
        }
        if s.landmark_runs >= opts.max_landmark_runs {
            return Ok(Verdict::OverBudget);
        }
        checked.push(det.roi);
        Ok(
            match self.check(photo, det, s, |p| {
                kept.iter().any(|(k, _)| same_person(k, p, w, h))
            })? {
                Ok((p, _)) if !plausible(&p) => Verdict::Implausible,
                Ok((p, own)) => {
                    checked.push(own);
                    kept.push((p, own));
                    Verdict::Person
                }
                Err(v) => v,
            },
        )
    }

    fn check(
        &self,
        photo: &RgbImage,
        det: &Detection,
        s: &mut Search,
        duplicate: impl Fn(&Person) -> bool,
    ) -> Result<Checked, PoseError> {
        let t = Instant::now();
        let found = self.landmarks_above(photo, det, f32::NEG_INFINITY);
        s.landmark_runs += 1;
        s.landmark_ms += ms_since(t);
        Ok(match found? {
            None => Err(Verdict::NoPose {
                pose_score: f32::NAN,
            }),
            Some((p, _)) if p.pose_score.is_nan() || p.pose_score < MIN_POSE_SCORE => {
                Err(Verdict::NoPose {
                    pose_score: p.pose_score,
                })
            }
            Some((p, _)) if duplicate(&p) => Err(Verdict::Duplicate),
            Some(found) => Ok(found),
        })
    }
}

mod movenet_stage;
pub use movenet_stage::movenet_windows;
mod same_person;
pub use same_person::*;
mod windows;
pub use windows::*;
#[cfg(test)]
mod tests;

/// One detector run of the search: the whole photo's raw outputs, or a window's
/// detections.
enum DetectorRun {
    Whole(Result<(Vec<f32>, Vec<f32>), PoseError>),
    Window(Result<Vec<Detection>, PoseError>),
}
