//! The evaluation loop behind `densebody eval` (docs/evaluation.md). By default the
//! whole pipeline: the pose model finds the person on each test render, the network
//! runs on the crop around them (flip-averaged unless told otherwise), the map goes
//! through the detected crop's frame to re-sampled vertices and regressed joints ->
//! metrics against the re-posed ground truth (3D and 2D), also after a dense body
//! fit and a keypoint-guided fit, plus the protocol's own floor. With the pose model
//! off, the network sees each sample's own crop (the comparison path).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use densebody_body::BodyModel;
use densebody_fit::{
    fit_guided, fit_vertices_prepared, FitModel, FitOptions, GuidedOptions, LandmarkRegressor,
    PosePrior,
};
use densebody_pipeline::flip;
use densebody_pipeline::{
    guided_options, GuidedEvidence, PoseModelChoice, GUIDED_DENSE_WEIGHT, GUIDED_LANDMARK_WEIGHT,
    POSE_PRIOR_FILE, REGRESSOR_FILE as LANDMARK_REGRESSOR_FILE,
};
use densebody_synth::{sample_crop_frame, Sample, ShardReader};
use densebody_uvmap::{CropFrame, UvMapper};

use crate::data::require_file;
use crate::eval_net::{load_weights, predict};
use crate::eval_pipeline::{box_side, detected_frame, pose_dir, project, PckSum, PoseStage};
pub use crate::eval_pipeline::{EvidenceOracle, Occlusion};
use crate::eval_report::mean_or_nan;
pub use crate::eval_report::{EvalReport, Facing, PipelineStats, SampleRow, SampleStage, Stage};
use crate::input::InputEncoder;
use crate::metrics::{
    axis_errors_mm, facing_error_deg, ground_truth, map_vertices, mean_distance, metrics,
    translate, JointRegressor, MeanMetrics,
};
use crate::TrainError;

/// What to evaluate, on what.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Exported weights or a training checkpoint.
    pub weights: PathBuf,
    /// A test dataset written by `densebody synth --split test`.
    pub data: PathBuf,
    /// Evaluate only the first N samples.
    pub limit: Option<u64>,
    /// Also fit the body model to the predicted vertices ("fitted" metrics).
    pub fit: bool,
    /// Average each image's map with its mirror image's (test-time flip averaging).
    pub flip_test: bool,
    /// Diagnostic: normalise with the batch's own statistics (training-mode batch
    /// norm, batches of 16) instead of the running statistics. Own crops only.
    pub bn_batch_stats: bool,
    /// The person detector and landmark model that frame each render's crop, as
    /// `reconstruct` does (the default); `Off`: the network sees each sample's own
    /// crop (the evaluation before the pose model, for comparison).
    pub pose: PoseModelChoice,
    /// The landmark regressor of the keypoint-guided fit (None: the pose model's
    /// folder's `landmark_regressor.safetensors` if there is one; otherwise that
    /// stage is skipped and the report says so).
    pub landmark_regressor: Option<PathBuf>,
    /// Diagnostic: ground truth in place of parts of the guided fit's evidence.
    pub oracle: EvidenceOracle,
    /// Diagnostic: keep every sample's numbers ([`EvalReport::per_sample`]).
    pub per_sample: bool,
    /// Diagnostic: part of every render covered or cut off (pipeline mode).
    pub occlusion: Option<Occlusion>,
}

impl EvalOptions {
    /// The options of `densebody eval` with its defaults (flip averaging, the fit,
    /// the pose model from the default search).
    pub fn new(weights: PathBuf, data: PathBuf) -> EvalOptions {
        EvalOptions {
            weights,
            data,
            limit: None,
            fit: true,
            flip_test: true,
            bn_batch_stats: false,
            pose: PoseModelChoice::Default,
            landmark_regressor: None,
            oracle: EvidenceOracle::default(),
            per_sample: false,
            occlusion: None,
        }
    }
}

