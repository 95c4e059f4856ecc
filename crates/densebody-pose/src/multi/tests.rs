use super::windows::levels;
use super::*;
use crate::landmarks::{project, CropLandmark};
use crate::{CropMask, NUM_LANDMARKS};

fn win(x: u32, y: u32, width: u32, height: u32) -> Window {
    Window {
        x,
        y,
        width,
        height,
    }
}

#[test]
fn window_layouts_of_the_measured_photos() {
    // Portrait 810x1080: two full-height columns, then three columns of two rows.
    assert_eq!(
        windows(810, 1080, 12),
        vec![
            win(0, 0, 486, 1080),
            win(324, 0, 486, 1080),
            win(0, 0, 347, 868),
            win(232, 0, 347, 868),
            win(463, 0, 347, 868),
            win(0, 212, 347, 868),
            win(232, 212, 347, 868),
            win(463, 212, 347, 868),
        ]
    );
    // Landscape 1280x720: 2 then 3 full-height columns.
    assert_eq!(
        windows(1280, 720, 12),
        vec![
            win(0, 0, 768, 720),
            win(512, 0, 768, 720),
            win(0, 0, 549, 720),
            win(366, 0, 549, 720),
            win(731, 0, 549, 720),
        ]
    );
}

/// Every level covers the photo, inside it, neighbours overlapping by about a
/// third of a window.
fn check_layout(width: u32, height: u32, max: usize) {
    let all = windows(width, height, max);
    assert!(all.len() <= max, "{width}x{height}: {} windows", all.len());
    for w in &all {
        assert!(w.width > 0 && w.height > 0, "{w:?}");
        assert!(w.x + w.width <= width && w.y + w.height <= height, "{w:?}");
        assert!(
            f64::from(w.width) <= MAX_WINDOW_ASPECT * f64::from(height) + 1.0,
            "{width}x{height}: {w:?} too wide"
        );
        assert_eq!(all.iter().filter(|v| *v == w).count(), 1, "{w:?} twice");
    }
    let lvls = levels(width, height, max);
    assert!(lvls.iter().flatten().count() >= all.len());
    for lvl in &lvls {
        let first = lvl[0];
        assert!(lvl
            .iter()
            .all(|w| (w.width, w.height) == (first.width, first.height)));
        let mut xs: Vec<u32> = lvl.iter().map(|w| w.x).collect();
        let mut ys: Vec<u32> = lvl.iter().map(|w| w.y).collect();
        for v in [&mut xs, &mut ys] {
            v.sort_unstable();
            v.dedup();
        }
        for (starts, len, total) in [(&xs, first.width, width), (&ys, first.height, height)] {
            assert_eq!(starts[0], 0);
            assert_eq!(starts[starts.len() - 1] + len, total, "{width}x{height}");
            for pair in starts.windows(2) {
                let overlap = pair[0] + len - pair[1];
                assert!(
                    overlap + 1 >= len / 3,
                    "{width}x{height}: overlap {overlap} of {len}"
                );
            }
        }
    }
}

#[test]
fn windows_cover_the_photo_with_overlap() {
    for (w, h) in [
        (810, 1080),
        (1280, 720),
        (256, 256),
        (900, 277),
        (4000, 500),
        (300, 1500),
        (3, 2),
        (2, 9),
    ] {
        check_layout(w, h, 12);
        check_layout(w, h, 100);
    }
}

#[test]
fn wide_photos_get_more_columns_and_the_cap_drops_levels() {
    // 900x277: columns at most 1.25x as wide as the photo is tall: 4, then 5.
    let w = windows(900, 277, 12);
    assert_eq!(w.len(), 9, "{w:?}");
    assert_eq!((w[0].width, w[4].width), (300, 245));
    // A level that does not fit is dropped with the finer ones.
    assert_eq!(windows(810, 1080, 7).len(), 2);
    assert_eq!(windows(810, 1080, 1), vec![]);
    assert_eq!(windows(1, 500, 12), vec![]);
    assert_eq!(windows(0, 0, 12), vec![]);
}

fn roi(cx: f32, cy: f32, size: f32) -> Roi {
    Roi {
        cx,
        cy,
        size,
        rotation: 0.0,
    }
}

