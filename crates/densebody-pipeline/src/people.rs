//! People in a photo (densebody-pose) -> the person to reconstruct, what of them
//! was seen, and the network's crop around them. Framing comes from the detected
//! person, not from a network pass.

use densebody_photo::CropBox;
use densebody_pose::{Landmark, Person, NUM_LANDMARKS};

use crate::PersonBox;

/// Which person of a photo to reconstruct.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum PersonChoice {
    /// The largest person (default).
    #[default]
    Largest,
    /// The N-th person from the left, 0-based.
    Index(usize),
    /// The person best matching this box; without a pose model, the box itself
    /// frames the crop.
    Box(PersonBox),
}

/// A landmark counts as seen from this visibility and presence on.
pub const SEEN: f32 = 0.5;

/// Mask probability taken as the person.
const MASK_THRESHOLD: f32 = 0.5;

/// How far past the seen landmarks (a fraction of their larger extent) the mask
/// still widens the box.
pub const BOX_MASK_REACH: f64 = 0.2;

/// Grid steps per side when the mask's extent is read from the photo.
const MASK_GRID: usize = 128;

/// Landmark indices (BlazePose order) of the knees, ankles, heels and feet: with
/// none of them seen, the legs are outside the photo or hidden.
const LEGS: [usize; 10] = [25, 26, 27, 28, 29, 30, 31, 32, 23, 24];

/// For each of the 24 SMPL joints (densebody_body::SMPL24_NAMES order), the
/// BlazePose landmarks that show it; a joint is seen when all of them are.
pub const JOINT_LANDMARKS: [&[usize]; 24] = [
    &[23, 24],         // pelvis
    &[23],             // left_hip
    &[24],             // right_hip
    &[23, 24, 11, 12], // spine1
    &[25],             // left_knee
    &[26],             // right_knee
    &[23, 24, 11, 12], // spine2
    &[27],             // left_ankle
    &[28],             // right_ankle
    &[11, 12],         // spine3
    &[31],             // left_foot
    &[32],             // right_foot
    &[11, 12],         // neck
    &[11],             // left_collar
    &[12],             // right_collar
    &[0, 7, 8],        // head
    &[11],             // left_shoulder
    &[12],             // right_shoulder
    &[13],             // left_elbow
    &[14],             // right_elbow
    &[15],             // left_wrist
    &[16],             // right_wrist
    &[17, 19],         // left_hand
    &[18, 20],         // right_hand
];

/// Whether each SMPL joint was seen (see [`JOINT_LANDMARKS`]).
pub fn joints_seen(seen: &[bool; NUM_LANDMARKS]) -> [bool; 24] {
    std::array::from_fn(|j| JOINT_LANDMARKS[j].iter().all(|&l| seen[l]))
}

/// The main body landmarks (shoulders, elbows, wrists, hips, knees, ankles).
const MAIN: [usize; 12] = [11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28];

/// Whether a landmark lies outside a `width` x `height` photo (the landmark model
/// places points beyond the frame too; a non-finite one counts as outside).
fn off_photo(l: &Landmark, width: u32, height: u32) -> bool {
    let (w, h) = (width as f32, height as f32);
    !(l.x >= 0.0 && l.y >= 0.0 && l.x < w && l.y < h)
}

/// Whether each landmark's place is in view: inside the photo, and visible or on
/// the person's mask. A point the body hides itself (a far arm in a side view)
/// lies on the body's own mask, so the network's map still shows its limb; one
/// hidden by something else (a desk, another person) lies off it, and nothing in
/// the photo shows it, as for a point past the frame.
pub fn in_view(person: &Person, width: u32, height: u32) -> [bool; NUM_LANDMARKS] {
    let reach = MASK_REACH * person.landmark_box(0.0).map_or(0.0, |b| b[2].max(b[3]));
    std::array::from_fn(|i| {
        person.landmarks.get(i).is_some_and(|l| {
            !off_photo(l, width, height) && (l.visibility >= SEEN || on_mask(person, l, reach))
        })
    })
}

/// How far from a landmark (a share of the larger side of the person's landmark
/// box) the mask may lie for the landmark to count as on it. A limb's end sits at
/// the mask's edge, and the mask thins out on dark clothes against a dark floor:
/// a woman sitting on the floor in black leggings had her knee 5 % of her size
/// off the mask (the real-photo benchmark, docs/evaluation.md).
pub const MASK_REACH: f32 = 0.08;

