//! Training checkpoints (weights + Adam moments + schedule position, so `--resume`
//! continues bit-for-bit), and the shipped-weights export (f16, with recipe
//! metadata). Where the default weights are looked for is the pipeline's
//! (`densebody_pipeline::assets`).
//!
//! A checkpoint is one safetensors file: the network's state dict (f32, PyTorch
//! names), `adam.m.NAME` / `adam.v.NAME` per parameter (f32, flat, in the net's
//! parameter layout), metadata `architecture`, `resolution`, `upsample`, `adam`
//! (JSON hyper-parameters and step count) and `train_state` ([`TrainState`] JSON).

use crate::net::DenseBodyNet;
use crate::schedule::LrSchedule;
use crate::weights::{
    config_from_metadata, f32_bytes, metadata_of, net_metadata, serialise, state_value, tensor_f32,
    write_atomic, StateValue,
};
use crate::{Adam, NetError};
use safetensors::tensor::Dtype;
use safetensors::SafeTensors;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// File name of the shipped default weights (under `assets/weights/`; the search
/// order is `densebody_pipeline::assets`).
pub const DEFAULT_WEIGHTS_FILE: &str = "densebody_default.safetensors";

/// Where training stands: everything besides weights and moments that a resumed
/// run needs to continue the same schedule on the same data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Optimiser updates done.
    pub step: u64,
    /// Index of the next training sample of the data stream.
    pub next_sample: u64,
    /// Images per step.
    pub batch: usize,
    /// Seed of the network initialisation and of the data stream.
    pub seed: u64,
    pub schedule: LrSchedule,
    /// Total steps the run was started for.
    pub total_steps: u64,
    /// Wall time spent training so far, seconds (summed over resumed runs).
    pub elapsed_s: f64,
    /// Free-form description of the run (loss weights, data source...), kept as is.
    pub recipe: serde_json::Value,
}

#[derive(Serialize, Deserialize)]
struct AdamMeta {
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    weight_decay: f32,
    t: u64,
}

/// Writes a training checkpoint (temp file + rename, so a kill never leaves half a file).
pub fn save_checkpoint(
    path: &Path,
    net: &mut DenseBodyNet,
    adam: &Adam,
    state: &TrainState,
) -> Result<(), NetError> {
    let mut tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = net
        .state_dict()
        .into_iter()
        .map(|(n, v)| match v {
            StateValue::F32 { shape, data } => (n, Dtype::F32, shape, f32_bytes(&data)),
            StateValue::I64(x) => (n, Dtype::I64, vec![], x.to_le_bytes().to_vec()),
        })
        .collect();
    let names: Vec<String> = net.params_and_grads().into_iter().map(|(n, _)| n).collect();
    let (m, v) = adam.moments();
    if !m.is_empty() {
        if m.len() != names.len() {
            return Err(NetError::State(format!(
                "Adam holds {} moments for {} parameters",
                m.len(),
                names.len()
            )));
        }
        for (i, name) in names.iter().enumerate() {
            tensors.push((
                format!("adam.m.{name}"),
                Dtype::F32,
                vec![m[i].len()],
                f32_bytes(&m[i]),
            ));
            tensors.push((
                format!("adam.v.{name}"),
                Dtype::F32,
                vec![v[i].len()],
                f32_bytes(&v[i]),
            ));
        }
    }
    let mut meta = net_metadata(&net.cfg);
    let am = AdamMeta {
        lr: adam.lr,
        beta1: adam.beta1,
        beta2: adam.beta2,
        eps: adam.eps,
        weight_decay: adam.weight_decay,
        t: adam.t,
    };
    let json =
        |e: serde_json::Error| NetError::Weights(format!("cannot encode checkpoint metadata: {e}"));
    meta.insert("adam".into(), serde_json::to_string(&am).map_err(json)?);
    meta.insert(
        "train_state".into(),
        serde_json::to_string(state).map_err(json)?,
    );
    write_atomic(path, &serialise(tensors, meta)?)
}

/// The safetensors metadata of a weights or checkpoint file.
pub fn read_metadata(path: &Path) -> Result<HashMap<String, String>, NetError> {
    let bytes =
        std::fs::read(path).map_err(|e| NetError::Io(format!("{}: {e}", path.display())))?;
    let md =
        metadata_of(&bytes).map_err(|e| NetError::Weights(format!("{}: {e}", path.display())))?;
    Ok(md.into_iter().collect())
}

