//! The network side of `densebody eval` on the samples' own crops: loading the
//! weights (exported or a training checkpoint) and running the network on a batch
//! of samples, every test-time view averaged.

use std::collections::HashMap;
use std::path::Path;

use densebody_net::{DenseBodyNet, Tensor};
use densebody_pipeline::flip::{self, average_views, view_image, View};
use densebody_synth::Sample;
use densebody_uvmap::UvMapper;

use crate::data::require_file;
use crate::eval_pipeline::sample_rgb;
use crate::input::InputEncoder;
use crate::TrainError;

/// The network of exported weights or of a training checkpoint, and the file's
/// metadata.
pub(crate) fn load_weights(
    path: &Path,
) -> Result<(DenseBodyNet, HashMap<String, String>), TrainError> {
    require_file("network weights", path)?;
    let bad = |e| TrainError::input(path, e);
    let meta = densebody_net::checkpoint::read_metadata(path).map_err(bad)?;
    if meta.contains_key("train_state") {
        let net = densebody_net::checkpoint::load_checkpoint(path)
            .map_err(bad)?
            .0;
        return Ok((net, meta));
    }
    // Exported weights: the one opener every other reader uses.
    let w = densebody_net::WeightsFile::open(path).map_err(bad)?;
    Ok((w.net, w.metadata.into_iter().collect()))
}

/// The network's input for sample `s` in `view`, resized to the network's `r`, with
/// the sample's pose evidence `ev` (mirrored with the view) where the network takes
/// it.
fn net_input(
    s: &Sample,
    r: usize,
    view: View,
    kind: densebody_net::InputKind,
    ev: Option<&densebody_net::PoseEvidence>,
) -> Result<Vec<f32>, TrainError> {
    let img = sample_rgb(s)?;
    // The crop frame is normalised to the crop, so a resized image keeps its map.
    let img = if s.resolution == r {
        img
    } else {
        image::imageops::resize(
            &img,
            r as u32,
            r as u32,
            image::imageops::FilterType::Triangle,
        )
    };
    let ev = ev.map(|e| flip::view_evidence(e, view));
    let img = view_image(&img, view);
    densebody_net::encode_conditioned(kind, r, r, Some(img.as_raw()), ev.as_deref()).map_err(|e| {
        TrainError::Sample {
            index: s.meta.index,
            problem: format!("network input: {e}"),
        }
    })
}

/// One map per sample: the network run on every view of the batch, the views'
/// maps averaged.
pub(crate) fn predict(
    net: &mut DenseBodyNet,
    enc: &InputEncoder,
    mapper: &UvMapper,
    views: &[View],
    samples: &[Sample],
    bn_batch_stats: bool,
) -> Result<Vec<Vec<f32>>, TrainError> {
    let r = net.cfg.resolution;
    let c = net.cfg.input.channels();
    let per = r * r * 3;
    // Drawn once per sample, mirrored per view.
    let evidence = samples
        .iter()
        .map(|s| enc.evidence(s))
        .collect::<Result<Vec<_>, _>>()?;
    let mut outputs = Vec::with_capacity(views.len());
    for &view in views {
        let mut data = Vec::with_capacity(samples.len() * r * r * c);
        for (s, ev) in samples.iter().zip(&evidence) {
            data.extend(net_input(s, r, view, enc.kind(), ev.as_ref())?);
        }
        let x = Tensor::from_vec(samples.len(), r, r, c, data)?;
        outputs.push(if bn_batch_stats {
            net.forward_train(&x)?.clone()
        } else {
            net.infer(&x)?
        });
    }
    (0..samples.len())
        .map(|b| {
            let maps: Vec<Vec<f32>> = outputs
                .iter()
                .map(|y| y.data[b * per..(b + 1) * per].to_vec())
                .collect();
            Ok(average_views(mapper, views, &maps)?)
        })
        .collect()
}
