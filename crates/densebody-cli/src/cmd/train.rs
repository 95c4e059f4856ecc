//! `densebody train`: trains the network on synthetic samples (docs/training.md).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use densebody_net::schedule::LrSchedule;
use densebody_train::{
    checkpoint_path, export_checkpoint, train, DataSource, LogLine, TrainOptions,
};
use densebody_uvmap::MaskOptions;
use indicatif::{ProgressBar, ProgressStyle};

const EXAMPLE: &str = "Examples:
  densebody train --on-the-fly --out runs/default/final.safetensors --steps 3000
  densebody train --data data/train --out W.safetensors --steps 500 --resolution 64
  densebody train --on-the-fly --out W.safetensors --resume        # continue runs/default/ckpt.safetensors
  densebody train --on-the-fly --input rgb+pose --init assets/weights/densebody_default.safetensors --out W.safetensors
  densebody train --on-the-fly --out W.safetensors --resume runs/x/ckpt.safetensors --run-dir runs/x";

/// Arguments of `densebody train`.
#[derive(clap::Args)]
#[command(after_help = EXAMPLE)]
pub struct Args {
    /// Where the trained weights go (written when the last step is done).
    #[arg(long, value_name = "W.safetensors")]
    pub out: PathBuf,
    /// Train on a dataset written by `densebody synth`.
    #[arg(long, value_name = "DIR", conflicts_with = "on_the_fly")]
    pub data: Option<PathBuf>,
    /// Generate training samples on worker threads while training (the default).
    #[arg(long)]
    pub on_the_fly: bool,
    /// Optimiser steps in total (a resumed run may extend its checkpoint's count).
    #[arg(long, default_value_t = 3000)]
    pub steps: u64,
    /// Images per step.
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    /// Input crop and map side (a multiple of 32).
    #[arg(long, default_value_t = 128)]
    pub resolution: usize,
    /// Peak learning rate (Adam).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    /// Linear warm-up steps.
    #[arg(long, default_value_t = 100)]
    pub warmup: u64,
    /// Final learning rate as a fraction of the peak (cosine decay; 1 = constant).
    #[arg(long, default_value_t = 0.05)]
    pub final_lr_fraction: f32,
    /// Weight of the same-part total-variation term.
    #[arg(long, default_value_t = 0.1)]
    pub tv_lambda: f32,
    /// Extra L1 weight near joints: weight x (1 + boost).
    #[arg(long, default_value_t = 1.0)]
    pub joint_boost: f32,
    /// Distance (m, rest pose) from a joint within which the boost applies.
    #[arg(long, default_value_t = 0.08)]
    pub joint_radius: f32,
    /// Seed of the initialisation and of the training samples.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Resume from a checkpoint (default: RUN_DIR/ckpt.safetensors).
    #[arg(long, value_name = "CKPT", num_args = 0..=1)]
    pub resume: Option<Option<PathBuf>>,
    /// Folder of the checkpoint and the JSON-lines log.
    #[arg(long, value_name = "DIR", default_value = "runs/default")]
    pub run_dir: PathBuf,
    /// Checkpoint at least every this many seconds.
    #[arg(long, default_value_t = 180.0)]
    pub checkpoint_secs: f64,
    /// Also checkpoint every N steps.
    #[arg(long, value_name = "N")]
    pub checkpoint_steps: Option<u64>,
    /// Evaluate the fixed test set every N steps (0: only at the end).
    #[arg(long, default_value_t = 250)]
    pub eval_every: u64,
    /// Size of the fixed test set evaluated during training.
    #[arg(long, default_value_t = 32)]
    pub eval_samples: usize,
    /// Sample-generation threads.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Only procedural poses (no motion clips).
    #[arg(long)]
    pub procedural_only: bool,
    /// A pose corpus (docs/poses.md) whose train clips join the motion clips; may be
    /// given several times (e.g. data/poses/cmu and data/poses/coco).
    #[arg(long, value_name = "DIR", conflicts_with = "procedural_only")]
    pub pose_corpus: Vec<PathBuf>,
    /// Share of training samples whose RGB channels are blanked (input rgb+pose
    /// only): the network learns to place the body from the pose evidence alone.
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub rgb_dropout: f32,
    /// L1 weight of the map's depth channel against 1 for x and y (the guided fit
    /// takes x and y from the landmarks, depth from the map).
    #[arg(long, default_value_t = 1.0, value_name = "W")]
    pub depth_weight: f32,
    /// Write the output weights in f16 (half the size).
    #[arg(long)]
    pub half: bool,
    /// Start from these weights instead of a random initialisation (a fresh schedule;
    /// e.g. the shipped assets/weights/densebody_default.safetensors on a new machine).
    #[arg(long, value_name = "W.safetensors", conflicts_with = "resume")]
    pub init: Option<PathBuf>,
    /// Stop after this step (checkpoint written, output not), as if the run were killed.
    #[arg(long, value_name = "STEP", hide = true)]
    pub stop_after: Option<u64>,
    /// Do not train: write the weights of checkpoint CKPT to --out (with --half in f16)
    /// with the run's metadata, e.g. to ship the latest checkpoint of a running job.
    #[arg(long, value_name = "CKPT")]
    pub export_from: Option<PathBuf>,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
    /// What the network sees: `rgb` (the crop), `rgb+pose` (the crop plus the pose
    /// model's landmark heatmaps and person mask) or `pose` (those alone). Default:
    /// what the --init weights see, else `rgb`. With --init, the weights are widened
    /// or narrowed to it (new first-layer channels start at zero); a resumed run
    /// keeps its checkpoint's.
    #[arg(long, value_name = "KIND", value_parser = parse_input)]
    pub input: Option<densebody_net::InputKind>,
    /// Folder with the landmark regressor and noise model that draw the training
    /// evidence of conditioned inputs (default: the pose-model search, docs/install.md).
    #[arg(long, value_name = "DIR")]
    pub pose_model: Option<PathBuf>,
}

