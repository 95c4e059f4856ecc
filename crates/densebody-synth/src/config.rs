//! Synthesis configuration and the train/test split.

use crate::error::SynthError;
use serde::{Deserialize, Serialize};

/// Dataset split. Train and test use disjoint motion clips and disjoint seed streams;
/// test samples always show the whole body inside the image (no truncation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Test,
}

impl Split {
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }
}

impl std::str::FromStr for Split {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "train" => Ok(Split::Train),
            "test" => Ok(Split::Test),
            other => Err(SynthError::Config(format!(
                "unknown split '{other}' (expected train or test)"
            ))),
        }
    }
}

/// What to generate and how.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    /// Image side in pixels (square images).
    pub resolution: usize,
    /// UV position-map side in pixels.
    pub map_resolution: usize,
    /// Margin around the body's bounding box, as a fraction of its larger side (each side).
    pub margin: f32,
    /// Standard deviation of the shape coefficients (beta ~ N(0, sd^2), clipped).
    pub beta_sd: f32,
    /// |beta_k| is clipped to this.
    pub beta_clip: f32,
    /// Probability of taking a motion-clip frame rather than a procedural pose
    /// (when clips are available).
    pub clip_probability: f32,
    /// Probability of drawing occluders over the person.
    pub occluder_probability: f32,
    /// Apply photo-like degradations (colour jitter, blur, noise, JPEG).
    pub degrade: bool,
    /// Render the photo-like image. Off, a sample is only its geometry (shape,
    /// pose, camera, position map; what the landmark / mask evidence of a
    /// pose-only network is drawn from) and its image a flat grey: no
    /// visibility pass, shading, background, occluders or degradations.
    #[serde(default = "render_by_default")]
    pub render_image: bool,
}

fn render_by_default() -> bool {
    true
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            resolution: 256,
            map_resolution: 256,
            margin: 0.1,
            beta_sd: 1.1,
            beta_clip: 3.0,
            clip_probability: 0.6,
            occluder_probability: 0.3,
            degrade: true,
            render_image: true,
        }
    }
}

impl SynthConfig {
    /// Checks value ranges; returns a config error naming the bad field.
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |m: String| Err(SynthError::Config(m));
        if !(16..=4096).contains(&self.resolution) {
            return bad(format!(
                "resolution {} is outside 16..=4096",
                self.resolution
            ));
        }
        if !(8..=4096).contains(&self.map_resolution) {
            return bad(format!(
                "map resolution {} is outside 8..=4096",
                self.map_resolution
            ));
        }
        if !(0.0..=1.0).contains(&self.margin) {
            return bad(format!("margin {} is outside 0..=1", self.margin));
        }
        if !(self.beta_sd >= 0.0
            && self.beta_sd.is_finite()
            && self.beta_clip >= 0.0
            && self.beta_clip.is_finite())
        {
            return bad("beta_sd and beta_clip must be finite and >= 0".into());
        }
        for (name, p) in [
            ("clip_probability", self.clip_probability),
            ("occluder_probability", self.occluder_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad(format!("{name} {p} is outside 0..=1"));
            }
        }
        Ok(())
    }
}