/// Progress hook: samples done, samples in all.
pub type EvalProgress<'a> = &'a mut dyn FnMut(u64, u64);

/// Batch-statistics mode needs a training-sized batch to mean anything.
const BN_BATCH: u64 = 16;

/// Seed of the evidence drawn for a conditioned network on the samples' own crops.
const EVAL_EVIDENCE_SEED: u64 = 23;

/// Evaluates `opts.weights` on `opts.data`; `progress` sees every sample.
pub fn evaluate(opts: &EvalOptions, progress: EvalProgress<'_>) -> Result<EvalReport, TrainError> {
    let t0 = Instant::now();
    let (mut net, meta) = load_weights(&opts.weights)?;
    let r = net.cfg.resolution;
    let model = densebody_body::default_model().map_err(TrainError::BodyModel)?;
    let mapper = UvMapper::for_model(&model, r)?;
    if let Some(l) = meta.get("uv_layout") {
        if l != mapper.layout_id() {
            return Err(TrainError::input(
                &opts.weights,
                format!(
                    "weights {} are for UV layout {l}, the body model's is {}",
                    opts.weights.display(),
                    mapper.layout_id()
                ),
            ));
        }
    }
    let data = &opts.data;
    let mut reader = ShardReader::open(data).map_err(|e| TrainError::input(data, e))?;
    if reader.index().uv_layout != mapper.layout_id() {
        return Err(TrainError::input(
            data,
            format!(
                "{}: UV layout {}, expected {}",
                data.display(),
                reader.index().uv_layout,
                mapper.layout_id()
            ),
        ));
    }
    let n = opts.limit.map_or(reader.len(), |l| l.min(reader.len()));
    if n == 0 {
        return Err(TrainError::input(
            data,
            format!("{}: no samples to evaluate", data.display()),
        ));
    }
    let views = flip::views(opts.flip_test, &mapper);
    let pipeline_mode = opts.pose != PoseModelChoice::Off;
    if opts.occlusion.is_some() && !pipeline_mode {
        return Err(TrainError::Options(
            "occluded renders need the pose model (the whole pipeline)".into(),
        ));
    }
    // On the samples' own crops a conditioned network gets evidence drawn from the
    // ground truth through the noise model, as in training (fixed seed); in pipeline
    // mode it gets the pose model's.
    let encoder = if pipeline_mode {
        InputEncoder::rgb()
    } else {
        InputEncoder::new(
            net.cfg.input,
            Arc::new(model.clone()),
            pose_dir(&opts.pose).as_deref(),
            EVAL_EVIDENCE_SEED,
        )?
    };
    if pipeline_mode && opts.bn_batch_stats {
        return Err(TrainError::Options(
            "batch-statistics mode runs on the samples' own crops: add --no-pose-model".into(),
        ));
    }
    let fit = opts.fit.then(|| FitModel::new(&model)).transpose()?;
    let (guided, guided_note) = guided_stage(opts, fit.as_ref())?;
    let stage = if pipeline_mode {
        let ckpt = meta.contains_key("train_state").then_some(&net);
        Some(PoseStage::load(
            &model,
            &opts.weights,
            ckpt,
            opts.flip_test,
            &opts.pose,
            opts.occlusion,
        )?)
    } else {
        None
    };
    let scorer = Scorer {
        regressor: JointRegressor::fit(&model, 200, 128, 1)?,
        fit,
        guided,
        oracle: opts.oracle,
        model: &model,
        mapper: &mapper,
        data,
    };
    let mut totals = Totals {
        keep_rows: opts.per_sample,
        ..Totals::default()
    };
    let mut pstats = PipelineSums::default();
    if let Some(stage) = &stage {
        for i in 0..n {
            let s = reader.get(i).map_err(|e| TrainError::input(data, e))?;
            let name = data.join(format!("sample {i}"));
            match stage.run(&s, &name)? {
                Ok(d) => {
                    *totals.seconds.entry("pose").or_default() += d.pose_s;
                    *totals.seconds.entry("network").or_default() += d.network_s;
                    pstats.add(&s, &d);
                    let frame = detected_frame(&s, d.crop)?;
                    let pred = Prediction {
                        map: &d.map,
                        frame,
                        guided: Some(&d.guided),
                    };
                    scorer.score(i, &s, Some(pred), &mut totals)?;
                }
                Err(pose_s) => {
                    *totals.seconds.entry("pose").or_default() += pose_s;
                    scorer.score(i, &s, None, &mut totals)?;
                }
            }
            progress(i + 1, n);
        }
    } else {
        let chunk = if opts.bn_batch_stats { BN_BATCH } else { 1 };
        let mut i = 0;
        while i < n {
            let k = chunk.min(n - i);
            let samples = (i..i + k)
                .map(|j| reader.get(j))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| TrainError::input(data, e))?;
            let t = Instant::now();
            let maps = predict(
                &mut net,
                &encoder,
                &mapper,
                &views,
                &samples,
                opts.bn_batch_stats,
            )?;
            *totals.seconds.entry("network").or_default() += t.elapsed().as_secs_f64();
            for (s, map) in samples.iter().zip(&maps) {
                let frame = sample_crop_frame(&s.meta.camera, s.meta.root_depth)?;
                let pred = Prediction {
                    map,
                    frame,
                    guided: None,
                };
                scorer.score(i, s, Some(pred), &mut totals)?;
                i += 1;
                progress(i, n);
            }
        }
    }
    let d = mean_or_nan(&totals.direct);
    let all = totals.all_joints;
    let [p05, p10] = totals.pck_direct.rates(all);
    Ok(EvalReport {
        n: totals.direct.n,
        n_samples: totals.samples,
        mode: if pipeline_mode {
            "pipeline"
        } else {
            "own_crop"
        }
        .into(),
        weights: opts.weights.display().to_string(),
        data: data.display().to_string(),
        resolution: r,
        uv_layout: mapper.layout_id().to_string(),
        test_time_views: views.len(),
        surface_error_mm: d.surface_error_mm,
        mpjpe_mm: d.mpjpe_mm,
        pa_mpjpe_mm: d.pa_mpjpe_mm,
        pck_2d_05: p05.0,
        pck_2d_10: p10.0,
        pck_2d_05_detected: p05.1,
        pck_2d_10_detected: p10.1,
        pck_body_height_px: totals.height_sum / totals.samples.max(1) as f64,
        fitted: scorer
            .fit
            .is_some()
            .then(|| Stage::of(&totals.fitted, totals.fit_failed, &totals.pck_fitted, all)),
        guided: scorer.guided.is_some().then(|| {
            Stage::of(
                &totals.guided,
                totals.guided_failed,
                &totals.pck_guided,
                all,
            )
        }),
        guided_fit: match &scorer.guided {
            Some(_) => format!(
                "{guided_note}; the left/right-swapped labelling won in {} of {} fits",
                totals.guided_mirrored, totals.guided.n
            ),
            None => guided_note,
        },
        pipeline: stage.is_some().then(|| {
            let mut r = pstats.report(totals.samples);
            if let Some(o) = opts.occlusion {
                r.note = format!("DIAGNOSTIC, renders occluded ({o:?}); {}", r.note);
            }
            r
        }),
        by_pose_source: totals
            .by_source
            .iter()
            .map(|(k, m)| (k.clone(), (m.n, m.mean())))
            .collect(),
        floor: totals.floor.mean(),
        facing: Facing::of(totals.facing),
        joint_axis_error_mm: totals.axis_sum.map(|v| v / totals.direct.n.max(1) as f64),
        stage_seconds: totals
            .seconds
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect(),
        seconds: t0.elapsed().as_secs_f64(),
        per_sample: totals.rows,
    })
}

