//! `densebody uvmap`: UV-map tools (the re-sampling error experiment, the training
//! loss masks for outside trainers).

use super::args::load_body;
use crate::exit::usage;
use anyhow::Context;
use densebody_uvmap::experiment::{measure, sample_bodies, ErrorRow};
use densebody_uvmap::{layout_for, Layout, MaskOptions, UvMapper, DEFAULT_LAYOUT};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Arguments of `densebody uvmap`.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  densebody uvmap error --resolutions 64,128,256,512 --samples 20 --layout all --json"
)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Re-sampling error (mm) of rasterising random posed bodies into maps and
    /// re-sampling their vertices, per layout and resolution.
    #[command(
        after_help = "Example:\n  densebody uvmap error --resolutions 64,128,256,512 --samples 20\n  densebody uvmap error --layout all --json > uv_error.json"
    )]
    Error(ErrorArgs),
    /// Write the training loss masks of the default layout (L1 weight, same-part
    /// total-variation pairs) as safetensors, for trainers outside this binary
    /// (tools/train/gpu, docs/training.md).
    #[command(
        after_help = "Example:\n  densebody uvmap masks -o masks128.safetensors --resolution 128 --joint-boost 3"
    )]
    Masks(MasksArgs),
}

#[derive(clap::Args)]
struct MasksArgs {
    /// Output file (.safetensors).
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
    /// Map resolution.
    #[arg(long, default_value_t = 128)]
    resolution: usize,
    /// Extra L1 weight near joints: weight x (1 + boost) (as `train --joint-boost`).
    #[arg(long, default_value_t = MaskOptions::default().joint_boost)]
    joint_boost: f32,
    /// Distance (m, rest pose) from a joint within which the boost applies.
    #[arg(long, default_value_t = MaskOptions::default().joint_radius)]
    joint_radius: f32,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LayoutChoice {
    /// The layout densebody uses (docs/uvmap.md).
    Default,
    /// The model's own UV layout.
    Native,
    /// The body-weighted repack (one per resolution).
    Repacked,
    /// Native and repacked.
    All,
}

#[derive(clap::Args)]
struct ErrorArgs {
    /// Map resolutions, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "64,128,256,512")]
    resolutions: Vec<usize>,
    /// Random posed bodies per layout and resolution.
    #[arg(long, default_value_t = 20)]
    samples: usize,
    /// Seed of the body sampler (the same bodies for every row).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Joint rotation spread, radians per axis-angle component.
    #[arg(long, default_value_t = 0.3)]
    pose_sigma: f32,
    /// Which UV layout(s) to measure.
    #[arg(long, value_enum, default_value_t = LayoutChoice::Default)]
    layout: LayoutChoice,
    /// Body model file (.safetensors); default: the embedded model.
    #[arg(long)]
    body: Option<PathBuf>,
    /// Print a JSON list of rows instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Error(a) => run_error(a),
        Command::Masks(a) => run_masks(a),
    }
}

fn run_masks(a: MasksArgs) -> anyhow::Result<()> {
    if a.resolution == 0 || a.resolution > 2048 {
        return Err(usage(format!(
            "--resolution {} is outside 1..=2048",
            a.resolution
        )));
    }
    if !(a.joint_boost.is_finite() && a.joint_boost >= 0.0) {
        return Err(usage("--joint-boost must be a finite number >= 0"));
    }
    if !(a.joint_radius.is_finite() && a.joint_radius > 0.0) {
        return Err(usage("--joint-radius must be a finite number > 0"));
    }
    let model = load_body(None)?;
    let mapper = UvMapper::for_model(&model, a.resolution).context("UV tables")?;
    let opts = MaskOptions {
        joint_radius: a.joint_radius,
        joint_boost: a.joint_boost,
    };
    let m = mapper.loss_masks(&model, opts).context("loss masks")?;
    let r = a.resolution;
    let bytes = m
        .to_safetensors(mapper.layout_id(), &model.name, opts)
        .context("serialising the masks")?;
    densebody_pipeline::staging::write_atomic(&a.output, &bytes).map_err(crate::exit::pipeline)?;
    println!(
        "wrote {} ({r}^2, layout {}, {} TV pairs)",
        a.output.display(),
        mapper.layout_id(),
        m.tv_right
            .iter()
            .chain(&m.tv_down)
            .filter(|&&v| v > 0.0)
            .count()
    );
    Ok(())
}

