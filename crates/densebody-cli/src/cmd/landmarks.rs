//! `densebody landmarks`: the BlazePose landmark regressor and the detector's noise
//! model, learned and measured on synthetic renders (docs/landmarks.md).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use densebody_body::BodyModel;
use densebody_synth::{clips, PoseSources, Split, Synthesizer};
use densebody_train::landmark_data::{
    self, analysis, CollectOptions, LandmarkDataError, LandmarkRecord, PoseModel,
};
use serde_json::json;

use crate::exit::{bad_input, code_of_kind, usage, CliError};

const EXAMPLE: &str = "Examples:
  densebody landmarks learn --count 60 --held-out 20 -o runs/lm_test.safetensors
  densebody landmarks learn --count 1500 --held-out 300 --seed 1 \\
      -o assets/pose/landmark_regressor.safetensors --noise-out assets/pose/landmark_noise.json";

/// Arguments of `densebody landmarks`.
#[derive(clap::Args)]
#[command(after_help = EXAMPLE)]
pub struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Subcommand)]
enum Cmd {
    /// Render samples, run the pose model, learn the landmark regressor on the
    /// training renders, check it and measure the noise model on held-out ones.
    #[command(after_help = EXAMPLE)]
    Learn(LearnArgs),
}

#[derive(clap::Args)]
struct LearnArgs {
    /// Training renders (samples 0..N of the train split, seed S).
    #[arg(long, value_name = "N", default_value_t = 1500)]
    count: u64,
    /// Held-out renders (samples 0..M of --held-out-split, seed --held-out-seed).
    #[arg(long, value_name = "M", default_value_t = 300)]
    held_out: u64,
    /// Seed of the training renders.
    #[arg(long, value_name = "S", default_value_t = 0)]
    seed: u64,
    /// Seed of the held-out renders (default: S + 1).
    #[arg(long, value_name = "S2")]
    held_out_seed: Option<u64>,
    /// Split of the held-out renders (train: the distribution a network trains on;
    /// test: held-out motion clips, whole bodies in view).
    #[arg(long, default_value = "train", value_parser = ["train", "test"])]
    held_out_split: String,
    /// Where the regressor goes (safetensors).
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
    /// Also write the noise model (JSON) here.
    #[arg(long, value_name = "FILE")]
    noise_out: Option<PathBuf>,
    /// Cache folder of the collected data (reused and extended across runs).
    #[arg(long, value_name = "DIR", default_value = "runs/landmark_data")]
    cache: PathBuf,
    /// Do not read or write the cache.
    #[arg(long)]
    no_cache: bool,
    /// Render side in pixels.
    #[arg(long, value_name = "R", default_value_t = 256)]
    resolution: usize,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Skip the pose mask vs silhouette IoU.
    #[arg(long)]
    no_mask: bool,
    /// Only procedural poses (no motion clips).
    #[arg(long)]
    procedural_only: bool,
    /// Body model (.safetensors asset, SMPL .npz/.pkl); default: the embedded model.
    #[arg(long, value_name = "MODEL")]
    body: Option<PathBuf>,
    /// Folder of the two pose model ONNX files (default: the usual search).
    #[arg(long, value_name = "DIR")]
    pose_dir: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.cmd {
        Cmd::Learn(a) => learn(a),
    }
}

fn lm_error(e: LandmarkDataError) -> anyhow::Error {
    CliError {
        code: code_of_kind(e.kind()),
        message: e.to_string(),
    }
    .into()
}

fn synthesizer(a: &LearnArgs) -> anyhow::Result<Synthesizer> {
    let model: BodyModel = match &a.body {
        Some(p) if !p.is_file() => {
            return Err(bad_input(format!("--body {}: no such file", p.display())))
        }
        p => super::args::load_body(p.as_deref())?,
    };
    let mut poses = PoseSources::procedural_only(&model).context("procedural poses")?;
    if !a.procedural_only {
        poses.clips = clips::builtin_clips(&model).context("packaged motion clips")?;
        if poses.clips.is_empty() {
            tracing::warn!("no packaged motion clips: procedural poses only");
        }
    }
    let config = landmark_data::synth_config(a.resolution);
    config.validate().map_err(usage)?;
    Synthesizer::new(Arc::new(model), config, poses).context("cannot set up the synthesizer")
}

struct Set {
    opts: CollectOptions,
    records: Vec<LandmarkRecord>,
    /// Records taken from the cache (not rendered by this run).
    reused: u64,
    seconds: f64,
}

fn collect(
    synth: &Synthesizer,
    pose: &PoseModel,
    opts: CollectOptions,
    cache: Option<&Path>,
    what: &str,
) -> anyhow::Result<Set> {
    let t = Instant::now();
    let pb = crate::cmd::args::counter_bar(opts.count, &format!("{what} "), "renders");
    // The first report is the count found in the cache.
    let reused = AtomicU64::new(u64::MAX);
    let records = landmark_data::collect(synth, pose, &opts, cache, &|done, _| {
        reused.fetch_min(done, Ordering::Relaxed);
        pb.set_position(done)
    })
    .map_err(lm_error)?;
    pb.finish_and_clear();
    let seconds = t.elapsed().as_secs_f64();
    let reused = reused.into_inner().min(records.len() as u64);
    let detected = records.iter().filter(|r| r.detected()).count();
    eprintln!(
        "{what}: {} renders ({} split, seed {}; {reused} from the cache), {detected} with a \
         person, {seconds:.0} s",
        records.len(),
        opts.split.as_str(),
        opts.seed
    );
    let worst = records
        .iter()
        .map(|r| r.projection_check_px)
        .fold(0.0f32, f32::max);
    if worst > 1e-2 {
        tracing::warn!("{what}: re-projected joints are up to {worst} px off the stored ones");
    }
    Ok(Set {
        opts,
        records,
        reused,
        seconds,
    })
}

