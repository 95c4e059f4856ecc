//! MoveNet MultiPose, the second person detector: its decoder against the
//! original TF.js model's own output, a person only it finds, no person where
//! there is none, and pose folders with and without its file.
//!
//! Needs assets/pose/*.onnx: without them the tests skip locally but fail under
//! CI=true. Photos are derived at run time from committed files
//! (tests/data/astronaut.png, public domain; examples/person.png, the project's
//! own render); nothing derived is stored.

use densebody_pose::{
    movenet_windows, DetectOptions, PoseError, PoseModel, Source, Verdict, DETECTOR_FILE,
    LANDMARK_FILE, MOVENET_FILE, MOVENET_INPUT, MOVENET_KEYPOINTS,
};
use image::RgbImage;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/pose")
}

fn model() -> Option<&'static PoseModel> {
    static MODEL: OnceLock<Option<PoseModel>> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            let dir = assets();
            let files = [DETECTOR_FILE, LANDMARK_FILE, MOVENET_FILE].map(|f| dir.join(f));
            if !files.iter().all(|f| f.is_file()) {
                assert!(
                    !std::env::var("CI").is_ok_and(|v| v == "true"),
                    "CI=true but the pose models are missing in {}",
                    dir.display()
                );
                eprintln!("skipping: pose models not found in {}", dir.display());
                return None;
            }
            let m = PoseModel::load(&files[0], &files[1]).unwrap_or_else(|e| panic!("{e}"));
            assert!(
                m.has_movenet(),
                "MoveNet is loaded from the detector's folder"
            );
            Some(m)
        })
        .as_ref()
}

fn photo(path: &Path) -> RgbImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8()
}

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// `examples/person.png` (a full-length render) with its top 200 rows cut
/// off: legs and hips, no head or shoulders, as a person cut off by the frame.
fn legs_only() -> RgbImage {
    let p = photo(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/person.png"));
    image::imageops::crop_imm(&p, 0, 200, p.width(), p.height() - 200).to_image()
}

#[test]
fn decoder_matches_the_tfjs_model() {
    let Some(model) = model() else { return };
    let golden: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(data("astronaut_movenet_tfjs.json")).expect("golden file"),
    )
    .expect("golden JSON");
    let want = golden["people"].as_array().expect("people");
    // The golden input: every second pixel of astronaut.png, 256 x 256, which
    // the letterbox leaves as it is (photo pixels = model-input pixels).
    let full = photo(&data("astronaut.png"));
    let side = MOVENET_INPUT as u32;
    let img = RgbImage::from_fn(side, side, |x, y| *full.get_pixel(2 * x, 2 * y));
    let got = model.movenet_people(&img).expect("runs").expect("loaded");
    assert_eq!(got.len(), want.len());
    let n = MOVENET_INPUT as f32;
    let (mut worst_px, mut worst_score) = (0.0f32, 0.0f32);
    for (g, w) in got.iter().zip(want) {
        let w: Vec<f32> = w
            .as_array()
            .expect("row")
            .iter()
            .map(|v| v.as_f64().expect("number") as f32)
            .collect();
        assert_eq!(w.len(), MOVENET_KEYPOINTS * 3 + 5);
        worst_score = worst_score.max((g.score - w[55]).abs());
        // TF.js rows: per keypoint (y, x, score); box ymin, xmin, ymax, xmax.
        for (k, kp) in g.keypoints.iter().enumerate() {
            worst_score = worst_score.max((kp.score - w[3 * k + 2]).abs());
            // Positions matter where the keypoint has any weight (elsewhere the
            // argmax of near-zero values is noise).
            if w[3 * k + 2] > 0.05 {
                worst_px = worst_px
                    .max((kp.y - w[3 * k] * n).abs())
                    .max((kp.x - w[3 * k + 1] * n).abs());
            }
        }
        let bbox = [w[52], w[51], w[54], w[53]].map(|v| v * n);
        for (a, b) in g.bbox.iter().zip(bbox) {
            worst_px = worst_px.max((a - b).abs());
        }
    }
    eprintln!("MoveNet vs TF.js: positions within {worst_px} px, scores within {worst_score}");
    assert!(worst_px < 0.05, "positions differ by {worst_px} px");
    assert!(worst_score < 1e-3, "scores differ by {worst_score}");
    // The astronaut is the first person, with the model's own score.
    assert!(got[0].score > 0.4, "{:?}", got[0]);
}

