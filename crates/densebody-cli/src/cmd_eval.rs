//! `densebody eval`: accuracy of network weights on a test split (docs/evaluation.md).

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use densebody_cli::bad_input;
use densebody_cli::eval_metrics::{
    axis_errors_mm, facing_error_deg, ground_truth, map_vertices, mean_distance, metrics,
    translate, JointRegressor, MeanMetrics, Metrics,
};
use densebody_cli::pipeline::net_input;
use densebody_cli::tta::{self, average_views, view_image, View};
use densebody_fit::{fit_vertices_prepared, FitModel, FitOptions};
use densebody_net::{DenseBodyNet, Tensor};
use densebody_synth::{Sample, ShardReader};
use densebody_uvmap::UvMapper;
use indicatif::{ProgressBar, ProgressStyle};

const EXAMPLE: &str = "Examples:
  densebody synth -o data/test --count 500 --seed 11 --split test --resolution 128
  densebody eval --data data/test                       # the shipped weights
  densebody eval --data data/test --weights runs/default/final.safetensors --json
  densebody eval --data data/test --limit 100 --no-fit  # network + re-sampling only";

/// Arguments of `densebody eval`.
#[derive(clap::Args)]
#[command(after_help = EXAMPLE)]
pub struct Args {
    /// Test dataset written by `densebody synth --split test`.
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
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
    /// Print the results as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Vertices and joints regressed from the re-sampled map are compared with the
/// ground truth; the same after fitting the body model to those vertices.
#[derive(Debug, serde::Serialize)]
struct Report {
    n: usize,
    weights: String,
    data: String,
    resolution: usize,
    uv_layout: String,
    /// Network passes averaged per image (1: none; 2: with the mirror image).
    test_time_views: usize,
    surface_error_mm: f64,
    mpjpe_mm: f64,
    pa_mpjpe_mm: f64,
    fitted: Option<Metrics>,
    /// Floors of the protocol itself: the ground-truth map re-sampled (surface), the
    /// joint regressor on the true vertices (MPJPE).
    floor: Metrics,
    /// Network metrics per pose source ("procedural", "clip:NAME"): motion clips
    /// of the test split are held out, so this shows how far poses generalise.
    by_pose_source: std::collections::BTreeMap<String, (usize, Metrics)>,
    /// Body orientation of the network's joints against the truth (a diagnostic).
    facing: Facing,
    /// The network's pelvis-relative joint error per camera axis (x right, y down,
    /// z depth), mean absolute, mm: image-plane versus depth error.
    joint_axis_error_mm: [f64; 3],
    seconds: f64,
}

/// How often the network confuses front and back (`facing_error_deg` over 90).
#[derive(Debug, serde::Serialize)]
struct Facing {
    median_error_deg: f64,
    flipped_fraction: f64,
    n: usize,
}

impl Facing {
    fn of(mut errors: Vec<f64>) -> Facing {
        errors.sort_by(|a, b| a.total_cmp(b));
        let n = errors.len();
        Facing {
            median_error_deg: errors.get(n / 2).copied().unwrap_or(f64::NAN),
            flipped_fraction: errors.iter().filter(|&&e| e > 90.0).count() as f64 / n.max(1) as f64,
            n,
        }
    }
}

fn net_image(s: &Sample, r: usize, view: View) -> anyhow::Result<Vec<f32>> {
    let img = image::RgbImage::from_raw(s.resolution as u32, s.resolution as u32, s.image.clone())
        .context("sample image has the wrong size")?;
    // The crop frame is normalised to the crop, so a resized image keeps its map.
    let img = if s.resolution == r {
        img
    } else {
        image::imageops::resize(
            &img,
            r as u32,
            r as u32,
            image::imageops::FilterType::Triangle,
        )
    };
    Ok(net_input(&view_image(&img, view)))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let weights = match &args.weights {
        Some(p) => p.clone(),
        None => densebody_net::default_weights_path().map_err(|tried| {
            let list: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
            bad_input(format!(
                "no network weights found (tried {}): pass --weights W.safetensors",
                list.join(", ")
            ))
        })?,
    };
    if !weights.is_file() {
        return Err(bad_input(format!(
            "network weights {} do not exist or are not a file",
            weights.display()
        )));
    }
    let meta = densebody_net::checkpoint::read_metadata(&weights).map_err(bad_input)?;
    // A training checkpoint evaluates as well as exported weights.
    let mut net = if meta.contains_key("train_state") {
        densebody_net::checkpoint::load_checkpoint(&weights)
            .map_err(bad_input)?
            .0
    } else {
        DenseBodyNet::load(&weights).map_err(bad_input)?
    };
    let r = net.cfg.resolution;
    let model =
        densebody_body::default_model().context("the embedded body model cannot be loaded")?;
    let mapper = UvMapper::for_model(&model, r).context("UV tables")?;
    if let Some(l) = meta.get("uv_layout") {
        if l != mapper.layout_id() {
            return Err(bad_input(format!(
                "weights {} are for UV layout {l}, the body model's is {}",
                weights.display(),
                mapper.layout_id()
            )));
        }
    }
    let mut reader = ShardReader::open(&args.data).map_err(bad_input)?;
    if reader.index().uv_layout != mapper.layout_id() {
        return Err(bad_input(format!(
            "{}: UV layout {}, expected {}",
            args.data.display(),
            reader.index().uv_layout,
            mapper.layout_id()
        )));
    }
    let n = args.limit.map_or(reader.len(), |l| l.min(reader.len()));
    if n == 0 {
        return Err(bad_input(format!(
            "{}: no samples to evaluate",
            args.data.display()
        )));
    }
    let views = tta::views(!args.no_flip_test, &mapper);
    let regressor = JointRegressor::fit(&model, 200, 128, 1)?;
    let fm = if args.no_fit {
        None
    } else {
        Some(FitModel::new(&model).context("the body model cannot be fitted")?)
    };
    let pb = if std::io::stderr().is_terminal() {
        ProgressBar::new(n)
    } else {
        ProgressBar::hidden()
    };
    if let Ok(style) =
        ProgressStyle::with_template("{bar:40} {pos}/{len} samples, {per_sec}, eta {eta}")
    {
        pb.set_style(style);
    }
    let mut by_source: std::collections::BTreeMap<String, MeanMetrics> = Default::default();
    let (mut direct, mut fitted, mut floor) = (
        MeanMetrics::default(),
        MeanMetrics::default(),
        MeanMetrics::default(),
    );
    let mut queue: std::collections::VecDeque<(Sample, Vec<f32>)> = Default::default();
    let mut facing = Vec::new();
    let mut axis_sum = [0.0f64; 3];
    for i in 0..n {
        if queue.is_empty() {
            // Batch-statistics mode needs a training-sized batch (16) to mean anything.
            let k = if args.bn_batch_stats {
                16.min(n - i)
            } else {
                1
            };
            let samples = (i..i + k)
                .map(|j| reader.get(j))
                .collect::<Result<Vec<_>, _>>()
                .map_err(bad_input)?;
            let mut run = |view: View| -> anyhow::Result<Tensor> {
                let mut data = Vec::with_capacity(k as usize * r * r * 3);
                for s in &samples {
                    data.extend(net_image(s, r, view)?);
                }
                let x = Tensor::from_vec(k as usize, r, r, 3, data)?;
                Ok(if args.bn_batch_stats {
                    net.forward_train(&x)?.clone()
                } else {
                    net.infer(&x)?
                })
            };
            let outputs = views
                .iter()
                .map(|&v| run(v))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let per = r * r * 3;
            for (b, s) in samples.into_iter().enumerate() {
                let maps: Vec<Vec<f32>> = outputs
                    .iter()
                    .map(|y| y.data[b * per..(b + 1) * per].to_vec())
                    .collect();
                let map = average_views(&mapper, &views, &maps)?;
                queue.push_back((s, map));
            }
        }
        let Some((s, pred)) = queue.pop_front() else {
            anyhow::bail!("internal error: no network output for sample {i}");
        };
        let pred_v = map_vertices(&mapper, &pred, &s)?;
        let pred_j = regressor.apply(&pred_v);
        let (gt_v, gt_j) = ground_truth(&model, &s)?;
        // The re-posed truth may differ from the stored joints by a constant offset only.
        let stored = translate(&s.meta.joints_3d, s.meta.joints_3d[0], gt_j[0]);
        let drift = mean_distance(&stored, &gt_j) * 1000.0;
        if drift > 1.0 {
            anyhow::bail!("{} sample {i}: re-posed ground truth joints differ from the stored ones by {drift:.1} mm", args.data.display());
        }
        let m = metrics(&pred_v, &pred_j, &gt_v, &gt_j);
        direct.add(m);
        facing.extend(facing_error_deg(&pred_j, &gt_j));
        let ax = axis_errors_mm(&pred_j, &gt_j);
        for q in 0..3 {
            axis_sum[q] += ax[q];
        }
        let source = s
            .meta
            .pose_source
            .split('#')
            .next()
            .unwrap_or("")
            .to_string();
        by_source.entry(source).or_default().add(m);
        let floor_v = map_vertices(&mapper, &s.map, &s);
        let floor_v = match (floor_v, s.map_resolution == r) {
            (Ok(v), true) => v,
            _ => gt_v.clone(),
        };
        let mut f = metrics(&floor_v, &regressor.apply(&gt_v), &gt_v, &gt_j);
        f.surface_error_mm = mean_distance(&floor_v, &gt_v) * 1000.0;
        floor.add(f);
        if let Some(fm) = &fm {
            match fit_vertices_prepared(fm, &pred_v, None, &FitOptions::default()) {
                Ok(fit) => fitted.add(metrics(
                    &fit.vertices_input,
                    &fit.smpl24_input,
                    &gt_v,
                    &gt_j,
                )),
                Err(e) => tracing::warn!("sample {i}: fit failed: {e}"),
            }
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let d = direct.mean();
    let report = Report {
        n: direct.n,
        weights: weights.display().to_string(),
        data: args.data.display().to_string(),
        resolution: r,
        uv_layout: mapper.layout_id().to_string(),
        test_time_views: views.len(),
        surface_error_mm: d.surface_error_mm,
        mpjpe_mm: d.mpjpe_mm,
        pa_mpjpe_mm: d.pa_mpjpe_mm,
        fitted: (fitted.n > 0).then(|| fitted.mean()),
        by_pose_source: by_source
            .iter()
            .map(|(k, m)| (k.clone(), (m.n, m.mean())))
            .collect(),
        floor: floor.mean(),
        facing: Facing::of(facing),
        joint_axis_error_mm: axis_sum.map(|v| v / direct.n.max(1) as f64),
        seconds: t0.elapsed().as_secs_f64(),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} samples of {} with {} ({}^2, layout {}, {} network pass(es) per image)",
            report.n, report.data, report.weights, r, report.uv_layout, report.test_time_views
        );
        println!(
            "{:<10} {:>17} {:>10} {:>12}",
            "", "surface_error_mm", "mpjpe_mm", "pa_mpjpe_mm"
        );
        println!(
            "{:<10} {:>17.1} {:>10.1} {:>12.1}",
            "network", d.surface_error_mm, d.mpjpe_mm, d.pa_mpjpe_mm
        );
        if let Some(f) = report.fitted {
            println!(
                "{:<10} {:>17.1} {:>10.1} {:>12.1}",
                "fitted", f.surface_error_mm, f.mpjpe_mm, f.pa_mpjpe_mm
            );
        }
        let f = report.floor;
        println!("{:<10} {:>17.1} {:>10.1} {:>12.1}   (ground-truth map / joint regressor on true vertices)", "floor", f.surface_error_mm, f.mpjpe_mm, f.pa_mpjpe_mm);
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
    Ok(())
}
