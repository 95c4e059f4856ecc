//! `densebody eval`: accuracy of network weights on a test split (docs/evaluation.md).

use std::path::PathBuf;

use densebody_pipeline::PoseModelChoice;
use densebody_train::eval_real::JointErrors;
use densebody_train::{
    evaluate, evaluate_people, evaluate_real, EvalOptions, EvalReport, EvidenceOracle, Occlusion,
    PeopleOptions, PeopleReport, RealOptions, RealReport,
};

use crate::exit::bad_input;

const EXAMPLE: &str = "Examples:
  densebody synth -o data/test --count 300 --seed 23 --split test --resolution 256
  densebody eval --data data/test                       # the whole pipeline, shipped weights
  densebody eval --data data/test --no-pose-model       # the network on each sample's own crop
  densebody eval --data data/test --weights runs/default/final.safetensors --json
  densebody eval --data data/test --limit 100 --no-fit  # network + re-sampling only
  tools/real3d/fetch.py -o data/real3d                  # photos with motion-capture joints
  densebody eval --real data/real3d --mirror            # the real-photo 3D benchmark
  densebody synth -o data/groups --count 100 --seed 5 --split test --people 2..5
  densebody eval --people data/groups                   # finding people: recall, duplicates";

/// Arguments of `densebody eval`.
#[derive(clap::Args)]
#[command(after_help = EXAMPLE)]
pub struct Args {
    /// Test dataset written by `densebody synth --split test`.
    #[arg(
        long,
        value_name = "DIR",
        required_unless_present_any = ["real", "people"],
        conflicts_with_all = ["real", "people"]
    )]
    pub data: Option<PathBuf>,
    /// Finding people: a group set written by `densebody synth --people`; the
    /// pipeline's people search runs on each render and is scored against its
    /// truth (recall by kind of person, duplicates, false positives, time per
    /// photo, landmarks on other people with and without the crowd rule). Needs
    /// no network weights.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["real", "no_pose_model", "oracle", "occlude", "no_fit", "weights", "landmark_regressor"])]
    pub people: Option<PathBuf>,
    /// The real-photo 3D benchmark: a folder with real3d.json (photos with
    /// motion-capture joints, written by tools/real3d/fetch.py); the whole pipeline
    /// runs on each photo and its 12 limb joints are scored against the truth,
    /// beside a flat skeleton and the pose model's world landmarks.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["no_pose_model", "oracle", "occlude", "no_fit"])]
    pub real: Option<PathBuf>,
    /// With --real: also reconstruct every photo mirrored and report how far the
    /// mirrored-back body is from the first (PA-MPJPE).
    #[arg(long, requires = "real")]
    pub mirror: bool,
    /// Network weights (default: $DENSEBODY_WEIGHTS, else the shipped weights).
    #[arg(long, value_name = "W.safetensors")]
    pub weights: Option<PathBuf>,
    /// Evaluate only the first N samples.
    #[arg(long, value_name = "N")]
    pub limit: Option<u64>,
    /// Skip the body-model fit (no "fitted" metrics).
    #[arg(long)]
    pub no_fit: bool,
    /// Diagnostic: normalise with each image's own batch-norm statistics (training
    /// mode, batch of one) instead of the running statistics.
    #[arg(long, hide = true)]
    pub bn_batch_stats: bool,
    /// One network pass per image: no test-time flip averaging (which `reconstruct`
    /// also does unless told --no-flip-test).
    #[arg(long)]
    pub no_flip_test: bool,
    /// Folder with the person detector and landmark model (pose_detection.onnx,
    /// pose_landmark_heavy.onnx). Default: $DENSEBODY_POSE_DIR, else
    /// share/densebody/pose next to the binary, else the checkout's assets/pose.
    #[arg(long, value_name = "DIR", conflicts_with = "no_pose_model")]
    pub pose_model: Option<PathBuf>,
    /// No person detector: the network sees each sample's own crop (the
    /// evaluation before the pose model; for comparison).
    #[arg(long)]
    pub no_pose_model: bool,
    /// Landmark regressor of the keypoint-guided fit stage (default:
    /// landmark_regressor.safetensors in the pose model's folder; without one that
    /// stage is skipped).
    #[arg(long, value_name = "FILE", conflicts_with = "no_pose_model")]
    pub landmark_regressor: Option<PathBuf>,
    /// Diagnostic: ground truth in place of parts of the guided fit's evidence
    /// (comma list: 2d = true 2D landmarks, world = true world landmarks,
    /// no-dense = no dense term), to measure what each part costs.
    #[arg(long, value_name = "LIST", hide = true, value_delimiter = ',',
          value_parser = ["2d", "world", "no-dense"], conflicts_with = "no_pose_model")]
    pub oracle: Vec<String>,
    /// Diagnostic: part of every render taken away before the pose model sees it
    /// (cover:F paints the rows from F of the height down flat, a desk; cut:F cuts
    /// the render off there, a frame's edge), to measure the limbs out of view.
    #[arg(long, value_name = "SPEC", hide = true, value_parser = Occlusion::parse,
          conflicts_with = "no_pose_model")]
    pub occlude: Option<Occlusion>,
    /// Diagnostic: also write every sample's numbers (JSON lines) to FILE.
    #[arg(long, value_name = "FILE", hide = true)]
    pub per_sample: Option<PathBuf>,
    /// Print the results as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(dir) = &args.real {
        return run_real(&args, dir);
    }
    if let Some(dir) = &args.people {
        return run_people(&args, dir);
    }
    let Some(data) = args.data.clone() else {
        anyhow::bail!("--data, --real or --people is required");
    };
    let weights = match &args.weights {
        Some(p) => p.clone(),
        None => densebody_pipeline::default_weights().map_err(bad_input)?,
    };
    let opts = EvalOptions {
        limit: args.limit,
        fit: !args.no_fit,
        flip_test: !args.no_flip_test,
        bn_batch_stats: args.bn_batch_stats,
        pose: match (&args.pose_model, args.no_pose_model) {
            (_, true) => PoseModelChoice::Off,
            (Some(d), false) => PoseModelChoice::Dir(d.clone()),
            (None, false) => PoseModelChoice::Default,
        },
        landmark_regressor: args.landmark_regressor.clone(),
        per_sample: args.per_sample.is_some(),
        occlusion: args.occlude,
        oracle: EvidenceOracle {
            landmarks_2d: args.oracle.iter().any(|o| o == "2d"),
            world: args.oracle.iter().any(|o| o == "world"),
            no_dense: args.oracle.iter().any(|o| o == "no-dense"),
        },
        ..EvalOptions::new(weights, data)
    };
    let pb = crate::cmd::args::counter_bar(0, "", "samples");
    let mut cb = |done: u64, total: u64| {
        pb.set_length(total);
        pb.set_position(done);
    };
    let report = evaluate(&opts, &mut cb).map_err(crate::exit::train)?;
    pb.finish_and_clear();
    if let Some(path) = &args.per_sample {
        let mut lines = String::new();
        for row in &report.per_sample {
            lines.push_str(&serde_json::to_string(row)?);
            lines.push('\n');
        }
        std::fs::write(path, lines)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    Ok(())
}

