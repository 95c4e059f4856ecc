//! The keypoint-guided fit's inputs (the pose model's keypoints, dense targets),
//! options and result (see the `guided` module for how the weights combine).

use crate::pose_prior::PosePrior;
use crate::{FitOptions, FitResult};
use std::sync::Arc;

/// Dense targets: one per model vertex (input frame), with optional confidences.
pub type DenseTargets<'a> = (&'a [[f32; 3]], Option<&'a [f32]>);

/// The pose model's output for one person.
#[derive(Debug, Clone, Default)]
pub struct Keypoints {
    /// 33 landmarks, map frame x, y (BlazePose order).
    pub points_2d: Vec<[f32; 2]>,
    /// 33 confidences in [0, 1] (0 = unseen: its point and world point may be NaN).
    pub confidence: Vec<f32>,
    /// 33 "world" landmarks (metres, hip-centred, camera axes: x right, y down, z
    /// away), if any. Weak (PA-MPJPE ~116 mm) and without body-size information:
    /// used root-relative with a fitted scale, low-weighted.
    pub world: Option<Vec<[f32; 3]>>,
    /// 33 factors on the world term, per landmark (None: all 1). Where nothing else
    /// shows a limb's depth (a limb outside the photo, left out of the dense term)
    /// its world landmarks can count for more. A landmark with a gain above 1 is
    /// world-led: its limb starts turned to the world landmarks, and its target is
    /// its segment's world direction at the model's bone length.
    pub world_gain: Option<Vec<f32>>,
}

/// Options of [`crate::fit_guided`]. See the module docs for how the weights combine.
#[derive(Debug, Clone)]
pub struct GuidedOptions {
    /// Solver options (robust loss, iterations, subsets, shapes, fixed scale or
    /// rotation, shape prior, weak L2 pose prior, joint limits, tolerance).
    pub fit: FitOptions,
    /// Weight of the dense term (0: landmarks and priors only).
    pub dense_weight: f32,
    /// Weight of the 2D landmark term.
    pub landmark_weight: f32,
    /// Weight of the world-landmark term.
    pub world_weight: f32,
    /// The Gaussian-mixture pose prior (None: only `fit.pose_prior`'s weak L2 prior).
    pub pose_prior: Option<Arc<PosePrior>>,
    /// Weight of the mixture's energy (metres^2 of mean data cost per unit).
    pub prior_weight: f32,
    /// Landmarks with a lower confidence count as unseen.
    pub min_confidence: f32,
    /// Also fit the left/right-swapped labelling; keep the lower cost. Only where
    /// something can tell the two apart: dense targets or world landmarks (2D alone
    /// is mirror-ambiguous, and the pick would be a coin toss).
    pub mirrored_hypothesis: bool,
    /// Undo left/right swaps of single limb pairs that break the bone lengths
    /// (before fitting; see `guided_init::Obs::repair_swaps`).
    pub repair_swaps: bool,
    /// Rounds of world-target updates (landmarks only; each round a solve).
    pub world_rounds: usize,
    /// Robust scale of the final cost that compares hypotheses, metres.
    pub compare_scale_m: f32,
    /// Weight of the world term in that cost (in place of `world_weight`).
    pub compare_world_weight: f32,
    /// The mirrored labelling wins only with a cost below this fraction of the given
    /// labelling's (measured on synthetic scenes: exact flips 0.02-0.17, noisy
    /// scenes of either kind 0.5-1.0).
    pub mirror_margin: f32,
    /// Smallest robust scale of the solve, metres (33 landmarks are few: a small
    /// scale lets a bounded loss give up whole limbs in a local minimum).
    pub min_robust_scale_m: f32,
}

impl Default for GuidedOptions {
    fn default() -> Self {
        GuidedOptions {
            fit: FitOptions {
                // Landmarks alone say little about the shape: keep it near the mean.
                beta_prior: 1e-5,
                ..FitOptions::default()
            },
            dense_weight: 1.0,
            landmark_weight: 0.5,
            // 2D error ~2 % of the height (~35 mm) against ~116 mm for the world
            // landmarks: inverse variances ~10:1.
            world_weight: 0.05,
            pose_prior: None,
            prior_weight: 1e-6,
            min_confidence: 0.05,
            mirrored_hypothesis: true,
            repair_swaps: true,
            world_rounds: 4,
            compare_scale_m: 0.1,
            compare_world_weight: 0.5,
            mirror_margin: 0.5,
            min_robust_scale_m: 0.06,
        }
    }
}

/// What [`crate::fit_guided`] produced.
#[derive(Debug, Clone)]
pub struct GuidedFit {
    /// The fit. Without dense vertices `residual_mm` / `residual_median_mm` are the
    /// confidence-weighted mean / median 2D landmark error (model millimetres).
    pub fit: FitResult,
    /// Whether the left/right-swapped labelling won.
    pub mirrored: bool,
    /// Final cost of the winner (fixed robust scale `compare_scale_m`).
    pub cost: f64,
    /// The other labelling's cost (None: not evaluated). With dense vertices it is
    /// evaluated at the winner's state, not fitted on its own.
    pub other_cost: Option<f64>,
    /// The regressed landmarks of the fit, input frame.
    pub landmarks_input: Vec<[f32; 3]>,
    /// Median 2D distance of the seen landmarks (winning labelling), input units.
    pub reprojection_median: f32,
    /// Per landmark, the 2D distance of the fitted landmark from the observed one
    /// (winning labelling, input units); None where unseen.
    pub reprojection: Vec<Option<f32>>,
    /// Input units per world-landmark metre (None without world landmarks).
    pub world_scale: Option<f32>,
    /// The mixture component in force at the end (None without a mixture prior).
    pub prior_component: Option<usize>,
}
