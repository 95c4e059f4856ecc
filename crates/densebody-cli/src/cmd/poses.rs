//! `densebody poses`: pose-corpus tools; `lift-coco` lifts COCO's real 2D poses to
//! 3D poses of the fitting rig, `sheet` draws a corpus's poses (docs/poses.md).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use densebody_fit::{FitModel, LandmarkRegressor, PosePrior};
use densebody_pipeline::{guided_options, POSE_PRIOR_FILE, REGRESSOR_FILE};
use densebody_synth::clips::load_corpus;
use densebody_synth::Split;
use densebody_train::lift::{lift_labels, write_pose_sheet, LiftOptions, Lifter, SheetOptions};

use crate::exit::{self, bad_input, usage};

const EXAMPLE: &str = "Examples:
  tools/poses/fetch_coco.sh                        # fetches the labels, then runs:
  densebody poses lift-coco data/poses/coco_labels -o data/poses/coco
  densebody poses lift-coco data/poses/coco_labels -o /tmp/coco_try --limit 200
  densebody poses sheet data/poses/coco -o coco_sheet.png      # 24 poses, front and side";

/// Arguments of `densebody poses`.
#[derive(clap::Args)]
#[command(after_help = EXAMPLE)]
pub struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Subcommand)]
enum Cmd {
    /// Lift COCO 2017 person keypoints (YOLO-pose label files) to 3D poses with the
    /// keypoint fit and write them as a pose corpus for `synth --pose-corpus`.
    #[command(after_help = EXAMPLE)]
    LiftCoco(LiftArgs),
    /// Draw a contact sheet of a pose corpus: evenly spaced poses of one split, each
    /// as the posed body from the front and from the side.
    #[command(after_help = EXAMPLE)]
    Sheet(SheetArgs),
}

#[derive(clap::Args)]
struct SheetArgs {
    /// A pose-corpus folder (manifest.json; `poses lift-coco` or tools/poses/fetch_cmu.sh).
    corpus: PathBuf,
    /// The PNG to write.
    #[arg(short, long, value_name = "PNG")]
    output: PathBuf,
    /// The corpus split drawn from.
    #[arg(long, default_value = "train", value_parser = ["train", "test"])]
    split: String,
    /// Poses shown.
    #[arg(long, default_value_t = SheetOptions::default().count)]
    count: usize,
    /// Tiles per row.
    #[arg(long, default_value_t = SheetOptions::default().columns)]
    columns: usize,
    /// Side of each pose's front view, pixels.
    #[arg(long, default_value_t = SheetOptions::default().tile)]
    tile: u32,
}

#[derive(clap::Args)]
struct LiftArgs {
    /// Folder with `train2017/*.txt` and/or `val2017/*.txt`.
    labels: PathBuf,
    /// The corpus folder to write (replaced when the run completes; the work so far
    /// is kept in OUT.parts/, so a stopped run resumes).
    #[arg(short, long, value_name = "OUT")]
    output: PathBuf,
    /// At most N label files (photos) per split, in name order.
    #[arg(long, value_name = "N")]
    limit: Option<usize>,
    /// Labelled joints a person needs (of 17, both shoulders and hips among them).
    #[arg(long, value_name = "N", default_value_t = LiftOptions::default().min_labelled)]
    min_joints: usize,
    /// Largest mean reprojection distance of a kept fit, the body's millimetres.
    #[arg(long, value_name = "MM", default_value_t = LiftOptions::default().max_residual_mm)]
    max_residual_mm: f32,
    /// Image shapes (width / height) tried per photo, the presumed one first (default
    /// 4:3, then 3:4 where it reprojects better by more than 3 mm).
    #[arg(long, value_delimiter = ',', value_name = "A,B,..")]
    aspects: Option<Vec<f32>>,
    /// Folder of the landmark regressor and pose prior (default: the shipped pose
    /// model folder).
    #[arg(long, value_name = "DIR")]
    pose_model: Option<PathBuf>,
    /// The pose prior of the fit (default: the pose model folder's). A prior learned
    /// on the CMU corpus lifts mocap-like poses with half the depth error of the
    /// shipped one (docs/poses.md).
    #[arg(long, value_name = "FILE")]
    prior: Option<PathBuf>,
    /// The prior's weight as a multiple of the pipeline's (more trusts the prior
    /// over the labels: fewer depth errors, more lifts rejected on reprojection).
    #[arg(long, value_name = "X", default_value_t = 1.0)]
    prior_weight: f32,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.cmd {
        Cmd::LiftCoco(a) => lift_coco(a),
        Cmd::Sheet(a) => sheet(a),
    }
}