fn print_table(report: &EvalReport) {
    println!(
        "{} samples of {} with {} ({}^2, layout {}, {} network pass(es) per image)",
        report.n_samples,
        report.data,
        report.weights,
        report.resolution,
        report.uv_layout,
        report.test_time_views
    );
    match &report.pipeline {
        Some(p) => println!(
            "crops: the pose model's largest person, as reconstruct frames it; detected in {} of {} ({:.1} %); 3D metrics over the {} detected, PCK over all / detected",
            p.detected,
            p.samples,
            100.0 * p.detection_rate,
            report.n
        ),
        None => println!("crops: each sample's own (--no-pose-model)"),
    }
    println!(
        "{:<10} {:>17} {:>10} {:>12} {:>18} {:>18}",
        "", "surface_error_mm", "mpjpe_mm", "pa_mpjpe_mm", "pck_2d_05 all/det", "pck_2d_10 all/det"
    );
    let pck = |all: f64, det: f64| format!("{:.3} / {:.3}", all, det);
    println!(
        "{:<10} {:>17.1} {:>10.1} {:>12.1} {:>18} {:>18}",
        "network",
        report.surface_error_mm,
        report.mpjpe_mm,
        report.pa_mpjpe_mm,
        pck(report.pck_2d_05, report.pck_2d_05_detected),
        pck(report.pck_2d_10, report.pck_2d_10_detected)
    );
    for (name, stage) in [("fitted", &report.fitted), ("guided", &report.guided)] {
        if let Some(f) = stage {
            println!(
                "{:<10} {:>17.1} {:>10.1} {:>12.1} {:>18} {:>18}{}",
                name,
                f.metrics.surface_error_mm,
                f.metrics.mpjpe_mm,
                f.metrics.pa_mpjpe_mm,
                pck(f.pck_2d_05, f.pck_2d_05_detected),
                pck(f.pck_2d_10, f.pck_2d_10_detected),
                if f.failed > 0 {
                    format!("   ({} failed)", f.failed)
                } else {
                    String::new()
                }
            );
        }
    }
    let f = report.floor;
    println!(
        "{:<10} {:>17.1} {:>10.1} {:>12.1}   (ground-truth map / joint regressor on true vertices)",
        "floor", f.surface_error_mm, f.mpjpe_mm, f.pa_mpjpe_mm
    );
    println!(
        "PCK thresholds: 0.05 / 0.1 of the body height (mean {:.0} px)",
        report.pck_body_height_px
    );
    if report.fitted.is_some() {
        println!("guided fit: {}", report.guided_fit);
    }
    println!(
        "facing: median error {:.0} deg, front/back confused in {:.0} % of {} samples",
        report.facing.median_error_deg,
        100.0 * report.facing.flipped_fraction,
        report.facing.n
    );
    let [ex, ey, ez] = report.joint_axis_error_mm;
    println!("joint error per axis (pelvis-relative, mean abs): x {ex:.1}, y {ey:.1}, z (depth) {ez:.1} mm");
    for (k, (n, m)) in &report.by_pose_source {
        println!(
            "  network, {k} ({n}): {:.1} / {:.1} / {:.1}",
            m.surface_error_mm, m.mpjpe_mm, m.pa_mpjpe_mm
        );
    }
}

