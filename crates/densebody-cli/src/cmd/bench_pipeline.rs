//! `densebody bench pipeline`: per-stage times of photo -> rigged avatar, cold and
//! warm, batch throughput, and ONNX Runtime's time for the pose stage on the same
//! ONNX files in the same run (`tools/bench/pose_ort.py`).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::Context;
use densebody_pipeline::{OutputFile, PersonChoice, StageTimes};
use std::sync::atomic::{AtomicUsize, Ordering};

use super::args::{ExportArgs, PipelineArgs};

/// Arguments of `densebody bench pipeline`.
#[derive(clap::Args)]
pub struct PipelineBenchArgs {
    /// The photo to reconstruct.
    pub photo: PathBuf,
    /// Timed warm repeats (after the cold run).
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// Photos in the batch-throughput run (0: skip it): the photo reconstructed this
    /// many times on a worker pool sharing one loaded pipeline, as `batch` does.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Worker threads of the batch run (default: every core).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Also time ONNX Runtime on the pose model's ONNX files (needs a Python with
    /// onnxruntime: $DENSEBODY_BENCH_PYTHON, else tools/.venv-bench/bin/python,
    /// else python3).
    #[arg(long)]
    pub reference: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub pipeline: PipelineArgs,
    #[command(flatten)]
    pub export: ExportArgs,
}

