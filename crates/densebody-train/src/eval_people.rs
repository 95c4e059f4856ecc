//! Finding people: the pipeline's people search (`densebody_pipeline::find_people`,
//! as `reconstruct` runs it) on the group renders of `densebody synth --people`,
//! scored against their ground truth (docs/evaluation.md, "Finding people").
//!
//! Matching: a found person's box (the pipeline's `body_box`) finds a true person
//! when it overlaps what shows of them or their whole body (clipped to the photo)
//! with IoU >= [`MIN_IOU`]: the box grows to the whole body the detector implies
//! when the legs are not seen, so either extent is a correct box. Pairs are taken
//! best IoU first, one found person per true person; a found person left over
//! that overlaps a found true person as well is a duplicate, one that overlaps a
//! true person too hidden to score ([`scored`]) is neither, the rest are false
//! positives.
//!
//! Crowding: of the landmarks the fit holds at full confidence (in view), those
//! on pixels that show another true person (the owner map), without and with
//! `densebody_pipeline::crowd`.

use std::path::PathBuf;
use std::time::Instant;

use densebody_photo::Photo;
use densebody_pipeline::{crowd, people, FoundPerson, PersonBox, PoseModelChoice};
use densebody_synth::group::GroupReader;
use densebody_synth::GroupPerson;
use serde::Serialize;

use crate::TrainError;

/// Least IoU of a found box with a true person's box to find them.
pub const MIN_IOU: f64 = 0.5;

/// True people with fewer pixels showing than this are not scored.
pub const MIN_VISIBLE_PIXELS: u64 = 400;

/// True people with less than this share of themselves showing (the rest hidden
/// behind nearer people) are not scored.
pub const MIN_VISIBLE_FRACTION: f32 = 0.2;

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct PeopleOptions {
    /// A group set (`densebody synth --people`).
    pub data: PathBuf,
    pub pose: PoseModelChoice,
    /// Only the first N renders.
    pub limit: Option<u64>,
}

/// Recall among the true people of one kind.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct KindRecall {
    pub kind: &'static str,
    pub people: u64,
    pub found: u64,
    pub recall: f64,
}

/// Landmarks of found people that lie on another true person.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Crowding {
    /// Landmarks in view (held at full confidence) of the matched found people,
    /// without the crowd rule.
    pub in_view: u64,
    /// Of those, on pixels showing another true person.
    pub on_others: u64,
    /// Of those, on another true person whom the search found too (the rule
    /// knows only of the people found).
    pub on_found_others: u64,
    /// Landmarks in view with the crowd rule.
    pub in_view_crowd: u64,
    /// Of those, on pixels showing another true person.
    pub on_others_crowd: u64,
    /// Of those, on another true person whom the search found too.
    pub on_found_others_crowd: u64,
    /// Landmarks the crowd rule hid that lie on the person's own pixels.
    pub own_hidden: u64,
}

impl Crowding {
    fn add(&mut self, o: Crowding) {
        self.in_view += o.in_view;
        self.on_others += o.on_others;
        self.on_found_others += o.on_found_others;
        self.on_found_others_crowd += o.on_found_others_crowd;
        self.in_view_crowd += o.in_view_crowd;
        self.on_others_crowd += o.on_others_crowd;
        self.own_hidden += o.own_hidden;
    }
}

/// Seconds per photo of the people search.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Timing {
    pub mean_s: f64,
    pub median_s: f64,
    pub min_s: f64,
    pub max_s: f64,
    /// Mean detector, MoveNet and landmark-model time per photo, milliseconds.
    pub detector_ms: f64,
    pub movenet_ms: f64,
    pub landmarks_ms: f64,
}

/// The figures of one evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct PeopleReport {
    pub data: String,
    pub photos: u64,
    /// True people scored.
    pub people: u64,
    /// True people too hidden or too small to score ([`scored`]).
    pub ignored: u64,
    /// People the search returned.
    pub returned: u64,
    pub found: u64,
    pub recall: f64,
    pub duplicates: u64,
    pub false_positives: u64,
    /// Found over returned (duplicates and false positives are the rest, with
    /// the few on unscored people).
    pub precision: f64,
    pub kinds: Vec<KindRecall>,
    pub time: Timing,
    pub crowding: Crowding,
}

/// Whether a true person is scored: enough of them shows.
pub fn scored(p: &GroupPerson) -> bool {
    p.visible_pixels >= MIN_VISIBLE_PIXELS && p.visible_fraction >= MIN_VISIBLE_FRACTION
}

/// How the found people of one photo match its true people.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PhotoMatch {
    /// Per true person, the found person matched to them.
    pub truth_to_found: Vec<Option<usize>>,
    pub duplicates: usize,
    pub false_positives: usize,
}