fn run_real(args: &Args, dir: &std::path::Path) -> anyhow::Result<()> {
    let opts = RealOptions {
        dir: dir.to_path_buf(),
        weights: args.weights.clone(),
        pose: match &args.pose_model {
            Some(d) => PoseModelChoice::Dir(d.clone()),
            None => PoseModelChoice::Default,
        },
        flip_test: !args.no_flip_test,
        mirror: args.mirror,
        limit: args.limit.map(|n| usize::try_from(n).unwrap_or(usize::MAX)),
    };
    let pb = crate::cmd::args::counter_bar(0, "", "photos");
    let mut cb = |done: u64, total: u64| {
        pb.set_length(total);
        pb.set_position(done);
    };
    let report = evaluate_real(&opts, &mut cb).map_err(crate::exit::train)?;
    pb.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_real(&report);
    }
    Ok(())
}

fn print_real(r: &RealReport) {
    println!(
        "{} of {} photos reconstructed ({}); weights {}",
        r.reconstructed, r.photos, r.data, r.weights
    );
    println!("12 limb joints, root-relative (mm): MPJPE / PA-MPJPE");
    let e = |e: Option<JointErrors>| match e {
        Some(e) => format!("{:>6.1} / {:>6.1}", e.mpjpe_mm, e.pa_mpjpe_mm),
        None => format!("{:>15}", "-"),
    };
    println!(
        "{:<48} {:>15} {:>15} {:>15} {:>15} {:>8}",
        "photo", "fit", "world", "flat", "floor", "mirror"
    );
    let mirror = |m: Option<f64>| m.map_or("-".to_string(), |m| format!("{m:.1}"));
    for row in &r.rows {
        println!(
            "{:<48} {} {} {} {} {:>8}",
            row.photo,
            e(row.fit),
            e(row.world),
            e(Some(row.flat)),
            e(row.floor),
            mirror(row.mirror_pa_mm)
        );
        for note in &row.notes {
            println!("    note: {note}");
        }
    }
    for (name, m) in r
        .per_dataset
        .iter()
        .map(|(k, v)| (format!("mean {k}"), v))
        .chain([("mean".to_string(), &r.mean)])
    {
        println!(
            "{:<48} {} {} {} {} {:>8}",
            name,
            e(Some(m.fit)),
            e(Some(m.world)),
            e(Some(m.flat)),
            e(Some(m.floor)),
            mirror(m.mirror_pa_mm)
        );
    }
    println!(
        "fit below the flat skeleton (PA-MPJPE) on {} of {} photos",
        r.below_flat, r.reconstructed
    );
    let o = r.mean.depth_order;
    let share = |s: [usize; 2]| format!("{} of {}", s[0], s[1]);
    println!(
        "limb bones in the right depth order (true depth change over {:.0} cm): fit {}, world landmarks {}, landmark z {}",
        100.0 * densebody_train::eval_real::ORDER_MIN_DEPTH_M,
        share(o.fit),
        share(o.world),
        share(o.landmark_z)
    );
}

