use super::*;
use crate::PersonBox;
use densebody_photo::CropBox;

const W: u32 = 200;
const H: u32 = 100;

fn lm(x: f32, y: f32, visibility: f32) -> Landmark {
    Landmark {
        x,
        y,
        z: 0.0,
        visibility,
        presence: 0.9,
    }
}

/// A person in a 200 x 100 photo whose mask covers x in `mask_x` (all rows), with
/// `landmarks` (33; the rest at `rest`, visible).
fn person(mask_x: (f32, f32), rest: (f32, f32), set: &[(usize, Landmark)]) -> FoundPerson {
    // A square ROI over the whole photo: cell (r, c) of a 40 x 40 grid covers
    // x = 5c .. 5c + 5, y = -50 + 5r .. (the ROI is 200 px square, centred).
    let roi = densebody_pose::Roi {
        cx: 100.0,
        cy: 50.0,
        size: 200.0,
        rotation: 0.0,
    };
    let side = 40;
    let logits: Vec<f32> = (0..side * side)
        .map(|i| {
            let x = (i % side) as f32 * 5.0 + 2.5;
            if x >= mask_x.0 && x < mask_x.1 {
                10.0
            } else {
                -10.0
            }
        })
        .collect();
    let mut landmarks = vec![lm(rest.0, rest.1, 0.9); NUM_LANDMARKS];
    // Spread the rest over a 40 px tall body so the landmark box has a size.
    for (i, l) in landmarks.iter_mut().enumerate() {
        l.y += (i % 5) as f32 * 10.0 - 20.0;
    }
    for &(i, l) in set {
        landmarks[i] = l;
    }
    let p = crate::test_person::person(landmarks, roi, &logits, side);
    (
        p,
        PersonBox::new(mask_x.0 as f64, 0.0, (mask_x.1 - mask_x.0) as f64, 100.0),
    )
}

/// Person A (mask x 20..90) overlapping person B (mask x 80..160).
fn pair(a_set: &[(usize, Landmark)], b_set: &[(usize, Landmark)]) -> Vec<FoundPerson> {
    reaching(80.0, a_set, b_set)
}

/// [`pair`] with B's mask from `b_from` (B reaching over A from the right).
fn reaching(
    b_from: f32,
    a_set: &[(usize, Landmark)],
    b_set: &[(usize, Landmark)],
) -> Vec<FoundPerson> {
    vec![
        person((20.0, 90.0), (50.0, 50.0), a_set),
        person((b_from, 160.0), (130.0, 50.0), b_set),
    ]
}

#[test]
fn points_on_a_neighbour_are_crowded_out_and_the_persons_own_are_kept() {
    let a = [
        (15, lm(120.0, 50.0, 0.9)), // on B only: B's
        (16, lm(85.0, 50.0, 0.2)),  // on both, unseen: behind B
        (13, lm(85.0, 40.0, 0.9)),  // on both, seen: A's arm in front
        (11, lm(50.0, 30.0, 0.3)),  // on A only, unseen: self-occluded
        (27, lm(240.0, 50.0, 0.9)), // past the frame (B's side)
    ];
    let people = pair(&a, &[]);
    let v = landmark_views(&people, 0, W, H);
    assert!(v.crowded[15] && v.crowded[16], "{:?}", &v.crowded[13..17]);
    assert!(!v.crowded[13] && !v.crowded[11] && !v.crowded[27]);
    assert!(!v.seen[15] && !v.in_view[15] && !v.in_view[16]);
    assert!(v.in_view[13] && v.in_view[11] && v.seen[13]);
    // What is not crowded out is as without neighbours.
    let alone = landmark_views(&people[..1], 0, W, H);
    assert!(alone.crowded.iter().all(|&c| !c));
    assert_eq!(alone.in_view, people::in_view(&people[0].0, W, H));
    assert_eq!(alone.seen, people::seen(&people[0].0, W, H));
    for i in (0..NUM_LANDMARKS).filter(|&i| i != 15 && i != 16) {
        assert_eq!(v.in_view[i], alone.in_view[i], "landmark {i}");
    }
    // B's own landmarks on B's mask are B's (A's mask does not reach x = 130).
    let b = landmark_views(&people, 1, W, H);
    assert!(b.crowded.iter().all(|&c| !c));
    // Out of range: nothing.
    assert!(landmark_views(&people, 2, W, H).in_view.iter().all(|&v| !v));
}

