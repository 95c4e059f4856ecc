//! `densebody train` and `densebody eval` through the real binary, on a tiny
//! configuration (32^2 crops, batch 2, a few steps).

use std::path::Path;
use std::process::Command;

struct Out {
    code: i32,
    stdout: String,
    stderr: String,
}

fn run(args: &[&str]) -> Out {
    // One thread: the parallel kernels may split reductions differently per run,
    // and the resume test compares losses bit for bit.
    let o = Command::new(env!("CARGO_BIN_EXE_densebody"))
        .args(args)
        .env("RAYON_NUM_THREADS", "1")
        .env_remove("DENSEBODY_WEIGHTS")
        .output()
        .expect("run densebody");
    Out {
        code: o.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&o.stdout).into(),
        stderr: String::from_utf8_lossy(&o.stderr).into(),
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const TINY: [&str; 14] = [
    "--steps",
    "4",
    "--batch",
    "2",
    "--resolution",
    "32",
    "--warmup",
    "2",
    "--eval-samples",
    "2",
    "--eval-every",
    "2",
    "--procedural-only",
    "--json",
];

fn train(dir: &Path, extra: &[&str]) -> Out {
    let out = dir.join("w.safetensors");
    let mut a = vec![
        "train",
        "--on-the-fly",
        "--out",
        s(&out),
        "--run-dir",
        s(dir),
    ];
    a.extend_from_slice(&TINY);
    a.extend_from_slice(extra);
    run(&a)
}

/// (kind, step, lr bits, loss bits) of every log line.
fn log(dir: &Path) -> Vec<(String, u64, u32, u32)> {
    std::fs::read_to_string(dir.join("train.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                v["kind"].as_str().unwrap().to_string(),
                v["step"].as_u64().unwrap(),
                (v["lr"].as_f64().unwrap() as f32).to_bits(),
                (v["loss"].as_f64().unwrap() as f32).to_bits(),
            )
        })
        .collect()
}