/// The guided fit's regressor and options, or why that stage does not run: the
/// pipeline's keypoint fit (its dense and landmark weights, the pose prior from the
/// pose model's folder when it is there).
fn guided_stage(
    opts: &EvalOptions,
    fit: Option<&FitModel<'_>>,
) -> Result<(Option<(LandmarkRegressor, GuidedOptions)>, String), TrainError> {
    let Some(fm) = fit else {
        return Ok((None, "not run (--no-fit)".into()));
    };
    if opts.pose == PoseModelChoice::Off {
        return Ok((
            None,
            "not run: it needs the pose model's landmarks (--no-pose-model)".into(),
        ));
    }
    let dir = pose_dir(&opts.pose);
    let path = match opts.landmark_regressor.as_deref() {
        Some(p) => {
            require_file("landmark regressor", p)?;
            p.to_path_buf()
        }
        None => match dir.as_ref().map(|d| d.join(LANDMARK_REGRESSOR_FILE)) {
            Some(p) if p.is_file() => p,
            _ => {
                let dir = dir.as_ref().map_or_else(
                    || "the pose model's folder".into(),
                    |d| d.display().to_string(),
                );
                return Ok((
                    None,
                    format!(
                        "not run: no {LANDMARK_REGRESSOR_FILE} in {dir} (make one with `densebody landmarks learn`, or pass --landmark-regressor FILE)"
                    ),
                ));
            }
        },
    };
    let reg =
        LandmarkRegressor::load(&path, fm.model()).map_err(|e| TrainError::input(&path, e))?;
    let prior = match dir.map(|d| d.join(POSE_PRIOR_FILE)) {
        Some(p) if p.is_file() => Some((
            Arc::new(PosePrior::load(&p, fm).map_err(|e| TrainError::input(&p, e))?),
            p,
        )),
        _ => None,
    };
    let note = format!(
        "ran: fit_guided as reconstruct runs it (dense weight {GUIDED_DENSE_WEIGHT}, landmark weight {GUIDED_LANDMARK_WEIGHT}), landmark regressor {} ({}), {}",
        path.display(),
        reg.source(),
        prior.as_ref().map_or_else(
            || "no pose prior".to_string(),
            |(_, p)| format!("pose prior {}", p.display())
        )
    );
    let note = if opts.oracle.any() {
        format!(
            "{note}; DIAGNOSTIC, ground truth in place of the evidence: {:?}",
            opts.oracle
        )
    } else {
        note
    };
    let gopts = guided_options(prior.map(|(p, _)| p));
    Ok((Some((reg, gopts)), note))
}