fn row_json(r: &ErrorRow) -> serde_json::Value {
    serde_json::json!({
        "layout": r.layout,
        "resolution": r.resolution,
        "mean_mm": r.mean_mm,
        "max_mm": r.max_mm,
        "p99_mm": r.p99_mm,
        "body_mean_mm": r.body_mean_mm,
        "coverage": r.coverage,
        "fallback_vertices": r.fallback_vertices,
        "build_ms": r.build_ms,
        "render_ms": r.render_ms,
        "resample_ms": r.resample_ms,
    })
}

fn run_error(a: ErrorArgs) -> anyhow::Result<()> {
    if a.samples == 0 {
        return Err(usage("--samples must be at least 1"));
    }
    if let Some(r) = a.resolutions.iter().find(|&&r| !(16..=2048).contains(&r)) {
        return Err(usage(format!("--resolutions: {r} is outside 16..=2048")));
    }
    if !(0.0..=2.0).contains(&a.pose_sigma) {
        return Err(usage(format!(
            "--pose-sigma {} is outside 0..=2 radians",
            a.pose_sigma
        )));
    }
    let model = load_body(a.body.as_deref())?;
    let kinds: Vec<fn(usize) -> Layout> = match a.layout {
        LayoutChoice::Default => vec![|r| match DEFAULT_LAYOUT {
            Layout::Native => Layout::Native,
            Layout::Repacked { .. } => Layout::Repacked { resolution: r },
        }],
        LayoutChoice::Native => vec![|_| Layout::Native],
        LayoutChoice::Repacked => vec![|r| Layout::Repacked { resolution: r }],
        LayoutChoice::All => vec![|_| Layout::Native, |r| Layout::Repacked { resolution: r }],
    };
    tracing::info!(samples = a.samples, seed = a.seed, "sampling posed bodies");
    let bodies = sample_bodies(&model, a.samples, a.seed, a.pose_sigma)?;
    let total = (kinds.len() * a.resolutions.len()) as u64;
    let bar = ProgressBar::new(total);
    if std::io::stderr().is_terminal() {
        bar.set_style(ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")?);
    } else {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    let mut rows = Vec::new();
    for kind in &kinds {
        for &r in &a.resolutions {
            let layout = layout_for(&model, kind(r))?;
            bar.set_message(format!("{} at {r}^2", layout.id));
            let row = measure(&model, &layout, r, &bodies)?;
            tracing::info!(layout = %row.layout, resolution = r, mean_mm = row.mean_mm, max_mm = row.max_mm, "measured");
            rows.push(row);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    if a.json {
        let list: Vec<serde_json::Value> = rows.iter().map(row_json).collect();
        println!("{}", serde_json::to_string_pretty(&list)?);
        return Ok(());
    }
    println!(
        "re-sampling error over {} random posed bodies of '{}' (seed {})",
        a.samples, model.name, a.seed
    );
    println!(
        "{:<28} {:>5} {:>9} {:>9} {:>9} {:>9} {:>8}",
        "layout", "res", "mean_mm", "body_mm", "p99_mm", "max_mm", "coverage"
    );
    for r in &rows {
        println!(
            "{:<28} {:>5} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>7.1}%",
            r.layout,
            r.resolution,
            r.mean_mm,
            r.body_mean_mm,
            r.p99_mm,
            r.max_mm,
            r.coverage * 100.0
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn run_with(argv: &[&str]) -> anyhow::Result<()> {
        let cli = Cli::try_parse_from(std::iter::once("uvmap").chain(argv.iter().copied()))?;
        run(cli.args)
    }

    #[test]
    fn measures_and_rejects_bad_input() {
        run_with(&[
            "error",
            "--samples",
            "1",
            "--resolutions",
            "32",
            "--layout",
            "all",
            "--json",
        ])
        .unwrap();
        let e = run_with(&["error", "--samples", "0"]).unwrap_err();
        assert_eq!(crate::exit::exit_code_of(&e), crate::exit::USAGE);
        let e = run_with(&["error", "--resolutions", "8"]).unwrap_err();
        assert_eq!(crate::exit::exit_code_of(&e), crate::exit::USAGE);
        let e = run_with(&[
            "error",
            "--samples",
            "1",
            "--body",
            "/nonexistent/model.safetensors",
        ])
        .unwrap_err();
        assert_eq!(crate::exit::exit_code_of(&e), crate::exit::BAD_INPUT);
        assert!(
            e.to_string().contains("/nonexistent/model.safetensors"),
            "{e}"
        );
        assert!(run_with(&["error", "--resolutions", "abc"]).is_err());
    }
}