/// A box `[x, y, w, h]` as a [`PersonBox`], clipped to a `width` x `height` photo
/// (None when nothing of it is inside).
fn clipped(b: [f32; 4], width: f64, height: f64) -> Option<PersonBox> {
    let [x, y, w, h] = b.map(f64::from);
    let (x0, y0) = (x.max(0.0), y.max(0.0));
    let (x1, y1) = ((x + w).min(width), (y + h).min(height));
    (x1 > x0 && y1 > y0).then(|| PersonBox::new(x0, y0, x1 - x0, y1 - y0))
}

/// The IoU of a found box with a true person: the better of what shows of them
/// and their whole body, clipped to the photo.
pub fn match_iou(found: &PersonBox, truth: &GroupPerson, width: f64, height: f64) -> f64 {
    // What lies outside the photo cannot be checked: the box of a person cut
    // off by the frame grows past it to the whole body.
    let b = found.to_array().map(|v| v as f32);
    let Some(found) = clipped(b, width, height) else {
        return 0.0;
    };
    [truth.box_visible, Some(truth.box_full)]
        .into_iter()
        .flatten()
        .filter_map(|b| clipped(b, width, height))
        .map(|b| found.iou(&b))
        .fold(0.0, f64::max)
}

/// Matches `found` boxes to the `truth` of a `width` x `height` photo (the rule
/// in the module's documentation).
pub fn match_photo(
    truth: &[GroupPerson],
    found: &[PersonBox],
    width: f64,
    height: f64,
) -> PhotoMatch {
    let iou: Vec<Vec<f64>> = found
        .iter()
        .map(|f| {
            truth
                .iter()
                .map(|t| match_iou(f, t, width, height))
                .collect()
        })
        .collect();
    let mut pairs: Vec<(usize, usize)> = (0..found.len())
        .flat_map(|f| (0..truth.len()).map(move |t| (f, t)))
        .filter(|&(f, t)| iou[f][t] >= MIN_IOU && scored(&truth[t]))
        .collect();
    pairs.sort_by(|a, b| iou[b.0][b.1].total_cmp(&iou[a.0][a.1]));
    let mut m = PhotoMatch {
        truth_to_found: vec![None; truth.len()],
        ..PhotoMatch::default()
    };
    let mut used = vec![false; found.len()];
    for (f, t) in pairs {
        if !used[f] && m.truth_to_found[t].is_none() {
            used[f] = true;
            m.truth_to_found[t] = Some(f);
        }
    }
    for f in (0..found.len()).filter(|&f| !used[f]) {
        let over = |t: usize| iou[f][t] >= MIN_IOU;
        if (0..truth.len()).any(|t| over(t) && m.truth_to_found[t].is_some()) {
            m.duplicates += 1;
        } else if !(0..truth.len()).any(|t| over(t) && !scored(&truth[t])) {
            m.false_positives += 1;
        }
    }
    m
}

/// The crowding figures of the matched found people of one photo (`owners`: the
/// render's owner map, `width` x `height`).
pub fn crowding(
    found: &[FoundPerson],
    m: &PhotoMatch,
    owners: &[u8],
    width: u32,
    height: u32,
) -> Crowding {
    let mut c = Crowding::default();
    let owner_at = |x: f32, y: f32| {
        let (x, y) = (x.floor(), y.floor());
        (x >= 0.0 && y >= 0.0 && x < width as f32 && y < height as f32)
            .then(|| owners[y as usize * width as usize + x as usize])
    };
    for (t, f) in m.truth_to_found.iter().enumerate() {
        let Some(f) = *f else { continue };
        let person = &found[f].0;
        let own = (t + 1) as u8;
        let before = people::in_view(person, width, height);
        let after = crowd::landmark_views(found, f, width, height);
        for (i, l) in person.landmarks.iter().enumerate().take(before.len()) {
            let Some(o) = owner_at(l.x, l.y) else {
                continue;
            };
            let other = o != 0 && o != own;
            // A neighbour the search found too: only then can the rule know of them.
            let found_other = other && m.truth_to_found[o as usize - 1].is_some();
            c.in_view += u64::from(before[i]);
            c.on_others += u64::from(before[i] && other);
            c.on_found_others += u64::from(before[i] && found_other);
            c.in_view_crowd += u64::from(after.in_view[i]);
            c.on_others_crowd += u64::from(after.in_view[i] && other);
            c.on_found_others_crowd += u64::from(after.in_view[i] && found_other);
            c.own_hidden += u64::from(after.crowded[i] && o == own);
        }
    }
    c
}

/// Whether a true person is of a kind.
type IsKind = fn(&GroupPerson) -> bool;

