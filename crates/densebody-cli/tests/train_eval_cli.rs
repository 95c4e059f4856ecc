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
    // A depth-weighted loss: the resumed run must take it from the checkpoint's
    // recipe (it is not given again), or its losses differ.
    let r = train(&a, &["--depth-weight", "2.5"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let summary: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert_eq!(summary["steps"], 4);
    assert!(summary["eval_map_error_mm"].as_f64().unwrap().is_finite());

    // "Killed" after step 2 (checkpoint written, no output weights yet), then resumed.
    let r = train(&b, &["--stop-after", "2", "--depth-weight", "2.5"]);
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

/// The three stages' metrics of a report (top level: the network alone).
fn stages(v: &serde_json::Value) -> Vec<(&str, &serde_json::Value)> {
    vec![
        ("network", v),
        ("fitted", &v["fitted"]),
        ("guided", &v["guided"]),
    ]
}

fn unit(v: &serde_json::Value, k: &str) -> f64 {
    let x = v[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {v}"));
    assert!((0.0..=1.0).contains(&x), "{k} = {x}");
    x
}

#[test]
fn eval_reports_metrics_on_a_synthetic_test_split() {
    let d = tempfile::tempdir().unwrap();
    let r = train(d.path(), &["--half"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let w = d.path().join("w.safetensors");
    // Renders of the standard test size, so the person detector sees the person; the
    // tiny network takes its 32^2 crop out of them.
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
        "256",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    // A landmark regressor for the guided-fit stage (the proxy one of the fit's tests:
    // a well-defined stand-in, not BlazePose's definition).
    let model = densebody_body::default_model().unwrap();
    let reg = d.path().join("reg.safetensors");
    densebody_fit::landmark_testing::proxy_regressor(&model)
        .unwrap()
        .save(&reg)
        .unwrap();

    // The JSON report of the first two samples, with `extra` options.
    let eval_two = |extra: &[&str]| {
        let mut a = vec![
            "eval",
            "--data",
            s(&data),
            "--weights",
            s(&w),
            "--json",
            "--limit",
            "2",
        ];
        a.extend_from_slice(extra);
        run(&a)
    };
    // The default: the whole pipeline (pose model -> crop -> network -> fits).
    let r = eval_two(&["--landmark-regressor", s(&reg)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert_eq!(v["mode"], "pipeline");
    assert_eq!(v["n_samples"], 2);
    let p = &v["pipeline"];
    assert_eq!(p["samples"], 2);
    let rate = unit(p, "detection_rate");
    assert_eq!(p["detected"].as_u64().unwrap() as f64, rate * 2.0);
    assert_eq!(
        v["n"], p["detected"],
        "3D metrics are over the detected samples"
    );
    assert!(rate > 0.0, "nobody detected on the test renders: {p}");
    assert!(p["crop_side_ratio"].as_f64().unwrap() > 0.5, "{p}");
    assert!(p["note"].as_str().unwrap().contains("skipped"), "{p}");
    let h = v["pck_body_height_px"].as_f64().unwrap();
    assert!(h > 100.0 && h < 256.0, "body height {h} px");
    assert!(v["guided_fit"].as_str().unwrap().starts_with("ran"), "{v}");
    for (stage, m) in stages(&v) {
        for k in ["surface_error_mm", "mpjpe_mm", "pa_mpjpe_mm"] {
            let x = m[k].as_f64().unwrap_or_else(|| panic!("{stage} {k}: {m}"));
            assert!(x.is_finite() && x > 0.0, "{stage} {k} = {x}");
        }
        // PA-MPJPE can only be below the pelvis-aligned MPJPE.
        assert!(m["pa_mpjpe_mm"].as_f64().unwrap() <= m["mpjpe_mm"].as_f64().unwrap() + 1e-9);
        for k in ["05", "10"] {
            let all = unit(m, &format!("pck_2d_{k}"));
            let det = unit(m, &format!("pck_2d_{k}_detected"));
            // Undetected samples count as misses over all, not over the detected.
            assert!(
                (all - det * rate).abs() < 1e-9,
                "{stage} pck {k}: {all} vs {det}"
            );
        }
        assert!(unit(m, "pck_2d_05") <= unit(m, "pck_2d_10"), "{stage}");
    }
    for k in ["surface_error_mm", "mpjpe_mm", "pa_mpjpe_mm"] {
        assert!(
            v["floor"][k].as_f64().unwrap() < 30.0,
            "floor {k}: {}",
            v["floor"]
        );
    }
    // By default each image is also run mirrored and the maps averaged.
    assert_eq!(v["test_time_views"], 2);
    assert!(v["stage_seconds"]["pose"].as_f64().unwrap() > 0.0);

    // The evidence oracle: true 2D and world landmarks, no dense term. The fit then
    // has exact evidence and must land near the truth whatever the tiny network
    // predicted; its note says that it is a diagnostic.
    let guided_pa = v["guided"]["pa_mpjpe_mm"].as_f64().unwrap();
    let r = eval_two(&[
        "--landmark-regressor",
        s(&reg),
        "--oracle",
        "2d,world,no-dense",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    let oracle_pa = o["guided"]["pa_mpjpe_mm"].as_f64().unwrap();
    assert!(
        oracle_pa < 50.0 && oracle_pa < guided_pa,
        "oracle {oracle_pa} mm, evidence {guided_pa} mm"
    );
    assert!(
        o["guided_fit"].as_str().unwrap().contains("DIAGNOSTIC"),
        "{o}"
    );
    assert_eq!(
        o["pa_mpjpe_mm"], v["pa_mpjpe_mm"],
        "the network stage is untouched"
    );
    let r = run(&[
        "eval",
        "--data",
        s(&data),
        "--weights",
        s(&w),
        "--oracle",
        "3d",
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);

    // Each sample's own crop (the comparison path): no detection statistics, every
    // sample scored, no guided fit (it needs the landmarks).
    let rows = d.path().join("rows.jsonl");
    let r = eval_two(&["--no-pose-model", "--per-sample", s(&rows)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert_eq!(v["mode"], "own_crop");
    // The per-sample diagnostic: one JSON line per sample, means as in the report.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&rows)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2);
    let mean: f64 = lines
        .iter()
        .map(|l| l["network"]["mpjpe_mm"].as_f64().unwrap())
        .sum::<f64>()
        / 2.0;
    assert!((mean - v["mpjpe_mm"].as_f64().unwrap()).abs() < 1e-6);
    assert_eq!(v["n"], 2);
    assert!(v["pipeline"].is_null() && v["guided"].is_null(), "{v}");
    assert!(v["guided_fit"]
        .as_str()
        .unwrap()
        .contains("--no-pose-model"));
    for (stage, m) in &stages(&v)[..2] {
        let x = m["mpjpe_mm"].as_f64().unwrap();
        assert!(x.is_finite() && x > 0.0, "{stage} mpjpe {x}");
        assert_eq!(unit(m, "pck_2d_05"), unit(m, "pck_2d_05_detected"));
    }

    let r = run(&[
        "eval",
        "--data",
        s(&data),
        "--weights",
        s(&w),
        "--no-fit",
        "--no-flip-test",
        "--limit",
        "1",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stdout.contains("surface_error_mm")
            && !r.stdout.contains("fitted")
            && r.stdout.contains("1 network pass(es) per image")
            && r.stdout.contains("pose model"),
        "{}",
        r.stdout
    );

    // A named landmark regressor that is not there, and batch statistics (own crops
    // only) with the pose model on, are refused.
    let nope = d.path().join("nope.safetensors");
    let r = run(&[
        "eval",
        "--data",
        s(&data),
        "--weights",
        s(&w),
        "--landmark-regressor",
        s(&nope),
    ]);
    assert_eq!(r.code, 3, "{}", r.stderr);
    assert!(r.stderr.contains("nope.safetensors"), "{}", r.stderr);
    let r = run(&[
        "eval",
        "--data",
        s(&data),
        "--weights",
        s(&w),
        "--bn-batch-stats",
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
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
    // RGB dropout: a share in [0, 1), and only for a network that sees RGB and the
    // pose evidence; neither run writes weights.
    let r = train(&d.path().join("p"), &["--rgb-dropout", "1.5"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("RGB dropout 1.5"), "{}", r.stderr);
    for w in ["0", "-1", "11", "nan"] {
        let r = train(&d.path().join("dw"), &["--depth-weight", w]);
        assert_eq!(r.code, 2, "--depth-weight {w}: {}", r.stderr);
    }
    assert!(!d.path().join("dw/w.safetensors").exists());
    let r = train(&d.path().join("q"), &["--rgb-dropout", "0.5"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("input rgb+pose"), "{}", r.stderr);
    assert!(!d.path().join("q/w.safetensors").exists());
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

/// `--input rgb+pose` widens RGB `--init` weights and trains on drawn evidence; a
/// run from conditioned weights keeps their kind unless `--input` says otherwise.
#[test]
fn input_kind_follows_init_unless_given() {
    let kind_of = |p: &Path| {
        densebody_net::WeightsFile::open(p)
            .unwrap()
            .metadata
            .get("input_kind")
            .cloned()
    };
    let a = tempfile::tempdir().unwrap();
    assert_eq!(train(a.path(), &[]).code, 0);
    let rgb = a.path().join("w.safetensors");
    assert_eq!(kind_of(&rgb).as_deref(), Some("rgb"));

    let b = tempfile::tempdir().unwrap();
    let r = train(b.path(), &["--init", s(&rgb), "--input", "rgb+pose"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let wide = b.path().join("w.safetensors");
    assert_eq!(kind_of(&wide).as_deref(), Some("rgb+pose"));

    let c = tempfile::tempdir().unwrap();
    let r = train(c.path(), &["--init", s(&wide)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(
        kind_of(&c.path().join("w.safetensors")).as_deref(),
        Some("rgb+pose")
    );

    let d = tempfile::tempdir().unwrap();
    let r = train(d.path(), &["--init", s(&wide), "--input", "rgb"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(
        kind_of(&d.path().join("w.safetensors")).as_deref(),
        Some("rgb")
    );

    // An unknown kind is a usage error; a missing noise model names the folder.
    let e = tempfile::tempdir().unwrap();
    let r = train(e.path(), &["--input", "depth"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("depth"), "{}", r.stderr);
    let r = train(
        e.path(),
        &["--input", "rgb+pose", "--pose-model", "/nonexistent/pose"],
    );
    assert_eq!(r.code, 3, "{}", r.stderr);
    assert!(r.stderr.contains("/nonexistent/pose"), "{}", r.stderr);
}
