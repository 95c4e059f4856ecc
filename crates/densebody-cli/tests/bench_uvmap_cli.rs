//! The real binary: `densebody bench net` and `densebody uvmap error`, results and
//! failure paths.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_densebody");

fn run(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(BIN)
        .args(args)
        .output()
        .expect("run densebody");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn bench_net_prints_one_json_object_per_batch_size() {
    let (code, out, err) = run(&[
        "bench",
        "net",
        "--resolution",
        "64",
        "--batch",
        "1,2",
        "--reps",
        "2",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let rows: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect();
    assert_eq!(rows.len(), 2, "{out}");
    for (row, batch) in rows.iter().zip([1u64, 2]) {
        assert_eq!(row["batch"], batch);
        assert_eq!(row["resolution"], 64);
        assert_eq!(row["mode"], "infer");
        let min = row["min_ms"].as_f64().unwrap();
        let med = row["median_ms"].as_f64().unwrap();
        assert!(min > 0.0 && min <= med, "{row}");
        assert!(row["peak_rss_mb"].as_f64().unwrap() > 0.0);
        assert!(row["gflops_min"].as_f64().unwrap() > 0.0);
    }
}

#[test]
fn bench_net_rejects_bad_options() {
    for args in [
        &["bench", "net", "--resolution", "50"][..],
        &["bench", "net", "--batch", "0"][..],
        &["bench", "net", "--resolution", "abc"][..],
    ] {
        let (code, _, err) = run(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(
            err.contains("--resolution") || err.contains("--batch"),
            "{err}"
        );
    }
}

#[test]
fn uvmap_error_reports_each_resolution() {
    let (code, out, err) = run(&[
        "uvmap",
        "error",
        "--resolutions",
        "32,64",
        "--samples",
        "1",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let rows: Vec<serde_json::Value> = serde_json::from_str(&out).expect("JSON list");
    assert_eq!(rows.len(), 2);
    let mean = |i: usize| rows[i]["mean_mm"].as_f64().unwrap();
    assert_eq!(rows[0]["resolution"], 32);
    assert_eq!(rows[1]["resolution"], 64);
    // A finer map re-samples more accurately.
    assert!(mean(1) < mean(0), "{out}");
    for r in &rows {
        assert!(r["max_mm"].as_f64().unwrap() >= r["mean_mm"].as_f64().unwrap());
    }
}

#[test]
fn uvmap_error_failure_paths() {
    let (code, _, err) = run(&["uvmap", "error", "--body", "/nonexistent/model.safetensors"]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("/nonexistent/model.safetensors"), "{err}");
    let (code, _, err) = run(&["uvmap", "error", "--resolutions", "x"]);
    assert_eq!(code, 2, "{err}");
}