/// Whether the person's mask covers the landmark or a point within `reach`
/// pixels of it.
fn on_mask(person: &Person, l: &Landmark, reach: f32) -> bool {
    const STEPS: i32 = 2;
    (-STEPS..=STEPS).any(|j| {
        (-STEPS..=STEPS).any(|i| {
            let (dx, dy) = (i as f32 / STEPS as f32, j as f32 / STEPS as f32);
            dx * dx + dy * dy <= 1.0
                && person.mask_at(l.x + dx * reach, l.y + dy * reach) >= MASK_THRESHOLD
        })
    })
}

/// Names of the main body landmarks out of view ([`in_view`]), or that the model
/// says are not in the photo: a person cut off by the frame or hidden in part
/// behind something. Self-occlusion is not counted.
pub fn out_of_view(person: &Person, in_view: &[bool; NUM_LANDMARKS]) -> Vec<&'static str> {
    MAIN.iter()
        .filter(|&&i| {
            person
                .landmarks
                .get(i)
                .is_some_and(|l| l.presence < SEEN || !in_view[i])
        })
        .map(|&i| densebody_pose::LANDMARK_NAMES[i])
        .collect()
}

/// The limbs: (SMPL-24 root joint, SMPL-24 middle joint, the middle joint's
/// landmark, the end's landmark, the landmarks beyond the end). Legs: hip, knee;
/// knee, ankle; heel, foot. Arms: shoulder, elbow; elbow, wrist; hand.
const LIMBS: [(usize, usize, usize, usize, &[usize]); 4] = [
    (1, 4, 25, 27, &[29, 31]),
    (2, 5, 26, 28, &[30, 32]),
    (16, 18, 13, 15, &[17, 19, 21]),
    (17, 19, 14, 16, &[18, 20, 22]),
];

/// The landmarks on the parts that hang from the SMPL-24 joints `parts` (as
/// [`parts_out_of_view`] gives them): from a limb's root, its middle, end and beyond;
/// from its middle, its end and beyond.
pub fn landmarks_below(parts: &[usize]) -> Vec<usize> {
    let mut out = Vec::new();
    for &(root, middle, mid_lm, end_lm, beyond) in &LIMBS {
        if parts.contains(&root) {
            out.push(mid_lm);
        }
        if parts.contains(&root) || parts.contains(&middle) {
            out.push(end_lm);
            out.extend_from_slice(beyond);
        }
    }
    out
}

/// The parts of the body out of view ([`in_view`]), as the SMPL-24 joints they
/// hang from (see `FitModel::vertices_below`): a limb whose middle landmark (knee,
/// elbow) is out of view hangs from its root joint (hip, shoulder), else one whose
/// end (ankle, wrist) is out of view hangs from its middle joint. Nothing of those
/// parts is in the photo, so nothing there is evidence. Place decides, not the
/// model's presence score.
pub fn parts_out_of_view(in_view: &[bool; NUM_LANDMARKS]) -> Vec<usize> {
    LIMBS
        .iter()
        .filter_map(|&(root, middle, mid_lm, end_lm, _)| {
            if !in_view[mid_lm] {
                Some(root)
            } else if !in_view[end_lm] {
                Some(middle)
            } else {
                None
            }
        })
        .collect()
}

/// Whether each landmark was seen: visible, present and inside the photo.
pub fn seen(person: &Person, width: u32, height: u32) -> [bool; NUM_LANDMARKS] {
    std::array::from_fn(|i| {
        person.landmarks.get(i).is_some_and(|l| {
            l.visibility >= SEEN && l.presence >= SEEN && !off_photo(l, width, height)
        })
    })
}