/// Reads a checkpoint written by [`save_checkpoint`]: the network, the optimiser and
/// the training state.
pub fn load_checkpoint(path: &Path) -> Result<(DenseBodyNet, Adam, TrainState), NetError> {
    let what = path.display().to_string();
    let bad = |m: String| NetError::Weights(format!("{what}: {m}"));
    let bytes = std::fs::read(path).map_err(|e| NetError::Io(format!("{what}: {e}")))?;
    let md = metadata_of(&bytes).map_err(bad)?;
    let cfg = config_from_metadata(&md).map_err(bad)?;
    let state: TrainState = serde_json::from_str(
        md.get("train_state")
            .ok_or_else(|| bad("no train_state metadata: not a training checkpoint".into()))?,
    )
    .map_err(|e| bad(format!("train_state metadata: {e}")))?;
    let am: AdamMeta = serde_json::from_str(
        md.get("adam")
            .ok_or_else(|| bad("no adam metadata".into()))?,
    )
    .map_err(|e| bad(format!("adam metadata: {e}")))?;
    let mut net = DenseBodyNet::new(cfg, 0).map_err(|e| bad(e.to_string()))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| bad(format!("not a safetensors file ({e})")))?;
    let mut sd = HashMap::new();
    let mut moments: HashMap<String, Vec<f32>> = HashMap::new();
    for (name, v) in st.tensors() {
        if name.starts_with("adam.") {
            moments.insert(name.clone(), tensor_f32(&name, &v).map_err(bad)?);
            continue;
        }
        let val = state_value(&name, &v).map_err(bad)?;
        sd.insert(name, val);
    }
    net.load_state_dict(sd).map_err(|e| bad(e.to_string()))?;
    let mut adam = Adam::new(am.lr);
    adam.beta1 = am.beta1;
    adam.beta2 = am.beta2;
    adam.eps = am.eps;
    adam.weight_decay = am.weight_decay;
    adam.t = am.t;
    if !moments.is_empty() {
        let (mut ms, mut vs) = (Vec::new(), Vec::new());
        for (name, p) in net.params_and_grads() {
            let m = moments
                .remove(&format!("adam.m.{name}"))
                .ok_or_else(|| bad(format!("adam.m.{name} is missing")))?;
            let v = moments
                .remove(&format!("adam.v.{name}"))
                .ok_or_else(|| bad(format!("adam.v.{name} is missing")))?;
            if m.len() != p.data.len() || v.len() != p.data.len() {
                return Err(bad(format!(
                    "Adam moments of {name} have {} values, the parameter {}",
                    m.len(),
                    p.data.len()
                )));
            }
            ms.push(m);
            vs.push(v);
        }
        if let Some(extra) = moments.keys().next() {
            return Err(bad(format!("unexpected entry {extra}")));
        }
        adam.set_moments(ms, vs).map_err(|e| bad(e.to_string()))?;
    }
    Ok((net, adam, state))
}