#[test]
fn same_region_needs_close_centres_and_similar_sizes() {
    let a = roi(100.0, 200.0, 400.0);
    assert!(same_region(&a, &a));
    assert!(same_region(&a, &roi(150.0, 210.0, 300.0)));
    // Side by side: hips 0.25 crop sides apart.
    assert!(!same_region(&a, &roi(200.0, 200.0, 400.0)));
    // One crop twice the other: a different reading (say, head and shoulders).
    assert!(!same_region(&a, &roi(100.0, 200.0, 200.0)));
    assert!(!same_region(&a, &roi(100.0, 200.0, 0.0)));
    assert!(!same_region(&a, &roi(f32::NAN, 200.0, 400.0)));
    assert!(!same_region(&a, &roi(100.0, 200.0, f32::INFINITY)));
}

fn det(score: f32, cx: f32, cy: f32, size: f32) -> Detection {
    Detection {
        score,
        bbox: [cx - 10.0, cy - 10.0, 20.0, 20.0],
        keypoints: [[cx, cy], [cx, cy - size / 2.5], [0.0; 2], [0.0; 2]],
        roi: roi(cx, cy, size),
    }
}

#[test]
fn groups_merge_one_person_across_windows_strongest_first() {
    let dets = vec![
        (1, det(0.6, 100.0, 300.0, 400.0)),
        (0, det(0.45, 500.0, 300.0, 380.0)),
        (2, det(0.9, 110.0, 290.0, 420.0)),
        (3, det(0.7, 505.0, 310.0, 400.0)),
        (2, det(0.55, 95.0, 305.0, 390.0)),
    ];
    let groups = group_regions(&dets);
    assert_eq!(groups, vec![vec![2, 0, 4], vec![3, 1]]);
    assert!(group_regions(&[]).is_empty());
}

/// An upright body in crop coordinates: nose, shoulders, hips, knees, ankles.
fn crop_pose(fold: f32) -> Vec<CropLandmark> {
    let mut pts = vec![[0.5f32, 0.2]; NUM_LANDMARKS];
    let set = |pts: &mut Vec<[f32; 2]>, i: usize, x: f32, y: f32| pts[i] = [x, y];
    for i in 1..11 {
        set(&mut pts, i, 0.5 + 0.01 * (i as f32 - 5.0), 0.19);
    }
    for (l, r, y) in [
        (11, 12, 0.27),
        (13, 14, 0.38),
        (15, 16, 0.48),
        (17, 18, 0.5),
        (19, 20, 0.5),
        (21, 22, 0.49),
        (23, 24, 0.5),
        (25, 26, 0.67),
        (27, 28, 0.82),
        (29, 30, 0.84),
        (31, 32, 0.85),
    ] {
        set(&mut pts, l, 0.56, y);
        set(&mut pts, r, 0.44, y);
    }
    pts.iter()
        .map(|&[x, y]| CropLandmark {
            x: 0.5 + (x - 0.5) * fold,
            y: 0.5 + (y - 0.5) * fold,
            z: 0.0,
            visibility: 0.9,
            presence: 0.9,
        })
        .collect()
}

/// A person on crop `r` with the landmarks `lms` and a body-shaped mask (a
/// column of the crop, x in 0.4..0.6, y in 0.15..0.85).
fn person_with(r: Roi, lms: &[CropLandmark]) -> Person {
    let side = 32;
    let logits: Vec<f32> = (0..side * side)
        .map(|i| {
            let (u, v) = (
                (i % side) as f32 / side as f32,
                (i / side) as f32 / side as f32,
            );
            if (0.4..0.6).contains(&u) && (0.15..0.85).contains(&v) {
                20.0
            } else {
                -20.0
            }
        })
        .collect();
    Person {
        detection: Detection {
            score: 0.9,
            bbox: [r.cx - 10.0, r.cy - 10.0, 20.0, 20.0],
            keypoints: [[r.cx, r.cy]; 4],
            roi: r,
        },
        landmarks: lms.iter().map(|l| project(l, &r, 1000)).collect(),
        world: vec![[0.0; 3]; NUM_LANDMARKS],
        pose_score: 0.99,
        mask: CropMask::from_logits(&logits, side, &r),
    }
}

