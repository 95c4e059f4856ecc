//! Prints the people found in a photo: box, scores, landmarks, what became of
//! every candidate, and the time each stage took.
//!
//! cargo run --release -p densebody-pose --example pose_photo -- [--whole-image] [--landmarks] photo.jpg [more.jpg ...]
//! (models from $DENSEBODY_POSE_DIR, else this checkout's assets/pose/;
//! `--whole-image`: MediaPipe's single detector pass only, no windows;
//! `--no-movenet`: the default search without MoveNet; `--no-windows`: without
//! the windows; `--movenet`: also print MoveNet's own six people)

use densebody_pose::{
    DetectOptions, PoseModel, DETECTOR_FILE, LANDMARK_FILE, LANDMARK_NAMES, POSE_DIR_ENV,
};
use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut opts = DetectOptions::default();
    let mut print_landmarks = false;
    let mut print_movenet = false;
    let mut photos = Vec::new();
    for arg in std::env::args().skip(1) {
        match arg.as_str() {
            "--whole-image" => opts = DetectOptions::whole_image(),
            "--no-movenet" => opts.movenet = false,
            "--no-windows" => opts.tiles = false,
            "--movenet" => print_movenet = true,
            "--landmarks" => print_landmarks = true,
            _ => photos.push(arg),
        }
    }
    if photos.is_empty() {
        return Err("usage: pose_photo [--whole-image] [--landmarks] PHOTO [PHOTO ...]".into());
    }
    let dir = std::env::var_os(POSE_DIR_ENV)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/pose"));
    let (det_path, lm_path) = (dir.join(DETECTOR_FILE), dir.join(LANDMARK_FILE));
    let t = Instant::now();
    let model = PoseModel::load(&det_path, &lm_path)?;
    println!(
        "loaded {} and {} in {:.2} s",
        det_path.display(),
        lm_path.display(),
        t.elapsed().as_secs_f64()
    );
    for path in &photos {
        let photo = image::open(path)
            .map_err(|e| format!("{path}: {e}"))?
            .to_rgb8();
        let t = Instant::now();
        let s = model.search(&photo, &opts)?;
        let total_ms = t.elapsed().as_secs_f64() * 1e3;
        println!(
            "{path}: {}x{}, {} people; detector {} runs {:.0} ms, MoveNet {} runs {:.0} ms, landmark model {} runs {:.0} ms, total {total_ms:.0} ms",
            photo.width(),
            photo.height(),
            s.people.len(),
            s.detector_runs,
            s.detector_ms,
            s.movenet_runs,
            s.movenet_ms,
            s.landmark_runs,
            s.landmark_ms,
        );
        if print_movenet {
            for p in model.movenet_people(&photo)?.unwrap_or_default() {
                let [x0, y0, x1, y1] = p.bbox;
                let confident = p.keypoints.iter().filter(|k| k.score >= 0.3).count();
                println!(
                    "  MoveNet: score {:.3}, box ({x0:.0}, {y0:.0})-({x1:.0}, {y1:.0}), {confident} keypoints >= 0.3",
                    p.score
                );
            }
        }
        for c in &s.candidates {
            let r = &c.detection.roi;
            let window = c.window.map_or(format!("{:?}", c.source), |w| {
                format!("window ({}, {}, {}x{})", w.x, w.y, w.width, w.height)
            });
            println!(
                "  candidate: score {:.3} in {window}, seen by {} window(s), crop centre ({:.0}, {:.0}) side {:.0} rotation {:.0}°: {:?}",
                c.detection.score,
                c.support,
                r.cx,
                r.cy,
                r.size,
                r.rotation.to_degrees(),
                c.verdict
            );
        }
        for (i, p) in s.people.iter().enumerate() {
            let [x, y, w, h] = p.landmark_box(0.5).unwrap_or([f32::NAN; 4]);
            let mask_px = p
                .mask_in_photo(photo.width(), photo.height())
                .iter()
                .filter(|&&v| v > 0.5)
                .count();
            println!(
                "  person {i}: detection score {:.3}, pose score {:.3}, visible landmarks in ({x:.0}, {y:.0}, {w:.0}x{h:.0}), mask {mask_px} px",
                p.detection.score, p.pose_score
            );
            if !print_landmarks {
                continue;
            }
            for (name, (l, w)) in LANDMARK_NAMES.iter().zip(p.landmarks.iter().zip(&p.world)) {
                println!(
                    "    {name:<17} ({:7.1}, {:7.1}) z {:+.3} vis {:.2} pres {:.2}  world ({:+.3}, {:+.3}, {:+.3}) m",
                    l.x, l.y, l.z, l.visibility, l.presence, w[0], w[1], w[2]
                );
            }
        }
    }
    Ok(())
}