/// Min and median of each stage over `runs`.
fn summary(runs: &[StageTimes]) -> Vec<(&'static str, f64, f64)> {
    let names = StageTimes::default().stages().map(|s| s.0);
    let mut rows: Vec<(&'static str, f64, f64)> = names
        .iter()
        .enumerate()
        .map(|(k, &name)| {
            let v: Vec<f64> = runs.iter().map(|r| r.stages()[k].1).collect();
            (name, min(&v), median(&v))
        })
        .collect();
    let totals: Vec<f64> = runs.iter().map(StageTimes::total_ms).collect();
    rows.push(("total", min(&totals), median(&totals)));
    rows
}

fn min(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// ONNX Runtime's detector and landmark-model times (ms: min, median), or why not.
fn reference(pose_dir: &Path, threads: usize) -> Result<serde_json::Value, String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let script = root.join("tools/bench/pose_ort.py");
    if !script.is_file() {
        return Err(format!("{} not found", script.display()));
    }
    let python = std::env::var_os("DENSEBODY_BENCH_PYTHON")
        .map(PathBuf::from)
        .or_else(|| {
            let venv = root.join("tools/.venv-bench/bin/python");
            venv.is_file().then_some(venv)
        })
        .unwrap_or_else(|| PathBuf::from("python3"));
    // MoveNet too when it is in the folder (the search then runs it).
    let models = if pose_dir.join(densebody_pose::MOVENET_FILE).is_file() {
        "detector,landmarks,movenet"
    } else {
        "detector,landmarks"
    };
    let out = Command::new(&python)
        .arg(&script)
        .arg(pose_dir)
        .args(["--threads", &threads.to_string(), "--models", models])
        .output()
        .map_err(|e| format!("cannot run {}: {e}", python.display()))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .ok_or_else(|| {
            let err = String::from_utf8_lossy(&out.stderr);
            format!(
                "{} printed no result: {}",
                script.display(),
                err.lines().last().unwrap_or("")
            )
        })?;
    serde_json::from_str(line).map_err(|e| format!("unreadable result: {e}"))
}

pub fn run(a: PipelineBenchArgs) -> anyhow::Result<()> {
    let dir = tempfile::tempdir().context("temp folder for the outputs")?;
    let out = |i: usize| -> anyhow::Result<Vec<OutputFile>> {
        let p = dir.path().join(format!("bench{i}.glb"));
        Ok(vec![OutputFile::new(&p, &p).map_err(crate::exit::pipeline)?])
    };
    let opts = a.export.options();
    let t = Instant::now();
    let pipeline = a.pipeline.load()?;
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let recon = |i: usize| -> anyhow::Result<StageTimes> {
        let o = pipeline
            .reconstruct_file(&a.photo, &opts, PersonChoice::Largest, &out(i)?, None)
            .map_err(crate::exit::pipeline)?;
        Ok(o.times)
    };
    let cold = recon(0)?;
    let warm: Vec<StageTimes> = (0..a.reps.max(1))
        .map(|i| recon(i + 1))
        .collect::<anyhow::Result<_>>()?;
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    // Plain worker threads pulling photo indices, as `batch` runs them.
    let batch = if a.batch > 0 {
        let next = AtomicUsize::new(0);
        let t = Instant::now();
        std::thread::scope(|scope| -> anyhow::Result<()> {
            let workers: Vec<_> = (0..jobs.min(a.batch))
                .map(|_| {
                    scope.spawn(|| -> anyhow::Result<()> {
                        loop {
                            let i = next.fetch_add(1, Ordering::Relaxed);
                            if i >= a.batch {
                                return Ok(());
                            }
                            recon(1000 + i)?;
                        }
                    })
                })
                .collect();
            for w in workers {
                w.join()
                    .map_err(|_| anyhow::anyhow!("a batch worker failed"))??;
            }
            Ok(())
        })?;
        Some(a.batch as f64 / t.elapsed().as_secs_f64())
    } else {
        None
    };
    let pose_threads = std::env::var(densebody_pose::POSE_THREADS_ENV)
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or(jobs);
    let reference = a
        .reference
        .then(|| match densebody_pipeline::assets::find_pose_models() {
            Ok((det, _)) => det
                .parent()
                .ok_or_else(|| "no pose-model folder".to_string())
                .and_then(|d| reference(d, pose_threads)),
            Err(e) => Err(e.to_string()),
        });
    let rows = summary(&warm);
    let stage_json: serde_json::Map<String, serde_json::Value> = rows
        .iter()
        .map(|(n, lo, med)| {
            (
                n.to_string(),
                serde_json::json!({"min_ms": lo, "median_ms": med}),
            )
        })
        .collect();
    let cold_json: serde_json::Map<String, serde_json::Value> = cold
        .stages()
        .iter()
        .map(|(n, v)| (n.to_string(), serde_json::json!(v)))
        .collect();
    // Ours per model run (a photo takes several detector and landmark runs) against
    // one ONNX Runtime run of the same file.
    let runs = |name: &str| match name {
        "detector" => cold.detector_runs,
        "movenet" => cold.movenet_runs,
        "landmarks" => cold.landmark_runs,
        _ => 0,
    };
    let per_run = |name: &str| -> Option<f64> {
        let med = rows.iter().find(|r| r.0 == name)?.2;
        let n = runs(name);
        (n > 0).then(|| med / n as f64)
    };
    let ratio = |name: &str, r: &serde_json::Value| -> Option<(f64, f64, f64)> {
        let ours = per_run(name)?;
        let (rlo, rmed) = (r[name]["min_ms"].as_f64()?, r[name]["median_ms"].as_f64()?);
        Some((rlo, rmed, ours / rmed))
    };
    if a.json {
        let mut v = serde_json::json!({
            "photo": a.photo.display().to_string(),
            "load_ms": load_ms,
            "cold_ms": cold_json,
            "cold_total_ms": cold.total_ms(),
            "warm": stage_json,
            "reps": warm.len(),
            "batch_photos_per_s": batch,
            "batch_jobs": jobs,
            "pose_threads": pose_threads,
            "detector_runs": cold.detector_runs,
            "landmark_runs": cold.landmark_runs,
            "detector_ms_per_run": per_run("detector"),
            "movenet_runs": cold.movenet_runs,
            "movenet_ms_per_run": per_run("movenet"),
            "landmarks_ms_per_run": per_run("landmarks"),
        });
        if let Some(r) = &reference {
            v["reference"] = match r {
                Ok(r) => r.clone(),
                Err(e) => serde_json::json!({"not_run": e}),
            };
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "{}: load {load_ms:.0} ms, cold run {:.0} ms; warm over {} runs (ms):",
        a.photo.display(),
        cold.total_ms(),
        warm.len()
    );
    let reference_ok = reference.as_ref().and_then(|r| r.as_ref().ok());
    println!(
        "{:>10} {:>9} {:>9} {:>9}{}",
        "stage",
        "cold",
        "min",
        "median",
        if reference_ok.is_some() {
            "   ORT min  ORT med  ratio (median per run)"
        } else {
            ""
        }
    );
    for (name, lo, med) in &rows {
        let c = if *name == "total" {
            cold.total_ms()
        } else {
            cold.stages()
                .iter()
                .find(|s| s.0 == *name)
                .map_or(0.0, |s| s.1)
        };
        let refcol = reference_ok
            .and_then(|r| ratio(name, r))
            .map(|(rlo, rmed, x)| format!(" {rlo:9.1} {rmed:8.1}  {x:.2}x"))
            .unwrap_or_default();
        println!("{name:>10} {c:9.1} {lo:9.1} {med:9.1}{refcol}");
    }
    if let Some(b) = batch {
        println!(
            "batch: {b:.2} photos/s ({} photos, {jobs} workers)",
            a.batch
        );
    }
    match &reference {
        Some(Ok(r)) => println!(
            "reference: onnxruntime {} on {} thread(s), one run of the same ONNX file; ours: densebody-pose's runtime on {pose_threads} thread(s), {} detector, {} MoveNet and {} landmark runs per photo (the ratio divides by them)",
            r["onnxruntime"].as_str().unwrap_or("?"),
            r["threads"],
            cold.detector_runs,
            cold.movenet_runs,
            cold.landmark_runs
        ),
        Some(Err(e)) => println!("reference not run: {e}"),
        None => {}
    }
    Ok(())
}
