//! The names of the ONNX files. Where they are looked for is the pipeline's
//! one search order (`densebody_pipeline::assets`), not this crate's business.

pub const DETECTOR_FILE: &str = "pose_detection.onnx";
pub const LANDMARK_FILE: &str = "pose_landmark_heavy.onnx";
/// The second person detector, optional: loaded from the detector's folder
/// when it is there.
pub const MOVENET_FILE: &str = "movenet_multipose.onnx";
/// Names the folder holding both files, overriding the search.
pub const POSE_DIR_ENV: &str = "DENSEBODY_POSE_DIR";
