//! Training data and loss set-up: where samples come from, how they become network
//! batches, and the loss built from the UV masks.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::input::InputEncoder;
use densebody_body::BodyModel;
use densebody_net::loss::MapLoss;
use densebody_net::Tensor;
use densebody_synth::{clips, PoseSources, Sample, SampleStream, ShardReader, Split, Synthesizer};
use densebody_uvmap::masks::NO_PART;
use densebody_uvmap::{MaskOptions, UvMapper};

use crate::TrainError;

/// Where training samples come from.
#[derive(Debug, Clone, PartialEq)]
pub enum DataSource {
    /// Generated on worker threads while the network trains (train split).
    OnTheFly,
    /// A dataset written by `densebody synth` (read cyclically, in index order).
    Shards(PathBuf),
}

/// Pose sources of the synthesiser: procedural, plus the packaged clips unless
/// `procedural_only`, plus the train clips of each pose corpus (docs/poses.md).
/// Clips belong to a split, so corpus clips never reach test-split samples (the
/// training monitor).
pub(crate) fn pose_sources(
    model: &BodyModel,
    procedural_only: bool,
    corpora: &[PathBuf],
) -> Result<PoseSources, TrainError> {
    let mut poses = PoseSources::procedural_only(model)?;
    if !procedural_only {
        poses.clips = clips::builtin_clips(model)?;
        if poses.clips.is_empty() {
            tracing::warn!(
                "no packaged motion clips in {}: procedural poses only",
                clips::CMU_DIR
            );
        }
        for dir in corpora {
            if !dir.is_dir() {
                return Err(TrainError::input(
                    dir,
                    format!("pose corpus {}: no such folder", dir.display()),
                ));
            }
            let corpus = clips::load_corpus(dir, model, Split::Train)
                .map_err(|e| TrainError::input(dir, e))?;
            tracing::info!(
                "{}: {} train clips, {} poses",
                dir.display(),
                corpus.len(),
                corpus.iter().map(|c| c.frames.len()).sum::<usize>()
            );
            poses.clips.extend(corpus);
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
) -> Result<MapLoss, TrainError> {
    let m = mapper.loss_masks(model, masks)?;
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

/// The training sample sequence, positioned at a sample index (for resuming).
pub(crate) enum Feed {
    Stream(SampleStream),
    Shards {
        dir: PathBuf,
        reader: ShardReader,
        next: u64,
    },
}

impl Feed {
    /// The feed of `source` from sample `next` on; a dataset must match the
    /// network's resolution and UV layout.
    pub(crate) fn open(
        source: &DataSource,
        synth: &Arc<Synthesizer>,
        mapper: &UvMapper,
        seed: u64,
        next: u64,
        workers: usize,
    ) -> Result<Feed, TrainError> {
        let dir = match source {
            DataSource::OnTheFly => {
                return Ok(Feed::Stream(SampleStream::new(
                    synth.clone(),
                    seed,
                    Split::Train,
                    next,
                    None,
                    workers.max(1),
                )))
            }
            DataSource::Shards(dir) => dir,
        };
        let r = mapper.resolution();
        let reader = ShardReader::open(dir).map_err(|e| TrainError::input(dir, e))?;
        let ix = reader.index();
        let problem = if ix.resolution != r || ix.map_resolution != r {
            Some(format!(
                "samples are {}^2 (map {}^2), the network is {r}^2",
                ix.resolution, ix.map_resolution
            ))
        } else if ix.uv_layout != mapper.layout_id() {
            Some(format!(
                "UV layout {}, the network uses {}",
                ix.uv_layout,
                mapper.layout_id()
            ))
        } else if reader.is_empty() {
            Some("the dataset has no samples".to_string())
        } else {
            None
        };
        if let Some(p) = problem {
            return Err(TrainError::input(dir, format!("{}: {p}", dir.display())));
        }
        Ok(Feed::Shards {
            dir: dir.clone(),
            reader,
            next,
        })
    }

    pub(crate) fn next_sample(&mut self) -> Result<Sample, TrainError> {
        match self {
            Feed::Stream(s) => Ok(s.next().ok_or(TrainError::StreamEnded)??),
            Feed::Shards { dir, reader, next } => {
                let i = *next % reader.len();
                *next += 1;
                reader.get(i).map_err(|e| TrainError::input(dir, e))
            }
        }
    }
}

/// Encodes samples into an NHWC batch (the network's input encoding through `enc`,
/// as at inference) and copies their maps into `target`.
pub fn fill_batch(
    samples: &[Sample],
    enc: &InputEncoder,
    x: &mut Tensor,
    target: &mut Vec<f32>,
) -> Result<(), TrainError> {
    let r = samples.first().map(|s| s.resolution).unwrap_or(0);
    let c = enc.kind().channels();
    for s in samples {
        if s.resolution != r
            || s.map_resolution != r
            || s.image.len() != r * r * 3
            || s.map.len() != r * r * 3
        {
            return Err(TrainError::Sample {
                index: s.meta.index,
                problem: format!(
                    "{}^2 with a {}^2 map, the batch is {r}^2",
                    s.resolution, s.map_resolution
                ),
            });
        }
    }
    x.resize(samples.len(), r, r, c);
    target.clear();
    for (b, (input, s)) in enc.encode(samples)?.iter().zip(samples).enumerate() {
        x.data[b * r * r * c..(b + 1) * r * r * c].copy_from_slice(input);
        target.extend_from_slice(&s.map);
    }
    Ok(())
}

/// Checks that `path` is an existing file, else a [`TrainError::Input`] naming it.
pub(crate) fn require_file(what: &str, path: &Path) -> Result<(), TrainError> {
    if path.is_file() {
        Ok(())
    } else {
        Err(TrainError::missing(what, path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use densebody_synth::SynthConfig;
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
    fn fill_batch_encodes_like_inference_and_checks_sizes() {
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
        let enc = InputEncoder::rgb();
        fill_batch(&s, &enc, &mut x, &mut t).unwrap();
        assert_eq!(x.shape(), (2, 32, 32, 3));
        assert_eq!(t.len(), 2 * 32 * 32 * 3);
        let n = 32 * 32 * 3;
        assert_eq!(x.data[n..], densebody_net::encode_input(&s[1].image)[..]);
        assert_eq!(x.data[n + 5], f32::from(s[1].image[5]) / 255.0);
        assert_eq!(&t[..n], &s[0].map[..]);
        let mut bad = s.clone();
        bad[1].map.truncate(10);
        let e = fill_batch(&bad, &enc, &mut x, &mut t).unwrap_err();
        assert_eq!(e.kind(), crate::ErrorKind::BadInput, "{e}");
    }
}