fn run_people(args: &Args, dir: &std::path::Path) -> anyhow::Result<()> {
    let opts = PeopleOptions {
        data: dir.to_path_buf(),
        pose: match &args.pose_model {
            Some(d) => PoseModelChoice::Dir(d.clone()),
            None => PoseModelChoice::Default,
        },
        limit: args.limit,
    };
    let pb = crate::cmd::args::counter_bar(0, "", "photos");
    let mut cb = |done: u64, total: u64| {
        pb.set_length(total);
        pb.set_position(done);
    };
    let report = evaluate_people(&opts, &mut cb).map_err(crate::exit::train)?;
    pb.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_people(&report);
    }
    Ok(())
}

fn print_people(r: &PeopleReport) {
    println!(
        "{} group renders of {}: {} people scored ({} too hidden to score), {} returned",
        r.photos, r.data, r.people, r.ignored, r.returned
    );
    println!(
        "recall {:.3} ({} of {}), duplicates {}, false positives {}, precision {:.3}",
        r.recall, r.found, r.people, r.duplicates, r.false_positives, r.precision
    );
    for k in &r.kinds {
        println!(
            "  {:<28} {:>5.3} ({} of {})",
            k.kind, k.recall, k.found, k.people
        );
    }
    let t = r.time;
    println!(
        "time per photo: mean {:.3} s, median {:.3} s, min {:.3} s, max {:.3} s (detector {:.0} ms, MoveNet {:.0} ms, landmarks {:.0} ms)",
        t.mean_s, t.median_s, t.min_s, t.max_s, t.detector_ms, t.movenet_ms, t.landmarks_ms
    );
    let c = r.crowding;
    println!(
        "landmarks in view on another person: {} of {} without the crowd rule, {} of {} with it ({} on the person's own pixels hidden)",
        c.on_others, c.in_view, c.on_others_crowd, c.in_view_crowd, c.own_hidden
    );
    println!(
        "  of those on another person who was found too: {} without, {} with the crowd rule",
        c.on_found_others, c.on_found_others_crowd
    );
}