#[test]
fn interrupted_and_resumed_training_matches_an_uninterrupted_run() {
    let d = tempfile::tempdir().unwrap();
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    let r = train(&a, &[]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let summary: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert_eq!(summary["steps"], 4);
    assert!(summary["eval_map_error_mm"].as_f64().unwrap().is_finite());

    // "Killed" after step 2 (checkpoint written, no output weights yet), then resumed.
    let r = train(&b, &["--stop-after", "2"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        !b.join("w.safetensors").exists(),
        "a stopped run must not write the final weights"
    );
    assert!(b.join("ckpt.safetensors").is_file());
    let r = train(&b, &["--resume"]);
    assert_eq!(r.code, 0, "{}", r.stderr);

    let (la, lb) = (log(&a), log(&b));
    assert_eq!(la.len(), 6, "4 steps + 2 evals: {la:?}");
    assert_eq!(
        la, lb,
        "step, learning rate and loss sequences differ after resuming"
    );
    let wa = densebody_net::DenseBodyNet::load(&a.join("w.safetensors")).unwrap();
    let wb = densebody_net::DenseBodyNet::load(&b.join("w.safetensors")).unwrap();
    assert_eq!(wa.state_dict(), wb.state_dict(), "final weights differ");
    let md = densebody_net::checkpoint::read_metadata(&a.join("w.safetensors")).unwrap();
    assert_eq!(md["steps"], "4");
    assert!(
        md.contains_key("uv_layout") && md.contains_key("recipe"),
        "{md:?}"
    );

    // Shipping a checkpoint: f16 export with the run's metadata, about half the size.
    let shipped = d.path().join("shipped.safetensors");
    let ckpt = b.join("ckpt.safetensors");
    let r = run(&[
        "train",
        "--out",
        s(&shipped),
        "--export-from",
        s(&ckpt),
        "--half",
        "--json",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let md = densebody_net::checkpoint::read_metadata(&shipped).unwrap();
    assert_eq!(md["steps"], "4");
    let full = std::fs::metadata(a.join("w.safetensors")).unwrap().len();
    assert!(std::fs::metadata(&shipped).unwrap().len() * 10 < full * 6);
    assert!(densebody_net::DenseBodyNet::load(&shipped).is_ok());
    let nope = d.path().join("nope.safetensors");
    let r = run(&["train", "--out", s(&shipped), "--export-from", s(&nope)]);
    assert_eq!(r.code, 3, "{}", r.stderr);
}

#[test]
fn eval_reports_metrics_on_a_synthetic_test_split() {
    let d = tempfile::tempdir().unwrap();
    let r = train(d.path(), &["--half"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let w = d.path().join("w.safetensors");
    let data = d.path().join("test");
    let r = run(&[
        "synth",
        "-o",
        s(&data),
        "--count",
        "3",
        "--seed",
        "4",
        "--split",
        "test",
        "--resolution",
        "32",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let r = run(&[
        "eval",
        "--data",
        s(&data),
        "--weights",
        s(&w),
        "--json",
        "--limit",
        "2",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert_eq!(v["n"], 2);
    for k in ["surface_error_mm", "mpjpe_mm", "pa_mpjpe_mm"] {
        let x = v[k].as_f64().unwrap();
        assert!(x.is_finite() && x > 0.0, "{k} = {x}");
        assert!(v["fitted"][k].as_f64().unwrap().is_finite(), "fitted {k}");
        assert!(
            v["floor"][k].as_f64().unwrap() < 30.0,
            "floor {k}: {}",
            v["floor"]
        );
    }
    // PA-MPJPE can only be below the pelvis-aligned MPJPE.
    assert!(v["pa_mpjpe_mm"].as_f64().unwrap() <= v["mpjpe_mm"].as_f64().unwrap() + 1e-9);
    // By default each image is also run mirrored and the maps averaged.
    assert_eq!(v["test_time_views"], 2);
    let r = run(&[
        "eval",
        "--data",
        s(&data),
        "--weights",
        s(&w),
        "--no-fit",
        "--no-flip-test",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stdout.contains("surface_error_mm")
            && !r.stdout.contains("fitted")
            && r.stdout.contains("1 network pass(es) per image"),
        "{}",
        r.stdout
    );
}

#[test]
fn bad_inputs_are_reported_with_exit_codes() {
    let d = tempfile::tempdir().unwrap();
    let missing = d.path().join("missing.safetensors");
    let r = run(&["eval", "--data", s(d.path()), "--weights", s(&missing)]);
    assert_eq!(r.code, 3, "{}", r.stderr);
    assert!(r.stderr.contains("missing.safetensors"), "{}", r.stderr);
    let junk = d.path().join("junk.safetensors");
    std::fs::write(&junk, b"junk").unwrap();
    let r = run(&["eval", "--data", s(d.path()), "--weights", s(&junk)]);
    assert_eq!(r.code, 3, "{}", r.stderr);
    assert!(r.stderr.contains("junk.safetensors"), "{}", r.stderr);
    let r = run(&[
        "train",
        "--out",
        s(&d.path().join("w.safetensors")),
        "--resolution",
        "33",
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    let r = train(&d.path().join("r"), &["--resume", s(&missing)]);
    assert_eq!(r.code, 3, "{}", r.stderr);
    assert!(r.stderr.contains("missing.safetensors"), "{}", r.stderr);
    let r = run(&["train", "--help"]);
    assert!(r.stdout.contains("Examples:"), "{}", r.stdout);
}

/// `--init` continues from trained weights (e.g. the shipped ones on a new machine):
/// the first logged loss starts where the first run ended, not at a random start.
#[test]
fn init_starts_a_fresh_run_from_trained_weights() {
    let a = tempfile::tempdir().unwrap();
    let r = train(a.path(), &["--lr", "3e-3"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let first = log(a.path());
    let w = a.path().join("w.safetensors");

    let b = tempfile::tempdir().unwrap();
    let r = train(b.path(), &["--init", s(&w)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let second = log(b.path());
    let step_loss = |l: &[(String, u64, u32, u32)], step: u64| {
        l.iter()
            .find(|x| x.0 == "step" && x.1 == step)
            .map(|x| f32::from_bits(x.3))
            .unwrap()
    };
    // Same seed, same first batch: from trained weights the loss is lower than from
    // the random initialisation the first run started with.
    assert!(
        step_loss(&second, 1) < step_loss(&first, 1),
        "init run {} vs random start {}",
        step_loss(&second, 1),
        step_loss(&first, 1)
    );

    // Weights of another resolution are refused, naming the file.
    let c = tempfile::tempdir().unwrap();
    let out = c.path().join("w.safetensors");
    let r = run(&[
        "train",
        "--out",
        s(&out),
        "--run-dir",
        s(c.path()),
        "--init",
        s(&w),
        "--resolution",
        "64",
        "--steps",
        "1",
    ]);
    assert_eq!(r.code, 3, "{}", r.stderr);
    assert!(
        r.stderr.contains("w.safetensors") && r.stderr.contains("resolution"),
        "{}",
        r.stderr
    );
    assert!(!out.exists());
}
