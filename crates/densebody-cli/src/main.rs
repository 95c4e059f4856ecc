//! The `densebody` binary: one photo (or a folder of photos) to a rigged avatar.

use clap::{Parser, Subcommand};

mod cmd_animate;
mod cmd_batch;
mod cmd_bench;
mod cmd_eval;
mod cmd_fit;
mod cmd_model;
mod cmd_reconstruct;
mod cmd_synth;
mod cmd_train;
mod cmd_uvmap;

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
    Reconstruct(cmd_reconstruct::Args),
    /// Convert a folder of photos to avatars.
    Batch(cmd_batch::Args),
    /// Generate synthetic training/test samples.
    Synth(cmd_synth::Args),
    /// Train the network.
    Train(cmd_train::Args),
    /// Evaluate weights on a test split.
    Eval(cmd_eval::Args),
    /// Fit the body model to a mesh or scan.
    Fit(cmd_fit::Args),
    /// Animate an avatar with a BVH motion.
    Animate(cmd_animate::Args),
    /// Inspect and export body models.
    Model(cmd_model::Args),
    /// UV-map tools (re-sampling error experiment).
    Uvmap(cmd_uvmap::Args),
    /// Benchmarks.
    Bench(cmd_bench::Args),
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
        Command::Reconstruct(a) => cmd_reconstruct::run(a),
        Command::Batch(a) => cmd_batch::run(a),
        Command::Synth(a) => cmd_synth::run(a),
        Command::Train(a) => cmd_train::run(a),
        Command::Eval(a) => cmd_eval::run(a),
        Command::Fit(a) => cmd_fit::run(a),
        Command::Animate(a) => cmd_animate::run(a),
        Command::Model(a) => cmd_model::run(a),
        Command::Uvmap(a) => cmd_uvmap::run(a),
        Command::Bench(a) => cmd_bench::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(exit_code(&e));
    }
}

fn exit_code(e: &anyhow::Error) -> i32 {
    densebody_cli::exit_code_of(e)
}