fn sheet(a: SheetArgs) -> anyhow::Result<()> {
    let opts = SheetOptions {
        count: a.count,
        columns: a.columns,
        tile: a.tile,
    };
    if !a.corpus.is_dir() {
        return Err(bad_input(format!("{}: no such folder", a.corpus.display())));
    }
    let split: Split = a.split.parse().map_err(usage)?;
    let model = super::args::load_body(None)?;
    let clips = load_corpus(&a.corpus, &model, split).map_err(bad_input)?;
    write_pose_sheet(&model, &clips, &opts, &a.output).map_err(exit::train)?;
    let frames: usize = clips.iter().map(|c| c.frames.len()).sum();
    println!(
        "{}: {} of {frames} {} poses of {}",
        a.output.display(),
        frames.min(opts.count),
        a.split,
        a.corpus.display()
    );
    Ok(())
}

fn pose_dir(given: Option<&Path>) -> anyhow::Result<PathBuf> {
    match given {
        Some(d) if d.is_dir() => Ok(d.to_path_buf()),
        Some(d) => Err(bad_input(format!(
            "--pose-model {}: no such folder",
            d.display()
        ))),
        None => {
            let (det, _) = densebody_pipeline::assets::find_pose_models().map_err(bad_input)?;
            Ok(det.parent().map(Path::to_path_buf).unwrap_or_default())
        }
    }
}

fn lift_coco(a: LiftArgs) -> anyhow::Result<()> {
    if !a.labels.is_dir() {
        return Err(bad_input(format!("{}: no such folder", a.labels.display())));
    }
    let mut opts = LiftOptions {
        min_labelled: a.min_joints,
        max_residual_mm: a.max_residual_mm,
        ..LiftOptions::default()
    };
    if let Some(v) = a.aspects {
        opts.aspects = v;
    }
    opts.validate().map_err(usage)?;
    let dir = pose_dir(a.pose_model.as_deref())?;
    let model = super::args::load_body(None)?;
    let fm = FitModel::new(&model).map_err(bad_input)?;
    let reg = LandmarkRegressor::load(&dir.join(REGRESSOR_FILE), &model).map_err(bad_input)?;
    let prior_path = a.prior.unwrap_or_else(|| dir.join(POSE_PRIOR_FILE));
    let prior = PosePrior::load(&prior_path, &fm).map_err(bad_input)?;
    if !(a.prior_weight.is_finite() && a.prior_weight > 0.0) {
        return Err(usage(format!(
            "--prior-weight {}: must be a positive number",
            a.prior_weight
        )));
    }
    let mut fit = guided_options(Some(Arc::new(prior)));
    fit.prior_weight *= a.prior_weight;
    let lifter = Lifter::new(&model, &fm, &reg, fit, opts).map_err(exit::train)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.jobs)
        .build()
        .map_err(|e| usage(format!("--jobs {}: {e}", a.jobs)))?;
    let bar = super::args::counter_bar(0, "lifting ", "photos");
    let start = Instant::now();
    let summary = pool
        .install(|| {
            lift_labels(&lifter, &a.labels, &a.output, a.limit, &|done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            })
        })
        .map_err(exit::train)?;
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    if a.json {
        let v = serde_json::json!({"output": a.output, "seconds": seconds, "summary": summary});
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    for (split, c) in &summary.splits {
        let rejected: Vec<String> = c.rejected.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!(
            "{split}: {} photos, {} people, {} kept ({:.1} %); not kept: {}",
            c.photos,
            c.people,
            c.kept,
            100.0 * c.kept as f64 / c.people.max(1) as f64,
            if rejected.is_empty() {
                "none".into()
            } else {
                rejected.join(", ")
            }
        );
    }
    println!(
        "corpus: {} ({} parts computed, {} reused, {seconds:.0} s; COCO-derived, see NOTICE.txt)",
        a.output.display(),
        summary.parts_computed,
        summary.parts_reused
    );
    Ok(())
}
