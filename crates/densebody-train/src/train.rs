//! The training loop behind `densebody train` (docs/training.md): synthetic samples
//! (generated on worker threads, or read from shards) -> NHWC batches -> network ->
//! weighted-L1 + same-part TV loss -> backward -> Adam with a warm-up + cosine
//! schedule; JSON-lines log, periodic evaluation on a fixed test set, checkpoints
//! that resume bit-for-bit (same step, same rate, same next sample).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use densebody_body::BodyModel;
use densebody_net::checkpoint::{export_weights, load_checkpoint, save_checkpoint, TrainState};
use densebody_net::loss::{LossValue, MapLoss};
use densebody_net::schedule::LrSchedule;
use densebody_net::{Adam, DenseBodyNet, InputKind, NetConfig, Tensor};
use densebody_synth::{Sample, Split, SynthConfig, Synthesizer};
use densebody_uvmap::{MaskOptions, UvMapper};

use crate::data::{build_loss, fill_batch, pose_sources, require_file, DataSource, Feed};
use crate::input::InputEncoder;
use crate::metrics::map_error_mm;
use crate::TrainError;

/// Seed of the fixed test set evaluated during training (test split).
pub const MONITOR_SEED: u64 = 7_000_001;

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
    /// Pose corpora whose train clips join the packaged clips (docs/poses.md). A
    /// resumed run keeps its checkpoint's.
    pub pose_corpus: Vec<PathBuf>,
    /// Write `out` in f16.
    pub half: bool,
    /// What a fresh run's network sees (an `init` network is widened or narrowed to
    /// it); None: the `init` network's kind, else RGB. A resumed run keeps its
    /// checkpoint's.
    pub input: Option<InputKind>,
    /// Folder of the landmark regressor and noise model for conditioned inputs
    /// (None: the pose-model search).
    pub pose_dir: Option<PathBuf>,
    /// Share of training samples whose RGB channels are blanked (`rgb+pose` only):
    /// the network must then place the body from the pose evidence alone, which
    /// looks alike on renders and photos. A resumed run keeps its checkpoint's.
    pub rgb_dropout: f32,
    /// L1 weight of the map's depth channel against 1 for x and y. The guided fit
    /// takes x and y from the pose model's landmarks and depth from the map, so
    /// depth is what the pipeline needs of the network. A resumed run keeps its
    /// checkpoint's.
    pub depth_weight: f32,
}