fn person(r: Roi) -> Person {
    person_with(r, &crop_pose(1.0))
}

#[test]
fn plausible_bodies_are_upright_and_spread() {
    assert!(plausible(&person(roi(300.0, 300.0, 400.0))));
    // Turned crops: the check is made in the crop, so any rotation passes.
    let turned = Roi {
        rotation: 2.0,
        ..roi(300.0, 300.0, 400.0)
    };
    assert!(plausible(&person(turned)));
    // Folded into a patch a quarter of the height (as on textures).
    assert!(!plausible(&person_with(
        roi(300.0, 300.0, 400.0),
        &crop_pose(0.3)
    )));
    // Upside down in its own crop.
    let mut flipped = crop_pose(1.0);
    for l in &mut flipped {
        l.y = 1.0 - l.y;
    }
    assert!(!plausible(&person_with(roi(300.0, 300.0, 400.0), &flipped)));
    // Nose below the shoulders.
    let mut neckless = crop_pose(1.0);
    neckless[0].y = 0.3;
    assert!(!plausible(&person_with(
        roi(300.0, 300.0, 400.0),
        &neckless
    )));
    let mut broken = person(roi(300.0, 300.0, 400.0));
    broken.landmarks[5].x = f32::NAN;
    assert!(!plausible(&broken));
    broken.landmarks.truncate(10);
    assert!(!plausible(&broken));
}

#[test]
fn one_person_seen_twice_is_one_person() {
    let (w, h) = (1000, 800);
    let a = person(roi(300.0, 400.0, 500.0));
    // The same body through a slightly different crop.
    let b = person(roi(310.0, 395.0, 480.0));
    assert!(mask_overlap(&a, &b, w, h) > 0.8);
    assert!(same_person(&a, &b, w, h));
    // The neighbour, one body width (0.2 crop) to the right plus a gap.
    let c = person(roi(430.0, 400.0, 500.0));
    assert_eq!(mask_overlap(&a, &c, w, h), 0.0);
    assert!(!same_person(&a, &c, w, h));
    // A small reading of the same body (head and chest): its mask lies inside
    // the big one, its torso does not match.
    let small = person(roi(300.0, 300.0, 150.0));
    assert!(mask_overlap(&a, &small, w, h) > 0.9);
    assert!(same_person(&a, &small, w, h));
    assert!(same_person(&small, &a, w, h));
}

#[test]
fn mirrored_labels_and_empty_masks() {
    let (w, h) = (1000, 800);
    let a = person(roi(300.0, 400.0, 500.0));
    // Left and right swapped (the model's two readings of a back view): the
    // torso points coincide once swapped.
    let mut b = a.clone();
    b.landmarks.swap(11, 12);
    b.landmarks.swap(23, 24);
    b.mask = CropMask::from_logits(&[-20.0; 4], 2, &b.detection.roi);
    assert_eq!(mask_overlap(&a, &b, w, h), 0.0, "empty mask");
    assert!(same_person(&a, &b, w, h));
    // Crops entirely outside the photo compare as empty.
    let far = person(roi(-5000.0, 400.0, 500.0));
    assert_eq!(mask_overlap(&a, &far, w, h), 0.0);
    assert!(!same_person(&a, &far, w, h));
}

#[test]
fn thresholds_are_sanitised() {
    assert_eq!(threshold(f32::NAN, 0.5), 0.5);
    assert_eq!(threshold(-1.0, 0.5), 0.0);
    assert_eq!(threshold(3.0, 0.5), 1.0);
    assert_eq!(threshold(0.4, 0.5), 0.4);
}

#[test]
fn options_default_to_windows_and_whole_image_has_none() {
    let d = DetectOptions::default();
    assert!(d.tiles);
    assert!(d.min_support_score <= d.min_tile_score && d.min_support >= 2);
    let w = DetectOptions::whole_image();
    assert!(!w.tiles);
    assert_eq!(w.max_landmark_runs, d.max_landmark_runs);
}

