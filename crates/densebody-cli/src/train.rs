//! The training loop behind `densebody train` (docs/training.md): synthetic samples
//! (generated on worker threads, or read from shards) -> NHWC batches -> network ->
//! weighted-L1 + same-part TV loss -> backward -> Adam with a warm-up + cosine
//! schedule; JSON-lines log, periodic evaluation on a fixed test set, checkpoints
//! that resume bit-for-bit (same step, same rate, same next sample).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use densebody_body::BodyModel;
use densebody_net::checkpoint::{export_weights, load_checkpoint, save_checkpoint, TrainState};
use densebody_net::loss::MapLoss;
use densebody_net::schedule::LrSchedule;
use densebody_net::{Adam, DenseBodyNet, NetConfig, Tensor};
use densebody_synth::{
    clips, PoseSources, Sample, SampleStream, ShardReader, Split, SynthConfig, Synthesizer,
};
use densebody_uvmap::masks::NO_PART;
use densebody_uvmap::{MaskOptions, UvMapper};

use crate::bad_input;
use crate::eval_metrics::map_error_mm;

/// Seed of the fixed test set evaluated during training (test split).
pub const MONITOR_SEED: u64 = 7_000_001;

/// Where training samples come from.
#[derive(Debug, Clone, PartialEq)]
pub enum DataSource {
    /// Generated on worker threads while the network trains (train split).
    OnTheFly,
    /// A dataset written by `densebody synth` (read cyclically, in index order).
    Shards(PathBuf),
}

/// Everything a run needs. On resume, the network shape, batch, seed, schedule and
/// loss come from the checkpoint; `steps` may extend the run.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    pub out: PathBuf,
    pub data: DataSource,
    pub steps: u64,
    pub batch: usize,
    pub resolution: usize,
    pub schedule: LrSchedule,
    pub tv_lambda: f32,
    pub masks: MaskOptions,
    pub seed: u64,
    /// Folder of the checkpoint (`ckpt.safetensors`) and the log (`train.jsonl`).
    pub run_dir: PathBuf,
    pub resume: Option<PathBuf>,
    /// Start a fresh run from these network weights (e.g. the shipped ones) instead of
    /// a random initialisation; ignored on resume.
    pub init: Option<PathBuf>,
    /// Checkpoint at least this often (seconds of wall time).
    pub checkpoint_secs: f64,
    /// Also checkpoint every this many steps.
    pub checkpoint_steps: Option<u64>,
    /// Evaluate the fixed test set every this many steps (0 = only at the end).
    pub eval_every: u64,
    pub eval_samples: usize,
    /// Sample-generation threads.
    pub workers: usize,
    /// Stop (after a checkpoint) once this step is reached, as if killed: for tests.
    pub stop_after: Option<u64>,
    pub procedural_only: bool,
    /// Write `out` in f16.
    pub half: bool,
}

/// One line of `train.jsonl` (kind "step" or "eval").
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct LogLine {
    pub kind: String,
    pub step: u64,
    pub loss: f32,
    pub l1: f32,
    pub tv: f32,
    pub lr: f32,
    pub images_per_s: f64,
    pub elapsed_s: f64,
    /// Eval lines: mean per-vertex error of the re-sampled maps, mm (no alignment).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub map_error_mm: Option<f64>,
}

/// What a finished (or stopped) run reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrainSummary {
    pub steps: u64,
    pub images: u64,
    pub elapsed_s: f64,
    pub images_per_s: f64,
    pub final_loss: f32,
    pub eval_loss: Option<f32>,
    pub eval_map_error_mm: Option<f64>,
    pub checkpoint: PathBuf,
    pub out: Option<PathBuf>,
}

/// Progress reporting hook: called after every step with the latest log line.
pub type Progress<'a> = &'a mut dyn FnMut(&LogLine, u64);

/// The checkpoint file of a run folder.
pub fn checkpoint_path(run_dir: &Path) -> PathBuf {
    run_dir.join("ckpt.safetensors")
}

fn pose_sources(model: &BodyModel, procedural_only: bool) -> anyhow::Result<PoseSources> {
    let mut poses = PoseSources::procedural_only(model).context("procedural pose sampler")?;
    if !procedural_only {
        poses.clips = clips::builtin_clips(model).context("packaged CMU clips")?;
        if poses.clips.is_empty() {
            tracing::warn!(
                "no packaged motion clips in {}: procedural poses only",
                clips::CMU_DIR
            );
        }
    }
    Ok(poses)
}

