//! Several people per photo: the window search of `PoseModel::people`.
//!
//! Needs assets/pose/*.onnx. Without them the tests skip locally, but fail when
//! CI=true. The multi-person photos are composed here at run time from the
//! public-domain tests/data/astronaut.png; nothing derived is stored.

use densebody_pose::{DetectOptions, PoseModel, Verdict};
use image::RgbImage;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn model() -> Option<&'static PoseModel> {
    static MODEL: OnceLock<Option<PoseModel>> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/pose");
            let (det, lm) = (
                dir.join(densebody_pose::DETECTOR_FILE),
                dir.join(densebody_pose::LANDMARK_FILE),
            );
            if !(det.is_file() && lm.is_file()) {
                if std::env::var("CI").is_ok_and(|v| v == "true") {
                    panic!(
                        "CI=true but the pose models are missing in {}",
                        dir.display()
                    );
                }
                eprintln!("skipping: pose models not found in {}", dir.display());
                return None;
            }
            Some(PoseModel::load(&det, &lm).unwrap_or_else(|e| panic!("loading: {e}")))
        })
        .as_ref()
}

fn photo(name: &str) -> RgbImage {
    image::open(data(name))
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .to_rgb8()
}

/// Photos side by side (same height).
fn side_by_side(photos: &[RgbImage]) -> RgbImage {
    let h = photos[0].height();
    let w = photos.iter().map(|p| p.width()).sum();
    let mut out = RgbImage::new(w, h);
    let mut x = 0i64;
    for p in photos {
        assert_eq!(p.height(), h);
        image::imageops::replace(&mut out, p, x, 0);
        x += i64::from(p.width());
    }
    out
}

/// Centre x of the visible landmarks.
fn centre_x(p: &densebody_pose::Person) -> f32 {
    let [x, _, w, _] = p.landmark_box(0.5).expect("visible landmarks");
    x + 0.5 * w
}

#[test]
fn two_astronauts_side_by_side_are_two_people() {
    let Some(model) = model() else { return };
    let one = photo("astronaut.png");
    let flipped = image::imageops::flip_horizontal(&one);
    for (name, pair) in [
        ("twins", side_by_side(&[one.clone(), one.clone()])),
        ("mirrored", side_by_side(&[one.clone(), flipped])),
    ] {
        let s = model
            .search(&pair, &DetectOptions::default())
            .expect("runs");
        let half = one.width() as f32;
        let xs: Vec<f32> = s.people.iter().map(centre_x).collect();
        assert_eq!(xs.len(), 2, "{name}: {:#?}", s.candidates);
        assert!(
            xs[0] < half && xs[1] > half,
            "{name}: left to right, one each: {xs:?}"
        );
        // The whole photo, each window, and the photo turned by 180 degrees when the
        // whole photo has someone (`DetectOptions::turn_check`).
        let whole_found = !model.detect(&pair).expect("detector").is_empty();
        assert_eq!(
            s.detector_runs,
            1 + s.windows.len() + usize::from(whole_found)
        );
        assert!(s.landmark_runs <= DetectOptions::default().max_landmark_runs);
        eprintln!(
            "{name}: {} people; detector {} runs {:.0} ms, landmark model {} runs {:.0} ms",
            s.people.len(),
            s.detector_runs,
            s.detector_ms,
            s.landmark_runs,
            s.landmark_ms
        );
    }
}

#[test]
fn the_landmark_budget_is_respected() {
    let Some(model) = model() else { return };
    let one = photo("astronaut.png");
    let pair = side_by_side(&[one.clone(), one]);
    let opts = DetectOptions {
        max_landmark_runs: 1,
        ..DetectOptions::default()
    };
    let s = model.search(&pair, &opts).expect("runs");
    assert_eq!(
        (s.landmark_runs, s.people.len()),
        (1, 1),
        "{:#?}",
        s.candidates
    );
    assert!(s
        .candidates
        .iter()
        .any(|c| c.verdict == Verdict::OverBudget));
    let none = DetectOptions {
        max_landmark_runs: 0,
        ..DetectOptions::default()
    };
    assert!(model.people_with(&pair, &none).expect("runs").is_empty());
}

