//! `densebody bench`: timings of the CPU network path and of the whole pipeline.

use anyhow::Context;
use densebody_net::{Adam, DenseBodyNet, NetConfig, Tensor};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::time::Instant;

/// Arguments of `densebody bench`.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  densebody bench net\n  densebody bench net --resolution 128 --batch 16 --train --json"
)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    /// The DenseBody network: inference (BN folded) or a full training step
    /// (forward, MSE gradient, backward, Adam).
    #[command(
        after_help = "Example:\n  densebody bench net --resolution 256 --batch 1,8 --reps 10"
    )]
    Net(NetArgs),
    /// The whole photo -> rigged .glb path: per-stage times (cold and warm, min and
    /// median), batch photos/s, and with --reference ONNX Runtime on the pose model.
    #[command(
        after_help = "Example:\n  densebody bench pipeline examples/person.png --reps 5 --batch 8 --reference"
    )]
    Pipeline(super::bench_pipeline::PipelineBenchArgs),
}

#[derive(clap::Args)]
struct NetArgs {
    /// Input (= output) resolution, a multiple of 32.
    #[arg(long, default_value_t = 256)]
    resolution: usize,
    /// Batch sizes, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    batch: Vec<usize>,
    /// Time a training step instead of inference.
    #[arg(long)]
    train: bool,
    /// Timed repeats per batch size.
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Untimed warm-up runs per batch size.
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// Print one JSON object per batch size.
    #[arg(long)]
    json: bool,
    /// Also print a per-layer time table (mean over the timed repeats), sorted in
    /// execution order, with GFLOP/s of every conv.
    #[arg(long)]
    profile: bool,
    /// Time these weights (their input channels) instead of a freshly initialised
    /// network: the shipped f16 weights let the deep layers keep f16 panels.
    #[arg(long)]
    weights: Option<std::path::PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Net(a) => bench_net(a),
        What::Pipeline(a) => super::bench_pipeline::run(a),
    }
}

fn scope(name: &'static str) -> Option<densebody_net::profile::Scope> {
    densebody_net::profile::scope(|| (name.to_string(), 0.0))
}

/// Per-layer table: records with the same name in the same position of every
/// repeat are summed (mean per repeat), in first-seen order; plus the untimed rest.
fn profile_table(recs: &[densebody_net::profile::Record], reps: usize, times: &[f64]) -> String {
    use std::fmt::Write;
    let mut order: Vec<(String, f64, f64, usize)> = Vec::new();
    for r in recs {
        match order.iter_mut().find(|o| o.0 == r.name) {
            Some(o) => {
                o.1 += r.secs;
                o.2 += r.flops;
                o.3 += 1;
            }
            None => order.push((r.name.clone(), r.secs, r.flops, 1)),
        }
    }
    let reps = reps.max(1) as f64;
    let total: f64 = times.iter().sum::<f64>() / reps;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>9} {:>6} {:>8} {:>4}  layer",
        "ms/rep", "share", "GFLOP/s", "x"
    );
    let mut timed = 0.0;
    for (name, secs, flops, count) in &order {
        let ms = secs / reps * 1e3;
        // Names indented by the kernels are sub-steps of the enclosing record.
        if !name.starts_with(' ') {
            timed += secs / reps;
        }
        let gf = if *flops > 0.0 {
            format!("{:8.1}", flops / secs / 1e9)
        } else {
            format!("{:>8}", "")
        };
        let _ = writeln!(
            s,
            "{ms:9.2} {:5.1}% {gf} {:4}  {name}",
            100.0 * secs / reps / total,
            (*count as f64 / reps).round()
        );
    }
    let _ = writeln!(
        s,
        "{:9.2} {:5.1}% {:>8} {:>4}  (untimed rest)\n{:9.2} 100.0%                total per repeat",
        (total - timed) * 1e3,
        100.0 * (total - timed) / total,
        "",
        "",
        total * 1e3
    );
    s
}

/// Deterministic pseudo-random input in [-1, 1).
fn input(n: usize, r: usize, c: usize, seed: u64) -> Tensor {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let data = (0..n * r * r * c)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        })
        .collect();
    Tensor {
        n,
        h: r,
        w: r,
        c,
        data,
    }
}

