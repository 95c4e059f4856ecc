use super::*;

const G: usize = MOVENET_GRID;
const K: usize = MOVENET_KEYPOINTS;

/// Heads with nothing in them (all zero).
struct Heads {
    center: Vec<f32>,
    heat: Vec<f32>,
    reg: Vec<f32>,
    off: Vec<f32>,
    scale: Vec<f32>,
    boff: Vec<f32>,
}

impl Heads {
    fn empty() -> Heads {
        let n = G * G;
        Heads {
            center: vec![0.0; n],
            heat: vec![0.0; n * K],
            reg: vec![0.0; n * 2 * K],
            off: vec![0.0; n * 2 * K],
            scale: vec![0.0; n * 2],
            boff: vec![0.0; n * 2],
        }
    }

    fn view(&self) -> MovenetHeads<'_> {
        MovenetHeads {
            center: &self.center,
            keypoint_heatmap: &self.heat,
            keypoint_regression: &self.reg,
            keypoint_offset: &self.off,
            box_scale: &self.scale,
            box_offset: &self.boff,
        }
    }

    /// A person centred on cell (y, x) with a box of (bh, bw) cells and keypoint
    /// k regressed to (y + dy[k], x + dx[k]) and peaking in the heatmap there.
    fn person(
        &mut self,
        y: usize,
        x: usize,
        score: f32,
        bh: f32,
        bw: f32,
        kps: &[(i32, i32, f32)],
    ) {
        let c = y * G + x;
        self.center[c] = score;
        self.scale[2 * c] = bh;
        self.scale[2 * c + 1] = bw;
        for (k, &(dy, dx, s)) in kps.iter().enumerate() {
            self.reg[c * 2 * K + 2 * k] = dy as f32;
            self.reg[c * 2 * K + 2 * k + 1] = dx as f32;
            let cell = (y as i32 + dy) as usize * G + (x as i32 + dx) as usize;
            self.heat[cell * K + k] = s;
            self.off[(cell * K + k) * 2] = 0.25;
            self.off[(cell * K + k) * 2 + 1] = -0.5;
        }
    }
}

fn standing(score: f32) -> Vec<(i32, i32, f32)> {
    // (dy, dx, heatmap): a person about 24 cells tall, centre near the hips.
    let mut v = vec![(0, 0, 0.0); K];
    v[0] = (-10, 0, score); // nose
    for (k, d) in [(1, -1), (2, 1), (3, -2), (4, 2)] {
        v[k] = (-11, d, score);
    }
    v[5] = (-7, -3, score);
    v[6] = (-7, 3, score);
    v[7] = (-3, -4, score);
    v[8] = (-3, 4, score);
    v[9] = (0, -4, score);
    v[10] = (0, 4, score);
    v[11] = (0, -2, score);
    v[12] = (0, 2, score);
    v[13] = (6, -2, score);
    v[14] = (6, 2, score);
    v[15] = (11, -2, score);
    v[16] = (11, 2, score);
    v
}

#[test]
fn decodes_a_person_like_the_graph() {
    let mut h = Heads::empty();
    h.person(30, 20, 0.8, 26.0, 10.0, &standing(0.9));
    let people = decode_movenet(&h.view()).expect("decodes");
    assert_eq!(people.len(), MOVENET_PEOPLE);
    let p = &people[0];
    let s = 4.0 / MOVENET_INPUT as f32;
    // Keypoints: the heatmap cell plus its offset, in input units.
    let nose = p.keypoints[0];
    assert!((nose.y - (20.0 + 0.25) * s).abs() < 1e-6, "{nose:?}");
    assert!((nose.x - (20.0 - 0.5) * s).abs() < 1e-6, "{nose:?}");
    // On its regressed cell the weight is exp(0) = 1: the score is the heatmap.
    assert!((nose.score - 0.9).abs() < 1e-6);
    // Person score: centre x mean of the counted keypoints.
    assert!((p.score - 0.8 * 0.9).abs() < 1e-5, "{}", p.score);
    // Box: centre +- half the size, x0 y0 x1 y1 normalised.
    let want = [15.0 * s, 17.0 * s, 25.0 * s, 43.0 * s];
    for (a, b) in p.bbox.iter().zip(want) {
        assert!((a - b).abs() < 1e-6, "{:?} vs {want:?}", p.bbox);
    }
    // The other five slots are empty.
    assert!(people[1..].iter().all(|q| q.score == 0.0));
}

#[test]
fn keypoints_outside_the_box_are_not_taken() {
    let mut h = Heads::empty();
    h.person(30, 20, 0.8, 10.0, 10.0, &standing(0.9));
    // The box ends 5 cells below the centre: the knees (6) and ankles (11) fall
    // outside it, so those keypoints score 0.
    let p = &decode_movenet(&h.view()).expect("decodes")[0];
    for k in [13, 14, 15, 16] {
        assert_eq!(p.keypoints[k].score, 0.0, "keypoint {k}");
    }
    assert!(p.keypoints[11].score > 0.8);
    // 13 counted keypoints of 0.9.
    assert!((p.score - 0.8 * 0.9).abs() < 1e-5);
}