/// Writes inference weights: the state dict in f32, or with `half` in f16 (tensors
/// f16 cannot hold stay f32), with the network metadata plus `extra` (uv_layout,
/// recipe, steps...). [`DenseBodyNet::load`] reads the result.
pub fn export_weights(
    net: &DenseBodyNet,
    path: &Path,
    half: bool,
    extra: &BTreeMap<String, String>,
) -> Result<(), NetError> {
    let tensors = net
        .state_dict()
        .into_iter()
        .map(|(n, v)| match v {
            StateValue::F32 { shape, data } => {
                // f16 tops out at 65504; keep such a tensor exact instead of saturating it.
                if half && data.iter().all(|x| x.abs() < 65000.0) {
                    let b: Vec<u8> = data
                        .iter()
                        .flat_map(|&x| half::f16::from_f32(x).to_le_bytes())
                        .collect();
                    (n, Dtype::F16, shape, b)
                } else {
                    (n, Dtype::F32, shape, f32_bytes(&data))
                }
            }
            StateValue::I64(x) => (n, Dtype::I64, vec![], x.to_le_bytes().to_vec()),
        })
        .collect();
    let mut meta = net_metadata(&net.cfg);
    for (k, v) in extra {
        if meta.contains_key(k) {
            return Err(NetError::Weights(format!("metadata key {k} is reserved")));
        }
        meta.insert(k.clone(), v.clone());
    }
    write_atomic(path, &serialise(tensors, meta)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::{NetConfig, ARCHITECTURE};
    use crate::Tensor;

    fn tiny_net() -> DenseBodyNet {
        DenseBodyNet::new(
            NetConfig {
                resolution: 32,
                ..Default::default()
            },
            5,
        )
        .unwrap()
    }

    fn one_step(net: &mut DenseBodyNet, adam: &mut Adam, seed: f32) {
        let x = Tensor::from_vec(
            2,
            32,
            32,
            3,
            (0..2 * 32 * 32 * 3)
                .map(|i| ((i as f32 * 0.37 + seed).sin() + 1.0) * 0.5)
                .collect(),
        )
        .unwrap();
        net.zero_grad();
        let y = net.forward_train(&x).unwrap();
        let g = Tensor::from_vec(
            y.n,
            y.h,
            y.w,
            y.c,
            y.data.iter().map(|v| v.signum() * 1e-3).collect(),
        )
        .unwrap();
        net.backward(&g).unwrap();
        adam.step(&mut net.params_and_grads()).unwrap();
    }

    fn state() -> TrainState {
        TrainState {
            step: 1,
            next_sample: 2,
            batch: 2,
            seed: 5,
            schedule: LrSchedule::constant(1e-3),
            total_steps: 10,
            elapsed_s: 1.5,
            recipe: serde_json::json!({"tv_lambda": 0.1}),
        }
    }

    #[test]
    fn checkpoint_round_trip_continues_identically() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/ckpt.safetensors");
        let (mut a, mut adam_a) = (tiny_net(), Adam::new(1e-3));
        one_step(&mut a, &mut adam_a, 0.0);
        save_checkpoint(&path, &mut a, &adam_a, &state()).unwrap();
        let (mut b, mut adam_b, st) = load_checkpoint(&path).unwrap();
        assert_eq!(st, state());
        assert_eq!(adam_b.t, 1);
        assert_eq!(adam_b.moments().0, adam_a.moments().0);
        assert_eq!(adam_b.moments().1, adam_a.moments().1);
        // The next step from the restored state is bit-identical to the original's
        // (on one thread: parallel reductions may split work differently per run).
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        pool.install(|| {
            one_step(&mut a, &mut adam_a, 1.0);
            one_step(&mut b, &mut adam_b, 1.0);
        });
        assert_eq!(a.state_dict(), b.state_dict());
        assert!(
            !std::path::Path::new(&format!("{}.tmp", path.display())).exists(),
            "temp file left behind"
        );
    }

    #[test]
    fn bad_checkpoints_are_rejected_with_the_file_name() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("junk.safetensors");
        std::fs::write(&p, b"not a safetensors file").unwrap();
        let e = load_checkpoint(&p).err().unwrap().to_string();
        assert!(e.contains("junk.safetensors"), "{e}");
        // Plain weights (no training state) are not a checkpoint.
        let w = dir.path().join("w.safetensors");
        tiny_net().save(&w).unwrap();
        let e = load_checkpoint(&w).err().unwrap().to_string();
        assert!(e.contains("train_state"), "{e}");
        assert!(load_checkpoint(&dir.path().join("missing.safetensors")).is_err());
    }

    #[test]
    fn f16_export_loads_and_carries_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("w16.safetensors");
        let net = tiny_net();
        let extra = BTreeMap::from([
            ("uv_layout".to_string(), "test-layout".to_string()),
            ("steps".to_string(), "7".to_string()),
        ]);
        export_weights(&net, &p, true, &extra).unwrap();
        let full = dir.path().join("w32.safetensors");
        export_weights(&net, &full, false, &extra).unwrap();
        let (s16, s32) = (
            std::fs::metadata(&p).unwrap().len(),
            std::fs::metadata(&full).unwrap().len(),
        );
        assert!(
            s16 * 10 < s32 * 6,
            "f16 file {s16} B is not about half of {s32} B"
        );
        let md = read_metadata(&p).unwrap();
        assert_eq!(md["uv_layout"], "test-layout");
        assert_eq!(md["architecture"], ARCHITECTURE);
        let back = DenseBodyNet::load(&p).unwrap();
        let x = Tensor::from_vec(
            1,
            32,
            32,
            3,
            (0..32 * 32 * 3).map(|i| (i % 7) as f32 / 7.0).collect(),
        )
        .unwrap();
        let (ya, yb) = (net.infer(&x).unwrap(), back.infer(&x).unwrap());
        let scale = ya
            .data
            .iter()
            .map(|v| v.abs())
            .fold(0.0f32, f32::max)
            .max(1e-6);
        let err = ya
            .data
            .iter()
            .zip(&yb.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(
            err / scale < 2e-2,
            "f16 weights change the output by {err} (scale {scale})"
        );
        let exact = DenseBodyNet::load(&full).unwrap();
        assert_eq!(exact.state_dict(), net.state_dict());
        let bad = BTreeMap::from([("architecture".to_string(), "x".to_string())]);
        assert!(
            export_weights(&net, &p, true, &bad).is_err(),
            "reserved keys are refused"
        );
    }

    #[test]
    fn weights_file_reads_net_and_metadata_once() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("w.safetensors");
        let net = tiny_net();
        let extra = BTreeMap::from([("uv_layout".to_string(), "test-layout".to_string())]);
        export_weights(&net, &p, false, &extra).unwrap();
        let w = crate::WeightsFile::open(&p).unwrap();
        assert_eq!(w.path, p);
        assert_eq!(w.uv_layout(), Some("test-layout"));
        assert_eq!(w.metadata["architecture"], ARCHITECTURE);
        assert_eq!(w.metadata["resolution"], "32");
        assert_eq!(w.net.state_dict(), net.state_dict());
        // Plain `save` writes no uv_layout.
        net.save(&p).unwrap();
        assert_eq!(crate::WeightsFile::open(&p).unwrap().uv_layout(), None);
        for bad in [dir.path().join("missing.safetensors"), {
            let j = dir.path().join("junk.safetensors");
            std::fs::write(&j, b"junk").unwrap();
            j
        }] {
            let e = crate::WeightsFile::open(&bad).unwrap_err().to_string();
            assert!(e.contains(&bad.display().to_string()), "{e}");
        }
    }
}