/// The loss for a mapper: the uvmap crate's weight mask and parts, plus `tv_lambda`.
pub fn build_loss(
    model: &BodyModel,
    mapper: &UvMapper,
    masks: MaskOptions,
    tv_lambda: f32,
) -> anyhow::Result<MapLoss> {
    let m = mapper.loss_masks(model, masks).context("loss masks")?;
    let part: Vec<Option<u16>> = m
        .part
        .iter()
        .map(|&p| (p != NO_PART).then_some(p as u16))
        .collect();
    Ok(MapLoss::new(
        mapper.resolution(),
        m.weight,
        &part,
        tv_lambda,
    )?)
}

enum Feed {
    Stream(SampleStream),
    Shards { reader: ShardReader, next: u64 },
}

impl Feed {
    fn next_sample(&mut self) -> anyhow::Result<Sample> {
        match self {
            Feed::Stream(s) => Ok(s.next().context("the sample stream ended")??),
            Feed::Shards { reader, next } => {
                let i = *next % reader.len();
                *next += 1;
                Ok(reader.get(i)?)
            }
        }
    }
}

/// Copies samples into an NHWC image batch (RGB / 255, like inference) and targets.
pub fn fill_batch(samples: &[Sample], x: &mut Tensor, target: &mut Vec<f32>) -> anyhow::Result<()> {
    let r = samples.first().map(|s| s.resolution).unwrap_or(0);
    x.resize(samples.len(), r, r, 3);
    target.clear();
    for (b, s) in samples.iter().enumerate() {
        if s.resolution != r
            || s.map_resolution != r
            || s.image.len() != r * r * 3
            || s.map.len() != r * r * 3
        {
            anyhow::bail!(
                "sample {} is {}^2 with a {}^2 map, the batch is {r}^2",
                s.meta.index,
                s.resolution,
                s.map_resolution
            );
        }
        let dst = &mut x.data[b * r * r * 3..(b + 1) * r * r * 3];
        for (d, &v) in dst.iter_mut().zip(&s.image) {
            *d = f32::from(v) / 255.0;
        }
        target.extend_from_slice(&s.map);
    }
    Ok(())
}

/// Test-set loss and map error of `net` (inference mode, BN running statistics).
pub fn evaluate_set(
    net: &DenseBodyNet,
    loss: &MapLoss,
    mapper: &UvMapper,
    set: &[Sample],
) -> anyhow::Result<(f32, f64)> {
    let (mut total, mut err, mut n) = (0.0f64, 0.0f64, 0usize);
    let mut x = Tensor::default();
    let mut target = Vec::new();
    for chunk in set.chunks(8) {
        fill_batch(chunk, &mut x, &mut target)?;
        let y = net.infer(&x)?;
        let mut grad = vec![0.0; y.data.len()];
        total += loss.evaluate(&y.data, &target, &mut grad).total as f64 * chunk.len() as f64;
        let per = y.data.len() / chunk.len();
        for (b, s) in chunk.iter().enumerate() {
            err += map_error_mm(mapper, &y.data[b * per..(b + 1) * per], s)?;
            n += 1;
        }
    }
    Ok(((total / n.max(1) as f64) as f32, err / n.max(1) as f64))
}

fn append_log(path: &Path, line: &LogLine) -> anyhow::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("cannot open log {}", path.display()))?;
    writeln!(f, "{}", serde_json::to_string(line)?)
        .with_context(|| format!("cannot write log {}", path.display()))
}

/// Metadata of exported weights: what they are and how they were made.
pub fn weights_metadata(
    mapper: &UvMapper,
    model: &BodyModel,
    state: &TrainState,
) -> anyhow::Result<std::collections::BTreeMap<String, String>> {
    let mut m = std::collections::BTreeMap::new();
    m.insert("uv_layout".into(), mapper.layout_id().to_string());
    m.insert("body_model".into(), model.name.clone());
    m.insert("steps".into(), state.step.to_string());
    m.insert(
        "images_seen".into(),
        (state.step * state.batch as u64).to_string(),
    );
    m.insert("train_wall_s".into(), format!("{:.0}", state.elapsed_s));
    m.insert(
        "input".into(),
        "RGB crop / 255, NHWC; output: UV position map in the crop frame".into(),
    );
    let recipe = serde_json::json!({
        "batch": state.batch,
        "seed": state.seed,
        "schedule": state.schedule,
        "optimizer": "adam",
        "details": state.recipe,
    });
    m.insert("recipe".into(), recipe.to_string());
    Ok(m)
}