impl TrainOptions {
    /// Checks the options ([`TrainError::Options`] if not). The batch size and
    /// step count only matter to a fresh run: a resumed one takes the checkpoint's.
    pub fn validate(&self) -> Result<(), TrainError> {
        if self.resolution == 0 || !self.resolution.is_multiple_of(32) {
            return Err(TrainError::Options(format!(
                "resolution {} must be a positive multiple of 32",
                self.resolution
            )));
        }
        self.schedule.validate().map_err(TrainError::Options)?;
        if !(0.0..1.0).contains(&self.rgb_dropout) {
            return Err(TrainError::Options(format!(
                "RGB dropout {} must be in [0, 1)",
                self.rgb_dropout
            )));
        }
        if !(self.depth_weight.is_finite() && self.depth_weight > 0.0 && self.depth_weight <= 10.0)
        {
            return Err(TrainError::Options(format!(
                "depth weight {} must be in (0, 10]",
                self.depth_weight
            )));
        }
        if self.resume.is_none() && (self.batch == 0 || self.steps == 0) {
            return Err(TrainError::Options(
                "the batch size and the step count must be at least 1".into(),
            ));
        }
        Ok(())
    }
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

/// Progress reporting hook: called after every step with the latest log line and
/// the run's total step count.
pub type Progress<'a> = &'a mut dyn FnMut(&LogLine, u64);

/// The checkpoint file of a run folder.
pub fn checkpoint_path(run_dir: &Path) -> PathBuf {
    run_dir.join("ckpt.safetensors")
}

/// Runs (or resumes) training. `progress` sees every step.
pub fn train(opts: &TrainOptions, progress: Progress<'_>) -> Result<TrainSummary, TrainError> {
    opts.validate()?;
    std::fs::create_dir_all(&opts.run_dir).map_err(|error| TrainError::Write {
        path: opts.run_dir.clone(),
        error,
    })?;
    let mut run = Run::start(opts)?;
    while run.state.step < run.end {
        let line = run.step()?;
        progress(&line, run.state.total_steps);
        run.evaluate_if_due(&line)?;
        run.checkpoint_if_due()?;
    }
    run.finish()
}

/// Test-set loss and map error of `net` (inference mode, BN running statistics).
pub fn evaluate_set(
    net: &DenseBodyNet,
    enc: &InputEncoder,
    loss: &MapLoss,
    mapper: &UvMapper,
    set: &[Sample],
) -> Result<(f32, f64), TrainError> {
    let (mut total, mut err, mut n) = (0.0f64, 0.0f64, 0usize);
    let mut x = Tensor::default();
    let mut target = Vec::new();
    for chunk in set.chunks(8) {
        fill_batch(chunk, enc, &mut x, &mut target)?;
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

/// Metadata of exported weights: what they are and how they were made.
pub fn weights_metadata(
    mapper: &UvMapper,
    model: &BodyModel,
    state: &TrainState,
) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("uv_layout".into(), mapper.layout_id().to_string());
    m.insert("body_model".into(), model.name.clone());
    m.insert("steps".into(), state.step.to_string());
    m.insert(
        "images_seen".into(),
        (state.step * state.batch as u64).to_string(),
    );
    m.insert("train_wall_s".into(), format!("{:.0}", state.elapsed_s));
    let conditioned = state
        .recipe
        .get("input")
        .and_then(|v| v.as_str())
        .unwrap_or("rgb")
        != "rgb";
    m.insert(
        "input".into(),
        if conditioned {
            "input_kind channels, NHWC: RGB crop / 255 (unless pose-only), 17 landmark heatmaps, person mask; output: UV position map in the crop frame"
        } else {
            "RGB crop / 255, NHWC; output: UV position map in the crop frame"
        }
        .into(),
    );
    let recipe = serde_json::json!({
        "batch": state.batch,
        "seed": state.seed,
        "schedule": state.schedule,
        "optimizer": "adam",
        "details": state.recipe,
    });
    m.insert("recipe".into(), recipe.to_string());
    m
}

/// Writes the weights of checkpoint `ckpt` to `out` (f16 with `half`) with the run's
/// metadata plus `exported_from`, without training; returns the checkpoint's state.
pub fn export_checkpoint(ckpt: &Path, out: &Path, half: bool) -> Result<TrainState, TrainError> {
    require_file("checkpoint", ckpt)?;
    let (net, _, state) = load_checkpoint(ckpt).map_err(|e| TrainError::input(ckpt, e))?;
    let model = densebody_body::default_model().map_err(TrainError::BodyModel)?;
    let mapper = UvMapper::for_model(&model, net.cfg.resolution)?;
    let mut meta = weights_metadata(&mapper, &model, &state);
    meta.insert("exported_from".into(), ckpt.display().to_string());
    export_weights(&net, out, half, &meta)?;
    Ok(state)
}

/// A run in progress: the network and optimiser, what feeds them, and the clocks
/// and buffers of the loop.
struct Run<'o> {
    opts: &'o TrainOptions,
    net: DenseBodyNet,
    adam: Adam,
    state: TrainState,
    model: Arc<BodyModel>,
    mapper: Arc<UvMapper>,
    loss: MapLoss,
    /// The network's input encoding (with the evidence drawer of a conditioned one).
    input: InputEncoder,
    /// Share of training samples seen without their RGB channels.
    rgb_dropout: f32,
    monitor: Vec<Sample>,
    feed: Feed,
    ckpt: PathBuf,
    log_path: PathBuf,
    /// The step this invocation stops at (`stop_after` or the run's end).
    end: u64,
    start: Instant,
    elapsed0: f64,
    start_step: u64,
    last_ckpt: Instant,
    x: Tensor,
    target: Vec<f32>,
    grad: Tensor,
    batch: Vec<Sample>,
    /// Smoothed images per second.
    rate: f64,
    last: Option<LossValue>,
    eval_result: Option<(f32, f64)>,
}

impl<'o> Run<'o> {
    /// Set-up: network, optimiser and state (resumed or fresh), the loss and data
    /// of that state, and the fixed test set.
    fn start(opts: &'o TrainOptions) -> Result<Self, TrainError> {
        let (net, adam, state) = match &opts.resume {
            Some(p) => resume(p, opts.steps)?,
            None => fresh(opts)?,
        };
        let r = net.cfg.resolution;
        let recipe = Recipe::of(&state, opts);
        let model = Arc::new(densebody_body::default_model().map_err(TrainError::BodyModel)?);
        let mapper = Arc::new(UvMapper::for_model(&model, r)?);
        let loss = build_loss(&model, &mapper, recipe.masks, recipe.tv_lambda)?
            .with_depth_weight(recipe.depth_weight)?;
        let input = InputEncoder::new(
            net.cfg.input,
            model.clone(),
            opts.pose_dir.as_deref(),
            state.seed,
        )?;
        if recipe.rgb_dropout > 0.0 && net.cfg.input != InputKind::RgbPose {
            return Err(TrainError::Options(format!(
                "RGB dropout needs a network that sees RGB and the pose evidence (input rgb+pose), this one sees {}",
                net.cfg.input.name()
            )));
        }
        let config = SynthConfig {
            resolution: r,
            map_resolution: r,
            // A pose-only network never sees the image: do not render it.
            render_image: net.cfg.input.uses_rgb(),
            ..SynthConfig::default()
        };
        let synth = Arc::new(Synthesizer::with_mapper(
            model.clone(),
            config,
            pose_sources(&model, recipe.procedural_only, &recipe.pose_corpus)?,
            mapper.clone(),
        )?);
        let monitor: Vec<Sample> = (0..opts.eval_samples as u64)
            .map(|i| synth.generate(MONITOR_SEED, Split::Test, i))
            .collect::<Result<_, _>>()?;
        let feed = Feed::open(
            &opts.data,
            &synth,
            &mapper,
            state.seed,
            state.next_sample,
            opts.workers,
        )?;
        let end = opts
            .stop_after
            .map_or(state.total_steps, |s| s.min(state.total_steps));
        Ok(Run {
            opts,
            ckpt: checkpoint_path(&opts.run_dir),
            log_path: opts.run_dir.join("train.jsonl"),
            end,
            start: Instant::now(),
            elapsed0: state.elapsed_s,
            start_step: state.step,
            last_ckpt: Instant::now(),
            batch: Vec::with_capacity(state.batch),
            net,
            adam,
            state,
            model,
            mapper,
            loss,
            input,
            rgb_dropout: recipe.rgb_dropout,
            monitor,
            feed,
            x: Tensor::default(),
            target: Vec::new(),
            grad: Tensor::default(),
            rate: 0.0,
            last: None,
            eval_result: None,
        })
    }