#[test]
fn the_neighbour_who_sees_a_point_better_claims_it() {
    // A's right elbow where B's arm reaches over A (both masks), B's left hand
    // seen 1 px away.
    let a = [(14, lm(60.0, 60.0, 0.6))];
    let surer = reaching(55.0, &a, &[(19, lm(61.0, 60.0, 0.95))]);
    assert!(landmark_views(&surer, 0, W, H).crowded[14]);
    // B keeps its own point: A does not see it better.
    assert!(!landmark_views(&surer, 1, W, H).crowded[19]);
    // Seen less surely by B: A keeps it; farther than B's reach: A keeps it.
    let weaker = reaching(55.0, &a, &[(19, lm(61.0, 60.0, 0.55))]);
    assert!(!landmark_views(&weaker, 0, W, H).crowded[14]);
    let far = reaching(55.0, &a, &[(19, lm(70.0, 60.0, 0.95))]);
    assert!(!landmark_views(&far, 0, W, H).crowded[14]);
    // An unseen neighbour's point claims nothing.
    let unseen = reaching(55.0, &a, &[(19, lm(61.0, 60.0, 0.45))]);
    assert!(!landmark_views(&unseen, 0, W, H).crowded[14]);
    // B's hand off B's own mask, on A's: it shows A, not B.
    let stray = pair(&a, &[(19, lm(61.0, 60.0, 0.95))]);
    assert!(landmark_views(&stray, 1, W, H).crowded[19]);
}

#[test]
fn crowded_out_points_hold_nothing_in_the_fit() {
    let people = pair(
        &[(15, lm(120.0, 50.0, 0.9)), (25, lm(50.0, 60.0, 0.2))],
        &[],
    );
    let p = &people[0].0;
    let v = landmark_views(&people, 0, W, H);
    let crop = CropBox {
        x: 0.0,
        y: 0.0,
        w: 200.0,
        h: 200.0,
    };
    let before = people::fit_keypoints(
        &p.landmarks,
        &people::seen(p, W, H),
        &people::in_view(p, W, H),
        &p.world,
        &crop,
    );
    assert!(before.confidence[15] > 0.5, "without the neighbour: held");
    let mut kp = people::fit_keypoints(&p.landmarks, &v.seen, &v.in_view, &p.world, &crop);
    hide_crowded(&mut kp, &v.crowded);
    assert_eq!(kp.confidence[15], 0.0);
    assert_eq!(
        kp.confidence[25], before.confidence[25],
        "own, unseen, on A"
    );
    let parts = people::parts_out_of_view(&v.in_view);
    assert!(
        parts.contains(&18),
        "the forearm from the elbow is out: {parts:?}"
    );
}

#[test]
fn an_unseen_point_past_the_outline_inside_a_neighbours_box_is_theirs() {
    // B's mask from x = 100 (faint where it meets A), B's box from `box_from`;
    // A's wrist just past A's mask (its edge at x = 87.5), in view only through the reach.
    let views = |visibility: f32, box_from: f64| {
        let mut people = reaching(100.0, &[(15, lm(89.5, 50.0, visibility))], &[]);
        people[1].1 = PersonBox::new(box_from, 0.0, 160.0 - box_from, 100.0);
        assert!(
            people::in_view(&people[0].0, W, H)[15],
            "in view by the reach"
        );
        assert!(people[0].0.mask_at(89.5, 50.0) < 0.5 && people[1].0.mask_at(89.5, 50.0) < 0.5);
        landmark_views(&people, 0, W, H)
    };
    assert!(views(0.2, 88.0).crowded[15], "unseen, in B's box");
    assert!(!views(0.9, 88.0).crowded[15], "seen: A's");
    assert!(!views(0.2, 95.0).crowded[15], "outside B's box");
}