#[test]
fn whole_image_option_is_the_mediapipe_path() {
    let Some(model) = model() else { return };
    let img = photo("astronaut.png");
    let dets = model.detect(&img).expect("detector");
    let want: Vec<_> = dets
        .iter()
        .filter_map(|d| model.landmarks(&img, d).expect("landmarks"))
        .collect();
    assert_eq!(want.len(), 1);
    let s = model
        .search(&img, &DetectOptions::whole_image())
        .expect("runs");
    assert_eq!(s.people, want);
    assert_eq!((s.detector_runs, s.landmark_runs), (1, 1));
    assert!(s.windows.is_empty());
    // The default search keeps that same person (the whole photo comes first)
    // and adds nobody.
    assert_eq!(model.people(&img).expect("runs"), want);
}

#[test]
fn photos_without_people_give_nobody_either_way() {
    let Some(model) = model() else { return };
    for name in ["chelsea.png", "coffee.png", "brick.png", "rocket.jpg"] {
        let img = photo(name);
        for opts in [DetectOptions::default(), DetectOptions::whole_image()] {
            let s = model.search(&img, &opts).expect("runs");
            assert!(
                s.people.is_empty(),
                "{name} (tiles: {}): {:#?}",
                opts.tiles,
                s.candidates
            );
        }
    }
}

/// Photos searched in parallel from rayon workers and from plain threads at once:
/// the same people as one at a time, and no panic or deadlock (the pose models'
/// own pool must not be entered from a rayon worker: it would steal the caller's
/// other jobs).
#[test]
fn parallel_callers_get_the_same_people() {
    use rayon::prelude::*;
    let Some(m) = model() else { return };
    let img = photo("astronaut.png");
    let one = m.people(&img).unwrap();
    assert!(!one.is_empty());
    let from_rayon: Vec<_> = (0..4)
        .into_par_iter()
        .map(|_| m.people(&img).unwrap())
        .collect();
    let from_threads: Vec<_> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..2)
            .map(|_| s.spawn(|| m.people(&img).unwrap()))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for p in from_rayon.iter().chain(&from_threads) {
        assert_eq!(p.len(), one.len());
        for (a, b) in p.iter().zip(&one) {
            for (x, y) in a.landmarks.iter().zip(&b.landmarks) {
                assert!((x.x - y.x).abs() < 1e-3 && (x.y - y.y).abs() < 1e-3);
            }
        }
    }
}

#[test]
fn a_person_upside_down_stays_upside_down() {
    // The turned detector run must not "right" a person who really is upside
    // down: the astronaut turned by 180 degrees is found once, with her nose
    // below her shoulders and hips in the photo, where the turned photo's own
    // read puts them, and her landmarks are the upright read's turned back.
    let Some(model) = model() else { return };
    let upright = photo("astronaut.png");
    let (w, h) = upright.dimensions();
    let turned = image::imageops::rotate180(&upright);
    let s = model
        .search(&turned, &DetectOptions::default())
        .expect("runs");
    assert_eq!(s.people.len(), 1, "{:#?}", s.candidates);
    let p = &s.people[0];
    let y = |i: usize| p.landmarks[i].y;
    assert!(
        y(0) > y(11) && y(11) > y(23),
        "nose {} shoulder {} hip {}",
        y(0),
        y(11),
        y(23)
    );
    let want = &model.people(&upright).expect("runs")[0];
    for i in [0, 11, 12, 23, 24] {
        let (a, b) = (&p.landmarks[i], &want.landmarks[i]);
        let d = ((w as f32 - a.x) - b.x).hypot((h as f32 - a.y) - b.y);
        assert!(
            d < 0.05 * h as f32,
            "landmark {i}: {d} px from the upright read"
        );
    }
}