    /// One optimiser step on the next batch; logs and returns its line.
    fn step(&mut self) -> Result<LogLine, TrainError> {
        let t0 = Instant::now();
        self.batch.clear();
        for _ in 0..self.state.batch {
            self.batch.push(self.feed.next_sample()?);
        }
        fill_batch(&self.batch, &self.input, &mut self.x, &mut self.target)?;
        crate::input::blank_rgb(&mut self.x, &self.batch, self.rgb_dropout, self.state.seed);
        self.net.zero_grad();
        let y = self.net.forward_train(&self.x)?;
        self.grad.resize(y.n, y.h, y.w, y.c);
        let v = self
            .loss
            .evaluate(&y.data, &self.target, &mut self.grad.data);
        if !v.total.is_finite() {
            let saved = self.opts.run_dir.join("diverged.safetensors");
            save_checkpoint(&saved, &mut self.net, &self.adam, &self.state)?;
            return Err(TrainError::Diverged {
                step: self.state.step,
                loss: v.total,
                saved,
            });
        }
        self.net.backward(&self.grad)?;
        let lr = self.state.schedule.lr_at(self.state.step);
        self.adam.lr = lr;
        self.adam.step(&mut self.net.params_and_grads())?;
        self.state.step += 1;
        self.state.next_sample += self.state.batch as u64;
        let inst = self.state.batch as f64 / t0.elapsed().as_secs_f64().max(1e-9);
        self.rate = if self.rate == 0.0 {
            inst
        } else {
            0.9 * self.rate + 0.1 * inst
        };
        self.state.elapsed_s = self.elapsed0 + self.start.elapsed().as_secs_f64();
        let line = LogLine {
            kind: "step".into(),
            step: self.state.step,
            loss: v.total,
            l1: v.l1,
            tv: v.tv,
            lr,
            images_per_s: self.rate,
            elapsed_s: self.state.elapsed_s,
            map_error_mm: None,
        };
        append_log(&self.log_path, &line)?;
        self.last = Some(v);
        Ok(line)
    }