/// Peak resident memory (VmHWM) in MiB, and a reset of it (Linux only).
fn peak_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn reset_peak_rss() {
    // "5" resets the peak RSS counter; harmless where unsupported.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn bench_net(a: NetArgs) -> anyhow::Result<()> {
    let usage = |message: String| -> anyhow::Error {
        crate::exit::CliError {
            code: crate::exit::USAGE,
            message,
        }
        .into()
    };
    if a.resolution == 0 || !a.resolution.is_multiple_of(32) {
        return Err(usage(format!(
            "--resolution must be a positive multiple of 32, got {}",
            a.resolution
        )));
    }
    if a.batch.is_empty() || a.batch.contains(&0) || a.reps == 0 {
        return Err(usage(
            "--batch needs positive sizes and --reps must be at least 1".into(),
        ));
    }
    let r = a.resolution;
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let pb = ProgressBar::with_draw_target(
        Some(((a.warmup + a.reps) * a.batch.len()) as u64),
        ProgressDrawTarget::stderr(),
    );
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len}").context("progress style")?,
    );
    for &n in &a.batch {
        reset_peak_rss();
        let mut net = match &a.weights {
            Some(p) => DenseBodyNet::load(p)?,
            None => DenseBodyNet::new(
                NetConfig {
                    resolution: r,
                    ..Default::default()
                },
                0,
            )?,
        };
        let x = input(n, r, net.cfg.input.channels(), 1);
        let macs_per_image = if a.train {
            net.train_macs(r, r)
        } else {
            net.forward_macs(r, r)
        };
        let mode = if a.train { "train" } else { "infer" };
        pb.set_message(format!("{mode} batch {n}"));
        let mut times = Vec::with_capacity(a.reps);
        let _ = densebody_net::profile::take();
        if a.train {
            let target = input(n, r, 3, 2);
            let mut adam = Adam::new(1e-4);
            let mut grad = Tensor::zeros(n, r, r, 3);
            for i in 0..a.warmup + a.reps {
                densebody_net::profile::enable(a.profile && i >= a.warmup);
                let t0 = Instant::now();
                let t = scope("zero_grad");
                net.zero_grad();
                drop(t);
                let y = net.forward_train(&x)?;
                let t = scope("mse grad");
                let scale = 2.0 / y.len() as f32;
                for ((g, y), t) in grad.data.iter_mut().zip(&y.data).zip(&target.data) {
                    *g = scale * (y - t);
                }
                drop(t);
                net.backward(&grad)?;
                let t = scope("adam");
                adam.step(&mut net.params_and_grads())?;
                drop(t);
                if i >= a.warmup {
                    times.push(t0.elapsed().as_secs_f64());
                }
                pb.inc(1);
            }
        } else {
            let inf = net.to_inference();
            drop(net);
            for i in 0..a.warmup + a.reps {
                densebody_net::profile::enable(a.profile && i >= a.warmup);
                let t0 = Instant::now();
                let y = inf.run(&x)?;
                std::hint::black_box(&y);
                if i >= a.warmup {
                    times.push(t0.elapsed().as_secs_f64());
                }
                pb.inc(1);
            }
        }
        densebody_net::profile::enable(false);
        if a.profile {
            let table = profile_table(&densebody_net::profile::take(), a.reps, &times);
            pb.suspend(|| eprint!("{table}"));
        }
        let mut sorted = times.clone();
        sorted.sort_by(f64::total_cmp);
        let min = sorted[0];
        let med = if sorted.len() % 2 == 1 {
            sorted[sorted.len() / 2]
        } else {
            0.5 * (sorted[sorted.len() / 2 - 1] + sorted[sorted.len() / 2])
        };
        let flop = 2.0 * macs_per_image as f64 * n as f64;
        let peak = peak_rss_mb();
        tracing::info!(mode, batch = n, min_ms = min * 1e3, "bench done");
        if a.json {
            let v = serde_json::json!({
                "fw": "densebody",
                "mode": mode,
                "resolution": r,
                "batch": n,
                "threads": threads,
                "min_ms": min * 1e3,
                "median_ms": med * 1e3,
                "images_per_s_min": n as f64 / min,
                "images_per_s_median": n as f64 / med,
                "gflops_min": flop / min / 1e9,
                "gflops_median": flop / med / 1e9,
                "peak_rss_mb": peak,
                "times_ms": times.iter().map(|t| t * 1e3).collect::<Vec<_>>(),
            });
            pb.suspend(|| println!("{v}"));
        } else {
            pb.suspend(|| {
                println!(
                    "{mode} {r}x{r} batch {n}: min {:.1} ms, median {:.1} ms, {:.2} img/s (median {:.2}), {:.0} GFLOP/s, peak RSS {}",
                    min * 1e3,
                    med * 1e3,
                    n as f64 / min,
                    n as f64 / med,
                    flop / min / 1e9,
                    peak.map(|p| format!("{p:.0} MiB")).unwrap_or_else(|| "n/a".into())
                )
            });
        }
    }
    pb.finish_and_clear();
    Ok(())
}