/// One prediction to score: the network's map and the crop frame it is in.
struct Prediction<'a> {
    map: &'a [f32],
    frame: CropFrame,
    /// The guided fit's inputs as `reconstruct` makes them: the pose model's
    /// landmarks in that crop's map frame and the dense confidences (pipeline mode).
    guided: Option<&'a GuidedEvidence>,
}

/// Running sums of the report.
#[derive(Default)]
struct Totals {
    samples: usize,
    direct: MeanMetrics,
    fitted: MeanMetrics,
    guided: MeanMetrics,
    fit_failed: usize,
    guided_failed: usize,
    guided_mirrored: usize,
    floor: MeanMetrics,
    by_source: BTreeMap<String, MeanMetrics>,
    facing: Vec<f64>,
    axis_sum: [f64; 3],
    /// Ground-truth joints of all samples (the PCK denominator "over all").
    all_joints: u64,
    height_sum: f64,
    pck_direct: PckSum,
    pck_fitted: PckSum,
    pck_guided: PckSum,
    seconds: BTreeMap<&'static str, f64>,
    /// Per-sample rows (kept when asked for).
    keep_rows: bool,
    rows: Vec<SampleRow>,
}

/// Running sums of the detection statistics.
#[derive(Default)]
struct PipelineSums {
    detected: usize,
    several: usize,
    side_ratio: f64,
    centre_offset: f64,
}

