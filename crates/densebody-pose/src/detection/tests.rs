use super::*;

const SILENT: f32 = -100.0;

struct Tensors {
    regressors: Vec<f32>,
    logits: Vec<f32>,
}

impl Tensors {
    fn new() -> Tensors {
        Tensors {
            regressors: vec![0.0; NUM_ANCHORS * DETECTOR_COORDS],
            logits: vec![SILENT; NUM_ANCHORS],
        }
    }

    /// A detection at `anchor`: box offset/size and keypoint offsets in 224-px units.
    fn set(&mut self, anchor: usize, logit: f32, bx: [f32; 4], kps: [[f32; 2]; 4]) {
        self.logits[anchor] = logit;
        let r = &mut self.regressors[anchor * DETECTOR_COORDS..(anchor + 1) * DETECTOR_COORDS];
        r[..4].copy_from_slice(&bx);
        for (k, kp) in kps.iter().enumerate() {
            r[4 + 2 * k] = kp[0];
            r[5 + 2 * k] = kp[1];
        }
    }

    fn decode(&self, w: u32, h: u32) -> Vec<Detection> {
        decode_detections(&self.regressors, &self.logits, w, h).expect("well-formed tensors")
    }
}

/// Index of the first anchor of cell (x, y) of the 28x28 map.
fn cell28(x: usize, y: usize) -> usize {
    (y * 28 + x) * 2
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol
}

const KPS: [[f32; 2]; 4] = [[4.0, 10.0], [4.0, -30.0], [0.0, 0.0], [0.0, 0.0]];

#[test]
fn one_strong_detection_lands_where_expected() {
    let mut t = Tensors::new();
    // Anchor centre (10.5, 12.5)/28 of 224 px = (84, 100).
    t.set(cell28(10, 12), 5.0, [4.0, -2.0, 40.0, 60.0], KPS);
    let d = t.decode(224, 224);
    assert_eq!(d.len(), 1, "{d:?}");
    let d = &d[0];
    assert!(close(d.score, 1.0 / (1.0 + (-5.0f32).exp()), 1e-6));
    let want = [68.0, 68.0, 40.0, 60.0];
    assert!(
        d.bbox.iter().zip(want).all(|(a, b)| close(*a, b, 1e-3)),
        "{:?}",
        d.bbox
    );
    assert!(close(d.keypoints[0][0], 88.0, 1e-3) && close(d.keypoints[0][1], 110.0, 1e-3));
    assert!(close(d.keypoints[1][1], 70.0, 1e-3));
    // Upright: hip to shoulder 40 px, crop side 2 * 40 * 1.25.
    assert!(close(d.roi.cx, 88.0, 1e-3) && close(d.roi.cy, 110.0, 1e-3));
    assert!(
        close(d.roi.size, 100.0, 1e-3) && close(d.roi.rotation, 0.0, 1e-6),
        "{:?}",
        d.roi
    );
}

#[test]
fn letterbox_is_removed() {
    let mut t = Tensors::new();
    // Centre of the 7x7 map's middle cell = the detector input's centre.
    let centre = 28 * 28 * 2 + 14 * 14 * 2 + (3 * 7 + 3) * 6;
    t.set(centre, 5.0, [0.0, 0.0, 56.0, 28.0], KPS);
    // 448x224 photo: scaled by 2, padded by 112 px above and below.
    let d = t.decode(448, 224);
    assert_eq!(d.len(), 1);
    let want = [224.0 - 56.0, 112.0 - 28.0, 112.0, 56.0];
    assert!(
        d[0].bbox.iter().zip(want).all(|(a, b)| close(*a, b, 1e-3)),
        "{:?}",
        d[0].bbox
    );
    // And a portrait photo: padding left and right.
    let d = t.decode(112, 224);
    let want = [56.0 - 28.0, 112.0 - 14.0, 56.0, 28.0];
    assert!(
        d[0].bbox.iter().zip(want).all(|(a, b)| close(*a, b, 1e-3)),
        "{:?}",
        d[0].bbox
    );
}

