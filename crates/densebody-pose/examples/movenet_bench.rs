//! MoveNet MultiPose speed: this crate's runtime and tract (the test-only
//! reference) on the same `movenet_multipose.onnx`, the same input and thread
//! count, side by side with ONNX Runtime (`tools/bench/pose_ort.py`, run here
//! when `--ort PYTHON` names a Python with onnxruntime). Min and median per run.
//!
//! cargo run --release -p densebody-pose --example movenet_bench -- [--threads T] [--reps N] [--ort PYTHON] [PHOTO]
//! (models from $DENSEBODY_POSE_DIR, else this checkout's assets/pose/; the
//! photo only sets the input, default tests/data/astronaut.png)

use densebody_pose::{
    decode_movenet, set_pose_threads, MovenetHeads, PoseModel, DETECTOR_FILE, LANDMARK_FILE,
    MOVENET_FILE, MOVENET_INPUT, POSE_DIR_ENV,
};
use std::path::PathBuf;
use std::time::Instant;
use tract_onnx::prelude::*;

fn stats(mut t: Vec<f64>) -> (f64, f64) {
    t.sort_by(f64::total_cmp);
    (t[0], t[t.len() / 2])
}

fn time(reps: usize, mut f: impl FnMut()) -> (f64, f64) {
    f();
    f();
    stats(
        (0..reps)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (mut threads, mut reps, mut ort, mut photo) = (1usize, 10usize, None, None);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--threads" => threads = args.next().ok_or("--threads N")?.parse()?,
            "--reps" => reps = args.next().ok_or("--reps N")?.parse()?,
            "--ort" => ort = Some(args.next().ok_or("--ort PYTHON")?),
            _ => photo = Some(PathBuf::from(a)),
        }
    }
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::var_os(POSE_DIR_ENV)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| here.join("../../assets/pose"));
    let photo = photo.unwrap_or_else(|| here.join("tests/data/astronaut.png"));
    let img = image::open(&photo)
        .map_err(|e| format!("{}: {e}", photo.display()))?
        .to_rgb8();
    set_pose_threads(threads);
    let file = dir.join(MOVENET_FILE);
    let model = PoseModel::load_with(
        &dir.join(DETECTOR_FILE),
        &dir.join(LANDMARK_FILE),
        Some(&file),
    )?;
    let ours = time(reps, || {
        model.movenet_outputs(&img).expect("runs");
    });
    let heads = model.movenet_outputs(&img)?.ok_or("MoveNet not loaded")?;
    let view = MovenetHeads {
        center: &heads[0],
        keypoint_heatmap: &heads[1],
        keypoint_regression: &heads[2],
        keypoint_offset: &heads[3],
        box_scale: &heads[4],
        box_offset: &heads[5],
    };
    let decode = time(reps, || {
        decode_movenet(&view).expect("decodes");
    });

    // tract: single-threaded (its default), on a random input of the model's range.
    let side = MOVENET_INPUT;
    let plan = tract_onnx::onnx()
        .model_for_path(&file)?
        .with_input_fact(0, f32::fact([1, side, side, 3]).into())?
        .into_optimized()?
        .into_runnable()?;
    let input: Vec<f32> = (0..side * side * 3)
        .map(|i| ((i * 2_654_435_761) % 256) as f32)
        .collect();
    let t = Tensor::from_shape(&[1, side, side, 3], &input)?;
    let tract = time(reps, || {
        plan.run(tvec!(t.clone().into())).expect("tract runs");
    });

    println!(
        "MoveNet MultiPose {}x{side}, {reps} runs, ms per run (min / median):",
        side
    );
    println!(
        "  densebody-pose runtime, {threads} thread(s), letterbox + inference: {:.1} / {:.1}",
        ours.0, ours.1
    );
    println!(
        "  decode_movenet (Rust):                         {:.2} / {:.2}",
        decode.0, decode.1
    );
    println!(
        "  tract 0.23.10, 1 thread, inference:            {:.1} / {:.1}",
        tract.0, tract.1
    );
    if let Some(py) = ort {
        let script = here.join("../../tools/bench/pose_ort.py");
        let out = std::process::Command::new(py)
            .arg(&script)
            .arg(&dir)
            .args(["--models", "movenet", "--threads", &threads.to_string()])
            .args(["--reps", &reps.to_string()])
            .output()?;
        let text = String::from_utf8_lossy(&out.stdout);
        let line = text
            .lines()
            .find_map(|l| l.strip_prefix("RESULT "))
            .ok_or_else(|| format!("pose_ort.py: {}", String::from_utf8_lossy(&out.stderr)))?;
        let v: serde_json::Value = serde_json::from_str(line)?;
        let m = &v["movenet"];
        println!(
            "  onnxruntime {}, {threads} thread(s), inference:   {:.1} / {:.1}",
            v["onnxruntime"].as_str().unwrap_or("?"),
            m["min_ms"].as_f64().unwrap_or(f64::NAN),
            m["median_ms"].as_f64().unwrap_or(f64::NAN)
        );
    }
    Ok(())
}