impl PipelineSums {
    fn add(&mut self, s: &Sample, d: &crate::eval_pipeline::Detected) {
        let side = s.resolution as f64;
        self.detected += 1;
        self.several += usize::from(d.people > 1);
        self.side_ratio += d.crop.w / side;
        let (cx, cy) = (d.crop.x + d.crop.w / 2.0, d.crop.y + d.crop.h / 2.0);
        self.centre_offset += (cx - side / 2.0).hypot(cy - side / 2.0) / side;
    }

    fn report(&self, samples: usize) -> PipelineStats {
        let per = |v: f64| v / self.detected.max(1) as f64;
        PipelineStats {
            detected: self.detected,
            samples,
            detection_rate: self.detected as f64 / samples.max(1) as f64,
            several_people: self.several,
            crop_side_ratio: per(self.side_ratio),
            crop_centre_offset: per(self.centre_offset),
            note: "3D metrics (surface_error_mm, mpjpe_mm, pa_mpjpe_mm, facing, axes, per pose source) are over the samples with a detection; samples without one are skipped there and count as misses in pck_2d_* (over all samples), not in pck_2d_*_detected; floor is over all samples".into(),
        }
    }
}

/// What scoring one prediction needs.
struct Scorer<'a> {
    model: &'a BodyModel,
    mapper: &'a UvMapper,
    regressor: JointRegressor,
    fit: Option<FitModel<'a>>,
    guided: Option<(LandmarkRegressor, GuidedOptions)>,
    oracle: EvidenceOracle,
    /// The dataset, for messages.
    data: &'a Path,
}