#[test]
fn centre_peaks_are_suppressed_within_five_cells() {
    let mut h = Heads::empty();
    h.person(30, 20, 0.8, 26.0, 10.0, &standing(0.9));
    // A weaker cell two cells away is no peak; one ten cells away is.
    h.center[30 * G + 22] = 0.7;
    h.center[30 * G + 40] = 0.6;
    let people = decode_movenet(&h.view()).expect("decodes");
    let scores: Vec<f32> = people.iter().map(|p| p.score).collect();
    // The second slot is the far peak (its box is empty: no size), not the
    // suppressed neighbour.
    assert!(scores[0] > 0.7, "{scores:?}");
    let s = 4.0 / 256.0;
    assert_eq!(people[1].bbox, [40.0 * s, 30.0 * s, 40.0 * s, 30.0 * s]);
    // An empty box holds no keypoint: the person scores 0.
    assert_eq!(people[1].score, 0.0);
}

#[test]
fn wrong_head_sizes_are_errors() {
    let h = Heads::empty();
    let short = vec![0.0; 10];
    let mut v = h.view();
    v.keypoint_offset = &short;
    let e = decode_movenet(&v).expect_err("too short");
    assert!(e.to_string().contains("keypoint_offset"), "{e}");
}

#[test]
fn non_finite_heads_do_not_panic() {
    let mut h = Heads::empty();
    h.center[5] = f32::NAN;
    h.center[7] = f32::INFINITY;
    h.heat[3] = f32::NAN;
    let people = decode_movenet(&h.view()).expect("decodes");
    assert_eq!(people.len(), MOVENET_PEOPLE);
}

fn kp(x: f32, y: f32, score: f32) -> MovenetKeypoint {
    MovenetKeypoint { x, y, score }
}

/// A standing person in photo pixels: hips at (500, 600), shoulders 200 px
/// above, head at 300, ankles at 900.
fn person_px() -> MovenetPerson {
    let mut k = [kp(0.0, 0.0, 0.9); MOVENET_KEYPOINTS];
    k[0] = kp(500.0, 330.0, 0.9);
    for (i, dx) in [(1, -5.0), (2, 5.0), (3, -10.0), (4, 10.0)] {
        k[i] = kp(500.0 + dx, 320.0, 0.9);
    }
    k[5] = kp(440.0, 400.0, 0.9);
    k[6] = kp(560.0, 400.0, 0.9);
    k[7] = kp(430.0, 500.0, 0.9);
    k[8] = kp(570.0, 500.0, 0.9);
    k[9] = kp(430.0, 600.0, 0.9);
    k[10] = kp(570.0, 600.0, 0.9);
    k[11] = kp(470.0, 600.0, 0.9);
    k[12] = kp(530.0, 600.0, 0.9);
    k[13] = kp(470.0, 750.0, 0.9);
    k[14] = kp(530.0, 750.0, 0.9);
    k[15] = kp(470.0, 900.0, 0.9);
    k[16] = kp(530.0, 900.0, 0.9);
    MovenetPerson {
        score: 0.8,
        bbox: [420.0, 300.0, 580.0, 920.0],
        keypoints: k,
    }
}

#[test]
fn roi_of_a_standing_person_is_hip_centred_and_upright() {
    let roi = movenet_roi(&person_px(), MIN_KEYPOINT_SCORE).expect("roi");
    assert!(
        (roi.cx - 500.0).abs() < 1e-3 && (roi.cy - 600.0).abs() < 1e-3,
        "{roi:?}"
    );
    assert!(roi.rotation.abs() < 1e-5, "{roi:?}");
    // The ankles are the farthest (300.7 px), with the margin; the box's top and
    // bottom edges are 300 and 320 px away along the body.
    let reach = (30.0f32.hypot(300.0) * REACH_MARGIN).max(320.0);
    assert!((roi.size - 2.5 * reach).abs() < 1e-2, "{roi:?} vs {reach}");
    let det = movenet_detection(&person_px(), MIN_KEYPOINT_SCORE).expect("detection");
    assert_eq!(det.roi, roi);
    // Its circle point gives the same crop back.
    assert_eq!(
        Roi::from_keypoints(det.keypoints[0], det.keypoints[1])
            .size
            .round(),
        roi.size.round()
    );
    assert_eq!(det.bbox, [420.0, 300.0, 160.0, 620.0]);
}