/// The person's box (x, y, w, h, photo pixels): the extent of the mask and of the
/// seen landmarks. When the legs are not seen (a person cut off by the photo's
/// edge, or sitting behind a desk) the box grows to the whole body the detector
/// implies (its crop is centred on the hips and 1.25 times the body's radius), so
/// the network sees a whole-body crop as in training.
pub fn body_box(person: &Person, width: u32, height: u32) -> Option<PersonBox> {
    let seen = seen(person, width, height);
    // The extent as x0, y0, x1, y1.
    let mut ext: Option<[f64; 4]> = None;
    for (l, s) in person.landmarks.iter().zip(seen) {
        if s {
            grow(&mut ext, f64::from(l.x), f64::from(l.y));
        }
    }
    // The mask, read on a grid over the landmark crop's bounding box, no further
    // than BOX_MASK_REACH from the seen landmarks: the landmark model segments
    // everyone in its crop, and a neighbour's mask would stretch the box over them.
    let roi = person.detection.roi;
    let half = 0.5 * f64::from(roi.size) * std::f64::consts::SQRT_2;
    let (cx, cy) = (f64::from(roi.cx), f64::from(roi.cy));
    let mut bounds = [cx - half, cy - half, cx + half, cy + half];
    if let Some([x0, y0, x1, y1]) = ext {
        let reach = BOX_MASK_REACH * (x1 - x0).max(y1 - y0);
        bounds = [
            bounds[0].max(x0 - reach),
            bounds[1].max(y0 - reach),
            bounds[2].min(x1 + reach),
            bounds[3].min(y1 + reach),
        ];
    }
    let x_lo = bounds[0].max(0.0);
    let x_hi = bounds[2].min(f64::from(width));
    let y_lo = bounds[1].max(0.0);
    let y_hi = bounds[3].min(f64::from(height));
    if x_hi > x_lo && y_hi > y_lo {
        for j in 0..=MASK_GRID {
            let y = y_lo + (y_hi - y_lo) * j as f64 / MASK_GRID as f64;
            for i in 0..=MASK_GRID {
                let x = x_lo + (x_hi - x_lo) * i as f64 / MASK_GRID as f64;
                if person.mask_at(x as f32, y as f32) >= MASK_THRESHOLD {
                    grow(&mut ext, x, y);
                }
            }
        }
    }
    let legs_seen = LEGS[..8].iter().any(|&i| seen[i]);
    if !legs_seen && roi.size.is_finite() && roi.size > 0.0 {
        // Body radius = ROI side / 2.5 (the detector's 1.25 scale on the diameter),
        // along the body's axis (the crop is turned so that it points up): a
        // square around the hips would take in the people beside them.
        let r = f64::from(roi.size) / 2.5;
        let (dx, dy) = (
            r * f64::from(roi.rotation.sin()),
            -r * f64::from(roi.rotation.cos()),
        );
        grow(&mut ext, cx + dx, cy + dy);
        grow(&mut ext, cx - dx, cy - dy);
    }
    let [x0, y0, x1, y1] = ext?;
    (x1 > x0 && y1 > y0).then_some(PersonBox::new(x0, y0, x1 - x0, y1 - y0))
}

/// `ext` (x0, y0, x1, y1) grown to hold (x, y).
fn grow(ext: &mut Option<[f64; 4]>, x: f64, y: f64) {
    *ext = Some(match *ext {
        None => [x, y, x, y],
        Some([x0, y0, x1, y1]) => [x0.min(x), y0.min(y), x1.max(x), y1.max(y)],
    });
}

/// The index of the chosen person among `boxes` (left to right), or None.
pub fn choose(boxes: &[PersonBox], choice: PersonChoice) -> Option<usize> {
    match choice {
        PersonChoice::Largest => {
            (0..boxes.len()).max_by(|&a, &b| boxes[a].area().total_cmp(&boxes[b].area()))
        }
        PersonChoice::Index(i) => (i < boxes.len()).then_some(i),
        PersonChoice::Box(g) => {
            let best =
                (0..boxes.len()).max_by(|&a, &b| boxes[a].iou(&g).total_cmp(&boxes[b].iou(&g)));
            best.filter(|&i| boxes[i].iou(&g) > 0.0)
        }
    }
}