impl Scorer<'_> {
    /// Scores the prediction `pred` of sample `s` (number `i`; None: the pose model
    /// found nobody) into `t`.
    fn score(
        &self,
        i: u64,
        s: &Sample,
        pred: Option<Prediction<'_>>,
        t: &mut Totals,
    ) -> Result<(), TrainError> {
        let bad = |m: String| TrainError::input(self.data, format!("{} {m}", self.data.display()));
        let (gt_v, gt_j) = ground_truth(self.model, s).map_err(|e| bad(e.to_string()))?;
        // The re-posed truth may differ from the stored joints by a constant offset only.
        let stored = match s.meta.joints_3d.first() {
            Some(&j0) => translate(&s.meta.joints_3d, j0, gt_j[0]),
            None => Vec::new(),
        };
        let drift = mean_distance(&stored, &gt_j) * 1000.0;
        if stored.len() != gt_j.len() || drift > 1.0 {
            return Err(bad(format!(
                "sample {i}: re-posed ground truth joints differ from the stored ones by {drift:.1} mm"
            )));
        }
        t.samples += 1;
        // A map of another resolution than the network's cannot be re-sampled here.
        let floor_v = match map_vertices(self.mapper, &s.map, s) {
            Ok(v) if s.map_resolution == self.mapper.resolution() => v,
            _ => gt_v.clone(),
        };
        let mut f = metrics(&floor_v, &self.regressor.apply(&gt_v), &gt_v, &gt_j);
        f.surface_error_mm = mean_distance(&floor_v, &gt_v) * 1000.0;
        t.floor.add(f);
        // 2D truth: the stored joints in sample pixels; the body height from the
        // projected vertices (root translation restored from the stored pelvis).
        let truth_2d = &s.meta.joints_2d;
        let h = match s.meta.joints_3d.first() {
            Some(&j0) => box_side(&project(s, &translate(&gt_v, gt_j[0], j0))),
            None => 0.0,
        };
        t.all_joints += truth_2d.len() as u64;
        t.height_sum += h;
        let mut row = SampleRow {
            index: s.meta.index,
            pose_source: s.meta.pose_source.clone(),
            detected: pred.is_some(),
            crop: pred.as_ref().map(|p| p.frame.crop.to_f32()),
            body_height_px: h,
            joints: truth_2d.len(),
            network: None,
            fitted: None,
            guided: None,
        };
        if let Some(p) = &pred {
            self.score_stages(s, p, (&gt_v, &gt_j), h, t, &mut row)?;
        }
        if t.keep_rows {
            t.rows.push(row);
        }
        Ok(())
    }

    /// The network's and the fits' metrics of a prediction `p` of sample `s`
    /// against the truth `gt` (vertices, joints) with body height `h`.
    fn score_stages(
        &self,
        s: &Sample,
        p: &Prediction<'_>,
        (gt_v, gt_j): (&[[f32; 3]], &[[f32; 3]]),
        h: f64,
        t: &mut Totals,
        row: &mut SampleRow,
    ) -> Result<(), TrainError> {
        let i = s.meta.index;
        let truth_2d = &s.meta.joints_2d;
        let map_v = self.mapper.resample(p.map)?;
        let pred_v = p.frame.points_from_map(&map_v);
        let pred_j = self.regressor.apply(&pred_v);
        let m = metrics(&pred_v, &pred_j, gt_v, gt_j);
        t.direct.add(m);
        let pck_hits = t.pck_direct.add(Some(&project(s, &pred_j)), truth_2d, h);
        row.network = Some(SampleStage {
            metrics: m,
            pck_hits,
        });
        t.facing.extend(facing_error_deg(&pred_j, gt_j));
        let ax = axis_errors_mm(&pred_j, gt_j);
        for (sum, e) in t.axis_sum.iter_mut().zip(ax) {
            *sum += e;
        }
        let source = s.meta.pose_source.split('#').next().unwrap_or("");
        t.by_source.entry(source.to_string()).or_default().add(m);
        let Some(fm) = &self.fit else {
            return Ok(());
        };
        let t_fit = Instant::now();
        match fit_vertices_prepared(fm, &pred_v, None, &FitOptions::default()) {
            Ok(fit) => {
                let m = metrics(&fit.vertices_input, &fit.smpl24_input, gt_v, gt_j);
                t.fitted.add(m);
                let pck_hits = t
                    .pck_fitted
                    .add(Some(&project(s, &fit.smpl24_input)), truth_2d, h);
                row.fitted = Some(SampleStage {
                    metrics: m,
                    pck_hits,
                });
            }
            Err(e) => {
                tracing::warn!("sample {i}: fit failed: {e}");
                t.fit_failed += 1;
                t.pck_fitted.add(None, truth_2d, h);
            }
        }
        *t.seconds.entry("fit").or_default() += t_fit.elapsed().as_secs_f64();
        let (Some((reg, gopts)), Some(ev)) = (&self.guided, p.guided) else {
            return Ok(());
        };
        // The guided fit works in the map frame (2D landmarks constrain x, y there),
        // its result leaves it through the crop frame like the network's vertices.
        let t_guided = Instant::now();
        let kp = self.oracle.apply(&ev.keypoints, reg, &p.frame, gt_v)?;
        let dense = (!self.oracle.no_dense).then_some((&map_v[..], ev.dense_confidence.as_deref()));
        match fit_guided(fm, reg, dense, &kp, gopts) {
            Ok(g) => {
                let v = p.frame.points_from_map(&g.fit.vertices_input);
                let j = p.frame.points_from_map(&g.fit.smpl24_input);
                let m = metrics(&v, &j, gt_v, gt_j);
                t.guided.add(m);
                let pck_hits = t.pck_guided.add(Some(&project(s, &j)), truth_2d, h);
                row.guided = Some(SampleStage {
                    metrics: m,
                    pck_hits,
                });
                t.guided_mirrored += usize::from(g.mirrored);
            }
            Err(e) => {
                tracing::warn!("sample {i}: guided fit failed: {e}");
                t.guided_failed += 1;
                t.pck_guided.add(None, truth_2d, h);
            }
        }
        *t.seconds.entry("guided_fit").or_default() += t_guided.elapsed().as_secs_f64();
        Ok(())
    }
}
