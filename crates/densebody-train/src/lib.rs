//! Training and evaluation of the DenseBody network: the training loop
//! ([`train()`]), the evaluation loop ([`evaluate()`]) and its metrics
//! ([`metrics`]). Both feed the network through [`input::InputEncoder`], which
//! encodes with `densebody_net::encode_conditioned` as inference does, so training
//! and inference cannot drift apart; conditioned networks get pose evidence drawn
//! from the ground truth through the measured noise model ([`evidence`]).

#![forbid(unsafe_code)]

mod data;
mod error;
mod eval;
mod eval_net;
pub mod eval_people;
mod eval_pipeline;
pub mod eval_real;
mod eval_report;
pub mod evidence;
pub mod evidence_file;
pub mod input;
pub mod landmark_data;
pub mod lift;
pub mod metrics;
mod train;

pub use data::{build_loss, fill_batch, DataSource};
pub use error::{ErrorKind, TrainError};
pub use eval::{
    evaluate, EvalOptions, EvalProgress, EvalReport, EvidenceOracle, Facing, Occlusion,
};
pub use eval_people::{evaluate_people, PeopleOptions, PeopleReport};
pub use eval_real::{evaluate_real, RealOptions, RealReport};
pub use train::{
    checkpoint_path, evaluate_set, export_checkpoint, train, weights_metadata, LogLine, Progress,
    TrainOptions, TrainSummary, MONITOR_SEED,
};