#[test]
fn shifted_detections_keep_their_crop() {
    let d = det(0.8, 50.0, 60.0, 100.0);
    let s = shifted(d.clone(), 200.0, 30.0);
    assert_eq!(s.bbox[..2], [d.bbox[0] + 200.0, d.bbox[1] + 30.0]);
    assert!((s.roi.cx - 250.0).abs() < 1e-4 && (s.roi.cy - 90.0).abs() < 1e-4);
    assert!((s.roi.size - d.roi.size).abs() < 1e-3);
    assert!((s.roi.rotation - d.roi.rotation).abs() < 1e-6);
}

#[test]
fn turning_a_detection_twice_is_the_identity() {
    let mut d = det(0.7, 100.0, 300.0, 400.0);
    d.roi.rotation = 0.3;
    let t = d.turned_half(640, 480);
    assert_eq!(t.bbox, [640.0 - 110.0, 480.0 - 310.0, 20.0, 20.0]);
    assert_eq!(t.keypoints[0], [540.0, 180.0]);
    assert_eq!((t.roi.cx, t.roi.cy, t.roi.size), (540.0, 180.0, 400.0));
    assert!((t.roi.rotation - (0.3 - std::f32::consts::PI)).abs() < 1e-6);
    let back = t.turned_half(640, 480);
    assert_eq!(back.bbox, d.bbox);
    assert!((back.roi.rotation - 0.3).abs() < 1e-6);
}

#[test]
fn the_turned_run_wins_only_where_it_disagrees_and_scores_higher() {
    let at = |score: f32, cx: f32, rotation: f32| {
        let mut d = det(score, cx, 300.0, 400.0);
        d.roi.rotation = rotation;
        d
    };
    let whole = vec![
        at(0.6, 100.0, 3.0),  // upside down; the turned run: upright, 0.8
        at(0.9, 500.0, 3.0),  // upside down; the turned run: upright but 0.7
        at(0.6, 900.0, 0.1),  // the turned run agrees (0.5 apart), 0.95
        at(0.6, 1300.0, 0.0), // nothing of it in the turned run
    ];
    let turned = vec![
        at(0.8, 105.0, 0.1),
        at(0.7, 500.0, 0.0),
        at(0.95, 900.0, 0.6),
        at(0.99, 2000.0, 2.0),
    ];
    let got = turn_checked(whole.clone(), &turned);
    assert_eq!(got[0], turned[0], "disagrees and scores higher: replaced");
    assert_eq!(
        got[1..],
        whole[1..],
        "lower score, agreement, no rival: kept"
    );
    assert!(turn_checked(Vec::new(), &turned).is_empty());
}

#[test]
fn movenet_windows_cover_a_wide_photo_at_two_scales() {
    let ws = super::movenet_windows(960, 640, 10);
    // Two squares of the photo's height, then a 4 x 2 grid of 0.6 of it.
    let sides: Vec<f32> = ws.iter().map(|r| r.size).collect();
    assert_eq!(sides[..2], [640.0, 640.0]);
    assert!(sides[2..].iter().all(|&s| (s - 384.0).abs() < 1e-3));
    assert_eq!(ws.len(), 10);
    for r in &ws {
        assert_eq!(r.rotation, 0.0);
        let h = 0.5 * r.size;
        assert!(r.cx - h >= -1e-3 && r.cx + h <= 960.0 + 1e-3, "{r:?}");
        assert!(r.cy - h >= -1e-3 && r.cy + h <= 640.0 + 1e-3, "{r:?}");
    }
    // Every point of the photo lies in a window of each level.
    for (x, y) in [(0.0, 0.0), (959.0, 639.0), (480.0, 320.0), (700.0, 10.0)] {
        for level in [&ws[..2], &ws[2..]] {
            assert!(level
                .iter()
                .any(|r| (x - r.cx).abs() <= 0.5 * r.size && (y - r.cy).abs() <= 0.5 * r.size));
        }
    }
    // A level that does not fit the budget is left out, with every finer one.
    assert_eq!(super::movenet_windows(960, 640, 9).len(), 2);
    assert!(super::movenet_windows(960, 640, 1).is_empty());
    // A square photo's first level would be the letterbox itself.
    let sq = super::movenet_windows(512, 512, 10);
    assert_eq!(sq.len(), 4);
    assert!(sq.iter().all(|r| r.size < 512.0));
    assert!(super::movenet_windows(0, 10, 10).is_empty());
}