    /// Evaluates the fixed test set every `eval_every` steps and at the run's end,
    /// logging an "eval" line after the step's `line`.
    fn evaluate_if_due(&mut self, line: &LogLine) -> Result<(), TrainError> {
        let step = self.state.step;
        let due = (self.opts.eval_every > 0 && step.is_multiple_of(self.opts.eval_every))
            || step == self.state.total_steps;
        if !due || self.monitor.is_empty() {
            return Ok(());
        }
        let (el, em) = evaluate_set(
            &self.net,
            &self.input,
            &self.loss,
            &self.mapper,
            &self.monitor,
        )?;
        tracing::info!("step {step}: test loss {el:.5}, map error {em:.1} mm");
        append_log(
            &self.log_path,
            &LogLine {
                kind: "eval".into(),
                loss: el,
                l1: el,
                tv: 0.0,
                map_error_mm: Some(em),
                ..line.clone()
            },
        )?;
        self.eval_result = Some((el, em));
        Ok(())
    }

    /// Checkpoints every `checkpoint_steps`, after `checkpoint_secs` of wall time,
    /// and at the step this invocation stops at.
    fn checkpoint_if_due(&mut self) -> Result<(), TrainError> {
        let step = self.state.step;
        let by_steps = self
            .opts
            .checkpoint_steps
            .is_some_and(|k| k > 0 && step.is_multiple_of(k));
        if by_steps
            || self.last_ckpt.elapsed().as_secs_f64() >= self.opts.checkpoint_secs
            || step == self.end
        {
            save_checkpoint(&self.ckpt, &mut self.net, &self.adam, &self.state)?;
            self.last_ckpt = Instant::now();
        }
        Ok(())
    }