/// Runs (or resumes) training. `progress` sees every step.
pub fn train(opts: &TrainOptions, progress: Progress<'_>) -> anyhow::Result<TrainSummary> {
    std::fs::create_dir_all(&opts.run_dir)
        .with_context(|| format!("cannot create run folder {}", opts.run_dir.display()))?;
    let ckpt = checkpoint_path(&opts.run_dir);
    let log_path = opts.run_dir.join("train.jsonl");
    let (mut net, mut adam, mut state) = match &opts.resume {
        Some(p) => {
            if !p.is_file() {
                return Err(bad_input(format!(
                    "checkpoint {} does not exist",
                    p.display()
                )));
            }
            let (net, adam, mut st) = load_checkpoint(p).map_err(bad_input)?;
            st.total_steps = st.total_steps.max(opts.steps);
            tracing::info!(
                "resuming {} at step {} (sample {})",
                p.display(),
                st.step,
                st.next_sample
            );
            (net, adam, st)
        }
        None => {
            opts.schedule.validate().map_err(|e| anyhow::anyhow!(e))?;
            if opts.batch == 0 || opts.steps == 0 {
                anyhow::bail!("--batch and --steps must be at least 1");
            }
            let net = match &opts.init {
                Some(w) => {
                    let net = DenseBodyNet::load(w).map_err(bad_input)?;
                    if net.cfg.resolution != opts.resolution {
                        return Err(bad_input(format!(
                            "{}: weights are for resolution {}, the run uses --resolution {}",
                            w.display(),
                            net.cfg.resolution,
                            opts.resolution
                        )));
                    }
                    tracing::info!("initialising from {}", w.display());
                    net
                }
                None => DenseBodyNet::new(
                    NetConfig {
                        resolution: opts.resolution,
                        ..Default::default()
                    },
                    opts.seed,
                )?,
            };
            let recipe = serde_json::json!({
                "init": opts.init.as_ref().map(|p| p.display().to_string()),
                "tv_lambda": opts.tv_lambda,
                "joint_radius": opts.masks.joint_radius,
                "joint_boost": opts.masks.joint_boost,
                "data": match &opts.data { DataSource::OnTheFly => "on-the-fly".to_string(), DataSource::Shards(d) => d.display().to_string() },
                "procedural_only": opts.procedural_only,
                "resolution": opts.resolution,
            });
            let st = TrainState {
                step: 0,
                next_sample: 0,
                batch: opts.batch,
                seed: opts.seed,
                schedule: opts.schedule,
                total_steps: opts.steps,
                elapsed_s: 0.0,
                recipe,
            };
            (net, Adam::new(opts.schedule.base_lr), st)
        }
    };
    let r = net.cfg.resolution;
    let tv_lambda = state.recipe["tv_lambda"]
        .as_f64()
        .unwrap_or(opts.tv_lambda as f64) as f32;
    let masks = MaskOptions {
        joint_radius: state.recipe["joint_radius"]
            .as_f64()
            .map(|v| v as f32)
            .unwrap_or(opts.masks.joint_radius),
        joint_boost: state.recipe["joint_boost"]
            .as_f64()
            .map(|v| v as f32)
            .unwrap_or(opts.masks.joint_boost),
    };
    let procedural_only = state.recipe["procedural_only"]
        .as_bool()
        .unwrap_or(opts.procedural_only);

    let model = Arc::new(
        densebody_body::default_model().context("the embedded body model cannot be loaded")?,
    );
    let mapper = Arc::new(UvMapper::for_model(&model, r).context("UV tables")?);
    let loss = build_loss(&model, &mapper, masks, tv_lambda)?;
    let config = SynthConfig {
        resolution: r,
        map_resolution: r,
        ..SynthConfig::default()
    };
    let synth = Arc::new(Synthesizer::with_mapper(
        model.clone(),
        config,
        pose_sources(&model, procedural_only)?,
        mapper.clone(),
    )?);
    let monitor: Vec<Sample> = (0..opts.eval_samples as u64)
        .map(|i| synth.generate(MONITOR_SEED, Split::Test, i))
        .collect::<Result<_, _>>()?;
    let mut feed = match &opts.data {
        DataSource::OnTheFly => Feed::Stream(SampleStream::new(
            synth.clone(),
            state.seed,
            Split::Train,
            state.next_sample,
            None,
            opts.workers.max(1),
        )),
        DataSource::Shards(dir) => {
            let reader = ShardReader::open(dir).map_err(bad_input)?;
            let ix = reader.index();
            if ix.resolution != r || ix.map_resolution != r {
                return Err(bad_input(format!(
                    "{}: samples are {}^2 (map {}^2), the network is {r}^2",
                    dir.display(),
                    ix.resolution,
                    ix.map_resolution
                )));
            }
            if ix.uv_layout != mapper.layout_id() {
                return Err(bad_input(format!(
                    "{}: UV layout {}, the network uses {}",
                    dir.display(),
                    ix.uv_layout,
                    mapper.layout_id()
                )));
            }
            if reader.is_empty() {
                return Err(bad_input(format!(
                    "{}: the dataset has no samples",
                    dir.display()
                )));
            }
            Feed::Shards {
                next: state.next_sample,
                reader,
            }
        }
    };

    let end = opts
        .stop_after
        .map_or(state.total_steps, |s| s.min(state.total_steps));
    let start = Instant::now();
    let elapsed0 = state.elapsed_s;
    let start_step = state.step;
    let mut last_ckpt = Instant::now();
    let (mut x, mut target) = (Tensor::default(), Vec::new());
    let mut grad = Tensor::default();
    let mut batch: Vec<Sample> = Vec::with_capacity(state.batch);
    let mut rate = 0.0f64;
    let mut last = None;
    let mut eval_result = None;
    while state.step < end {
        let t0 = Instant::now();
        batch.clear();
        for _ in 0..state.batch {
            batch.push(feed.next_sample()?);
        }
        fill_batch(&batch, &mut x, &mut target)?;
        net.zero_grad();
        let y = net.forward_train(&x)?;
        grad.resize(y.n, y.h, y.w, y.c);
        let v = loss.evaluate(&y.data, &target, &mut grad.data);
        if !v.total.is_finite() {
            save_checkpoint(
                &opts.run_dir.join("diverged.safetensors"),
                &mut net,
                &adam,
                &state,
            )?;
            anyhow::bail!("the loss became {} at step {}: stopped (state before the step in diverged.safetensors)", v.total, state.step);
        }
        net.backward(&grad)?;
        let lr = state.schedule.lr_at(state.step);
        adam.lr = lr;
        adam.step(&mut net.params_and_grads())?;
        state.step += 1;
        state.next_sample += state.batch as u64;
        let dt = t0.elapsed().as_secs_f64();
        let inst = state.batch as f64 / dt.max(1e-9);
        rate = if rate == 0.0 {
            inst
        } else {
            0.9 * rate + 0.1 * inst
        };
        state.elapsed_s = elapsed0 + start.elapsed().as_secs_f64();
        let line = LogLine {
            kind: "step".into(),
            step: state.step,
            loss: v.total,
            l1: v.l1,
            tv: v.tv,
            lr,
            images_per_s: rate,
            elapsed_s: state.elapsed_s,
            map_error_mm: None,
        };
        append_log(&log_path, &line)?;
        progress(&line, state.total_steps);
        last = Some(v);
        let eval_now = (opts.eval_every > 0 && state.step % opts.eval_every == 0)
            || state.step == state.total_steps;
        if eval_now && !monitor.is_empty() {
            let (el, em) = evaluate_set(&net, &loss, &mapper, &monitor)?;
            tracing::info!(
                "step {}: test loss {el:.5}, map error {em:.1} mm",
                state.step
            );
            append_log(
                &log_path,
                &LogLine {
                    kind: "eval".into(),
                    loss: el,
                    l1: el,
                    tv: 0.0,
                    map_error_mm: Some(em),
                    ..line.clone()
                },
            )?;
            eval_result = Some((el, em));
        }
        let by_steps = opts
            .checkpoint_steps
            .is_some_and(|k| k > 0 && state.step % k == 0);
        if by_steps
            || last_ckpt.elapsed().as_secs_f64() >= opts.checkpoint_secs
            || state.step == end
        {
            save_checkpoint(&ckpt, &mut net, &adam, &state)?;
            last_ckpt = Instant::now();
        }
    }
    let out = if state.step >= state.total_steps {
        let meta = weights_metadata(&mapper, &model, &state)?;
        export_weights(&net, &opts.out, opts.half, &meta)?;
        Some(opts.out.clone())
    } else {
        None
    };
    let images = (state.step - start_step) * state.batch as u64;
    let secs = start.elapsed().as_secs_f64();
    Ok(TrainSummary {
        steps: state.step,
        images,
        elapsed_s: state.elapsed_s,
        images_per_s: images as f64 / secs.max(1e-9),
        final_loss: last.map_or(f32::NAN, |v| v.total),
        eval_loss: eval_result.map(|e| e.0),
        eval_map_error_mm: eval_result.map(|e| e.1),
        checkpoint: ckpt,
        out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use densebody_uvmap::synthetic;

    /// The loss built from the uvmap masks of a hand-made model (a sheet with three
    /// parts): a constant offset c of a map costs exactly c in L1 and nothing in TV;
    /// a step across a part border costs no TV, a step inside a part does.
    #[test]
    fn loss_from_masks_on_hand_made_maps() {
        let m = synthetic::sheet(10);
        let mapper = UvMapper::new(&m, m.uv.as_ref().unwrap(), 32).unwrap();
        let loss = build_loss(&m, &mapper, MaskOptions::default(), 0.5).unwrap();
        let n = 32 * 32 * 3;
        let target = vec![0.0f32; n];
        let mut grad = vec![0.0f32; n];
        let v = loss.evaluate(&vec![0.25; n], &target, &mut grad);
        assert!((v.l1 - 0.25).abs() < 1e-5, "{v:?}");
        assert_eq!(v.tv, 0.0);
        // Outside the support the gradient is zero.
        for p in 0..32 * 32 {
            if !mapper.raster.in_support(p) {
                assert_eq!(grad[3 * p], 0.0);
            }
        }
        // Every TV pair joins two support texels of one part.
        let masks = mapper.loss_masks(&m, MaskOptions::default()).unwrap();
        assert!(!loss.tv_pairs.is_empty());
        for &(a, b) in &loss.tv_pairs {
            assert_ne!(masks.part[a as usize], NO_PART);
            assert_eq!(masks.part[a as usize], masks.part[b as usize]);
        }
        // A map that is 1 on one part and 0 elsewhere: TV only from pairs inside parts,
        // so it stays 0 (the step sits on the part border).
        let part0 = masks.part.iter().find(|&&p| p != NO_PART).copied().unwrap();
        let pred: Vec<f32> = (0..n)
            .map(|i| if masks.part[i / 3] == part0 { 1.0 } else { 0.0 })
            .collect();
        assert_eq!(loss.evaluate(&pred, &target, &mut grad).tv, 0.0);
        // A ramp inside the parts has TV.
        let ramp: Vec<f32> = (0..n).map(|i| (i / 3 % 32) as f32 * 0.01).collect();
        assert!(loss.evaluate(&ramp, &target, &mut grad).tv > 0.0);
    }

    #[test]
    fn fill_batch_normalises_and_checks_sizes() {
        let model = Arc::new(densebody_body::default_model().unwrap());
        let mapper = Arc::new(UvMapper::for_model(&model, 32).unwrap());
        let cfg = SynthConfig {
            resolution: 32,
            map_resolution: 32,
            ..SynthConfig::default()
        };
        let synth = Synthesizer::with_mapper(
            model.clone(),
            cfg,
            PoseSources::procedural_only(&model).unwrap(),
            mapper,
        )
        .unwrap();
        let s: Vec<Sample> = (0..2)
            .map(|i| synth.generate(1, Split::Train, i).unwrap())
            .collect();
        let (mut x, mut t) = (Tensor::default(), Vec::new());
        fill_batch(&s, &mut x, &mut t).unwrap();
        assert_eq!(x.shape(), (2, 32, 32, 3));
        assert_eq!(t.len(), 2 * 32 * 32 * 3);
        assert_eq!(x.data[32 * 32 * 3 + 5], f32::from(s[1].image[5]) / 255.0);
        assert_eq!(&t[..32 * 32 * 3], &s[0].map[..]);
        let mut bad = s.clone();
        bad[1].map.truncate(10);
        assert!(fill_batch(&bad, &mut x, &mut t).is_err());
    }
}