fn parse_input(s: &str) -> Result<densebody_net::InputKind, String> {
    densebody_net::InputKind::parse(s).ok_or_else(|| {
        let known: Vec<&str> = densebody_net::InputKind::ALL
            .iter()
            .map(|k| k.name())
            .collect();
        format!("unknown input {s:?} (one of: {})", known.join(", "))
    })
}

fn export(ckpt: &Path, args: &Args) -> anyhow::Result<()> {
    let state = export_checkpoint(ckpt, &args.out, args.half).map_err(crate::exit::train)?;
    let size = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    if args.json {
        let v = serde_json::json!({"out": args.out.display().to_string(), "steps": state.step, "bytes": size, "half": args.half});
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "wrote {} ({} steps, {:.1} MB)",
            args.out.display(),
            state.step,
            size as f64 / 1e6
        );
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(ckpt) = &args.export_from {
        return export(ckpt, &args);
    }
    let opts = TrainOptions {
        out: args.out.clone(),
        data: args
            .data
            .clone()
            .map_or(DataSource::OnTheFly, DataSource::Shards),
        steps: args.steps,
        batch: args.batch,
        resolution: args.resolution,
        schedule: LrSchedule {
            base_lr: args.lr,
            warmup_steps: args.warmup,
            total_steps: args.steps,
            final_fraction: args.final_lr_fraction,
        },
        tv_lambda: args.tv_lambda,
        masks: MaskOptions {
            joint_radius: args.joint_radius,
            joint_boost: args.joint_boost,
        },
        seed: args.seed,
        run_dir: args.run_dir.clone(),
        resume: args
            .resume
            .clone()
            .map(|r| r.unwrap_or_else(|| checkpoint_path(&args.run_dir))),
        checkpoint_secs: args.checkpoint_secs,
        checkpoint_steps: args.checkpoint_steps,
        eval_every: args.eval_every,
        eval_samples: args.eval_samples,
        workers: args.workers,
        stop_after: args.stop_after,
        procedural_only: args.procedural_only,
        pose_corpus: args.pose_corpus.clone(),
        rgb_dropout: args.rgb_dropout,
        depth_weight: args.depth_weight,
        half: args.half,
        init: args.init.clone(),
        input: args.input,
        pose_dir: args.pose_model.clone(),
    };
    // Checked before the progress bar shows (train() checks again).
    opts.validate().map_err(crate::exit::train)?;
    let tty = std::io::stderr().is_terminal();
    let pb = if tty {
        ProgressBar::new(args.steps)
    } else {
        ProgressBar::hidden()
    };
    if let Ok(style) = ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {msg}  eta {eta}")
    {
        pb.set_style(style);
    }
    let mut cb = |l: &LogLine, total: u64| {
        pb.set_length(total);
        pb.set_position(l.step);
        pb.set_message(format!(
            "loss {:.4} (l1 {:.4} tv {:.4})  {:.1} img/s  lr {:.2e}",
            l.loss, l.l1, l.tv, l.images_per_s, l.lr
        ));
        if !tty && (l.step.is_multiple_of(20) || l.step == total) {
            tracing::info!(
                "step {}/{total} loss {:.4} l1 {:.4} tv {:.4} lr {:.2e} {:.1} img/s {:.0} s",
                l.step,
                l.loss,
                l.l1,
                l.tv,
                l.lr,
                l.images_per_s,
                l.elapsed_s
            );
        }
    };
    let s = train(&opts, &mut cb).map_err(crate::exit::train)?;
    pb.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "{} steps, {} images in this run at {:.1} img/s, final loss {:.4}{}; checkpoint {}{}",
            s.steps,
            s.images,
            s.images_per_s,
            s.final_loss,
            s.eval_map_error_mm
                .map(|e| format!(", test map error {e:.1} mm"))
                .unwrap_or_default(),
            s.checkpoint.display(),
            s.out
                .as_ref()
                .map(|o| format!(", weights {}", o.display()))
                .unwrap_or_default()
        );
    }
    Ok(())
}
