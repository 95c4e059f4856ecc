//! What `densebody eval` reports (its JSON, docs/evaluation.md): the whole
//! report, each stage's metrics, the detection statistics, one sample's row.

use std::collections::BTreeMap;

use crate::eval_pipeline::PckSum;
use crate::metrics::{MeanMetrics, Metrics};

/// Vertices and joints regressed from the re-sampled map are compared with the
/// ground truth; the same after fitting the body model to those vertices. The JSON
/// of `densebody eval --json` (docs/evaluation.md). The top-level metrics are the
/// network's ("network alone"); `fitted` and `guided` are the later stages. 3D
/// metrics are over the samples with a detection (`n`); PCK over all samples
/// (`pck_2d_*`, a sample without a detection is all misses) and over those with one
/// (`pck_2d_*_detected`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct EvalReport {
    /// Samples the 3D metrics are over: those with a detection (all samples with
    /// the pose model off).
    pub n: usize,
    /// Samples evaluated.
    pub n_samples: usize,
    /// "pipeline": crops from the pose model's person; "own_crop": each sample's
    /// own crop (`--no-pose-model`).
    pub mode: String,
    pub weights: String,
    pub data: String,
    pub resolution: usize,
    pub uv_layout: String,
    /// Network passes averaged per image (1: none; 2: with the mirror image).
    pub test_time_views: usize,
    pub surface_error_mm: f64,
    pub mpjpe_mm: f64,
    pub pa_mpjpe_mm: f64,
    /// Share of all samples' ground-truth 2D joints (`joints_2d`, sample pixels)
    /// within 0.05 / 0.1 of the body height of the network's projected joints.
    pub pck_2d_05: f64,
    pub pck_2d_10: f64,
    /// The same over the samples with a detection only.
    pub pck_2d_05_detected: f64,
    pub pck_2d_10_detected: f64,
    /// Mean body height of the PCK thresholds: the larger side of the ground-truth
    /// projected body's box, pixels.
    pub pck_body_height_px: f64,
    /// After fitting the body model to the network's vertices (dense only).
    pub fitted: Option<Stage>,
    /// After the keypoint-guided fit (dense vertices + the pose model's 2D and
    /// world landmarks, `densebody_fit::fit_guided`); None when not run, see
    /// `guided_fit`.
    pub guided: Option<Stage>,
    /// Whether and how the guided fit ran (or why not).
    pub guided_fit: String,
    /// Detection statistics of the whole-pipeline mode (None: own crops).
    pub pipeline: Option<PipelineStats>,
    /// Floors of the protocol itself: the ground-truth map re-sampled (surface), the
    /// joint regressor on the true vertices (MPJPE).
    pub floor: Metrics,
    /// Network metrics per pose source ("procedural", "clip:NAME"): motion clips
    /// of the test split are held out, so this shows how far poses generalise.
    pub by_pose_source: BTreeMap<String, (usize, Metrics)>,
    /// Body orientation of the network's joints against the truth (a diagnostic).
    pub facing: Facing,
    /// The network's pelvis-relative joint error per camera axis (x right, y down,
    /// z depth), mean absolute, mm: image-plane versus depth error.
    pub joint_axis_error_mm: [f64; 3],
    /// Wall time per stage, seconds: "pose" (person detector + landmarks),
    /// "network", "fit", "guided_fit".
    pub stage_seconds: BTreeMap<String, f64>,
    pub seconds: f64,
    /// Per sample, when [`crate::EvalOptions::per_sample`] asks for it (not in the JSON).
    #[serde(skip)]
    pub per_sample: Vec<SampleRow>,
}

/// One sample's numbers (the `--per-sample` diagnostic).
#[derive(Debug, Clone, serde::Serialize)]
pub struct SampleRow {
    pub index: u64,
    pub pose_source: String,
    /// Whether there was a prediction (always with the pose model off).
    pub detected: bool,
    /// The network crop, sample pixels (x, y, w, h).
    pub crop: Option<[f32; 4]>,
    pub body_height_px: f64,
    pub joints: usize,
    pub network: Option<SampleStage>,
    pub fitted: Option<SampleStage>,
    pub guided: Option<SampleStage>,
}

/// One stage on one sample: the 3D metrics and the joints within the PCK
/// thresholds (0.05 h, 0.1 h).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct SampleStage {
    #[serde(flatten)]
    pub metrics: Metrics,
    pub pck_hits: [u64; 2],
}

/// The metrics of one stage after the network.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Stage {
    /// Mean over the samples the stage produced a body for (`n`).
    #[serde(flatten)]
    pub metrics: Metrics,
    pub n: usize,
    /// Samples with a detection where the stage failed (left out of the 3D
    /// metrics, all misses in PCK).
    pub failed: usize,
    pub pck_2d_05: f64,
    pub pck_2d_10: f64,
    pub pck_2d_05_detected: f64,
    pub pck_2d_10_detected: f64,
}

impl Stage {
    pub(crate) fn of(m: &MeanMetrics, failed: usize, pck: &PckSum, all_joints: u64) -> Stage {
        let [a, b] = pck.rates(all_joints);
        Stage {
            metrics: mean_or_nan(m),
            n: m.n,
            failed,
            pck_2d_05: a.0,
            pck_2d_10: b.0,
            pck_2d_05_detected: a.1,
            pck_2d_10_detected: b.1,
        }
    }
}

/// The mean, NaN (null in the JSON) over no samples at all.
pub(crate) fn mean_or_nan(m: &MeanMetrics) -> Metrics {
    if m.n == 0 {
        Metrics {
            surface_error_mm: f64::NAN,
            mpjpe_mm: f64::NAN,
            pa_mpjpe_mm: f64::NAN,
        }
    } else {
        m.mean()
    }
}

/// How the pose model did on the test renders.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PipelineStats {
    /// Samples where the pose model found a person.
    pub detected: usize,
    pub samples: usize,
    /// `detected / samples`.
    pub detection_rate: f64,
    /// Samples where it found more than one person (the largest is taken).
    pub several_people: usize,
    /// Mean side of the detected crop over the side of the sample's own crop.
    pub crop_side_ratio: f64,
    /// Mean distance between the detected crop's centre and the sample's own
    /// crop's, as a fraction of the sample's side.
    pub crop_centre_offset: f64,
    /// What the metrics are over.
    pub note: String,
}

/// How often the network confuses front and back (`facing_error_deg` over 90).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Facing {
    pub median_error_deg: f64,
    pub flipped_fraction: f64,
    pub n: usize,
}

impl Facing {
    pub(crate) fn of(mut errors: Vec<f64>) -> Facing {
        errors.sort_by(|a, b| a.total_cmp(b));
        let n = errors.len();
        Facing {
            median_error_deg: errors.get(n / 2).copied().unwrap_or(f64::NAN),
            flipped_fraction: errors.iter().filter(|&&e| e > 90.0).count() as f64 / n.max(1) as f64,
            n,
        }
    }
}