#[test]
fn roi_follows_a_person_lying_down() {
    // The person turned by 90 degrees clockwise on screen about the hips: head
    // to the right.
    let mut p = person_px();
    for k in p.keypoints.iter_mut() {
        let (dx, dy) = (k.x - 500.0, k.y - 600.0);
        *k = kp(500.0 - dy, 600.0 + dx, k.score);
    }
    p.bbox = [180.0, 520.0, 800.0, 680.0];
    let roi = movenet_roi(&p, MIN_KEYPOINT_SCORE).expect("roi");
    assert!(
        (roi.rotation.abs() - std::f32::consts::FRAC_PI_2).abs() < 1e-4,
        "{roi:?}"
    );
    assert!((roi.cx - 500.0).abs() < 1e-3 && (roi.cy - 600.0).abs() < 1e-3);
}

#[test]
fn roi_without_hips_puts_them_below_the_shoulders() {
    // Cut off at the waist (a portrait): hips, knees, ankles missing.
    let mut p = person_px();
    for k in [9, 10, 11, 12, 13, 14, 15, 16] {
        p.keypoints[k].score = 0.05;
    }
    p.bbox = [420.0, 300.0, 580.0, 560.0];
    let roi = movenet_roi(&p, MIN_KEYPOINT_SCORE).expect("roi");
    // Shoulders 120 px apart -> torso 156 px; the neck (70 px) gives 154.
    assert!((roi.cx - 500.0).abs() < 1e-3, "{roi:?}");
    assert!((roi.cy - (400.0 + 156.0)).abs() < 1e-2, "{roi:?}");
    assert!(roi.rotation.abs() < 1e-5, "{roi:?}");
    // The head is the farthest point: the crop reaches above it.
    assert!(roi.cy - roi.size / 2.0 < 320.0, "{roi:?}");
}

#[test]
fn roi_without_shoulders_or_head_stands_on_the_knees() {
    // Only the lower body (upper half out of the frame).
    let mut p = person_px();
    for k in 0..11 {
        p.keypoints[k].score = 0.0;
    }
    p.bbox = [420.0, 0.0, 580.0, 920.0];
    let roi = movenet_roi(&p, MIN_KEYPOINT_SCORE).expect("roi");
    assert!((roi.cx - 500.0).abs() < 1e-3 && (roi.cy - 600.0).abs() < 1e-3);
    assert!(roi.rotation.abs() < 1e-5, "{roi:?}");
    // The box reaches the top edge of the frame, 600 px above the hips.
    assert!((roi.size - 2.5 * 600.0).abs() < 1e-2, "{roi:?}");
}

#[test]
fn no_roi_without_hips_and_shoulders_or_with_zero_scores() {
    let mut p = person_px();
    for k in [5, 6, 11, 12] {
        p.keypoints[k].score = 0.1;
    }
    assert_eq!(movenet_roi(&p, MIN_KEYPOINT_SCORE), None);
    let mut zero = person_px();
    for k in zero.keypoints.iter_mut() {
        k.score = 0.0;
    }
    assert_eq!(movenet_roi(&zero, MIN_KEYPOINT_SCORE), None);
    assert!(movenet_detection(&zero, MIN_KEYPOINT_SCORE).is_none());
    // One shoulder and nothing else gives no torso length.
    let mut one = zero.clone();
    one.keypoints[5].score = 0.9;
    assert_eq!(movenet_roi(&one, MIN_KEYPOINT_SCORE), None);
    // Coinciding hips and shoulders: no direction.
    let mut flat = person_px();
    for k in [5, 6] {
        flat.keypoints[k].y = 600.0;
        flat.keypoints[k].x = if k == 5 { 470.0 } else { 530.0 };
    }
    assert_eq!(movenet_roi(&flat, MIN_KEYPOINT_SCORE), None);
    // NaN positions are not used.
    let mut nan = person_px();
    for k in nan.keypoints.iter_mut() {
        k.x = f32::NAN;
    }
    assert_eq!(movenet_roi(&nan, MIN_KEYPOINT_SCORE), None);
}

#[test]
fn to_photo_maps_the_letterbox_back() {
    // A 512 x 256 photo letterboxed into 256: scale 2, 64 px of padding on top.
    let t = Roi::letterbox(512, 256).crop_transform(MOVENET_INPUT);
    let mut p = person_px();
    p.bbox = [0.25, 0.25, 0.75, 0.5];
    p.keypoints[0] = kp(0.5, 0.5, 0.7);
    let q = p.to_photo(&t);
    assert!(
        (q.keypoints[0].x - 256.0).abs() < 1e-3,
        "{:?}",
        q.keypoints[0]
    );
    assert!(
        (q.keypoints[0].y - 128.0).abs() < 1e-3,
        "{:?}",
        q.keypoints[0]
    );
    assert_eq!(q.keypoints[0].score, 0.7);
    let want = [128.0, 0.0, 384.0, 128.0];
    for (a, b) in q.bbox.iter().zip(want) {
        assert!((a - b).abs() < 1e-3, "{:?}", q.bbox);
    }
}
