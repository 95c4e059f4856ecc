//! What one reconstruction produced besides its files: the person it is of, the
//! fit's agreement with the evidence, warnings and the time of each stage.

use densebody_photo::CropBox;

/// The person a reconstruction is of, as the pose model saw them.
#[derive(Debug, Clone)]
pub struct PersonInfo {
    /// Index from the left among the people found.
    pub index: usize,
    /// How many people were found.
    pub count: usize,
    /// The person's box.
    pub body_box: crate::PersonBox,
    /// The 33 landmarks (photo pixels, visibility), BlazePose order.
    pub landmarks: Vec<densebody_pose::Landmark>,
    /// Whether each landmark was seen (visible and inside the photo, not crowded out).
    pub seen: [bool; densebody_pose::NUM_LANDMARKS],
    /// Whether each landmark's place is in view (`people::in_view`: inside the
    /// photo, visible or on the person's mask; not crowded out).
    pub in_view: [bool; densebody_pose::NUM_LANDMARKS],
    /// Whether each landmark shows another person instead (`crowd::crowded`):
    /// neither seen nor in view, and held with confidence 0 by the fit.
    pub crowded: [bool; densebody_pose::NUM_LANDMARKS],
    /// The 33 world landmarks (metres, hip-centred, camera axes).
    pub world: Vec<[f32; 3]>,
    /// The detector's score.
    pub score: f32,
}

/// What one reconstruction produced, besides its files.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The crop of the final network pass, photo pixels.
    pub crop: CropBox,
    /// The crop of the locating pass (None with a given box).
    pub first_pass: Option<CropBox>,
    /// Mean fitted-to-predicted vertex distance, millimetres.
    pub fit_residual_mm: f64,
    /// Non-fatal problems, e.g. a poor fit.
    pub warnings: Vec<String>,
    /// The person, when the pose model framed the crop.
    pub person: Option<PersonInfo>,
    /// Median distance (photo pixels) of the fitted body's landmarks from the
    /// detected ones (keypoint-guided fits only).
    pub landmark_error_px: Option<f64>,
    /// Share of the seen landmarks whose fitted position lies within 0.05 and 0.1
    /// of the person's box height of the detected one (PCK against the landmark
    /// model: does the fit follow the evidence?); keypoint-guided fits only.
    pub landmark_pck: Option<[f64; 2]>,
    /// The fitted body's 24 SMPL-named joints (`SMPL24_NAMES` order) as the
    /// reconstruction JSON's `joints_3d`: metres, the crop's view axes (x right,
    /// y down, z away from the camera), origin arbitrary.
    pub joints_3d: Vec<[f32; 3]>,
    /// Wall time of each stage of this reconstruction.
    pub times: StageTimes,
    /// The fit itself (`--scene` places it, the group preview draws it).
    pub fit: std::sync::Arc<densebody_fit::FitResult>,
}

/// Wall time of each stage of one reconstruction, milliseconds (0 for a stage that
/// did not run). `densebody bench pipeline` reports them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Reading and decoding the photo.
    pub decode_ms: f64,
    /// The person detector (every window searched).
    pub detector_ms: f64,
    /// The second person detector, MoveNet MultiPose (the whole photo and its
    /// windows), when its file is in the pose model's folder.
    pub movenet_ms: f64,
    /// The landmark model (every candidate confirmed).
    pub landmarks_ms: f64,
    /// Cropping, input encoding and the network passes (framing and flip views
    /// included).
    pub network_ms: f64,
    /// Re-sampling the map to vertices.
    pub resample_ms: f64,
    /// The body fit.
    pub fit_ms: f64,
    /// Building and writing the outputs (texture baking included).
    pub export_ms: f64,
    /// Drawing the preview.
    pub preview_ms: f64,
    /// Detector runs (the whole photo and each window searched).
    pub detector_runs: usize,
    /// MoveNet runs (the whole photo and each of its windows).
    pub movenet_runs: usize,
    /// Landmark-model runs (each candidate person).
    pub landmark_runs: usize,
}

impl StageTimes {
    /// The stages as (name, ms), in pipeline order.
    pub fn stages(&self) -> [(&'static str, f64); 9] {
        [
            ("decode", self.decode_ms),
            ("detector", self.detector_ms),
            ("movenet", self.movenet_ms),
            ("landmarks", self.landmarks_ms),
            ("network", self.network_ms),
            ("resample", self.resample_ms),
            ("fit", self.fit_ms),
            ("export", self.export_ms),
            ("preview", self.preview_ms),
        ]
    }

    pub fn total_ms(&self) -> f64 {
        self.stages().iter().map(|s| s.1).sum()
    }
}

pub(crate) fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