fn set_json(s: &Set) -> serde_json::Value {
    json!({
        "split": s.opts.split.as_str(),
        "seed": s.opts.seed,
        "count": s.records.len(),
        "detected": s.records.iter().filter(|r| r.detected()).count(),
        "from_cache": s.reused,
        "collect_seconds": (s.seconds * 10.0).round() / 10.0,
    })
}

fn write_file(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    densebody_pipeline::staging::write_atomic(path, bytes).map_err(crate::exit::pipeline)
}

fn learn(a: LearnArgs) -> anyhow::Result<()> {
    let start = Instant::now();
    if a.count == 0 || a.held_out == 0 {
        return Err(usage("--count and --held-out must be at least 1"));
    }
    let held_split: Split = a.held_out_split.parse().map_err(usage)?;
    let held_seed = a.held_out_seed.unwrap_or(a.seed.wrapping_add(1));
    if held_split == Split::Train && held_seed == a.seed {
        return Err(usage(
            "the held-out renders would be the training renders: pick another --held-out-seed",
        ));
    }
    if let Some(d) = &a.pose_dir {
        if !d.is_dir() {
            return Err(bad_input(format!(
                "--pose-dir {}: no such folder",
                d.display()
            )));
        }
    }
    let jobs = match a.jobs {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        j => j,
    };
    let synth = synthesizer(&a)?;
    let (pose, pose_id) =
        landmark_data::load_pose_model(a.pose_dir.as_deref()).map_err(lm_error)?;
    let cache = (!a.no_cache).then_some(a.cache.as_path());
    let opts = |seed, split, count| CollectOptions {
        seed,
        split,
        count,
        jobs,
        mask_iou: !a.no_mask,
        pose_model_id: pose_id.clone(),
    };
    let train = collect(
        &synth,
        &pose,
        opts(a.seed, Split::Train, a.count),
        cache,
        "train",
    )?;
    let held = collect(
        &synth,
        &pose,
        opts(held_seed, held_split, a.held_out),
        cache,
        "held-out",
    )?;

    let model_name = synth.model().name.clone();
    let detected = train.records.iter().filter(|r| r.detected()).count();
    let source = format!(
        "densebody landmarks learn: {detected} of {} train-split renders (seed {}, {} px) \
         with BlazePose GHUM heavy ({pose_id}); LearnOptions::default()",
        a.count, a.seed, a.resolution
    );
    let t = Instant::now();
    let (reg, stats) =
        landmark_data::learn_regressor(&model_name, &train.records, &source).map_err(lm_error)?;
    let learn_seconds = t.elapsed().as_secs_f64();
    if let Some(dir) = a.output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    reg.save(&a.output)
        .with_context(|| format!("cannot write {}", a.output.display()))?;
    let terms: Vec<usize> = stats.iter().map(|s| s.terms).collect();
    let inlier = stats
        .iter()
        .map(|s| s.inliers as f32 / s.samples.max(1) as f32)
        .fold(1.0f32, f32::min);
    println!(
        "regressor: {} ({} bytes), terms per landmark {}..{}, lowest inlier fraction {inlier:.2}, \
         learned in {learn_seconds:.1} s",
        a.output.display(),
        std::fs::metadata(&a.output).map_or(0, |m| m.len()),
        terms.iter().min().unwrap_or(&0),
        terms.iter().max().unwrap_or(&0),
    );

    let table = analysis::held_out_table(&held.records, &reg);
    println!(
        "\nheld-out ({} split, seed {held_seed}): regressed ground truth vs detection, \
         % of body height, confident points (visibility >= {})",
        held_split.as_str(),
        analysis::CONFIDENT_VISIBILITY
    );
    print!("{}", analysis::format_table(&table));
    let source = json!({
        "command": std::iter::once("densebody".to_string())
            .chain(std::env::args().skip(1))
            .collect::<Vec<_>>()
            .join(" "),
        "body_model": model_name,
        "pose_model": pose_id,
        "resolution": a.resolution,
        "train": set_json(&train),
        "held_out": set_json(&held),
        "noise_measured_on": "held_out",
        "regressor": a.output.display().to_string(),
        "held_out_table": table,
        "wall_seconds": start.elapsed().as_secs().max(1),
    });
    let noise = analysis::noise_model(&held.records, &reg, source);
    println!(
        "\nnoise model (held-out):\n{}",
        analysis::format_noise(&noise)
    );
    if let Some(p) = &a.noise_out {
        let text = serde_json::to_string_pretty(&noise)?;
        write_file(p, format!("{text}\n").as_bytes())?;
        println!("noise model: {} ({} bytes)", p.display(), text.len() + 1);
    }
    println!("total {:.0} s", start.elapsed().as_secs_f64());
    Ok(())
}