/// The kinds of true people recall is broken down by.
const KINDS: [(&str, IsKind); 6] = [
    ("facing the camera", |p| !p.facing_away),
    ("facing away", |p| p.facing_away),
    ("small", GroupPerson::is_small),
    ("occluded", GroupPerson::is_occluded),
    ("cut off", GroupPerson::is_cut_off),
    ("whole, in view, not small", |p| {
        !(p.is_small() || p.is_occluded() || p.is_cut_off())
    }),
];

/// Runs the people search on every render of `opts.data` and scores it;
/// `progress(done, total)` after each render.
pub fn evaluate_people(
    opts: &PeopleOptions,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<PeopleReport, TrainError> {
    let bad = |e: densebody_synth::SynthError| TrainError::input(&opts.data, e);
    let reader = GroupReader::open(&opts.data).map_err(bad)?;
    let pose = densebody_pipeline::load_pose(&opts.pose)
        .map_err(|e| TrainError::Options(e.to_string()))?
        .ok_or_else(|| TrainError::Options("finding people needs the pose model".into()))?;
    let n = opts.limit.map_or(reader.len(), |l| l.min(reader.len()));
    let mut kinds: Vec<KindRecall> = KINDS
        .iter()
        .map(|&(kind, _)| KindRecall {
            kind,
            people: 0,
            found: 0,
            recall: 0.0,
        })
        .collect();
    let (mut people, mut ignored, mut returned, mut found_n) = (0u64, 0u64, 0u64, 0u64);
    let (mut duplicates, mut false_positives) = (0u64, 0u64);
    let mut seconds = Vec::with_capacity(n as usize);
    let (mut detector_ms, mut movenet_ms, mut landmarks_ms) = (0.0, 0.0, 0.0);
    let mut crowd_total = Crowding::default();
    for i in 0..n {
        let s = reader.get(i).map_err(bad)?;
        let (w, h) = (s.meta.width as u32, s.meta.height as u32);
        let path = reader.image_path(i);
        let rgb = image::RgbImage::from_raw(w, h, s.image)
            .ok_or_else(|| TrainError::input(&path, "image size does not match its metadata"))?;
        let photo = Photo {
            path: path.clone(),
            rgb,
            reoriented: false,
        };
        let t = Instant::now();
        let (found, times) =
            densebody_pipeline::find_people(&pose, &photo).map_err(|e| TrainError::Sample {
                index: i,
                problem: e.to_string(),
            })?;
        seconds.push(t.elapsed().as_secs_f64());
        detector_ms += times.detector_ms;
        movenet_ms += times.movenet_ms;
        landmarks_ms += times.landmarks_ms;
        let boxes: Vec<PersonBox> = found.iter().map(|(_, b)| *b).collect();
        let m = match_photo(&s.meta.people, &boxes, f64::from(w), f64::from(h));
        returned += boxes.len() as u64;
        duplicates += m.duplicates as u64;
        false_positives += m.false_positives as u64;
        for (t, p) in s.meta.people.iter().enumerate() {
            if !scored(p) {
                ignored += 1;
                continue;
            }
            people += 1;
            let hit = m.truth_to_found[t].is_some();
            found_n += u64::from(hit);
            for (k, (_, is)) in kinds.iter_mut().zip(KINDS) {
                if is(p) {
                    k.people += 1;
                    k.found += u64::from(hit);
                }
            }
        }
        crowd_total.add(crowding(&found, &m, &s.owners, w, h));
        progress(i + 1, n);
    }
    if n == 0 {
        return Err(TrainError::input(
            &opts.data,
            format!("{} holds no group renders", opts.data.display()),
        ));
    }
    let share = |a: u64, b: u64| if b > 0 { a as f64 / b as f64 } else { f64::NAN };
    for k in &mut kinds {
        k.recall = share(k.found, k.people);
    }
    let mut sorted = seconds.clone();
    sorted.sort_by(f64::total_cmp);
    Ok(PeopleReport {
        data: opts.data.display().to_string(),
        photos: n,
        people,
        ignored,
        returned,
        found: found_n,
        recall: share(found_n, people),
        duplicates,
        false_positives,
        precision: share(found_n, returned),
        kinds,
        time: Timing {
            mean_s: sorted.iter().sum::<f64>() / n as f64,
            median_s: sorted[sorted.len() / 2],
            min_s: sorted[0],
            max_s: sorted[sorted.len() - 1],
            detector_ms: detector_ms / n as f64,
            movenet_ms: movenet_ms / n as f64,
            landmarks_ms: landmarks_ms / n as f64,
        },
        crowding: crowd_total,
    })
}

#[cfg(test)]
mod tests;
