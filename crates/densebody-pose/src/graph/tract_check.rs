//! The runtime against tract (a test-only dependency) on the shipped models:
//! every output within float noise (2e-4 of its largest value: the kernels sum
//! in other orders), on one and on several threads.

use super::compile;
use std::path::{Path, PathBuf};
use tract_onnx::prelude::*;

/// The shipped model file `name`, or None (skip) where it is absent, except under
/// CI=true, where its absence fails the test.
pub(super) fn model(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/pose")
        .join(name);
    if p.is_file() {
        return Some(p);
    }
    assert!(
        !std::env::var("CI").is_ok_and(|v| v == "true"),
        "CI=true but {} is missing",
        p.display()
    );
    eprintln!("skipping: {} not found", p.display());
    None
}

/// A smooth image with some texture, in `[lo, hi]`.
fn image(side: usize, lo: f32, hi: f32) -> Vec<f32> {
    let mut v = Vec::with_capacity(side * side * 3);
    for y in 0..side {
        for x in 0..side {
            for c in 0..3 {
                let (fx, fy) = (x as f32 / side as f32, y as f32 / side as f32);
                let t = 0.5
                    + 0.3 * (6.0 * fx + 2.0 * c as f32).sin() * (4.0 * fy).cos()
                    + 0.2 * ((x * 7 + y * 13 + c * 5) % 17) as f32 / 17.0
                    - 0.1;
                v.push(lo + (hi - lo) * t.clamp(0.0, 1.0));
            }
        }
    }
    v
}

fn tract_outputs(path: &Path, side: usize, input: &[f32]) -> Vec<Vec<f32>> {
    let plan = tract_onnx::onnx()
        .model_for_path(path)
        .and_then(|m| m.with_input_fact(0, f32::fact([1, side, side, 3]).into()))
        .and_then(|m| m.into_optimized())
        .and_then(|m| m.into_runnable())
        .expect("tract loads the model");
    let t = Tensor::from_shape(&[1, side, side, 3], input).expect("tensor");
    plan.run(tvec!(t.into()))
        .expect("tract runs")
        .iter()
        .map(|t| {
            t.try_as_plain_ram()
                .and_then(|v| v.as_slice::<f32>().map(|s| s.to_vec()))
                .expect("f32 output")
        })
        .collect()
}

fn check(name: &str, side: usize, lo: f32, hi: f32) {
    let Some(path) = model(name) else { return };
    let bytes = std::fs::read(&path).expect("read model");
    let graph = compile(&bytes, &[1, side, side, 3]).expect("our runtime compiles the model");
    let input = image(side, lo, hi);
    let want = tract_outputs(&path, side, &input);
    for threads in [1, 2] {
        let got = graph.run(&input, threads).expect("our runtime runs");
        assert_eq!(got.len(), want.len(), "{name}: output count");
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            assert_eq!(g.len(), w.len(), "{name} output {k}: length");
            let scale = w.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1.0);
            let worst = g
                .iter()
                .zip(w)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            eprintln!(
                "{name} output {k} ({threads} threads): max difference {worst} (scale {scale})"
            );
            assert!(
                worst <= 2e-4 * scale,
                "{name} output {k} ({threads} threads): max difference {worst} (scale {scale})"
            );
        }
    }
}

#[test]
fn detector_matches_tract() {
    check(crate::DETECTOR_FILE, crate::DETECTOR_INPUT, -1.0, 1.0);
}

#[test]
fn landmark_model_matches_tract() {
    check(crate::LANDMARK_FILE, crate::LANDMARK_INPUT, 0.0, 1.0);
}

#[test]
fn movenet_matches_tract() {
    check(crate::MOVENET_FILE, crate::MOVENET_INPUT, 0.0, 255.0);
}
