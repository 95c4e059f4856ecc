use super::*;

fn truth(visible: [f32; 4], full: [f32; 4], pixels: u64, fraction: f32) -> GroupPerson {
    GroupPerson {
        box_visible: Some(visible),
        box_full: full,
        visible_pixels: pixels,
        visible_fraction: fraction,
        in_frame_fraction: 1.0,
        height_fraction: full[3] / 400.0,
        facing_away: false,
        depth: 3.0,
        joints_3d: vec![],
        joints_2d: vec![],
        pose_source: "procedural".into(),
    }
}

#[test]
fn found_boxes_match_best_first_and_the_rest_are_duplicates_or_false_positives() {
    let people = [
        // A in full view; B half behind someone (what shows: its left half);
        // C nearly hidden (not scored).
        truth(
            [0.0, 0.0, 100.0, 200.0],
            [0.0, 0.0, 100.0, 200.0],
            15000,
            1.0,
        ),
        truth(
            [200.0, 0.0, 50.0, 200.0],
            [200.0, 0.0, 100.0, 200.0],
            7000,
            0.5,
        ),
        truth(
            [400.0, 0.0, 20.0, 50.0],
            [400.0, 0.0, 100.0, 200.0],
            300,
            0.1,
        ),
    ];
    let found = [
        PersonBox::new(10.0, 10.0, 95.0, 190.0),   // A, second best
        PersonBox::new(2.0, 0.0, 100.0, 200.0),    // A, best
        PersonBox::new(205.0, 0.0, 95.0, 200.0),   // B's whole body
        PersonBox::new(400.0, 0.0, 100.0, 200.0),  // C: neither
        PersonBox::new(600.0, 100.0, 50.0, 100.0), // nobody
    ];
    let m = match_photo(&people, &found, 800.0, 400.0);
    assert_eq!(m.truth_to_found, [Some(1), Some(2), None]);
    assert_eq!((m.duplicates, m.false_positives), (1, 1));
    // B by what shows of it only: a box of its left half.
    let half = [PersonBox::new(200.0, 0.0, 52.0, 200.0)];
    assert_eq!(
        match_photo(&people, &half, 800.0, 400.0).truth_to_found[1],
        Some(0)
    );
    // Below the IoU threshold: not found, a false positive.
    let off = [PersonBox::new(60.0, 0.0, 100.0, 200.0)];
    let m = match_photo(&people, &off, 800.0, 400.0);
    assert_eq!(m.truth_to_found, [None, None, None]);
    assert_eq!(m.false_positives, 1);
    // Nothing found: nothing matched, nothing false.
    assert_eq!(match_photo(&people, &[], 800.0, 400.0).false_positives, 0);
}

#[test]
fn a_whole_body_past_the_frame_is_clipped_before_matching() {
    // Half the body past the right edge of a 300 px wide photo.
    let cut = [truth(
        [250.0, 0.0, 50.0, 200.0],
        [250.0, 0.0, 100.0, 200.0],
        5000,
        1.0,
    )];
    let inside = PersonBox::new(250.0, 0.0, 50.0, 200.0);
    assert!((match_iou(&inside, &cut[0], 300.0, 400.0) - 1.0).abs() < 1e-9);
    assert!(match_iou(&inside, &cut[0], 1000.0, 400.0) > 0.49);
    let mut hidden = cut[0].clone();
    hidden.box_visible = None;
    assert!((match_iou(&inside, &hidden, 300.0, 400.0) - 1.0).abs() < 1e-9);
}

#[test]
fn a_set_that_is_not_there_is_bad_input() {
    let e = evaluate_people(
        &PeopleOptions {
            data: "/nonexistent/groups".into(),
            pose: PoseModelChoice::Default,
            limit: None,
        },
        &mut |_, _| {},
    )
    .unwrap_err();
    assert_eq!(e.kind(), crate::ErrorKind::BadInput, "{e}");
    assert!(e.to_string().contains("/nonexistent/groups"), "{e}");
}

/// Group renders `indices` (seed 5, test split, 960 x 640, procedural poses on the
/// embedded body model) through the pipeline's people search: per render its
/// match and crowding figures.
fn renders_through_the_search(indices: &[u64]) -> Vec<(u64, PhotoMatch, Crowding)> {
    use densebody_synth::{group::GroupConfig, PoseSources, Split, SynthConfig, Synthesizer};
    let model = std::sync::Arc::new(densebody_body::default_model().unwrap());
    let poses = PoseSources::procedural_only(&model).unwrap();
    let cfg = SynthConfig {
        resolution: 64,
        map_resolution: 32,
        ..SynthConfig::default()
    };
    let synth = Synthesizer::new(model, cfg, poses).unwrap();
    let pose = densebody_pipeline::load_pose(&PoseModelChoice::Default)
        .unwrap()
        .expect("the pose model in assets/pose");
    let group = GroupConfig::default();
    let mut ws = densebody_synth::Workspace::default();
    indices
        .iter()
        .map(|&i| {
            let s = synth
                .generate_group(&group, 5, Split::Test, i, &mut ws)
                .unwrap();
            let (w, h) = (s.meta.width as u32, s.meta.height as u32);
            let photo = Photo {
                path: format!("group {i}").into(),
                rgb: image::RgbImage::from_raw(w, h, s.image).unwrap(),
                reoriented: false,
            };
            let (found, _) = densebody_pipeline::find_people(&pose, &photo).unwrap();
            let boxes: Vec<PersonBox> = found.iter().map(|(_, b)| *b).collect();
            let m = match_photo(&s.meta.people, &boxes, f64::from(w), f64::from(h));
            let c = crowding(&found, &m, &s.owners, w, h);
            (i, m, c)
        })
        .collect()
}

/// Renders 28 and 35 hold two people who overlap, both found: without the crowd
/// rule landmarks of one lie on the other (1 and 4); with it none on render 28
/// and fewer on render 35. (If the people search changes, list the renders
/// where both are found with `renders_through_the_search(&(0..40).collect())`.)
#[test]
fn the_crowd_rule_keeps_two_overlapping_people_apart_on_a_render() {
    let runs = renders_through_the_search(&[28, 35]);
    for (i, m, c) in &runs {
        assert!(
            m.truth_to_found.iter().all(Option::is_some),
            "render {i}: the search no longer finds everyone: {:?}",
            m.truth_to_found
        );
        assert!(
            c.on_found_others > 0,
            "render {i}: nothing to keep apart: {c:?}"
        );
        assert!(
            c.on_found_others_crowd < c.on_found_others,
            "render {i}: {c:?}"
        );
        // Only landmarks on the neighbour are dropped, near enough.
        assert!(
            c.in_view - c.in_view_crowd <= c.on_found_others + c.own_hidden,
            "render {i}: {c:?}"
        );
        assert!(c.own_hidden <= 1, "render {i}: {c:?}");
    }
    assert_eq!(
        runs[0].2.on_found_others_crowd, 0,
        "no landmark of one on the other"
    );
}
