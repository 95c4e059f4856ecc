//! Samples as network input: the RGB render, and for a network conditioned on the
//! pose model ([`InputKind::RgbPose`], [`InputKind::Pose`]) the landmarks and mask
//! drawn from the sample's ground truth through the measured noise model
//! ([`crate::evidence`]), encoded by the same code as at inference
//! (`densebody_net::encode_conditioned`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use densebody_body::BodyModel;
use densebody_fit::LandmarkRegressor;
use densebody_net::{InputKind, PoseEvidence};
use densebody_synth::Sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::data::require_file;
use crate::evidence::{load_noise_model, sample_evidence};
use crate::landmark_data::analysis::NoiseModel;
use crate::TrainError;

/// The noise model's file in the pose-model folder (`densebody landmarks learn
/// --noise-out`).
pub const NOISE_MODEL_FILE: &str = "landmark_noise.json";

/// Draws a conditioned network's evidence for a sample: deterministic per (seed,
/// sample index), so a resumed run and every evaluation see the same evidence.
pub struct EvidenceDrawer {
    model: Arc<BodyModel>,
    regressor: LandmarkRegressor,
    noise: NoiseModel,
    seed: u64,
}

impl EvidenceDrawer {
    /// The regressor and noise model from the pose-model folder `dir`.
    pub fn open(model: Arc<BodyModel>, dir: &Path, seed: u64) -> Result<Self, TrainError> {
        let reg_path = dir.join(densebody_pipeline::REGRESSOR_FILE);
        let noise_path = dir.join(NOISE_MODEL_FILE);
        require_file("landmark regressor", &reg_path)?;
        require_file("landmark noise model", &noise_path)?;
        let regressor = LandmarkRegressor::load(&reg_path, &model)
            .map_err(|e| TrainError::input(&reg_path, e))?;
        let noise = load_noise_model(&noise_path)?;
        Ok(EvidenceDrawer {
            model,
            regressor,
            noise,
            seed,
        })
    }

    /// [`EvidenceDrawer::open`] on `pose_dir`, else on the pose-model search's folder.
    pub fn find(
        model: Arc<BodyModel>,
        pose_dir: Option<&Path>,
        seed: u64,
    ) -> Result<Self, TrainError> {
        let dir: PathBuf = match pose_dir {
            Some(d) => d.to_path_buf(),
            None => crate::eval_pipeline::pose_dir(&densebody_pipeline::PoseModelChoice::Default)
                .ok_or_else(|| {
                    TrainError::Options(
                        "the pose evidence needs the landmark regressor and noise model: no pose-model folder found (pass --pose-model DIR)".into(),
                    )
                })?,
        };
        EvidenceDrawer::open(model, &dir, seed)
    }

    /// The evidence of `s` in its crop's map frame.
    pub fn draw(&self, s: &Sample) -> Result<PoseEvidence, TrainError> {
        let mix = self.seed ^ s.meta.index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut rng = ChaCha8Rng::seed_from_u64(mix);
        let d = sample_evidence(&self.model, &self.regressor, s, &self.noise, &mut rng)?;
        let side = s.resolution as f32;
        // Render pixels (centres at +0.5) -> map frame ([-1, 1] over the crop).
        let points = d
            .points
            .iter()
            .map(|p| [p[0] / side * 2.0 - 1.0, p[1] / side * 2.0 - 1.0])
            .collect();
        PoseEvidence::new(points, d.confidence, d.mask, s.resolution).map_err(|e| {
            TrainError::Sample {
                index: s.meta.index,
                problem: format!("drawn pose evidence: {e}"),
            }
        })
    }
}

/// How samples become network input.
pub struct InputEncoder {
    kind: InputKind,
    drawer: Option<EvidenceDrawer>,
}

impl InputEncoder {
    /// RGB only (today's networks).
    pub fn rgb() -> InputEncoder {
        InputEncoder {
            kind: InputKind::Rgb,
            drawer: None,
        }
    }

    /// The encoder of a network that sees `kind`; conditioned kinds read the
    /// regressor and noise model from `pose_dir` (else the pose-model search).
    pub fn new(
        kind: InputKind,
        model: Arc<BodyModel>,
        pose_dir: Option<&Path>,
        seed: u64,
    ) -> Result<InputEncoder, TrainError> {
        if !kind.uses_pose() {
            return Ok(InputEncoder::rgb());
        }
        Ok(InputEncoder {
            kind,
            drawer: Some(EvidenceDrawer::find(model, pose_dir, seed)?),
        })
    }

    pub fn kind(&self) -> InputKind {
        self.kind
    }

    /// The evidence drawn for `s` (None for an RGB network).
    pub fn evidence(&self, s: &Sample) -> Result<Option<PoseEvidence>, TrainError> {
        self.drawer.as_ref().map(|d| d.draw(s)).transpose()
    }

    /// The network input of `samples` (N x R x R x channels, NHWC).
    pub fn encode(&self, samples: &[Sample]) -> Result<Vec<Vec<f32>>, TrainError> {
        samples
            .par_iter()
            .map(|s| {
                let ev = self.evidence(s)?;
                let r = s.resolution;
                densebody_net::encode_conditioned(self.kind, r, r, Some(&s.image), ev.as_ref())
                    .map_err(|e| TrainError::Sample {
                        index: s.meta.index,
                        problem: format!("network input: {e}"),
                    })
            })
            .collect()
    }
}

/// The value a blanked RGB channel takes (mid grey, as the flat image of a
/// geometry-only sample).
pub const BLANK_RGB: f32 = 0.5;