    /// Exports the weights if the run is complete, and sums it up.
    fn finish(self) -> Result<TrainSummary, TrainError> {
        let state = &self.state;
        let out = if state.step >= state.total_steps {
            let meta = weights_metadata(&self.mapper, &self.model, state);
            export_weights(&self.net, &self.opts.out, self.opts.half, &meta)?;
            Some(self.opts.out.clone())
        } else {
            None
        };
        let images = (state.step - self.start_step) * state.batch as u64;
        let secs = self.start.elapsed().as_secs_f64();
        Ok(TrainSummary {
            steps: state.step,
            images,
            elapsed_s: state.elapsed_s,
            images_per_s: images as f64 / secs.max(1e-9),
            final_loss: self.last.map_or(f32::NAN, |v| v.total),
            eval_loss: self.eval_result.map(|e| e.0),
            eval_map_error_mm: self.eval_result.map(|e| e.1),
            checkpoint: self.ckpt,
            out,
        })
    }
}

/// Network, optimiser and state of checkpoint `path`; `steps` may extend the run.
fn resume(path: &Path, steps: u64) -> Result<(DenseBodyNet, Adam, TrainState), TrainError> {
    require_file("checkpoint", path)?;
    let (net, adam, mut state) = load_checkpoint(path).map_err(|e| TrainError::input(path, e))?;
    state.total_steps = state.total_steps.max(steps);
    tracing::info!(
        "resuming {} at step {} (sample {})",
        path.display(),
        state.step,
        state.next_sample
    );
    Ok((net, adam, state))
}

/// A new run: the network from `init` or randomly initialised, a new optimiser,
/// and the recipe recorded in the state (what a resumed run reads back).
fn fresh(opts: &TrainOptions) -> Result<(DenseBodyNet, Adam, TrainState), TrainError> {
    let net = match &opts.init {
        Some(w) => {
            let net = DenseBodyNet::load(w).map_err(|e| TrainError::input(w, e))?;
            if net.cfg.resolution != opts.resolution {
                return Err(TrainError::input(
                    w,
                    format!(
                        "{}: weights are for resolution {}, the run uses resolution {}",
                        w.display(),
                        net.cfg.resolution,
                        opts.resolution
                    ),
                ));
            }
            tracing::info!("initialising from {}", w.display());
            let mut net = net;
            let want = opts.input.unwrap_or(net.cfg.input);
            if net.cfg.input != want {
                tracing::info!(
                    "input {} -> {}: new first-layer channels start at zero",
                    net.cfg.input.name(),
                    want.name()
                );
                net.set_input(want);
            }
            net
        }
        None => DenseBodyNet::new(
            NetConfig {
                resolution: opts.resolution,
                input: opts.input.unwrap_or_default(),
                ..Default::default()
            },
            opts.seed,
        )?,
    };
    let data = match &opts.data {
        DataSource::OnTheFly => "on-the-fly".to_string(),
        DataSource::Shards(d) => d.display().to_string(),
    };
    let recipe = serde_json::json!({
        "init": opts.init.as_ref().map(|p| p.display().to_string()),
        "tv_lambda": opts.tv_lambda,
        "joint_radius": opts.masks.joint_radius,
        "joint_boost": opts.masks.joint_boost,
        "data": data,
        "procedural_only": opts.procedural_only,
        "pose_corpus": opts.pose_corpus.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "resolution": opts.resolution,
        "input": net.cfg.input.name(),
        "rgb_dropout": opts.rgb_dropout,
        "depth_weight": opts.depth_weight,
    });
    let state = TrainState {
        step: 0,
        next_sample: 0,
        batch: opts.batch,
        seed: opts.seed,
        schedule: opts.schedule,
        total_steps: opts.steps,
        elapsed_s: 0.0,
        recipe,
    };
    Ok((net, Adam::new(opts.schedule.base_lr), state))
}

/// The loss and data settings of a run: from its recorded recipe, so a resumed run
/// keeps them; the options fill in what an older checkpoint lacks.
struct Recipe {
    tv_lambda: f32,
    masks: MaskOptions,
    procedural_only: bool,
    pose_corpus: Vec<PathBuf>,
    rgb_dropout: f32,
    depth_weight: f32,
}

impl Recipe {
    fn of(state: &TrainState, opts: &TrainOptions) -> Recipe {
        let r = &state.recipe;
        let f32_or = |key: &str, default: f32| r[key].as_f64().map_or(default, |v| v as f32);
        Recipe {
            tv_lambda: f32_or("tv_lambda", opts.tv_lambda),
            masks: MaskOptions {
                joint_radius: f32_or("joint_radius", opts.masks.joint_radius),
                joint_boost: f32_or("joint_boost", opts.masks.joint_boost),
            },
            procedural_only: r["procedural_only"]
                .as_bool()
                .unwrap_or(opts.procedural_only),
            // Checkpoints from before the option drew no corpus.
            pose_corpus: match r["pose_corpus"].as_array() {
                Some(a) => a
                    .iter()
                    .filter_map(|v| v.as_str().map(PathBuf::from))
                    .collect(),
                None if r.is_object() => Vec::new(),
                None => opts.pose_corpus.clone(),
            },
            // A fresh run records it; checkpoints from before the option had none.
            rgb_dropout: f32_or("rgb_dropout", 0.0),
            depth_weight: f32_or("depth_weight", 1.0),
        }
    }
}

fn append_log(path: &Path, line: &LogLine) -> Result<(), TrainError> {
    let write = || -> std::io::Result<()> {
        let mut text = serde_json::to_string(line)?;
        text.push('\n');
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?
            .write_all(text.as_bytes())
    };
    write().map_err(|error| TrainError::Write {
        path: path.to_path_buf(),
        error,
    })
}
