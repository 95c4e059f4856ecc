//! Drawn pose evidence stored beside a dataset (`densebody synth --evidence`), for
//! trainers outside this crate (tools/train/gpu/torch_train.py) that cannot pose
//! the body model or draw from the noise model themselves.
//!
//! One file per shard, `DIR/evidence/shard-NNNNN.safetensors`, written before the
//! shard is listed in `index.json` (so a reader that follows the index never finds
//! a shard without it): `points` (n, 33, 2) f32 in the crop's map frame,
//! `confidence` (n, 33) f32, `mask` (n, R, R) u8 (the soft mask x 255), and
//! `reference` (R, R, POSE_CHANNELS) f32: the first sample's evidence encoded by
//! `densebody_net::encode_conditioned` (from the stored, quantised mask), so a
//! reader can check that its own encoding is the network's. The metadata gives the
//! heatmap sigma and landmarks, the first sample index and the drawing seed.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use densebody_net::{InputKind, PoseEvidence, HEATMAP_LANDMARKS, POSE_CHANNELS};
use densebody_synth::Sample;
use safetensors::tensor::TensorView;
use safetensors::Dtype;

use crate::input::EvidenceDrawer;
use crate::TrainError;

/// The folder of the evidence files inside a dataset.
pub const EVIDENCE_DIR: &str = "evidence";
/// The files' `format` metadata.
pub const EVIDENCE_FORMAT: &str = "densebody-evidence-v1";

/// Draws each pushed sample's evidence and writes a file per shard.
pub struct EvidenceWriter {
    drawer: EvidenceDrawer,
    dir: PathBuf,
    shard_size: u64,
    seed: u64,
    pending: Vec<PoseEvidence>,
    first: u64,
}

impl EvidenceWriter {
    /// Files go to `dataset/evidence/`; shards of `shard_size` samples as the
    /// dataset's; `seed` is the drawer's (recorded).
    pub fn create(
        dataset: &Path,
        drawer: EvidenceDrawer,
        shard_size: u64,
        seed: u64,
    ) -> Result<EvidenceWriter, TrainError> {
        let dir = dataset.join(EVIDENCE_DIR);
        std::fs::create_dir_all(&dir).map_err(|error| TrainError::Write {
            path: dir.clone(),
            error,
        })?;
        Ok(EvidenceWriter {
            drawer,
            dir,
            shard_size: shard_size.max(1),
            seed,
            pending: Vec::new(),
            first: 0,
        })
    }

    /// Draws `s`'s evidence (samples in index order); writes the shard's file once
    /// its last sample is in (`total`: the dataset's sample count).
    pub fn push(&mut self, s: &Sample, total: u64) -> Result<(), TrainError> {
        let i = s.meta.index;
        if i != self.first + self.pending.len() as u64 {
            return Err(TrainError::Sample {
                index: i,
                problem: format!(
                    "evidence pushed out of order (expected sample {})",
                    self.first + self.pending.len() as u64
                ),
            });
        }
        self.pending.push(self.drawer.draw(s)?);
        if (i + 1).is_multiple_of(self.shard_size) || i + 1 == total {
            let path = self.dir.join(format!(
                "shard-{:05}.safetensors",
                self.first / self.shard_size
            ));
            write_evidence(&path, &self.pending, self.first, self.seed)?;
            self.first = i + 1;
            self.pending.clear();
        }
        Ok(())
    }
}

/// The soft mask as stored (x 255, rounded).
fn quantise(m: f32) -> u8 {
    (m.clamp(0.0, 1.0) * 255.0).round() as u8
}

fn write_evidence(
    path: &Path,
    evs: &[PoseEvidence],
    first: u64,
    seed: u64,
) -> Result<(), TrainError> {
    let err = |e: String| TrainError::input(path, e);
    let side = evs.first().map_or(0, |e| e.side);
    if evs.is_empty() || evs.iter().any(|e| e.side != side) {
        return Err(err("no evidence, or masks of different sizes".into()));
    }
    let n = evs.len();
    let f32s = |v: &mut dyn Iterator<Item = f32>| v.flat_map(f32::to_le_bytes).collect::<Vec<u8>>();
    let points = f32s(&mut evs.iter().flat_map(|e| e.points.iter().flatten().copied()));
    let confidence = f32s(&mut evs.iter().flat_map(|e| e.confidence.iter().copied()));
    let mask: Vec<u8> = evs
        .iter()
        .flat_map(|e| e.mask.iter().map(|&m| quantise(m)))
        .collect();
    // The first sample as a reader will see it: the mask de-quantised.
    let e0 = &evs[0];
    let stored = PoseEvidence::new(
        e0.points.clone(),
        e0.confidence.clone(),
        mask[..side * side]
            .iter()
            .map(|&m| f32::from(m) / 255.0)
            .collect(),
        side,
    )
    .map_err(|e| err(e.to_string()))?;
    let reference =
        densebody_net::encode_conditioned(InputKind::Pose, side, side, None, Some(&stored))
            .map_err(|e| err(e.to_string()))?;
    let reference = f32s(&mut reference.into_iter());
    let data = [
        ("points", Dtype::F32, vec![n, 33, 2], points),
        ("confidence", Dtype::F32, vec![n, 33], confidence),
        ("mask", Dtype::U8, vec![n, side, side], mask),
        (
            "reference",
            Dtype::F32,
            vec![side, side, POSE_CHANNELS],
            reference,
        ),
    ];
    let views = data
        .iter()
        .map(|(name, dt, shape, b)| TensorView::new(*dt, shape.clone(), b).map(|v| (*name, v)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| err(e.to_string()))?;
    let landmarks: Vec<String> = HEATMAP_LANDMARKS.iter().map(|l| l.to_string()).collect();
    let meta: HashMap<String, String> = [
        ("format", EVIDENCE_FORMAT.to_string()),
        ("first_index", first.to_string()),
        ("seed", seed.to_string()),
        (
            "heatmap_sigma",
            densebody_net::input::HEATMAP_SIGMA.to_string(),
        ),
        ("heatmap_landmarks", landmarks.join(",")),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let bytes = safetensors::serialize(views, Some(meta)).map_err(|e| err(e.to_string()))?;
    densebody_body::fsutil::write_atomic(path, &bytes).map_err(|e| err(e.to_string()))
}
