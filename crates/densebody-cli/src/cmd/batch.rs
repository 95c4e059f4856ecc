//! `densebody batch`: a folder of photos to avatars (docs/cli.md, docs/scale-out.md).

use std::path::PathBuf;
use std::sync::Mutex;

use densebody_pipeline::batch::{self, BatchItem, ReportEntry, RunOptions, Shard, Status};
use densebody_pipeline::{all_people_outputs, output_format, GroupOutputs, People, PhotoOp};

use super::args::{ExportArgs, PipelineArgs};
use crate::exit::{self, bad_input, CliError};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

const EXAMPLE: &str = "Examples:
  densebody batch photos/ -o avatars/ --jobs 2 --report report.json
  densebody batch photos/ -o avatars/ --format glb,json --resume
  densebody batch /mnt/photos -o /mnt/avatars --shard 3/16 --resume   # machine 3 of 16
  densebody batch groups/ -o avatars/ --people all --scene             # a.person0.glb, ..., a.scene.glb";

/// Arguments of `densebody batch`.
#[derive(clap::Args)]
#[command(after_help = EXAMPLE)]
pub struct Args {
    /// Folder of photos (.jpg, .jpeg, .png, any case), searched recursively.
    pub input: PathBuf,
    /// Output folder; sub-folders mirror the input's.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Output formats per photo, comma-separated: glb, gltf, usda, usdc, usdz, obj, bvh, json.
    #[arg(long, default_value = "glb", value_delimiter = ',')]
    pub format: Vec<String>,
    /// Photos processed at the same time.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Only this shard of the files: I/N, 0 <= I < N (by a hash of each relative path).
    #[arg(long)]
    pub shard: Option<String>,
    /// Skip photos whose outputs all exist (complete: they only appear by rename).
    #[arg(long)]
    pub resume: bool,
    /// Write a JSON report (status, seconds, residual, error per file).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// List the files this run would process (after --shard and --resume) and stop.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the summary (or the --dry-run list) as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Whose avatars: `largest` (default), `all` (one avatar per person found,
    /// `<stem>.person<N>.<ext>`, N from the left from 0; the report lists them;
    /// needs the pose model) or an index N (person N of every photo).
    #[arg(long, value_name = "WHO", value_parser = super::reconstruct::parse_people)]
    pub people: Option<People>,
    /// Deprecated spelling of `--people all` (its outputs were named
    /// `<stem>.p<N>.<ext>`; --resume still counts those as done).
    #[arg(long, hide = true, conflicts_with = "people")]
    pub all_people: bool,
    /// With --people all: also every person of a photo together, standing on one
    /// floor, as `<stem>.scene.glb` and `<stem>.scene.usda`.
    #[arg(long)]
    pub scene: bool,
    #[command(flatten)]
    pub pipeline: PipelineArgs,
    #[command(flatten)]
    pub export: ExportArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let shard = match &args.shard {
        Some(s) => Shard::parse(s).map_err(|e| CliError {
            code: exit::USAGE,
            message: e.to_string(),
        })?,
        None => Shard::ALL,
    };
    let formats: Vec<String> = args
        .format
        .iter()
        .map(|f| f.trim().to_ascii_lowercase())
        .filter(|f| !f.is_empty())
        .collect();
    for f in &formats {
        output_format(std::path::Path::new(&format!("x.{f}"))).map_err(|_| CliError {
            code: exit::USAGE,
            message: format!(
                "unknown --format {f:?} (expected glb, gltf, usda, usdc, usdz, obj, bvh or json)"
            ),
        })?;
    }
    let export = args.export.options();
    if formats.is_empty() {
        return Err(CliError {
            code: exit::USAGE,
            message: "--format needs at least one format".into(),
        }
        .into());
    }
    if args.jobs == 0 {
        return Err(CliError {
            code: exit::USAGE,
            message: "--jobs must be at least 1".into(),
        }
        .into());
    }
    let files = batch::discover(&args.input).map_err(bad_input)?;
    if files.is_empty() {
        return Err(bad_input(format!(
            "no photos (.jpg, .jpeg, .png) found under {}",
            args.input.display()
        )));
    }
    let people = if args.all_people {
        tracing::warn!("--all-people is deprecated: use --people all");
        People::All
    } else {
        args.people.unwrap_or_default()
    };
    if args.scene && people != People::All {
        return Err(CliError {
            code: exit::USAGE,
            message: "--scene needs --people all".into(),
        }
        .into());
    }
    if people == People::All && args.pipeline.no_pose_model {
        return Err(CliError {
            code: exit::USAGE,
            message: "--people all needs the pose model (drop --no-pose-model)".into(),
        }
        .into());
    }
    let mut items = batch::plan(&args.input, &args.output, &files, &formats, shard);
    if people == People::All {
        all_people_outputs(&mut items);
    }
    tracing::info!(
        found = files.len(),
        in_shard = items.len(),
        "discovered photos"
    );
    if args.dry_run {
        return dry_run(&items, args.resume, args.json);
    }
    // Photos run side by side: the pose models' threads share the cores between them
    // (measured on 2 cores: 8.4 photos/s single-threaded against 6.7 with 2 threads).
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    densebody_pose::set_pose_threads((cores / args.jobs).max(1));
    let opts = RunOptions {
        jobs: args.jobs,
        resume: args.resume,
        shard,
        slow_ms: test_slow_ms(),
        exit_code_of: exit::code_of_kind,
    };
    let pending = items
        .iter()
        .filter(|i| !(args.resume && batch::is_complete(i)))
        .count();
    // Load the network and body model only if there is work: a finished shard
    // re-run with --resume costs nothing.
    let pipeline = if pending > 0 {
        Some(args.pipeline.load()?)
    } else {
        None
    };
    let op = PhotoOp {
        pipeline: pipeline.as_ref(),
        export,
        people,
        group: GroupOutputs {
            scene: args.scene,
            preview: None,
        },
    };
    let bar = progress_bar(items.len() as u64);
    let failures = Mutex::new(Vec::new());
    let on_done = |e: &ReportEntry| {
        match e.status {
            Status::Failed => {
                let msg = format!(
                    "failed: {}: {}",
                    e.input,
                    e.error.as_deref().unwrap_or("unknown error")
                );
                bar.suspend(|| eprintln!("{msg}"));
                if let Ok(mut f) = failures.lock() {
                    f.push(e.input.clone());
                }
            }
            Status::Ok => {
                for w in &e.warnings {
                    bar.suspend(|| eprintln!("warning: {}: {w}", e.input));
                }
            }
            Status::Skipped => {}
        }
        bar.inc(1);
    };
    let report = batch::run_batch(&items, &opts, &op, &on_done)?;
    bar.finish_and_clear();
    if let Some(path) = &args.report {
        batch::write_report(path, &report)?;
    }
    let summary = serde_json::json!({
        "found": files.len(), "in_shard": items.len(), "ok": report.ok, "failed": report.failed,
        "skipped": report.skipped, "seconds": report.seconds,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    eprintln!(
        "{} ok, {} failed, {} skipped of {} photos in {:.1} s ({:.2} files/s)",
        report.ok,
        report.failed,
        report.skipped,
        items.len(),
        report.seconds,
        (report.ok + report.failed) as f64 / report.seconds.max(1e-9)
    );
    if report.failed > 0 {
        return Err(CliError {
            code: exit::PARTIAL,
            message: format!(
                "{} of {} photos failed (listed above{})",
                report.failed,
                items.len(),
                if args.report.is_some() {
                    " and in the report"
                } else {
                    ""
                }
            ),
        }
        .into());
    }
    Ok(())
}

fn dry_run(items: &[BatchItem], resume: bool, json: bool) -> anyhow::Result<()> {
    let todo: Vec<&BatchItem> = items
        .iter()
        .filter(|i| !(resume && batch::is_complete(i)))
        .collect();
    if json {
        let list: Vec<_> = todo
            .iter()
            .map(|i| serde_json::json!({"input": i.rel, "outputs": i.outputs.iter().map(|o| o.display().to_string()).collect::<Vec<_>>()}))
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({"files": list, "skipped": items.len() - todo.len()})
            )?
        );
    } else {
        for i in &todo {
            println!("{}", i.rel);
        }
    }
    Ok(())
}

/// files/s and ETA; indicatif hides it when stderr is not a terminal.
fn progress_bar(n: u64) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(n), ProgressDrawTarget::stderr());
    if let Ok(style) = ProgressStyle::with_template(
        "{bar:40} {pos}/{len} photos  {per_sec:.1}  ETA {eta}  {elapsed}",
    ) {
        bar.set_style(style);
    }
    bar
}

/// Test-only: DENSEBODY_TEST_SLOW_MS delays each file between writing its temp
/// outputs and renaming them, so the crash-safety test can kill the process with
/// temp files on disk. Not for production use.
fn test_slow_ms() -> u64 {
    std::env::var("DENSEBODY_TEST_SLOW_MS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}
