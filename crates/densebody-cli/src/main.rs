//! The `densebody` binary: one photo (or a folder of photos) to a rigged avatar.

#![forbid(unsafe_code)]

use clap::{Parser, Subcommand};

mod cmd;
mod exit;

#[derive(Parser)]
#[command(
    name = "densebody",
    version,
    about = "One photo of a person in, a rigged, shaped, posed 3D avatar out"
)]
struct Cli {
    /// More log output (-v info, -vv debug).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reconstruct a rigged avatar from one photo.
    Reconstruct(cmd::reconstruct::Args),
    /// Convert a folder of photos to avatars.
    Batch(cmd::batch::Args),
    /// Generate synthetic training/test samples.
    Synth(cmd::synth::Args),
    /// Train the network.
    Train(cmd::train::Args),
    /// Evaluate weights on a test split.
    Eval(cmd::eval::Args),
    /// Fit the body model to a mesh or scan.
    Fit(cmd::fit::Args),
    /// Learn the pose-landmark regressor and measure the detector's noise model.
    Landmarks(cmd::landmarks::Args),
    /// Pose-corpus tools (COCO's 2D poses lifted to 3D).
    Poses(cmd::poses::Args),
    /// Animate an avatar with a BVH motion.
    Animate(cmd::animate::Args),
    /// Inspect and export body models.
    Model(cmd::model::Args),
    /// UV-map tools (re-sampling error experiment).
    Uvmap(cmd::uvmap::Args),
    /// Benchmarks.
    Bench(cmd::bench::Args),
}

fn main() {
    let cli = Cli::parse();
    let level = match cli.verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let result = match cli.command {
        Command::Reconstruct(a) => cmd::reconstruct::run(a),
        Command::Batch(a) => cmd::batch::run(a),
        Command::Synth(a) => cmd::synth::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Fit(a) => cmd::fit::run(a),
        Command::Landmarks(a) => cmd::landmarks::run(a),
        Command::Poses(a) => cmd::poses::run(a),
        Command::Animate(a) => cmd::animate::run(a),
        Command::Model(a) => cmd::model::run(a),
        Command::Uvmap(a) => cmd::uvmap::run(a),
        Command::Bench(a) => cmd::bench::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(exit_code(&e));
    }
}

fn exit_code(e: &anyhow::Error) -> i32 {
    exit::exit_code_of(e)
}