/// The keypoint fit's evidence from a person: landmarks in the map frame of `crop`
/// (x_map = (x_px - crop.x) / crop.w * 2 - 1, y likewise), confidence =
/// min(visibility, presence) where the landmark was seen (0 elsewhere), and the world
/// landmarks where all are finite. Inference and evaluation share it.
pub fn keypoints_in_crop(
    landmarks: &[Landmark],
    seen: &[bool; NUM_LANDMARKS],
    world: &[[f32; 3]],
    crop: &CropBox,
) -> densebody_fit::Keypoints {
    let points_2d = landmarks
        .iter()
        .map(|l| {
            let (x, y) = crop.image_to_norm(f64::from(l.x), f64::from(l.y));
            [x as f32, y as f32]
        })
        .collect();
    let confidence = landmarks
        .iter()
        .zip(seen)
        .map(|(l, &s)| {
            if s {
                l.visibility.min(l.presence).clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
        .collect();
    let world = (world.len() == NUM_LANDMARKS && world.iter().flatten().all(|v| v.is_finite()))
        .then(|| world.to_vec());
    densebody_fit::Keypoints {
        points_2d,
        confidence,
        world,
        world_gain: None,
    }
}

/// The fit's confidence of a landmark out of view. The landmark model still
/// guesses where such points are (a person cut off at the waist gets legs below
/// the frame, one behind a desk legs behind it); weakly held, the guess keeps
/// those limbs where nothing of them shows, and near a body-like pose.
pub const OUT_OF_VIEW_CONFIDENCE: f32 = 0.3;

/// [`keypoints_in_crop`] for the guided fit. Hidden means hidden: a landmark in
/// view (`in_view`: inside the photo, and visible or on the person's mask) counts
/// as seen, at its presence, whatever its visibility, since the landmark model
/// gives low visibility to limbs it sees poorly (dark legs on a dark floor, the far
/// arm of a person lying down) and nothing else shows where they are; on the
/// real-photo benchmark that took the mean PA-MPJPE from 130 to 107 mm. Landmarks
/// out of view count with [`OUT_OF_VIEW_CONFIDENCE`].
pub fn fit_keypoints(
    landmarks: &[Landmark],
    seen: &[bool; NUM_LANDMARKS],
    in_view: &[bool; NUM_LANDMARKS],
    world: &[[f32; 3]],
    crop: &CropBox,
) -> densebody_fit::Keypoints {
    let mut kp = keypoints_in_crop(landmarks, seen, world, crop);
    for (i, l) in landmarks.iter().enumerate().take(NUM_LANDMARKS) {
        if !(l.x.is_finite() && l.y.is_finite()) {
            continue;
        }
        // A landmark seen is in view; one out of view is not seen.
        kp.confidence[i] = if in_view[i] {
            l.presence.clamp(0.0, 1.0)
        } else if !seen[i] {
            OUT_OF_VIEW_CONFIDENCE
        } else {
            kp.confidence[i]
        };
    }
    kp
}

/// The pose model's evidence for a network that takes it, in the crop's frame: the
/// landmarks and confidences of [`keypoints_in_crop`], the person mask sampled at the
/// centres of a `side` x `side` grid over the crop. The same drawing code
/// (`densebody_net::encode_conditioned`) turns it into network input as in training.
pub fn evidence_in_crop(
    person: &Person,
    seen: &[bool; NUM_LANDMARKS],
    crop: &CropBox,
    side: usize,
) -> Result<densebody_net::PoseEvidence, densebody_net::NetError> {
    let kp = keypoints_in_crop(&person.landmarks, seen, &[], crop);
    let mut mask = Vec::with_capacity(side * side);
    for i in 0..side {
        let y = crop.y + (i as f64 + 0.5) / side as f64 * crop.h;
        for j in 0..side {
            let x = crop.x + (j as f64 + 0.5) / side as f64 * crop.w;
            mask.push(person.mask_at(x as f32, y as f32).clamp(0.0, 1.0));
        }
    }
    densebody_net::PoseEvidence::new(kp.points_2d, kp.confidence, mask, side)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choose_picks_by_size_index_and_box() {
        let boxes = [
            PersonBox::new(0.0, 0.0, 10.0, 20.0),
            PersonBox::new(50.0, 0.0, 30.0, 60.0),
            PersonBox::new(100.0, 0.0, 5.0, 5.0),
        ];
        assert_eq!(choose(&boxes, PersonChoice::Largest), Some(1));
        assert_eq!(choose(&boxes, PersonChoice::Index(2)), Some(2));
        assert_eq!(choose(&boxes, PersonChoice::Index(3)), None);
        assert_eq!(
            choose(
                &boxes,
                PersonChoice::Box(PersonBox::new(98.0, 0.0, 6.0, 6.0))
            ),
            Some(2)
        );
        assert_eq!(
            choose(
                &boxes,
                PersonChoice::Box(PersonBox::new(500.0, 500.0, 6.0, 6.0))
            ),
            None
        );
        assert_eq!(choose(&[], PersonChoice::Largest), None);
    }

    #[test]
    fn keypoints_are_in_the_crop_map_frame() {
        let lm = |x, y| Landmark {
            x,
            y,
            z: 0.0,
            visibility: 0.8,
            presence: 0.9,
        };
        let mut landmarks = vec![lm(60.0, 40.0); NUM_LANDMARKS];
        landmarks[1] = lm(20.0, 120.0);
        landmarks[2].presence = 1.5;
        let mut seen = [true; NUM_LANDMARKS];
        seen[1] = false;
        let crop = CropBox {
            x: 20.0,
            y: 40.0,
            w: 80.0,
            h: 80.0,
        };
        let world = vec![[0.0f32; 3]; NUM_LANDMARKS];
        let kp = keypoints_in_crop(&landmarks, &seen, &world, &crop);
        assert_eq!(kp.points_2d[0], [0.0, -1.0]);
        assert_eq!(kp.points_2d[1], [-1.0, 1.0]);
        assert_eq!(kp.confidence[0], 0.8);
        assert_eq!(kp.confidence[1], 0.0, "unseen");
        assert_eq!(kp.confidence[2], 0.8, "min(visibility, presence), clamped");
        assert_eq!(kp.world.as_ref().map(Vec::len), Some(NUM_LANDMARKS));
        // World landmarks that are not all finite (or not 33) are dropped.
        let mut bad = world.clone();
        bad[5][1] = f32::NAN;
        assert!(keypoints_in_crop(&landmarks, &seen, &bad, &crop)
            .world
            .is_none());
        assert!(keypoints_in_crop(&landmarks, &seen, &world[..3], &crop)
            .world
            .is_none());
    }

    /// A standing body in a 100 x 100 photo: landmarks at y = 10 (head) .. 90
    /// (ankles), all visible.
    fn standing() -> Vec<Landmark> {
        let mut l = vec![
            Landmark {
                x: 50.0,
                y: 10.0,
                z: 0.0,
                visibility: 0.9,
                presence: 0.9,
            };
            NUM_LANDMARKS
        ];
        for (i, y) in [
            (11, 30.0),
            (13, 45.0),
            (15, 55.0),
            (23, 55.0),
            (25, 72.0),
            (27, 90.0),
        ] {
            l[i].y = y;
            l[i + 1].y = y;
        }
        l
    }

    /// A person in a 100 x 100 photo with `landmarks` and a mask that covers the
    /// upper half (y < 50) of the photo.
    fn person_with(landmarks: Vec<Landmark>) -> Person {
        let roi = densebody_pose::Roi {
            cx: 50.0,
            cy: 50.0,
            size: 100.0,
            rotation: 0.0,
        };
        let side = 8;
        let logits: Vec<f32> = (0..side * side)
            .map(|i| if i / side < side / 2 { 10.0 } else { -10.0 })
            .collect();
        crate::test_person::person(landmarks, roi, &logits, side)
    }

    #[test]
    fn the_box_takes_no_neighbour_from_the_mask() {
        // The mask covers the whole upper half, as when the landmark model
        // segments the people beside the person too; the landmarks are a line at
        // x = 50 from y = 10 to 90.
        let p = person_with(standing());
        let b = body_box(&p, 100, 100).expect("a box");
        let reach = BOX_MASK_REACH * 80.0;
        assert!(
            b.x >= 50.0 - reach - 1.0 && b.x + b.w <= 50.0 + reach + 1.0,
            "{b:?}"
        );
        assert!(
            b.w > 2.0 * reach - 2.0,
            "the mask near the landmarks counts: {b:?}"
        );
        assert!(b.y <= 10.0 && b.y + b.h >= 90.0, "{b:?}");
        // Legs not seen: the box grows along the body (the crop's up), not into
        // a square around the hips.
        let mut l = standing();
        for i in LEGS {
            l[i].visibility = 0.0;
        }
        let b = body_box(&person_with(l), 100, 100).expect("a box");
        assert!(b.y <= 10.0 && b.y + b.h >= 90.0, "{b:?}");
        assert!(b.w < 0.5 * b.h, "{b:?}");
    }

    #[test]
    fn landmarks_hidden_behind_something_are_out_of_view() {
        let mut l = standing();
        let p = person_with(l.clone());
        assert!(p.mask_at(50.0, 20.0) > 0.9 && p.mask_at(50.0, 80.0) < 0.1);
        assert!(in_view(&p, 100, 100).iter().all(|&v| v), "all visible");
        // Hidden below the mask's edge (a desk): the knees and ankles. A hidden
        // elbow on the mask (behind the body itself) stays in view; one past the
        // frame is out of it.
        for i in [25, 26, 27, 28, 13] {
            l[i].visibility = 0.05;
        }
        l[13].y = 35.0;
        l[14].x = 130.0;
        let p = person_with(l);
        let v = in_view(&p, 100, 100);
        for i in [25, 26, 27, 28, 14] {
            assert!(!v[i], "landmark {i}");
        }
        assert!(v[13], "self-occluded elbow");
        assert!(v[23] && v[11], "hip, shoulder");
        assert_eq!(
            out_of_view(&p, &v),
            [
                "right_elbow",
                "left_knee",
                "right_knee",
                "left_ankle",
                "right_ankle"
            ]
        );
        // Fewer landmarks than 33: the missing ones are out of view.
        let short = person_with(standing()[..20].to_vec());
        assert!(!in_view(&short, 100, 100)[25]);
        // A hidden landmark just past the mask's edge is within reach of it (the
        // landmark box is 80 px tall: reach 6.4 px); one farther off is not.
        let mut l = standing();
        l[25].visibility = 0.05;
        l[26].visibility = 0.05;
        l[25].y = 48.0;
        l[26].y = 60.0;
        let p = person_with(l);
        assert!(p.mask_at(50.0, 48.0) < 0.2, "off the mask itself");
        let v = in_view(&p, 100, 100);
        assert!(v[25] && !v[26], "{:?}", &v[25..27]);
    }

    #[test]
    fn parts_out_of_view_are_the_limbs_past_the_frame_or_hidden() {
        let mut v = [true; NUM_LANDMARKS];
        assert!(parts_out_of_view(&v).is_empty(), "all in");
        // The left knee (25) in view, both ankles out; the right knee out too.
        v[27] = false;
        v[28] = false;
        v[26] = false;
        assert_eq!(parts_out_of_view(&v), [4, 2], "left shin, right leg");
        // A hand out of view: the forearm below the elbow (left: 18); an elbow
        // out of view: the arm from the shoulder (right: 17).
        v[15] = false;
        v[14] = false;
        assert_eq!(parts_out_of_view(&v), [4, 2, 18, 17]);
    }

    #[test]
    fn fit_keypoints_hold_the_guesses_out_of_view_weakly() {
        let mut l = standing();
        l[27].y = 130.0;
        l[28].y = f32::NAN;
        l[13].visibility = 0.1;
        let mut seen = [true; NUM_LANDMARKS];
        for i in [13, 27, 28, 26] {
            seen[i] = false;
        }
        let mut view = [true; NUM_LANDMARKS];
        for i in [27, 28, 26] {
            view[i] = false;
        }
        let crop = CropBox {
            x: 0.0,
            y: 0.0,
            w: 200.0,
            h: 200.0,
        };
        let kp = fit_keypoints(&l, &seen, &view, &[], &crop);
        assert_eq!(kp.confidence[27], OUT_OF_VIEW_CONFIDENCE, "below the photo");
        assert_eq!(kp.confidence[26], OUT_OF_VIEW_CONFIDENCE, "hidden");
        assert_eq!(kp.confidence[28], 0.0, "no position");
        assert_eq!(
            kp.confidence[13], 0.9,
            "unseen, in view: seen, at its presence"
        );
        assert_eq!(kp.confidence[25], 0.9, "seen");
        assert_eq!(kp.points_2d[27], [-0.5, 0.3]);
        assert!(kp.world_gain.is_none());
        // The network's evidence is not affected.
        assert_eq!(keypoints_in_crop(&l, &seen, &[], &crop).confidence[27], 0.0);
    }

    #[test]
    fn landmarks_below_the_parts_out_of_view() {
        assert!(landmarks_below(&[]).is_empty());
        // The left leg from the hip: knee, ankle, heel, foot.
        assert_eq!(landmarks_below(&[1]), [25, 27, 29, 31]);
        // The right shin (from the knee) and the left forearm (from the elbow).
        assert_eq!(landmarks_below(&[5, 18]), [28, 30, 32, 15, 17, 19, 21]);
        // The right arm from the shoulder.
        assert_eq!(landmarks_below(&[17]), [14, 16, 18, 20, 22]);
        // Joints that are no limb's root or middle hang nothing.
        assert!(landmarks_below(&[0, 9, 15]).is_empty());
    }
}
