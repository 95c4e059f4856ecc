//! People close together: each person's landmarks kept apart from their
//! neighbours'. The landmark model looks at one person's crop, and where people
//! overlap it places the points it cannot see on whoever is in front (a hand
//! behind a neighbour's back lands on the back) or takes a neighbour's limb for
//! its own. Such a point shows the neighbour, not the person: it counts as hidden
//! (not seen, not in view) and holds nothing in the fit (confidence 0, not even
//! the weak hold of [`people::OUT_OF_VIEW_CONFIDENCE`]: the guess lies on someone
//! else). The neighbours' masks, boxes and landmarks say where they are;
//! docs/evaluation.md ("Crowded scenes") measures it on group renders.

use densebody_pose::{Landmark, Person, NUM_LANDMARKS};

use crate::{people, FoundPerson, PersonBox};

/// Mask probability taken as a person (as in [`people`]).
const MASK_THRESHOLD: f32 = 0.5;

/// How close (a share of the larger side of the neighbour's landmark box) a
/// neighbour's seen landmark must lie to claim a point.
pub const CLAIM_REACH: f32 = 0.03;

/// What of one person's landmarks shows, among the other people of the photo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkViews {
    /// Seen ([`people::seen`]) and not crowded out.
    pub seen: [bool; NUM_LANDMARKS],
    /// In view ([`people::in_view`]) and not crowded out.
    pub in_view: [bool; NUM_LANDMARKS],
    /// Crowded out: the point shows a neighbour ([`crowded`]).
    pub crowded: [bool; NUM_LANDMARKS],
}

/// The landmark views of person `index` of `people` (all the people found in a
/// `width` x `height` photo). With one person this is [`people::seen`] and
/// [`people::in_view`].
pub fn landmark_views(
    people: &[FoundPerson],
    index: usize,
    width: u32,
    height: u32,
) -> LandmarkViews {
    let Some((person, _)) = people.get(index) else {
        return LandmarkViews {
            seen: [false; NUM_LANDMARKS],
            in_view: [false; NUM_LANDMARKS],
            crowded: [false; NUM_LANDMARKS],
        };
    };
    let others: Vec<(&Person, PersonBox)> = people
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != index)
        .map(|(_, (p, b))| (p, *b))
        .collect();
    let crowded = crowded(person, &others, width, height);
    let seen = people::seen(person, width, height);
    let in_view = people::in_view(person, width, height);
    LandmarkViews {
        seen: std::array::from_fn(|i| seen[i] && !crowded[i]),
        in_view: std::array::from_fn(|i| in_view[i] && !crowded[i]),
        crowded,
    }
}

/// Which of `person`'s landmarks are crowded out by `others` (the other people of
/// a `width` x `height` photo). A landmark inside the photo is crowded out when a
/// neighbour
///
/// 1. covers it with their mask while the person does not (it lies off the
///    person's own mask), or does and the landmark model does not see the point
///    (visibility below [`people::SEEN`]: it is behind the neighbour, whose mask
///    is in front); or
/// 2. claims it: one of the neighbour's seen landmarks lies within
///    [`CLAIM_REACH`] of their size of it, seen more surely (higher visibility)
///    than the person's: two landmark models put a point on one body part, and
///    the one that sees it better keeps it; or
/// 3. has it inside their box while the landmark model does not see it and the
///    person's mask does not cover it (it is in view only through the mask's
///    reach, [`people::MASK_REACH`]): masks are faint where people overlap, and
///    an unseen point past the person's own outline, among a neighbour's, is
///    more likely the neighbour's than a limb's end.
pub fn crowded(
    person: &Person,
    others: &[(&Person, PersonBox)],
    width: u32,
    height: u32,
) -> [bool; NUM_LANDMARKS] {
    let (w, h) = (width as f32, height as f32);
    let inside = |l: &Landmark| l.x >= 0.0 && l.y >= 0.0 && l.x < w && l.y < h;
    // Each neighbour's claim radius and seen landmarks.
    let claims: Vec<(f32, Vec<&Landmark>)> = others
        .iter()
        .map(|(o, _)| {
            let size = o.landmark_box(0.0).map_or(0.0, |b| b[2].max(b[3]));
            let seen = people::seen(o, width, height);
            let pts = o
                .landmarks
                .iter()
                .zip(seen)
                .filter(|&(_, s)| s)
                .map(|(l, _)| l)
                .collect();
            (CLAIM_REACH * size, pts)
        })
        .collect();
    std::array::from_fn(|i| {
        let Some(l) = person.landmarks.get(i).filter(|l| inside(l)) else {
            return false;
        };
        let own = person.mask_at(l.x, l.y) >= MASK_THRESHOLD;
        let unseen = l.visibility < people::SEEN;
        others.iter().zip(&claims).any(|((o, b), (reach, pts))| {
            let covered = o.mask_at(l.x, l.y) >= MASK_THRESHOLD && (!own || unseen);
            let claimed = pts.iter().any(|m| {
                m.visibility > l.visibility
                    && (m.x - l.x).powi(2) + (m.y - l.y).powi(2) <= reach * reach
            });
            let (x, y) = (f64::from(l.x), f64::from(l.y));
            let in_box = x >= b.x && x < b.x + b.w && y >= b.y && y < b.y + b.h;
            covered || claimed || (unseen && !own && in_box)
        })
    })
}

/// Sets the fit's confidence of the crowded-out landmarks to 0.
pub fn hide_crowded(keypoints: &mut densebody_fit::Keypoints, crowded: &[bool; NUM_LANDMARKS]) {
    for (c, &out) in keypoints.confidence.iter_mut().zip(crowded) {
        if out {
            *c = 0.0;
        }
    }
}

#[cfg(test)]
mod tests;
