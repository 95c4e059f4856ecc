//! The DenseBody CNN, losses, training, checkpoints, inference and fast CPU kernels.
//!
//! # Fast CPU path (the default for training and inference)
//!
//! Activations are NHWC f32 [`Tensor`]s. [`DenseBodyNet`] is the network of
//! `tools/bench/torch_reference.py`, the project's PyTorch reference (defined in
//! `tools/bench/densebody_torch.py`): ResNet-18 encoder + 5 decoder stages + conv
//! head, input N x R x R x 3 -> output N x R x R x 3, R a multiple of 32. Inputs are
//! RGB / 255 ([`encode_input`]).
//!
//! ```no_run
//! use densebody_net::{Adam, DenseBodyNet, NetConfig, Tensor};
//! # fn main() -> Result<(), densebody_net::NetError> {
//! let mut net = DenseBodyNet::new(NetConfig { resolution: 128, ..Default::default() }, 42)?;
//! let mut adam = Adam::new(1e-4);
//! let x = Tensor::zeros(8, 128, 128, 3); // NHWC batch
//! // one training step:
//! net.zero_grad();
//! let y = net.forward_train(&x)?;            // N x R x R x 3, BN in training mode
//! let grad = Tensor::zeros(y.n, y.h, y.w, y.c); // dLoss/dy, from the loss
//! net.backward(&grad)?;                      // accumulates parameter gradients
//! adam.step(&mut net.params_and_grads())?;   // names as in the PyTorch state dict
//! net.save(std::path::Path::new("ckpt.safetensors"))?;
//! let net = DenseBodyNet::load(std::path::Path::new("ckpt.safetensors"))?;
//! let out = net.infer(&Tensor::zeros(1, 128, 128, 3))?; // BN folded, ReLU fused
//! # Ok(()) }
//! ```
//!
//! - `forward_train` copies the input and keeps every activation for `backward`;
//!   buffers are reused between steps of the same shape.
//! - `backward` never computes a gradient for the input image.
//! - `params_and_grads()` lists `(name, &mut Param)`: `Param { data, grad }`; conv
//!   weights are held HWIO (`kh, kw, cin, cout`), converted to PyTorch's OIHW only in
//!   checkpoints (`state_dict`, `save`, `load`).
//! - `infer(&self)` runs the BN-folded network (built on first call, invalidated by
//!   any `&mut` use); `to_inference()` gives a standalone [`InferNet`].
//! - Checkpoints are safetensors with PyTorch state-dict names (`encoder.layer1.0.conv1.weight`,
//!   `decoder.1.weight`, ...) and metadata `architecture`, `resolution`, `upsample`,
//!   `input_kind` ([`InputKind`]; absent = `rgb`).
//!   [`WeightsFile::open`] reads the network and all metadata (e.g. `uv_layout`)
//!   from one read of the file.
//! - Work is parallel over rayon's pool; set `RAYON_NUM_THREADS` to limit it.
//!
//! The kernels (`kernels::*`) and layers (`layers::*`) are public for tests and
//! benchmarks; see docs/kernels.md for their design and measurements.

pub mod checkpoint;
pub mod infer;
pub mod input;
pub mod kernels;
pub mod layers;
pub mod loss;
pub mod net;
pub mod optim;
pub mod profile;
pub mod schedule;
pub mod tensor;
pub mod weights;

pub use checkpoint::DEFAULT_WEIGHTS_FILE;
pub use infer::InferNet;
pub use input::{
    encode_conditioned, encode_input, InputKind, PoseEvidence, HEATMAP_LANDMARKS, POSE_CHANNELS,
};
pub use layers::{Param, UpsampleMode};
pub use net::{DenseBodyNet, NetConfig};
pub use optim::Adam;
pub use tensor::Tensor;
pub use weights::WeightsFile;

/// Errors of the network crate.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// A tensor has the wrong shape for the operation.
    #[error("shape error: {0}")]
    Shape(String),
    /// An invalid network configuration.
    #[error("invalid network configuration: {0}")]
    Config(String),
    /// A checkpoint is malformed or does not match the network.
    #[error("bad weights: {0}")]
    Weights(String),
    /// Calls in the wrong order (e.g. backward before forward).
    #[error("invalid state: {0}")]
    State(String),
    /// Reading or writing a file failed (the message names the file).
    #[error("i/o error: {0}")]
    Io(String),
}