#[test]
fn movenet_finds_a_person_cut_off_by_the_frame() {
    let Some(model) = model() else { return };
    let img = legs_only();
    let without = DetectOptions {
        movenet: false,
        ..DetectOptions::default()
    };
    let before = model.search(&img, &without).expect("runs");
    assert!(
        before.people.is_empty(),
        "BlazePose's detector alone finds nobody here (windows included): {:#?}",
        before.candidates
    );
    assert_eq!(before.movenet_runs, 0);
    let s = model.search(&img, &DetectOptions::default()).expect("runs");
    assert_eq!(s.people.len(), 1, "{:#?}", s.candidates);
    let windows = movenet_windows(
        img.width(),
        img.height(),
        DetectOptions::default().movenet_windows,
    );
    assert_eq!(s.movenet_runs, 1 + windows.len());
    let found: Vec<_> = s
        .candidates
        .iter()
        .filter(|c| c.verdict == Verdict::Person)
        .collect();
    assert_eq!(found.len(), 1);
    assert_eq!(found[0].source, Source::Movenet);
    // Its crop is on the hips (in the photo) and upright, reaching above the
    // frame for the missing upper body.
    let p = &s.people[0];
    let r = p.detection.roi;
    assert!(r.cy > 0.0 && r.cy < img.height() as f32, "{r:?}");
    assert!(r.rotation.abs() < 0.5, "{r:?}");
    assert!(r.cy - 0.5 * r.size < 0.0, "{r:?}");
    // The hips the landmark model finds are near the crop centre.
    let hips = [
        0.5 * (p.landmarks[23].x + p.landmarks[24].x),
        0.5 * (p.landmarks[23].y + p.landmarks[24].y),
    ];
    let d = (hips[0] - r.cx).hypot(hips[1] - r.cy);
    assert!(d < 0.15 * r.size, "hips {hips:?} vs crop {r:?}");
}

#[test]
fn photos_without_people_stay_empty_with_movenet() {
    let Some(model) = model() else { return };
    for name in ["chelsea.png", "coffee.png", "brick.png", "rocket.jpg"] {
        let img = photo(&data(name));
        let s = model.search(&img, &DetectOptions::default()).expect("runs");
        assert!(s.people.is_empty(), "{name}: {:#?}", s.candidates);
        let windows = movenet_windows(
            img.width(),
            img.height(),
            DetectOptions::default().movenet_windows,
        );
        assert_eq!(s.movenet_runs, 1 + windows.len(), "{name}");
        // Even with every MoveNet person a candidate, the landmark checks
        // refuse them.
        let eager = DetectOptions {
            min_movenet_score: 0.0,
            ..DetectOptions::default()
        };
        let s = model.search(&img, &eager).expect("runs");
        assert!(
            s.people.is_empty(),
            "{name} (any score): {:#?}",
            s.candidates
        );
        assert!(
            s.candidates.iter().any(|c| c.source == Source::Movenet),
            "{name}: MoveNet's people were considered"
        );
    }
}

#[test]
fn the_whole_image_path_runs_no_movenet() {
    let Some(model) = model() else { return };
    let img = legs_only();
    let s = model
        .search(&img, &DetectOptions::whole_image())
        .expect("runs");
    assert_eq!(s.movenet_runs, 0);
    assert!(s.people.is_empty());
}

/// Links (or copies) `files` of assets/pose into a fresh folder.
fn folder_with(files: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    for f in files {
        let (src, dst) = (assets().join(f), dir.path().join(f));
        if std::fs::hard_link(&src, &dst).is_err() {
            std::fs::copy(&src, &dst).expect("copy model");
        }
    }
    dir
}

#[test]
fn a_folder_without_movenet_still_loads() {
    if model().is_none() {
        return;
    }
    let dir = folder_with(&[DETECTOR_FILE, LANDMARK_FILE]);
    let m = PoseModel::load(
        &dir.path().join(DETECTOR_FILE),
        &dir.path().join(LANDMARK_FILE),
    )
    .expect("loads without MoveNet");
    assert!(!m.has_movenet());
    let img = photo(&data("astronaut.png"));
    assert!(m.movenet_people(&img).expect("runs").is_none());
    let s = m.search(&img, &DetectOptions::default()).expect("runs");
    assert_eq!((s.people.len(), s.movenet_runs), (1, 0));
}

#[test]
fn a_broken_movenet_file_is_an_error_naming_it() {
    if model().is_none() {
        return;
    }
    let dir = folder_with(&[DETECTOR_FILE, LANDMARK_FILE]);
    let bad = dir.path().join(MOVENET_FILE);
    std::fs::write(&bad, b"not an onnx file \xff\xff").expect("write");
    let e = PoseModel::load(
        &dir.path().join(DETECTOR_FILE),
        &dir.path().join(LANDMARK_FILE),
    )
    .expect_err("a broken MoveNet file fails");
    assert!(matches!(e, PoseError::ModelInvalid { .. }), "{e:?}");
    assert!(e.to_string().contains(MOVENET_FILE), "{e}");
    // The BlazePose detector in MoveNet's place: its outputs are not MoveNet's.
    let e = PoseModel::load_with(
        &dir.path().join(DETECTOR_FILE),
        &dir.path().join(LANDMARK_FILE),
        Some(&dir.path().join(DETECTOR_FILE)),
    )
    .expect_err("wrong model");
    assert!(matches!(e, PoseError::ModelInterface { .. }), "{e:?}");
}