#[test]
fn overlapping_boxes_merge_by_score() {
    let mut t = Tensors::new();
    let a = cell28(10, 12);
    t.set(a, 3.0, [0.0, 0.0, 40.0, 60.0], KPS);
    t.set(
        a + 1,
        1.0,
        [8.0, 0.0, 40.0, 60.0],
        [[12.0, 10.0], [12.0, -30.0], [0.0; 2], [0.0; 2]],
    );
    let d = t.decode(224, 224);
    assert_eq!(d.len(), 1, "{d:?}");
    let (s1, s2) = (1.0 / (1.0 + (-3.0f32).exp()), 1.0 / (1.0 + (-1.0f32).exp()));
    // The top box keeps its score, the geometry is the weighted mean.
    assert!(close(d[0].score, s1, 1e-6));
    let shift = 8.0 * s2 / (s1 + s2);
    assert!(
        close(d[0].bbox[0], 84.0 - 20.0 + shift, 1e-3),
        "{:?}",
        d[0].bbox
    );
    assert!(close(d[0].bbox[2], 40.0, 1e-3));
    assert!(close(d[0].keypoints[0][0], 88.0 + shift, 1e-3));
}

#[test]
fn separate_people_stay_separate_left_to_right() {
    let mut t = Tensors::new();
    // The stronger one is on the right: output order is by position, not score.
    t.set(cell28(22, 12), 6.0, [0.0, 0.0, 30.0, 60.0], KPS);
    t.set(cell28(4, 12), 2.0, [0.0, 0.0, 30.0, 60.0], KPS);
    let d = t.decode(224, 224);
    assert_eq!(d.len(), 2, "{d:?}");
    assert!(d[0].bbox[0] < d[1].bbox[0]);
    assert!(d[0].score < d[1].score);
}

#[test]
fn below_threshold_gives_nobody() {
    let mut t = Tensors::new();
    t.set(cell28(10, 12), -0.01, [0.0, 0.0, 40.0, 60.0], KPS);
    assert!(t.decode(224, 224).is_empty());
    // Negative sizes are dropped, as in MediaPipe.
    let mut t = Tensors::new();
    t.set(cell28(10, 12), 5.0, [0.0, 0.0, -40.0, 60.0], KPS);
    assert!(t.decode(224, 224).is_empty());
}

#[test]
fn wrong_sizes_are_errors() {
    let t = Tensors::new();
    assert!(matches!(
        decode_detections(&t.regressors[1..], &t.logits, 10, 10),
        Err(PoseError::BadOutputShape { .. })
    ));
    assert!(decode_detections(&t.regressors, &t.logits[..5], 10, 10).is_err());
    assert!(decode_detections(&t.regressors, &t.logits, 0, 10).is_err());
}

fn assert_finite(d: &[Detection]) {
    for d in d {
        let vals = d.bbox.iter().chain(d.keypoints.iter().flatten()).chain([
            &d.score,
            &d.roi.cx,
            &d.roi.cy,
            &d.roi.size,
            &d.roi.rotation,
        ]);
        for v in vals {
            assert!(v.is_finite(), "{d:?}");
        }
    }
}

#[test]
fn non_finite_inputs_never_leak_out() {
    let specials = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MAX,
        -f32::MAX,
        1e30,
        0.0,
        3.0,
    ];
    for (step, &s) in specials.iter().enumerate() {
        let mut t = Tensors::new();
        // A valid person, plus garbage everywhere else.
        t.set(cell28(10, 12), 5.0, [0.0, 0.0, 40.0, 60.0], KPS);
        for (i, v) in t.regressors.iter_mut().enumerate() {
            if i % (step + 2) == 0 {
                *v = s;
            }
        }
        for (i, v) in t.logits.iter_mut().enumerate() {
            if i % (step + 3) == 0 {
                *v = specials[(i + step) % specials.len()];
            }
        }
        let d = t.decode(640, 480);
        assert_finite(&d);
        let d = decode_detections(
            &vec![s; NUM_ANCHORS * 12],
            &vec![s; NUM_ANCHORS],
            1,
            u32::MAX,
        )
        .expect("sizes are right");
        assert_finite(&d);
    }
}