/// Blanks the RGB channels (the first three of each pixel) of a share `p` of the
/// batch `x` (NHWC, one image per sample): which ones depends only on (seed, sample
/// index), so a resumed run blanks the same samples.
pub fn blank_rgb(x: &mut densebody_net::Tensor, samples: &[Sample], p: f32, seed: u64) {
    use rand::Rng;
    if p <= 0.0 || x.c < 3 {
        return;
    }
    let per = x.h * x.w * x.c;
    for (img, s) in x.data.chunks_exact_mut(per).zip(samples) {
        let mix = (seed ^ 0xB1A2_C3D4_E5F6_0718) ^ s.meta.index.wrapping_mul(0xD1B5_4A32_D192_ED03);
        if ChaCha8Rng::seed_from_u64(mix).random::<f32>() < p {
            for px in img.chunks_exact_mut(x.c) {
                px[..3].fill(BLANK_RGB);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use densebody_synth::{PoseSources, Split, SynthConfig, Synthesizer};

    fn pose_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/pose")
    }

    fn samples(model: &Arc<BodyModel>, n: u64) -> Vec<Sample> {
        let poses = PoseSources::procedural_only(model).expect("poses");
        let cfg = SynthConfig {
            resolution: 64,
            map_resolution: 64,
            ..SynthConfig::default()
        };
        let synth = Synthesizer::new(model.clone(), cfg, poses).expect("synth");
        (0..n)
            .map(|i| synth.generate(3, Split::Train, i).expect("sample"))
            .collect()
    }

    #[test]
    fn conditioned_input_is_deterministic_and_puts_the_evidence_on_the_body() {
        let model = Arc::new(densebody_body::default_model().unwrap());
        let s = samples(&model, 6);
        let enc = InputEncoder::new(InputKind::RgbPose, model.clone(), Some(&pose_dir()), 9)
            .expect("encoder");
        let a = enc.encode(&s).unwrap();
        assert_eq!(
            a,
            enc.encode(&s).unwrap(),
            "same seed and index, same input"
        );
        let c = InputKind::RgbPose.channels();
        assert_eq!(a[0].len(), 64 * 64 * c);
        let mut mask_on = 0usize;
        for (x, smp) in a.iter().zip(&s) {
            // RGB first, as the RGB network sees it.
            for p in 0..64 * 64 {
                assert_eq!(x[p * c], f32::from(smp.image[p * 3]) / 255.0);
            }
            mask_on += (0..64 * 64).filter(|&p| x[p * c + c - 1] > 0.5).count();
        }
        // A person fills a good part of a training crop.
        assert!(mask_on > 6 * 64 * 64 / 20, "mask pixels {mask_on}");
        // Another seed draws other noise.
        let other = InputEncoder::new(InputKind::RgbPose, model, Some(&pose_dir()), 10).unwrap();
        assert_ne!(a, other.encode(&s).unwrap());
    }

    #[test]
    fn rgb_dropout_blanks_a_share_of_samples_and_only_their_rgb() {
        let model = Arc::new(densebody_body::default_model().unwrap());
        let s = samples(&model, 40);
        let enc = InputEncoder::new(InputKind::RgbPose, model, Some(&pose_dir()), 9).unwrap();
        let c = InputKind::RgbPose.channels();
        let encoded = enc.encode(&s).unwrap();
        let batch = |p: f32, seed: u64| {
            let mut x = densebody_net::Tensor::zeros(s.len(), 64, 64, c);
            for (dst, src) in x.data.chunks_exact_mut(64 * 64 * c).zip(&encoded) {
                dst.copy_from_slice(src);
            }
            blank_rgb(&mut x, &s, p, seed);
            x
        };
        let blanked = |x: &densebody_net::Tensor| -> Vec<bool> {
            x.data
                .chunks_exact(64 * 64 * c)
                .map(|img| img.chunks_exact(c).all(|px| px[..3] == [BLANK_RGB; 3]))
                .collect()
        };
        assert_eq!(
            batch(0.0, 1).data,
            batch(0.0, 2).data,
            "p = 0 changes nothing"
        );
        let x = batch(0.5, 1);
        let b = blanked(&x);
        let n = b.iter().filter(|&&v| v).count();
        assert!((8..=32).contains(&n), "{n} of 40 blanked at p = 0.5");
        for ((img, src), &was) in x.data.chunks_exact(64 * 64 * c).zip(&encoded).zip(&b) {
            for (px, sp) in img.chunks_exact(c).zip(src.chunks_exact(c)) {
                // The evidence channels always stay; RGB stays unless blanked.
                assert_eq!(px[3..], sp[3..]);
                if !was {
                    assert_eq!(px[..3], sp[..3]);
                }
            }
        }
        // Deterministic per (seed, index); another seed picks other samples.
        assert_eq!(blanked(&batch(0.5, 1)), b);
        assert_ne!(blanked(&batch(0.5, 2)), b);
    }

    #[test]
    fn rgb_needs_no_pose_files_and_missing_files_are_named() {
        let model = Arc::new(densebody_body::default_model().unwrap());
        let enc = InputEncoder::new(
            InputKind::Rgb,
            model.clone(),
            Some(Path::new("/nonexistent")),
            0,
        )
        .expect("RGB needs nothing");
        let s = samples(&model, 1);
        assert_eq!(
            enc.encode(&s).unwrap()[0],
            densebody_net::encode_input(&s[0].image)
        );
        let err = InputEncoder::new(InputKind::Pose, model, Some(Path::new("/nonexistent")), 0)
            .err()
            .expect("missing regressor");
        assert!(err.to_string().contains("/nonexistent"), "{err}");
    }
}
